//! The LMIs posed for Clarabel's PSD-triangle cone.
//!
//! Clarabel solves `min ½xᵀPx + qᵀx` s.t. `Ax + s = b`, `s ∈ K`. An LMI
//! `F(v) = C + Σ v_k B_k ⪰ ε I` becomes `s = svec(F(v) − εI)`, i.e.
//! `b = svec(C − εI)` and column `k` of `A` is `−svec(B_k)`.
//!
//! `svec` is Clarabel's layout (checked by a test against the discrete Lyapunov
//! equation): the **upper triangle in column-major order** `(0,0), (0,1), (1,1),
//! (0,2), …`, off-diagonal entries multiplied by `√2`.

use super::lmi::AffineLmi;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use std::time::Instant;

/// Index of entry `(i, j)`, `i ≤ j`, in the svec of an `n × n` matrix.
#[inline]
pub fn svec_index(i: usize, j: usize) -> usize {
    debug_assert!(i <= j);
    j * (j + 1) / 2 + i
}

/// `svec(M)` in Clarabel's layout (upper triangle, column-major, `√2` off-diagonal).
pub fn svec(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    let mut v = vec![0.0; n * (n + 1) / 2];
    for j in 0..n {
        for i in 0..=j {
            let s = if i == j {
                1.0
            } else {
                std::f64::consts::SQRT_2
            };
            v[svec_index(i, j)] = s * 0.5 * (m[(i, j)] + m[(j, i)]);
        }
    }
    v
}

/// Inverse of [`svec`].
pub fn smat(v: &[f64], n: usize) -> nalgebra::DMatrix<f64> {
    let mut m = nalgebra::DMatrix::zeros(n, n);
    for j in 0..n {
        for i in 0..=j {
            let s = if i == j {
                1.0
            } else {
                std::f64::consts::FRAC_1_SQRT_2
            };
            let x = s * v[svec_index(i, j)];
            m[(i, j)] = x;
            m[(j, i)] = x;
        }
    }
    m
}

/// What to optimize.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum ConicObjective {
    /// No objective (feasibility): `q = 0`.
    Feasibility,
    /// Minimize variable `index` (here `t = γ²`).
    Minimize(usize),
    /// Maximize a common margin `s`: every block `⪰ s·I`, `s ≤ 1`.
    MaxMargin,
}

/// One conic problem: affine PSD blocks, linear lower bounds, equalities.
#[derive(Debug, Clone)]
pub struct ConicProblem<'a> {
    /// Number of decision variables.
    pub n_vars: usize,
    /// PSD blocks, each `⪰ margin·I`.
    pub blocks: &'a [AffineLmi],
    /// Margin `ε` applied to every block.
    pub margin: f64,
    /// Lower bounds `v_k ≥ b`.
    pub lower_bounds: Vec<(usize, f64)>,
    /// Equalities `v_k = b`.
    pub equalities: Vec<(usize, f64)>,
    /// The objective.
    pub objective: ConicObjective,
}

/// What Clarabel returned.
#[derive(Debug, Clone)]
pub struct ConicOutcome {
    /// Clarabel's status (`Solved`, `PrimalInfeasible`, …).
    pub status: SolverStatus,
    /// Whether the status is `Solved` or `AlmostSolved`.
    pub solved: bool,
    /// Whether Clarabel reported (almost) primal infeasibility.
    pub infeasible: bool,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Wall time of set-up and solve, in seconds.
    pub seconds: f64,
    /// The primal solution (decision variables; for `MaxMargin` without the margin).
    pub x: Vec<f64>,
    /// The margin reached (for `MaxMargin`).
    pub margin_value: f64,
    /// Clarabel's primal objective value (it minimizes: for `MaxMargin`, `−margin`).
    pub primal_objective: f64,
    /// Clarabel's dual objective value; `primal_objective − dual_objective` is the
    /// duality gap it stopped at.
    pub dual_objective: f64,
    /// Clarabel's dual variables, one per constraint row (equalities, linear
    /// rows, then each block's svec); with a primal infeasibility, the
    /// certificate. Read by [`super::solver::farkas`].
    pub z: Vec<f64>,
}

/// Sets OpenBLAS (used inside Clarabel's PSD cones) to one thread: its
/// multi-threaded kernels sum in another order, which moved γ_min in the fifth
/// digit; single-threaded, every answer is bit-for-bit repeatable (and these
/// problems are too small to gain from threads).
fn single_threaded_blas() {
    extern "C" {
        fn openblas_set_num_threads(n: std::ffi::c_int);
    }
    static ONCE: std::sync::Once = std::sync::Once::new();
    // SAFETY: a plain setter of OpenBLAS' global thread count, called once.
    ONCE.call_once(|| unsafe { openblas_set_num_threads(1) });
}

