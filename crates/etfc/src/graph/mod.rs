//! Undirected communication graphs and their Laplacians (paper §II).
//!
//! `L = D − W` for symmetric non-negative edge weights `W`; the graph must be
//! connected, so `0 = λ1 < λ2 ≤ … ≤ λN`. The synthesis needs only `λ2` and `λN`
//! (paper Theorem 1); the simulation needs the neighbor lists (`O(N + E)` per step).
//!
//! # Families
//!
//! Deterministic: [`Graph::complete`], [`Graph::ring`], [`Graph::path`],
//! [`Graph::star`], [`Graph::torus`], [`Graph::grid`]. Seeded random (same seed,
//! same edge list on every platform — see the PRNG notes in `rng.rs`):
//! [`Graph::random_regular`] and [`Graph::k_nearest`], whose `λN/λ2` stays
//! bounded as `N` grows (expanders with high probability), unlike rings, paths and
//! grids where `λ2 → 0`.
//!
//! # Eigenvalues
//!
//! [`Graph::lambda2_lambda_n`] uses, in this order: a closed form (complete, ring,
//! path, star, torus, grid and the ring lattice [`Graph::k_nearest`] with no extra
//! edges, all with one common edge weight, e.g. after [`Graph::scaled`] or
//! [`Graph::normalized`]); a dense symmetric eigendecomposition for
//! `N ≤` [`DENSE_MAX`]; otherwise the sparse Lanczos iteration of
//! [`Graph::lambda2_lambda_n_lanczos`] (see `graph/lanczos.rs` for the method),
//! falling back to the dense solver if Lanczos fails and `N ≤` [`DENSE_LIMIT`].
//!
//! Size: over 800 lines (about 1150 without the unit tests): `Graph` is one type with
//! its constructors, the CSR storage and the eigenvalue dispatch; the methods
//! (Lanczos, the random draws) are in `graph/`.

mod lanczos;
mod random;

use crate::error::{Error, Result};
use crate::rng::Rng;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// Largest `N` for which [`Graph::lambda2_lambda_n`] uses the dense eigensolver directly.
pub const DENSE_MAX: usize = 400;
/// Largest `N` that [`Graph::lambda2_lambda_n_dense`] accepts (`O(N³)` time, `O(N²)` memory).
pub const DENSE_LIMIT: usize = 4000;
/// Default relative residual tolerance of the Lanczos iteration: `‖Lv − λv‖ ≤ tol·λN`.
pub const LANCZOS_TOL: f64 = 1e-10;
/// Bound on the Lanczos steps of [`Graph::lambda2_lambda_n`] (beyond it: an error).
pub(crate) const LANCZOS_MAX_ITER: usize = 5000;
/// Above this many agents a graph without a closed form gets a *bracket* from
/// [`Graph::lambda2_lambda_n`]: the Ritz values widened outward by their residuals
/// (see [`Graph::lambda_bracket`]).
pub const LANCZOS_BRACKET_MIN: usize = 200_000;
/// The residual tolerances (relative to `λN`) tried in turn for a bracket: the
/// first whose `λ2` bracket is within 10 % of the Ritz value is used.
pub const LANCZOS_BRACKET_TOLS: [f64; 4] = [1e-3, 1e-5, 1e-7, LANCZOS_TOL];

/// How [`Graph::lambda2_lambda_n`] obtains `(λ2, λN)` for a graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum SpectrumMethod {
    /// A closed form of the unit-weight family (ring, path, star, grid, torus, complete, …).
    ClosedForm,
    /// A dense symmetric eigendecomposition (`N ≤ DENSE_MAX`).
    Dense,
    /// The Lanczos Ritz values to the residual tolerance [`LANCZOS_TOL`]·λN.
    Lanczos,
    /// `N > LANCZOS_BRACKET_MIN`: the Lanczos Ritz values widened outward by their
    /// residuals, `λ2 = θ₂ − r₂`, `λN = θN + rN` (conservative for the synthesis).
    LanczosBracket,
}

/// The family a graph was built from (recorded for reports and closed forms).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
#[non_exhaustive]
pub enum GraphKind {
    /// Every pair connected (unit weights).
    Complete,
    /// Cycle 1–2–…–N–1.
    Ring,
    /// Path 1–2–…–N.
    Path,
    /// Agent 1 connected to every other agent.
    Star,
    /// An explicit edge list.
    Edges,
    /// A seeded random `d`-regular simple graph ([`Graph::random_regular`]).
    RandomRegular,
    /// A ring lattice plus seeded random long-range edges ([`Graph::k_nearest`]).
    KNearest,
    /// A 2-D torus, the grid with wrap-around ([`Graph::torus`]).
    Torus,
    /// A 2-D grid without wrap-around ([`Graph::grid`]).
    Grid,
}

impl GraphKind {
    /// The name a scenario's `[graph].kind` uses (`"random-regular"`, `"k-nearest"`, …).
    pub fn name(self) -> &'static str {
        match self {
            GraphKind::Complete => "complete",
            GraphKind::Ring => "ring",
            GraphKind::Path => "path",
            GraphKind::Star => "star",
            GraphKind::Edges => "edges",
            GraphKind::RandomRegular => "random-regular",
            GraphKind::KNearest => "k-nearest",
            GraphKind::Torus => "torus",
            GraphKind::Grid => "grid",
        }
    }
}

/// Which closed form (if any) gives the spectrum of the unit-weight graph.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Spectrum {
    /// No closed form: dense or Lanczos.
    General,
    Complete,
    Ring,
    Path,
    Star,
    /// Cartesian product of two cycles (a cycle of length 1 is a point, of length 2 an edge).
    Torus(usize, usize),
    /// Cartesian product of two paths.
    Grid(usize, usize),
    /// Circulant: `i ~ i ± 1, …, i ± k (mod N)`.
    RingLattice(usize),
}

/// Settings of [`Graph::lambda2_lambda_n_lanczos`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LanczosOptions {
    /// Relative residual tolerance: converged when `‖Lv − λv‖ ≤ tol·λN` at both ends.
    pub tol: f64,
    /// Bound on the Lanczos steps; running out is an [`Error::Computation`].
    pub max_iter: usize,
    /// Form the Ritz vectors in a second pass (twice the work) and check the true
    /// residuals, instead of trusting the Lanczos estimate `β_k·|s_k|`.
    pub verify: bool,
}

impl Default for LanczosOptions {
    fn default() -> Self {
        LanczosOptions {
            tol: LANCZOS_TOL,
            max_iter: LANCZOS_MAX_ITER,
            verify: false,
        }
    }
}