/// Builds the problem data and calls Clarabel (no time limit).
pub fn solve(p: &ConicProblem<'_>) -> Result<ConicOutcome, String> {
    solve_within(p, f64::INFINITY)
}

/// [`solve`] with Clarabel's wall-time limit `seconds` (it then stops with
/// [`SolverStatus::MaxTime`]); the answer is the same as [`solve`]'s whenever the
/// limit is not reached.
pub fn solve_within(p: &ConicProblem<'_>, seconds: f64) -> Result<ConicOutcome, String> {
    solve_limited(p, seconds, MAX_ITERATIONS)
}

/// Clarabel's interior-point iteration limit per solve (unless the design sets
/// `max_iterations`).
pub const MAX_ITERATIONS: u32 = 200;

/// The work of one Clarabel interior-point iteration on `p`, in units of
/// `10⁶`: `Σ_j d_j² + n²`, `d_j = m_j(m_j + 1)/2` the svec length of block `j`
/// (size `m_j`) and `n` the number of variables: the entries of the dense
/// blocks of Clarabel's KKT system (one `d_j × d_j` block per PSD cone, and
/// the variables'), which its assembly and sparse factorization work through
/// each iteration. An estimate of an iteration's time that depends only on the
/// problem's shape, not on the machine or its load: over the CI campaign's
/// solves (docs/synthesis.md §6) one unit took 40–160 ms on the shared
/// 2-core machine, where `Σ d_j³` (the dense factorization's count, the
/// estimate before) spread 130–1070 ms per its unit.
pub fn kkt_work(p: &ConicProblem<'_>) -> f64 {
    let square = |d: usize| (d as f64).powi(2);
    let blocks: f64 = p
        .blocks
        .iter()
        .map(|b| square(b.dim() * (b.dim() + 1) / 2))
        .sum();
    (blocks + square(p.n_vars)) * 1e-6
}

/// The default [`crate::synthesis::Design::work_budget`]: the budget of one
/// synthesis for Clarabel's work, the sum over all its Clarabel iterations
/// (the interior Farkas certificate's included) of [`kkt_work`]. Chosen from
/// both campaigns with the budget off (docs/synthesis.md §3, "Why 1000", has
/// the commands and the numbers): about 1.5 times the most that any
/// certificate or proof of infeasibility used (the larger campaign's proof of
/// seed 255); no CI model reaches it.
pub const CLARABEL_WORK_BUDGET: f64 = 1000.0;

/// [`solve_within`] with at most `max_iter` interior-point iterations (then
/// [`SolverStatus::MaxIterations`]).
pub fn solve_limited(
    p: &ConicProblem<'_>,
    seconds: f64,
    max_iter: u32,
) -> Result<ConicOutcome, String> {
    solve_tol(p, seconds, max_iter, None)
}

/// [`solve_limited`] with Clarabel's gap and feasibility tolerances set to
/// `tol` (None: Clarabel's defaults, `1e−8`).
///
/// Three named steps: `assemble` the data, `settings`, then Clarabel's solve
/// read back by `outcome`.
pub fn solve_tol(
    p: &ConicProblem<'_>,
    seconds: f64,
    max_iter: u32,
    tol: Option<f64>,
) -> Result<ConicOutcome, String> {
    single_threaded_blas();
    let started = Instant::now();
    let data = assemble(p);
    let settings = settings(seconds, max_iter, tol)?;
    let mut solver = DefaultSolver::new(&data.p, &data.q, &data.a, &data.b, &data.cones, settings)
        .map_err(|e| format!("Clarabel rejected the problem data: {e:?}"))?;
    solver.solve();
    Ok(outcome(p, &solver.solution, started))
}

/// A conic problem given directly in Clarabel's form (`P = 0`): `min qᵀx`
/// s.t. `Ax + s = b`, `s ∈ cones`, `A` by its columns' `(row, value)` entries.
pub(crate) struct RawConic {
    /// The objective `q` (its length is the number of variables).
    pub(crate) q: Vec<f64>,
    /// The columns of `A`.
    pub(crate) cols: Vec<Vec<(usize, f64)>>,
    /// The right-hand side `b` (its length is the number of rows).
    pub(crate) b: Vec<f64>,
    /// The cones, in row order.
    pub(crate) cones: Vec<SupportedConeT<f64>>,
}