/// What [`Graph::lambda2_lambda_n_lanczos`] found, with its convergence diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LanczosEigs {
    /// `λ2` (Ritz value, or the Rayleigh quotient of the Ritz vector when verified).
    pub lambda2: f64,
    /// `λN` (Ritz value, or the Rayleigh quotient of the Ritz vector when verified).
    pub lambda_n: f64,
    /// `‖L v − λ2 v‖` for the unit Ritz vector `v` of `λ2` (estimate unless `verified`).
    pub residual2: f64,
    /// `‖L v − λN v‖` for the unit Ritz vector `v` of `λN` (estimate unless `verified`).
    pub residual_n: f64,
    /// Lanczos steps taken (the Krylov dimension).
    pub iterations: usize,
    /// Sparse Laplacian products, both passes and the checks included.
    pub matvecs: usize,
    /// Whether the residuals were computed from explicit Ritz vectors.
    pub verified: bool,
}

/// An undirected weighted graph on agents `0..n` (1-based in files and output).
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    n: usize,
    kind: GraphKind,
    /// CSR adjacency: neighbors of `i` are `adj[start[i]..start[i+1]]`.
    start: Vec<usize>,
    adj: Vec<(usize, f64)>,
    degree: Vec<f64>,
    /// `Some(w)` when every edge has weight `w` (closed forms scale by `w`).
    uniform_weight: Option<f64>,
    spectrum: Spectrum,
    /// A complete graph stored without its `N(N−1)` adjacency entries
    /// (`O(N)` memory; every pair is adjacent with weight `uniform_weight`).
    implicit_complete: bool,
    /// `(λ2, λN)` once computed (the eigen-solve of a large graph is the slow
    /// part of `check`, synthesis and verify; it is done once per graph).
    eigs: EigCache,
}

/// A write-once cache of `(λ2, λN)`; ignored by `==` (a cached and an uncached
/// copy of one graph are the same graph).
#[derive(Debug, Clone, Default)]
struct EigCache(std::sync::OnceLock<(f64, f64)>);

impl PartialEq for EigCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

/// Below this `λ2` the synthesis refuses a connected graph: the LMI's
/// `λ`-dependent blocks are then indistinguishable from the disconnected case
/// in double precision.
pub const LAMBDA2_MIN: f64 = 1e-12;

/// Complete graphs with more agents than this are stored implicitly.
pub const IMPLICIT_COMPLETE_MIN: usize = 512;

/// The neighbors of one agent with their weights, in increasing order.
#[derive(Debug, Clone)]
#[non_exhaustive]
pub enum Neighbors<'a> {
    /// Stored adjacency (CSR).
    Stored(std::slice::Iter<'a, (usize, f64)>),
    /// Every other agent of an implicitly stored complete graph.
    All {
        /// The agent whose neighbors these are.
        of: usize,
        /// Next candidate.
        next: usize,
        /// Number of agents.
        n: usize,
        /// The common weight.
        w: f64,
    },
}

impl Iterator for Neighbors<'_> {
    type Item = (usize, f64);
    fn next(&mut self) -> Option<(usize, f64)> {
        match self {
            Neighbors::Stored(it) => it.next().copied(),
            Neighbors::All { of, next, n, w } => {
                if *next == *of {
                    *next += 1;
                }
                if *next >= *n {
                    return None;
                }
                *next += 1;
                Some((*next - 1, *w))
            }
        }
    }
    fn size_hint(&self) -> (usize, Option<usize>) {
        let k = match self {
            Neighbors::Stored(it) => it.len(),
            Neighbors::All { of, next, n, .. } => {
                n.saturating_sub(*next) - usize::from(*of >= *next && *of < *n)
            }
        };
        (k, Some(k))
    }
}

impl ExactSizeIterator for Neighbors<'_> {}

/// `2 − 2 cos θ` without cancellation for small `θ` (`4 sin²(θ/2)` there).
fn one_minus_cos2(theta: f64) -> f64 {
    if theta < std::f64::consts::FRAC_PI_2 {
        let s = (0.5 * theta).sin();
        4.0 * s * s
    } else {
        2.0 - 2.0 * theta.cos()
    }
}

/// `(λ2, λmax)` of the cycle `C_m` as a simple graph (`None` for λ2 when `m = 1`).
fn cycle_extremes(m: usize) -> (Option<f64>, f64) {
    use std::f64::consts::PI;
    match m {
        1 => (None, 0.0),
        2 => (Some(2.0), 2.0),
        _ => {
            let mf = m as f64;
            (
                Some(one_minus_cos2(2.0 * PI / mf)),
                one_minus_cos2(2.0 * PI * (m / 2) as f64 / mf),
            )
        }
    }
}

/// `(λ2, λmax)` of the path `P_m` (`None` for λ2 when `m = 1`).
fn path_extremes(m: usize) -> (Option<f64>, f64) {
    use std::f64::consts::PI;
    if m == 1 {
        return (None, 0.0);
    }
    let mf = m as f64;
    (
        Some(one_minus_cos2(PI / mf)),
        one_minus_cos2(PI * (mf - 1.0) / mf),
    )
}

/// `(λ2, λN)` of a Cartesian product from the factors' extremes.
fn product_extremes(a: (Option<f64>, f64), b: (Option<f64>, f64)) -> (f64, f64) {
    let l2 = match (a.0, b.0) {
        (Some(x), Some(y)) => x.min(y),
        (Some(x), None) | (None, Some(x)) => x,
        (None, None) => 0.0,
    };
    (l2, a.1 + b.1)
}

/// Weighted degrees (and so λN ≤ 2·d_max) must stay finite in f64.
fn check_degrees(degree: &[f64]) -> Result<()> {
    match degree.iter().position(|d| !(d.is_finite() && *d < 1e150)) {
        Some(i) => Err(Error::Graph(format!(
            "agent {}: the weighted degree {:e} overflows (λN would not be finite); scale the \
             weights down",
            i + 1,
            degree[i]
        ))),
        None => Ok(()),
    }
}

fn graph_err(msg: String) -> Error {
    Error::Graph(msg)
}

/// Refuses, before building, a graph whose adjacency would not fit in
/// [`crate::limits::memory_budget`] (an [`Error::Limit`] with the estimate).
fn check_edge_memory(what: &str, edges: u128) -> Result<()> {
    let bytes = edges as f64 * crate::limits::BYTES_PER_EDGE as f64;
    crate::limits::check_memory(
        &format!("{what} ({edges} edges)"),
        bytes,
        "use fewer agents or a smaller degree (formation control needs connectivity, not density)",
    )
}

impl Graph {
    /// Builds a graph from an undirected edge list `(i, j, weight)`, 0-based.
    /// Duplicate edges are an error; self-loops are an error.
    pub fn from_weighted_edges(n: usize, edges: &[(usize, usize, f64)]) -> Result<Self> {
        Self::build(n, edges, GraphKind::Edges)
    }

    /// Builds a graph from an unweighted edge list, 0-based.
    pub fn from_edges(n: usize, edges: &[(usize, usize)]) -> Result<Self> {
        let e: Vec<_> = edges.iter().map(|&(i, j)| (i, j, 1.0)).collect();
        Self::build(n, &e, GraphKind::Edges)
    }

    /// The complete graph, `L = N·I − 11ᵀ`; above [`IMPLICIT_COMPLETE_MIN`] agents
    /// it is stored implicitly (`O(N)` memory instead of `N(N−1)` entries).
    pub fn complete(n: usize) -> Result<Self> {
        if n > IMPLICIT_COMPLETE_MIN {
            return Ok(Graph {
                n,
                kind: GraphKind::Complete,
                start: vec![0; n + 1],
                adj: Vec::new(),
                degree: vec![(n - 1) as f64; n],
                uniform_weight: Some(1.0),
                spectrum: Spectrum::Complete,
                implicit_complete: true,
                eigs: EigCache::default(),
            });
        }
        let mut e = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                e.push((i, j, 1.0));
            }
        }
        Ok(Self::build(n, &e, GraphKind::Complete)?.with_spectrum(Spectrum::Complete))
    }

    /// The ring (cycle) graph; `n ≥ 3`.
    pub fn ring(n: usize) -> Result<Self> {
        if n < 3 {
            return Err(Error::Graph(format!(
                "a ring needs at least 3 agents (got {n})"
            )));
        }
        let g = Self::from_rows(n, 2 * n, GraphKind::Ring, |i, row| {
            row.extend([(i + n - 1) % n, (i + 1) % n]);
            row.sort_unstable();
        })?;
        Ok(g.with_spectrum(Spectrum::Ring))
    }

    /// The path graph.
    pub fn path(n: usize) -> Result<Self> {
        let g = Self::from_rows(n, 2 * n.saturating_sub(1), GraphKind::Path, |i, row| {
            row.extend(i.checked_sub(1));
            row.extend((i + 1 < n).then_some(i + 1));
        })?;
        Ok(g.with_spectrum(Spectrum::Path))
    }

    /// The star graph centered at agent 1.
    pub fn star(n: usize) -> Result<Self> {
        let g = Self::from_rows(n, 2 * n.saturating_sub(1), GraphKind::Star, |i, row| {
            if i == 0 {
                row.extend(1..n);
            } else {
                row.push(0);
            }
        })?;
        Ok(g.with_spectrum(Spectrum::Star))
    }

    /// The `rows × cols` torus (grid with wrap-around in both directions), agent
    /// `r·cols + c` at row `r`, column `c`, unit weights.
    ///
    /// Eigenvalues `(2 − 2cos(2πa/rows)) + (2 − 2cos(2πb/cols))`. A dimension of 1
    /// has no edges along it (`torus(1, n)` is the ring); a dimension of 2 has a
    /// single edge along it (the wrap-around coincides with the direct edge and is
    /// kept once, so that factor is the path `P2`, eigenvalues 0 and 2).
    pub fn torus(rows: usize, cols: usize) -> Result<Self> {
        let n = Self::grid_size("torus", rows, cols)?;
        // Neighbors along both cycles; a cycle of length 1 adds none (the
        // wrap-around is the agent itself) and of length 2 one (both ways
        // reach the same agent: kept once).
        let g = Self::from_rows(n, 4 * n, GraphKind::Torus, |i, row| {
            let (r, c) = (i / cols, i % cols);
            row.extend([
                ((r + rows - 1) % rows) * cols + c,
                r * cols + (c + cols - 1) % cols,
                r * cols + (c + 1) % cols,
                ((r + 1) % rows) * cols + c,
            ]);
            row.retain(|&j| j != i);
            row.sort_unstable();
            row.dedup();
        })?;
        Ok(g.with_spectrum(Spectrum::Torus(rows, cols)))
    }

    /// The `rows × cols` grid without wrap-around, agent `r·cols + c`, unit weights.
    ///
    /// Eigenvalues `(2 − 2cos(πa/rows)) + (2 − 2cos(πb/cols))` (sums of path eigenvalues).
    pub fn grid(rows: usize, cols: usize) -> Result<Self> {
        let n = Self::grid_size("grid", rows, cols)?;
        let g = Self::from_rows(n, 4 * n, GraphKind::Grid, |i, row| {
            let (r, c) = (i / cols, i % cols);
            row.extend((r > 0).then(|| i - cols));
            row.extend((c > 0).then(|| i - 1));
            row.extend((c + 1 < cols).then_some(i + 1));
            row.extend((r + 1 < rows).then_some(i + cols));
        })?;
        Ok(g.with_spectrum(Spectrum::Grid(rows, cols)))
    }

    fn grid_size(what: &str, rows: usize, cols: usize) -> Result<usize> {
        if rows == 0 || cols == 0 {
            return Err(graph_err(format!(
                "{what}: rows and cols must be ≥ 1 (got rows = {rows}, cols = {cols})"
            )));
        }
        match rows.checked_mul(cols) {
            Some(n) if n >= 2 => Ok(n),
            Some(n) => Err(graph_err(format!(
                "{what}: rows·cols = {n}, but a formation needs at least 2 agents \
                 (got rows = {rows}, cols = {cols})"
            ))),
            None => Err(graph_err(format!(
                "{what}: rows·cols overflows (rows = {rows}, cols = {cols})"
            ))),
        }
    }

    /// A random simple connected `d`-regular graph on `n` agents, from `seed`.
    ///
    /// Method: a uniform pairing of the `n·d` half-edges (configuration model),
    /// self-loops and repeated edges repaired by random edge switches (which never
    /// create new defects); redrawn if disconnected (at most 100 draws). The result
    /// is close to, though not exactly, uniform over `d`-regular graphs. `d = 2`
    /// draws a uniformly random Hamiltonian cycle (the only connected 2-regular
    /// graphs); `2d ≥ n` draws a random `(n − 1 − d)`-regular graph and takes its
    /// complement (always connected then). Requires `n ≥ 2`, `1 ≤ d < n`, `n·d` even,
    /// and `d ≥ 2` unless `n = 2`. Any seed, zero included; the same seed gives the
    /// same edge list on every platform.
    ///
    /// Size: about 90 lines: the special cases (n = 2, d = 2, the complement
    /// route) and the pairing-and-switch draw in one place, so that the order of
    /// the random numbers, and so every edge list, stays what it is.
    pub fn random_regular(n: usize, d: usize, seed: u64) -> Result<Self> {
        let err = |m: String| Err(graph_err(format!("random_regular(n = {n}, d = {d}): {m}")));
        if n < 2 {
            return err(format!("n must be ≥ 2 agents (got n = {n})"));
        }
        if d >= n {
            return err(format!(
                "the degree d must be < n, a simple graph has at most n − 1 = {} neighbors",
                n - 1
            ));
        }
        if d == 0 || (d == 1 && n > 2) {
            return err(format!(
                "the degree d must be ≥ 2 (a {d}-regular graph on {n} agents is disconnected)"
            ));
        }
        if (n * d) % 2 == 1 {
            return err(
                "n·d must be even (the sum of the degrees is twice the number of edges)".into(),
            );
        }
        if n.checked_mul(d).is_none_or(|m| m >= u32::MAX as usize) {
            return err("n·d is too large (must be < 2³²)".into());
        }
        // The complement route holds the complement's edges too.
        check_edge_memory(
            &format!("random-regular graph with N = {n}, d = {d}"),
            (n as u128 * d as u128) / 2 + (n as u128 * (n - 1 - d).min(d) as u128) / 2,
        )?;
        let mut rng = Rng::new(seed);
        let edges = if 2 * d >= n {
            let dc = n - 1 - d;
            let comp = if dc == 0 {
                Vec::new()
            } else {
                (0..100)
                    .find_map(|_| random::pair_stubs(n, dc, &mut rng, &|_, _| false))
                    .ok_or_else(|| {
                        graph_err(format!(
                            "random_regular(n = {n}, d = {d}): could not draw the complement graph"
                        ))
                    })?
            };
            let mut nb: Vec<Vec<usize>> = vec![Vec::new(); n];
            for &(u, v) in &comp {
                nb[u].push(v);
                nb[v].push(u);
            }
            let mut e = Vec::with_capacity(n * d / 2);
            for (i, l) in nb.iter_mut().enumerate() {
                l.sort_unstable();
                let mut it = l.iter().peekable();
                for j in i + 1..n {
                    while it.peek().is_some_and(|&&x| x < j) {
                        it.next();
                    }
                    if it.peek() != Some(&&j) {
                        e.push((i, j, 1.0));
                    }
                }
            }
            e
        } else if d == 2 {
            let mut p: Vec<usize> = (0..n).collect();
            rng.shuffle(&mut p);
            (0..n).map(|i| (p[i], p[(i + 1) % n], 1.0)).collect()
        } else {
            let mut found = None;
            for _ in 0..100 {
                let Some(pairs) = random::pair_stubs(n, d, &mut rng, &|_, _| false) else {
                    continue;
                };
                let e: Vec<_> = pairs.into_iter().map(|(u, v)| (u, v, 1.0)).collect();
                let g = Self::build_unchecked(n, &e, GraphKind::RandomRegular)?;
                if g.unreached_agent().is_none() {
                    found = Some(g);
                    break;
                }
            }
            return found.ok_or_else(|| {
                graph_err(format!(
                    "random_regular(n = {n}, d = {d}): no simple connected graph in 100 draws \
                     (try another seed or a larger d)"
                ))
            });
        };
        Self::build(n, &edges, GraphKind::RandomRegular)
    }

    /// A ring lattice with seeded random long-range edges (Newman–Watts-like:
    /// edges are added, never rewired, so the graph stays connected).
    ///
    /// Agent `i` links to its `k` nearest agents on each side (`i ± 1, …, i ± k mod n`),
    /// then `extra` long-range edges per agent are added: a random `extra`-regular
    /// simple graph that avoids the lattice edges (same pairing-and-switch method as
    /// [`Graph::random_regular`]; when `n·extra` is odd one agent gets `extra − 1`).
    /// Degrees are `2k + extra`. With `extra ≥ 1` the graph is an expander with high
    /// probability (bounded `λN/λ2`); `extra = 0` is the plain ring lattice, whose
    /// eigenvalues `Σ_{s ≤ k} (2 − 2cos(2πas/n))` are used in closed form. Requires
    /// `n ≥ 3`, `k ≥ 1`, `2k < n` and `2k + extra ≤ n − 1`.
    pub fn k_nearest(n: usize, k: usize, extra: usize, seed: u64) -> Result<Self> {
        let err = |m: String| {
            Err(graph_err(format!(
                "k_nearest(n = {n}, k = {k}, extra = {extra}): {m}"
            )))
        };
        if n < 3 {
            return err(format!("n must be ≥ 3 agents (got n = {n})"));
        }
        if k == 0 {
            return err("k must be ≥ 1 (neighbors on each side of the ring)".into());
        }
        if 2 * k >= n {
            return err(format!(
                "k is too large: 2k must be < n (k = {k} neighbors on each side of {n} agents)"
            ));
        }
        if 2 * k + extra > n - 1 {
            return err(format!(
                "extra is too large: the degree 2k + extra = {} must be ≤ n − 1 = {}",
                2 * k + extra,
                n - 1
            ));
        }
        if n.checked_mul(extra).is_none_or(|m| m >= u32::MAX as usize) {
            return err("n·extra is too large (must be < 2³²)".into());
        }
        check_edge_memory(
            &format!("k-nearest graph with N = {n}, k = {k}, extra = {extra}"),
            n as u128 * (2 * k + extra) as u128 / 2,
        )?;
        let mut e = Vec::with_capacity(n * (2 * k + extra) / 2);
        for i in 0..n {
            for s in 1..=k {
                e.push((i, (i + s) % n, 1.0));
            }
        }
        if extra > 0 {
            let mut rng = Rng::new(seed);
            let (nn, kk) = (n as u32, k as u32);
            let lattice = move |u: u32, v: u32| {
                let d = u.abs_diff(v);
                d.min(nn - d) <= kk
            };
            let pairs = (0..100)
                .find_map(|_| random::pair_stubs(n, extra, &mut rng, &lattice))
                .ok_or_else(|| {
                    graph_err(format!(
                        "k_nearest(n = {n}, k = {k}, extra = {extra}): could not place the \
                         extra long-range edges in 100 draws (the graph is too dense; lower extra)"
                    ))
                })?;
            e.extend(pairs.into_iter().map(|(u, v)| (u, v, 1.0)));
        }
        let g = Self::build(n, &e, GraphKind::KNearest)?;
        Ok(if extra == 0 {
            g.with_spectrum(Spectrum::RingLattice(k))
        } else {
            g
        })
    }

    fn with_spectrum(mut self, s: Spectrum) -> Self {
        self.spectrum = s;
        self
    }

    /// The CSR adjacency of a connected unit-weight family straight from its
    /// rows: `row(i, buf)` pushes the neighbors of `i` in ascending order (no
    /// duplicates, no `i`). No edge list is formed and nothing is sorted, so a
    /// ring of 10^7 agents takes its final 0.5 GB and no more.
    /// `entries` is the number of adjacency entries (`2·edges`) or a bound.
    fn from_rows(
        n: usize,
        entries: usize,
        kind: GraphKind,
        mut row: impl FnMut(usize, &mut Vec<usize>),
    ) -> Result<Self> {
        if n < 2 {
            return Err(Error::Graph(format!(
                "a formation needs at least 2 agents (got {n})"
            )));
        }
        // The CSR in huge pages (crate::hugepage), advised before it is filled.
        let mut start = Vec::with_capacity(n + 1);
        let mut adj = Vec::with_capacity(entries);
        let mut degree = Vec::with_capacity(n);
        crate::hugepage::advise(&mut start);
        crate::hugepage::advise(&mut adj);
        crate::hugepage::advise(&mut degree);
        let mut buf = Vec::new();
        start.push(0);
        for i in 0..n {
            buf.clear();
            row(i, &mut buf);
            debug_assert!(buf.windows(2).all(|p| p[0] < p[1]) && !buf.contains(&i));
            adj.extend(buf.iter().map(|&j| (j, 1.0)));
            start.push(adj.len());
            degree.push(buf.len() as f64);
        }
        adj.shrink_to_fit();
        Ok(Graph {
            n,
            kind,
            start,
            adj,
            degree,
            uniform_weight: Some(1.0),
            spectrum: Spectrum::General,
            implicit_complete: false,
            eigs: EigCache::default(),
        })
    }

    fn build(n: usize, edges: &[(usize, usize, f64)], kind: GraphKind) -> Result<Self> {
        let g = Self::build_unchecked(n, edges, kind)?;
        if let Some(comp) = g.unreached_agent() {
            return Err(Error::Graph(format!(
                "the graph is disconnected (λ2 = 0): agent {} cannot be reached from agent 1; \
                 formation control needs a connected graph",
                comp + 1
            )));
        }
        Ok(g)
    }

    /// Validates the edges and builds the CSR adjacency (rows sorted by neighbor),
    /// without the connectivity check. Reports the first bad edge in list order.
    ///
    /// Size: about 90 lines: the first invalid edge, the CSR counts, the rows'
    /// fill and sort, the first repeated edge; the passes share the row offsets.
    fn build_unchecked(n: usize, edges: &[(usize, usize, f64)], kind: GraphKind) -> Result<Self> {
        if n < 2 {
            return Err(Error::Graph(format!(
                "a formation needs at least 2 agents (got {n})"
            )));
        }
        // First edge that is out of range, a self-loop or badly weighted.
        let first_invalid = edges
            .iter()
            .position(|&(i, j, w)| i >= n || j >= n || i == j || !(w.is_finite() && w > 0.0));
        let valid = &edges[..first_invalid.unwrap_or(edges.len())];
        // The CSR in huge pages (crate::hugepage): `count` becomes `start`, and
        // `slots` is collected in place into `adj`.
        let mut count = crate::hugepage::filled(n + 1, 0usize);
        for &(i, j, _) in valid {
            count[i + 1] += 1;
            count[j + 1] += 1;
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let start = count;
        let mut fill = start.clone();
        // (neighbor, weight, edge index) per row.
        let mut slots = crate::hugepage::filled(2 * valid.len(), (0usize, 0.0f64, 0usize));
        for (k, &(i, j, w)) in valid.iter().enumerate() {
            slots[fill[i]] = (j, w, k);
            fill[i] += 1;
            slots[fill[j]] = (i, w, k);
            fill[j] += 1;
        }
        drop(fill);
        // First repeated edge in list order: the smallest index of a second occurrence.
        let mut first_dup: Option<usize> = None;
        for i in 0..n {
            let row = &mut slots[start[i]..start[i + 1]];
            row.sort_unstable_by_key(|&(j, _, k)| (j, k));
            for p in row.windows(2) {
                if p[0].0 == p[1].0 {
                    first_dup = Some(first_dup.map_or(p[1].2, |d| d.min(p[1].2)));
                }
            }
        }
        if let Some(k) = first_dup {
            let (i, j, _) = edges[k];
            return Err(Error::Graph(format!(
                "edge {} ({}, {}) is listed twice",
                k + 1,
                i + 1,
                j + 1
            )));
        }
        if let Some(k) = first_invalid {
            let (i, j, w) = edges[k];
            return Err(Error::Graph(if i >= n || j >= n {
                format!(
                    "edge {} ({}, {}) names an agent outside 1..{n}",
                    k + 1,
                    i + 1,
                    j + 1
                )
            } else if i == j {
                format!("edge {} is a self-loop at agent {}", k + 1, i + 1)
            } else {
                format!(
                    "edge {} ({}, {}) has weight {w}; weights must be finite and > 0",
                    k + 1,
                    i + 1,
                    j + 1
                )
            }));
        }
        let adj: Vec<(usize, f64)> = slots.into_iter().map(|(j, w, _)| (j, w)).collect();
        let degree: Vec<f64> = crate::hugepage::collect(
            n,
            (0..n).map(|i| adj[start[i]..start[i + 1]].iter().map(|&(_, w)| w).sum()),
        );
        check_degrees(&degree)?;
        let uniform_weight = match adj.first() {
            Some(&(_, w)) if adj.iter().all(|&(_, x)| x == w) => Some(w),
            _ => None,
        };
        Ok(Graph {
            n,
            kind,
            start,
            adj,
            degree,
            uniform_weight,
            spectrum: Spectrum::General,
            implicit_complete: false,
            eigs: EigCache::default(),
        })
    }

    /// Multiplies every edge weight by `w` (e.g. `3/N` normalizes a complete graph).
    pub fn scaled(mut self, w: f64) -> Result<Self> {
        if !(w.is_finite() && w > 0.0) {
            return Err(Error::Graph(format!("weight scale must be > 0 (got {w})")));
        }
        for a in &mut self.adj {
            a.1 *= w;
        }
        for d in &mut self.degree {
            *d *= w;
        }
        check_degrees(&self.degree)?;
        self.uniform_weight = self.uniform_weight.map(|u| u * w);
        self.eigs = EigCache::default();
        Ok(self)
    }

    /// Divides every edge weight by the largest weighted degree `d_max`, so `λN ≤ 2`.
    ///
    /// For a `d`-regular graph (unit weights) this is `L = I − A/d` exactly, the
    /// symmetric normalized Laplacian `I − D^{-1/2} A D^{-1/2}`. For other graphs it
    /// is the uniform scaling by `1/d_max`, not the symmetric normalization (which is
    /// not the Laplacian of any graph); the eigenvectors are unchanged and every
    /// eigenvalue is divided by `d_max`, so `λN/λ2` is unchanged.
    pub fn normalized(mut self) -> Self {
        let dmax = self.max_degree();
        for a in &mut self.adj {
            a.1 /= dmax;
        }
        for d in &mut self.degree {
            *d /= dmax;
        }
        self.uniform_weight = self.uniform_weight.map(|u| u / dmax);
        self.eigs = EigCache::default();
        self
    }

    /// Number of agents `N`.
    pub fn n(&self) -> usize {
        self.n
    }
    /// The family the graph was built from.
    pub fn kind(&self) -> GraphKind {
        self.kind
    }
    /// Number of undirected edges.
    pub fn n_edges(&self) -> usize {
        if self.implicit_complete {
            return self.n * (self.n - 1) / 2;
        }
        self.adj.len() / 2
    }
    /// Neighbors of agent `i` with their weights, sorted by neighbor.
    pub fn neighbors(&self, i: usize) -> Neighbors<'_> {
        if self.implicit_complete {
            return Neighbors::All {
                of: i,
                next: 0,
                n: self.n,
                w: self.uniform_weight.unwrap_or(1.0),
            };
        }
        Neighbors::Stored(self.stored_neighbors(i).iter())
    }
    /// The stored (CSR) neighbors of `i`: empty for an implicitly stored
    /// complete graph, whose products use [`Graph::uniform_complete_weight`].
    pub(crate) fn stored_neighbors(&self, i: usize) -> &[(usize, f64)] {
        &self.adj[self.start[i]..self.start[i + 1]]
    }
    /// Weighted degree `L_ii`.
    pub fn degree(&self, i: usize) -> f64 {
        self.degree[i]
    }
    /// The largest weighted degree (`λN ≤ 2·max_degree`, Gershgorin).
    pub fn max_degree(&self) -> f64 {
        self.degree.iter().copied().fold(0.0, f64::max)
    }
    /// The undirected edges `(i, j, w)` with `i < j`, sorted (0-based).
    pub fn edges(&self) -> Vec<(usize, usize, f64)> {
        (0..self.n)
            .flat_map(|i| {
                self.neighbors(i)
                    .filter(move |&(j, _)| j > i)
                    .map(move |(j, w)| (i, j, w))
            })
            .collect()
    }
    /// `Some(w)` when every edge has the same weight `w`.
    pub fn uniform_weight(&self) -> Option<f64> {
        self.uniform_weight
    }
    /// Whether every pair of agents is adjacent (required by the closed-loop estimator).
    pub fn is_complete(&self) -> bool {
        self.implicit_complete || (0..self.n).all(|i| self.neighbors(i).len() == self.n - 1)
    }

    /// `Some(w)` when the graph is complete with one common edge weight `w`:
    /// then `Σ_j L_ij v_j = w·(N·v_i − Σ_j v_j)`, an `O(N)` product.
    pub fn uniform_complete_weight(&self) -> Option<f64> {
        if self.implicit_complete {
            return self.uniform_weight;
        }
        if !self.is_complete() {
            return None;
        }
        let w = self.adj[0].1;
        self.adj.iter().all(|&(_, x)| x == w).then_some(w)
    }

    fn unreached_agent(&self) -> Option<usize> {
        let mut seen = vec![false; self.n];
        let mut stack = vec![0];
        seen[0] = true;
        if self.implicit_complete {
            return None;
        }
        while let Some(i) = stack.pop() {
            for (j, _) in self.neighbors(i) {
                if !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            }
        }
        seen.iter().position(|s| !s)
    }

    /// The dense Laplacian `L` (for small graphs, tests and checks).
    pub fn laplacian(&self) -> DMatrix<f64> {
        let mut l = DMatrix::zeros(self.n, self.n);
        for i in 0..self.n {
            l[(i, i)] = self.degree[i];
            for (j, w) in self.neighbors(i) {
                l[(i, j)] -= w;
            }
        }
        l
    }

    /// `y = L x` with the sparse Laplacian (`O(N + E)`).
    ///
    /// # Panics
    /// If `x` or `y` does not have length `N`.
    pub fn laplacian_mul(&self, x: &[f64], y: &mut [f64]) {
        assert!(
            x.len() == self.n && y.len() == self.n,
            "laplacian_mul: length ≠ N"
        );
        if self.implicit_complete {
            let w = self.uniform_weight.unwrap_or(1.0);
            let sum: f64 = x.iter().sum();
            for i in 0..self.n {
                y[i] = w * (self.n as f64 * x[i] - sum);
            }
            return;
        }
        for i in 0..self.n {
            let s: f64 = self.neighbors(i).map(|(j, w)| w * x[j]).sum();
            y[i] = self.degree[i] * x[i] - s;
        }
    }

    /// `(λ2, λN)` of the unit-weight family in closed form, times the common weight.
    fn closed_form(&self) -> Option<(f64, f64)> {
        use std::f64::consts::PI;
        let w = self.uniform_weight?;
        let n = self.n as f64;
        let (l2, ln) = match self.spectrum {
            Spectrum::General => return None,
            Spectrum::Complete => (n, n),
            Spectrum::Star => (1.0, n),
            Spectrum::Path => {
                let (a, b) = path_extremes(self.n);
                (a?, b)
            }
            Spectrum::Ring => {
                let (a, b) = cycle_extremes(self.n);
                (a?, b)
            }
            Spectrum::Torus(r, c) => product_extremes(cycle_extremes(r), cycle_extremes(c)),
            Spectrum::Grid(r, c) => product_extremes(path_extremes(r), path_extremes(c)),
            Spectrum::RingLattice(k) => {
                let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
                for a in 1..=self.n / 2 {
                    let lam: f64 = (1..=k)
                        .map(|s| one_minus_cos2(2.0 * PI * ((a * s) % self.n) as f64 / n))
                        .sum();
                    lo = lo.min(lam);
                    hi = hi.max(lam);
                }
                (lo, hi)
            }
        };
        Some((w * l2, w * ln))
    }

    /// `(λ2, λN)` of the Laplacian: closed forms for the regular families with one
    /// common edge weight, a dense symmetric eigendecomposition for `N ≤ DENSE_MAX`,
    /// the sparse Lanczos iteration (tolerance [`LANCZOS_TOL`]) above, with the dense
    /// solver as a fallback up to [`DENSE_LIMIT`] agents, and above
    /// [`LANCZOS_BRACKET_MIN`] agents the conservative [`Graph::lambda_bracket`]
    /// ([`Graph::spectrum_method`] says which).
    ///
    /// The result is computed once per graph and cached. A Lanczos iteration
    /// that does not converge is an [`Error::Computation`] (a failed computation
    /// on a valid graph, not bad input).
    pub fn lambda2_lambda_n(&self) -> Result<(f64, f64)> {
        if let Some(&l) = self.eigs.0.get() {
            return Ok(l);
        }
        let l = self.lambda2_lambda_n_uncached()?;
        Ok(*self.eigs.0.get_or_init(|| l))
    }

    /// Which method [`Graph::lambda2_lambda_n`] uses for this graph.
    pub fn spectrum_method(&self) -> SpectrumMethod {
        if self.closed_form().is_some() {
            SpectrumMethod::ClosedForm
        } else if self.n <= DENSE_MAX {
            SpectrumMethod::Dense
        } else if self.n > LANCZOS_BRACKET_MIN {
            SpectrumMethod::LanczosBracket
        } else {
            SpectrumMethod::Lanczos
        }
    }

    /// A bracket `(λ2⁻, λN⁺)` with `λ2⁻ ≤ λ2` and `λN ≤ λN⁺` from a short Lanczos run:
    /// the extreme Ritz values `θ₂ ≥ λ2` and `θN ≤ λN` widened by their residuals.
    ///
    /// A residual `r` guarantees an eigenvalue within `r` of its Ritz value, so the
    /// widened interval contains `λ2` and `λN` whenever those Ritz values belong to
    /// the extreme eigenvalues (what Lanczos converges to first; no eigensolver
    /// excludes an unseen eigenvalue beyond them without a factorization). The LMI
    /// imposed at the bracket's ends covers every λ in between, so the design is
    /// conservative by the widening. Used by [`Graph::lambda2_lambda_n`] for general
    /// graphs above [`LANCZOS_BRACKET_MIN`] agents, where the residual tolerance
    /// 1e−10·λN takes more than ten times the steps: the ends of a large expander's
    /// spectrum are clustered (random 6-regular, N = 10^6: λ3 − λ2 ≈ 1e−4). The
    /// tolerances [`LANCZOS_BRACKET_TOLS`] are tried in turn until the `λ2` bracket
    /// is within 10 % of `θ₂`.
    pub fn lambda_bracket(&self) -> Result<(f64, f64)> {
        let mut last = None;
        for tol in LANCZOS_BRACKET_TOLS {
            let e = self.lambda2_lambda_n_lanczos(&LanczosOptions {
                tol,
                ..LanczosOptions::default()
            })?;
            let lo = e.lambda2 - e.residual2;
            let hi = e.lambda_n + e.residual_n;
            last = Some((lo, hi));
            if lo >= 0.9 * e.lambda2 {
                break;
            }
        }
        let (lo, hi) = last.expect("at least one tolerance");
        Ok((lo.max(0.0), hi))
    }

    fn lambda2_lambda_n_uncached(&self) -> Result<(f64, f64)> {
        if let Some(l) = self.closed_form() {
            return Ok(l);
        }
        if self.n <= DENSE_MAX {
            return self.lambda2_lambda_n_dense();
        }
        if self.n > LANCZOS_BRACKET_MIN {
            return self.lambda_bracket();
        }
        match self.lambda2_lambda_n_lanczos(&LanczosOptions::default()) {
            Ok(e) => Ok((e.lambda2, e.lambda_n)),
            Err(_) if self.n <= DENSE_LIMIT => self.lambda2_lambda_n_dense(),
            Err(e) => Err(e),
        }
    }

    /// `(λ2, λN)` for the synthesis at trigger level `sigma`: an [`Error::Graph`]
    /// when the (connected) graph's `λ2` is below [`LAMBDA2_MIN`], saying so
    /// rather than calling the graph disconnected.
    pub fn lambda2_lambda_n_for_synthesis(&self, sigma: f64) -> Result<(f64, f64)> {
        let (l2, ln) = self.lambda2_lambda_n()?;
        if !(l2 > LAMBDA2_MIN) {
            return Err(Error::Graph(format!(
                "the graph is connected, but λ2 = {} (λN = {}) is too small for synthesis \
                 with σ = {sigma} (λ2 must exceed {LAMBDA2_MIN:e}; it is numerically \
                 indistinguishable from a disconnected graph's 0): use fewer agents, a \
                 better-connected kind (random-regular, k-nearest with extra) or larger \
                 weights",
                crate::text::num(l2),
                crate::text::num(ln)
            )));
        }
        Ok((l2, ln))
    }

    /// `(λ2, λN)` from a dense symmetric eigendecomposition (nalgebra; `N ≤ DENSE_LIMIT`).
    pub fn lambda2_lambda_n_dense(&self) -> Result<(f64, f64)> {
        if self.n > DENSE_LIMIT {
            return Err(Error::Graph(format!(
                "λ2/λN of a general graph with {} agents needs a dense eigendecomposition; \
                 at most {DENSE_LIMIT} agents are supported by the dense solver",
                self.n
            )));
        }
        let eig = self.laplacian().symmetric_eigenvalues();
        let mut ev: Vec<f64> = eig.iter().copied().collect();
        ev.sort_by(|a, b| a.total_cmp(b));
        Ok((ev[1], ev[self.n - 1]))
    }

    /// `λ2` and `λN` by the sparse Lanczos iteration on `L` restricted to `1⊥`,
    /// converged when both Ritz residuals satisfy `‖Lv − λv‖ ≤ tol·λN` (`‖v‖ = 1`);
    /// at most `max_iter` steps, else an [`Error::Computation`] (invalid options
    /// are an [`Error::Graph`]). `O(N + E)` memory.
    pub fn lambda2_lambda_n_lanczos(&self, opts: &LanczosOptions) -> Result<LanczosEigs> {
        if self.implicit_complete {
            return Err(graph_err(
                "an implicitly stored complete graph has λ2 = λN = N·w in closed form; \
                 use lambda2_lambda_n"
                    .into(),
            ));
        }
        let tol = opts.tol;
        if !(tol.is_finite() && tol > 0.0) {
            return Err(graph_err(format!(
                "Lanczos tolerance must be > 0 (got {tol})"
            )));
        }
        if opts.max_iter == 0 {
            return Err(graph_err("Lanczos max_iter must be ≥ 1".into()));
        }
        if self.n > u32::MAX as usize {
            return Err(graph_err(format!(
                "{} agents are too many for Lanczos",
                self.n
            )));
        }
        let op = lanczos::Laplacian::new(&self.start, &self.adj, &self.degree, self.uniform_weight);
        let e = lanczos::extremes(&op, tol, opts.max_iter, opts.verify).map_err(|m| {
            Error::Computation(format!(
                "λ2/λN of the {}-agent graph: the Lanczos eigensolver failed: {m}",
                self.n
            ))
        })?;
        Ok(LanczosEigs {
            lambda2: e.lambda2,
            lambda_n: e.lambda_n,
            residual2: e.residual2,
            residual_n: e.residual_n,
            iterations: e.iterations,
            matvecs: e.matvecs,
            verified: e.verified,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dense(g: &Graph) -> (f64, f64) {
        let mut ev: Vec<f64> = g
            .laplacian()
            .symmetric_eigenvalues()
            .iter()
            .copied()
            .collect();
        ev.sort_by(|a, b| a.total_cmp(b));
        (ev[1], ev[g.n() - 1])
    }

    #[test]
    fn closed_forms_match_dense_eigenvalues() {
        for n in [3, 4, 5, 8, 13] {
            for g in [
                Graph::complete(n).unwrap(),
                Graph::ring(n).unwrap(),
                Graph::path(n).unwrap(),
                Graph::star(n).unwrap(),
            ] {
                let (a, b) = g.lambda2_lambda_n().unwrap();
                let (c, d) = dense(&g);
                assert!(
                    (a - c).abs() < 1e-12 && (b - d).abs() < 1e-12,
                    "{:?} n={n}",
                    g.kind()
                );
            }
        }
    }

    #[test]
    fn paper_laplacian() {
        let g = Graph::complete(3).unwrap();
        let l = g.laplacian();
        let want = DMatrix::from_row_slice(3, 3, &[2., -1., -1., -1., 2., -1., -1., -1., 2.]);
        assert_eq!(l, want);
        assert_eq!(g.lambda2_lambda_n().unwrap(), (3.0, 3.0));
        assert!(g.is_complete());
        assert!(!Graph::ring(4).unwrap().is_complete());
    }

    #[test]
    fn disconnected_and_bad_edges_are_errors() {
        let e = Graph::from_edges(4, &[(0, 1), (2, 3)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("disconnected") && e.contains("agent 3"), "{e}");
        let e = Graph::from_edges(3, &[(0, 1), (1, 5)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("outside"), "{e}");
        let e = Graph::from_edges(3, &[(0, 1), (1, 1)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("self-loop"), "{e}");
        let e = Graph::from_edges(3, &[(0, 1), (1, 0), (1, 2)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("twice"), "{e}");
        assert!(Graph::complete(1).is_err());
    }

    #[test]
    fn weighted_graph_uses_dense_eigenvalues() {
        let g = Graph::complete(5).unwrap().scaled(0.6).unwrap();
        let (a, b) = g.lambda2_lambda_n().unwrap();
        assert!((a - 3.0).abs() < 1e-12 && (b - 3.0).abs() < 1e-12);
    }

    #[test]
    fn first_bad_edge_in_list_order_is_reported() {
        // A repeated edge before a self-loop, and the other way round.
        let e = Graph::from_edges(4, &[(0, 1), (1, 0), (2, 2)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("edge 2 (2, 1) is listed twice"), "{e}");
        let e = Graph::from_edges(4, &[(0, 1), (2, 2), (1, 0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("edge 2 is a self-loop at agent 3"), "{e}");
        // The earliest second occurrence wins across rows.
        let e = Graph::from_edges(5, &[(3, 4), (0, 1), (1, 0), (4, 3)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("edge 3 (2, 1)"), "{e}");
        let e = Graph::from_weighted_edges(3, &[(0, 1, 1.0), (1, 2, -1.0)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("edge 2 (2, 3) has weight -1"), "{e}");
    }

    /// The families built row by row equal the same edges built from a list.
    #[test]
    fn families_built_from_rows_equal_their_edge_lists() {
        let same = |g: Graph, edges: Vec<(usize, usize)>, what: &str| {
            let n = g.n();
            let h = Graph::from_edges(n, &edges).unwrap();
            assert_eq!(g.edges(), h.edges(), "{what}");
            assert_eq!(
                (&g.start, &g.adj, &g.degree),
                (&h.start, &h.adj, &h.degree),
                "{what}"
            );
            assert_eq!(g.uniform_weight(), Some(1.0), "{what}");
        };
        for n in [3, 4, 5, 17] {
            same(
                Graph::ring(n).unwrap(),
                (0..n).map(|i| (i, (i + 1) % n)).collect(),
                "ring",
            );
        }
        for n in [2, 3, 9] {
            same(
                Graph::path(n).unwrap(),
                (1..n).map(|i| (i - 1, i)).collect(),
                "path",
            );
            same(
                Graph::star(n).unwrap(),
                (1..n).map(|i| (0, i)).collect(),
                "star",
            );
        }
        for (r, c) in [
            (1, 2),
            (2, 1),
            (2, 2),
            (1, 5),
            (2, 3),
            (3, 3),
            (4, 5),
            (3, 1),
        ] {
            let mut grid = Vec::new();
            let mut torus = Vec::new();
            for a in 0..r {
                for b in 0..c {
                    let i = a * c + b;
                    if b + 1 < c {
                        grid.push((i, i + 1));
                    }
                    if a + 1 < r {
                        grid.push((i, i + c));
                    }
                    if c > 1 && !(c == 2 && b == 1) {
                        torus.push((i, a * c + (b + 1) % c));
                    }
                    if r > 1 && !(r == 2 && a == 1) {
                        torus.push((i, ((a + 1) % r) * c + b));
                    }
                }
            }
            same(Graph::grid(r, c).unwrap(), grid, &format!("grid {r}×{c}"));
            same(
                Graph::torus(r, c).unwrap(),
                torus,
                &format!("torus {r}×{c}"),
            );
        }
        assert!(Graph::path(1).is_err() && Graph::star(1).is_err() && Graph::ring(2).is_err());
    }

    #[test]
    fn csr_rows_are_sorted_and_degrees_summed() {
        let g =
            Graph::from_weighted_edges(4, &[(2, 0, 0.5), (0, 3, 2.0), (1, 0, 1.0), (2, 3, 1.0)])
                .unwrap();
        assert_eq!(
            g.neighbors(0).collect::<Vec<_>>(),
            vec![(1, 1.0), (2, 0.5), (3, 2.0)]
        );
        assert_eq!(g.degree(0), 3.5);
        assert_eq!(g.max_degree(), 3.5);
        assert_eq!(g.uniform_weight(), None);
        assert_eq!(
            g.edges(),
            vec![(0, 1, 1.0), (0, 2, 0.5), (0, 3, 2.0), (2, 3, 1.0)]
        );
        let x = [1.0, -2.0, 0.5, 3.0];
        let mut y = [0.0; 4];
        g.laplacian_mul(&x, &mut y);
        let want = g.laplacian() * nalgebra::DVector::from_row_slice(&x);
        for i in 0..4 {
            assert!((y[i] - want[i]).abs() < 1e-15);
        }
        assert_eq!(Graph::ring(5).unwrap().uniform_weight(), Some(1.0));
        assert_eq!(
            Graph::ring(5)
                .unwrap()
                .scaled(0.5)
                .unwrap()
                .uniform_weight(),
            Some(0.5)
        );
    }

    #[test]
    fn closed_forms_are_accurate_for_large_n() {
        use std::f64::consts::PI;
        // 2 − 2cos(2π/N) loses digits for large N; 4 sin²(π/N) does not.
        let n = 1_000_000;
        let (a, b) = Graph::ring(n).unwrap().lambda2_lambda_n().unwrap();
        let want = 4.0 * (PI / n as f64).sin().powi(2);
        assert!((a - want).abs() <= 1e-15 * want, "{a} vs {want}");
        assert_eq!(b, 4.0);
        assert!((one_minus_cos2(1e-3) - 1e-6).abs() < 1e-6 * 1e-7);
        assert_eq!(one_minus_cos2(PI), 4.0);
        let (a, b) = Graph::path(2).unwrap().lambda2_lambda_n().unwrap();
        assert!((a - 2.0).abs() < 1e-15 && (b - 2.0).abs() < 1e-15);
    }

    #[test]
    fn implicit_complete_graph_behaves_like_the_stored_one() {
        let n = IMPLICIT_COMPLETE_MIN + 8;
        let imp = Graph::complete(n).unwrap().scaled(0.5).unwrap();
        let mut e = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                e.push((i, j, 0.5));
            }
        }
        let st = Graph::from_weighted_edges(n, &e).unwrap();
        assert!(imp.is_complete() && st.is_complete());
        assert_eq!(imp.n_edges(), st.n_edges());
        assert_eq!(imp.uniform_complete_weight(), Some(0.5));
        assert_eq!(st.uniform_complete_weight(), Some(0.5));
        for i in [0, 7, n - 1] {
            assert_eq!(imp.neighbors(i).len(), n - 1);
            assert_eq!(
                imp.neighbors(i).collect::<Vec<_>>(),
                st.neighbors(i).collect::<Vec<_>>()
            );
            assert_eq!(imp.degree(i), st.degree(i));
        }
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let (mut a, mut b) = (vec![0.0; n], vec![0.0; n]);
        imp.laplacian_mul(&x, &mut a);
        st.laplacian_mul(&x, &mut b);
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).abs() < 1e-9);
        }
        let (l2, ln) = imp.lambda2_lambda_n().unwrap();
        assert!((l2 - 0.5 * n as f64).abs() < 1e-12 && (ln - l2).abs() < 1e-12);
        assert_eq!(imp.edges().len(), n * (n - 1) / 2);
    }
}