/// Solves a [`RawConic`] with the settings of [`solve`] (no time limit, at
/// most `max_iter` iterations): the status, `x` and the iterations.
pub(crate) fn solve_raw(
    r: RawConic,
    max_iter: u32,
) -> Result<(SolverStatus, Vec<f64>, u32), String> {
    single_threaded_blas();
    let n = r.q.len();
    let a = csc_of_columns(r.b.len(), r.cols);
    let settings = settings(f64::INFINITY, max_iter, None)?;
    let mut solver = DefaultSolver::new(
        &CscMatrix::zeros((n, n)),
        &r.q,
        &a,
        &r.b,
        &r.cones,
        settings,
    )
    .map_err(|e| format!("Clarabel rejected the problem data: {e:?}"))?;
    solver.solve();
    let sol = &solver.solution;
    Ok((sol.status, sol.x.clone(), sol.iterations))
}

/// Clarabel's data of one [`ConicProblem`]: `min ½xᵀPx + qᵀx` s.t.
/// `Ax + s = b`, `s ∈ cones`.
struct ClarabelData {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

/// The rows of `p` in Clarabel's order: the equalities (zero cone), the lower
/// bounds and `m ≤ 1` (non-negative cone), then one PSD-triangle cone per block
/// (module documentation); for `MaxMargin` one more column, the margin `m`.
fn assemble(p: &ConicProblem<'_>) -> ClarabelData {
    let extra = usize::from(p.objective == ConicObjective::MaxMargin);
    let n = p.n_vars + extra;
    let mut cols: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    let mut b: Vec<f64> = Vec::new();
    let mut cones = Vec::new();
    let mut row = 0;

    if !p.equalities.is_empty() {
        for &(k, val) in &p.equalities {
            cols[k].push((row, 1.0));
            b.push(val);
            row += 1;
        }
        cones.push(SupportedConeT::ZeroConeT(p.equalities.len()));
    }
    let n_lin = p.lower_bounds.len() + extra;
    if n_lin > 0 {
        // v_k ≥ lb  ⇔  s = v_k − lb ≥ 0  ⇔  A = −1, b = −lb.
        for &(k, lb) in &p.lower_bounds {
            cols[k].push((row, -1.0));
            b.push(-lb);
            row += 1;
        }
        if extra == 1 {
            // margin ≤ 1  ⇔  s = 1 − m ≥ 0.
            cols[p.n_vars].push((row, 1.0));
            b.push(1.0);
            row += 1;
        }
        cones.push(SupportedConeT::NonnegativeConeT(n_lin));
    }
    for blk in p.blocks {
        let m = blk.dim();
        let mut c = blk.constant.clone();
        for i in 0..m {
            c[(i, i)] -= p.margin;
        }
        b.extend(svec(&c));
        for (k, entries) in &blk.terms {
            for &(r, cc, val) in entries {
                let (i, j) = (cc, r); // lower (r ≥ c) → upper (i ≤ j)
                let s = if i == j {
                    1.0
                } else {
                    std::f64::consts::SQRT_2
                };
                cols[*k].push((row + svec_index(i, j), -s * val));
            }
        }
        if extra == 1 {
            for i in 0..m {
                cols[p.n_vars].push((row + svec_index(i, i), 1.0));
            }
        }
        row += m * (m + 1) / 2;
        cones.push(SupportedConeT::PSDTriangleConeT(m));
    }
    let a = csc_of_columns(row, cols);
    let mut q = vec![0.0; n];
    match p.objective {
        ConicObjective::Feasibility => {}
        ConicObjective::Minimize(k) => q[k] = 1.0,
        ConicObjective::MaxMargin => q[p.n_vars] = -1.0,
    }
    ClarabelData {
        p: CscMatrix::zeros((n, n)),
        q,
        a,
        b,
        cones,
    }
}

/// The `rows × cols.len()` CSC matrix of the columns' `(row, value)` entries
/// (sorted by row; duplicates summed, none expected).
fn csc_of_columns(rows: usize, cols: Vec<Vec<(usize, f64)>>) -> CscMatrix<f64> {
    let n = cols.len();
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for mut col in cols {
        col.sort_by_key(|&(r, _)| r);
        let mut last: Option<usize> = None;
        for (r, v) in col {
            if last == Some(r) {
                *nzval.last_mut().unwrap() += v;
            } else {
                rowval.push(r);
                nzval.push(v);
                last = Some(r);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(rows, n, colptr, rowval, nzval)
}

/// Clarabel's settings: quiet, one thread, the iteration and time limits, and
/// the tolerances `tol` (None: Clarabel's defaults).
fn settings(
    seconds: f64,
    max_iter: u32,
    tol: Option<f64>,
) -> Result<clarabel::solver::DefaultSettings<f64>, String> {
    // Clarabel's default tolerances. On the paper's decay-rate min-t problem they
    // stop 0.7 % above the certified γ_min(r) (0.322065 vs 0.319756), and tighter
    // ones approach it only slowly (0.321443 at 1e-10, 0.321268 at 1e-12): that is
    // why `synthesize` computes γ_min(r) with the barrier method (`barrier.rs`) and
    // uses Clarabel as the fallback.
    let mut builder = DefaultSettingsBuilder::default();
    builder
        .verbose(false)
        // The KKT factorization dominates: faer's supernodal LDLᵀ where the
        // KKT matrix fills in (Clarabel's "auto" choice by the fill of an AMD
        // ordering), QDLDL otherwise; one thread, so the answer does not depend
        // on the thread count.
        .direct_solve_method("auto".to_string())
        .max_threads(1)
        .max_iter(max_iter)
        .time_limit(seconds.max(0.0));
    if let Some(t) = tol {
        builder
            .tol_gap_abs(t)
            .tol_gap_rel(t)
            .tol_feas(t)
            .tol_infeas_abs(t)
            .tol_infeas_rel(t)
            .tol_ktratio(t.sqrt());
    }
    builder
        .build()
        .map_err(|e| format!("Clarabel settings: {e:?}"))
}

/// What Clarabel's `sol` says about `p`.
fn outcome(
    p: &ConicProblem<'_>,
    sol: &clarabel::solver::DefaultSolution<f64>,
    started: Instant,
) -> ConicOutcome {
    let status = sol.status;
    let solved = matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved);
    let infeasible = matches!(
        status,
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible
    );
    let x = sol.x[..p.n_vars].to_vec();
    let margin_value = if p.objective == ConicObjective::MaxMargin {
        sol.x[p.n_vars]
    } else {
        p.margin
    };
    ConicOutcome {
        status,
        solved,
        infeasible,
        iterations: sol.iterations,
        seconds: started.elapsed().as_secs_f64(),
        x,
        margin_value,
        primal_objective: sol.obj_val,
        dual_objective: sol.obj_val_dual,
        z: sol.z.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    #[test]
    fn svec_round_trip_and_layout() {
        let m = DMatrix::from_row_slice(3, 3, &[1., 2., 4., 2., 3., 5., 4., 5., 6.]);
        let v = svec(&m);
        let r2 = std::f64::consts::SQRT_2;
        let want = [1., 2. * r2, 3., 4. * r2, 5. * r2, 6.];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-15);
        }
        assert!((smat(&v, 3) - m).abs().max() < 1e-15);
    }

    /// Discrete Lyapunov inequality `P − AᵀPA ⪰ I`, `P ⪰ 0`, `min tr P`: its
    /// optimum is the solution of the Lyapunov equation `P − AᵀPA = I`.
    #[test]
    fn lyapunov_inequality_matches_equation() {
        let a = DMatrix::from_row_slice(2, 2, &[0.5, 0.3, -0.2, 0.7]);
        // variables: svec-free packing of symmetric P: p00, p01, p11
        let idx = [(0, 0), (0, 1), (1, 1)];
        let mut terms = Vec::new();
        let mut terms_p = Vec::new();
        for (k, &(i, j)) in idx.iter().enumerate() {
            let mut e = DMatrix::<f64>::zeros(2, 2);
            e[(i, j)] = 1.0;
            e[(j, i)] = 1.0;
            let f = &e - a.transpose() * &e * &a;
            let mut ent = Vec::new();
            for c in 0..2 {
                for r in c..2 {
                    if f[(r, c)] != 0.0 {
                        ent.push((r, c, f[(r, c)]));
                    }
                }
            }
            terms.push((k, ent));
            terms_p.push((k, vec![(j, i, 1.0)]));
        }
        let lyap = AffineLmi {
            constant: -DMatrix::<f64>::identity(2, 2),
            terms,
        };
        let pos = AffineLmi {
            constant: DMatrix::zeros(2, 2),
            terms: terms_p,
        };
        // Every feasible P satisfies P ⪰ P* (the equation's solution), so
        // min p00 is attained at p00 = P*_00.
        let blocks = [lyap, pos];
        let out = solve(&ConicProblem {
            n_vars: 3,
            blocks: &blocks,
            margin: 0.0,
            lower_bounds: vec![],
            equalities: vec![],
            objective: ConicObjective::Minimize(0),
        })
        .unwrap();
        assert!(out.solved, "{}", out.status);
        // Solve P − AᵀPA = I by fixed-point iteration P = Σ (Aᵀ)^k A^k.
        let mut p = DMatrix::<f64>::identity(2, 2);
        let mut term = DMatrix::<f64>::identity(2, 2);
        for _ in 0..400 {
            term = a.transpose() * &term * &a;
            p += &term;
        }
        assert!(
            (out.x[0] - p[(0, 0)]).abs() < 1e-6,
            "{} vs {}",
            out.x[0],
            p[(0, 0)]
        );
    }
}
