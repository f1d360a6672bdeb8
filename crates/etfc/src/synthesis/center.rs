//! The analytic centre of a set of LMIs by a damped Newton method (SPEC §4, step 4).
//!
//! Minimizes the barrier `φ(v) = −Σ_i log det F_i(v)` over the free variables
//! `v`, with `F_i(v) = C_i + Σ_k v_k B_{ik}`. With `W_i = F_i⁻¹`:
//!
//! ```text
//! ∂φ/∂v_k      = −Σ_i tr(W_i B_ik)
//! ∂²φ/∂v_k∂v_l =  Σ_i tr(W_i B_ik W_i B_il)
//! ```
//!
//! The barrier is self-concordant, so the damped step `1/(1 + λ)` with the Newton
//! decrement `λ = √(gᵀH⁻¹g)` stays strictly feasible and converges from any strictly
//! feasible start; near the centre full steps converge quadratically. On a bounded
//! feasible set the barrier is strictly convex: the centre is unique, whatever
//! point (or solver) it started from.

use super::lmi::AffineLmi;
use nalgebra::{DMatrix, DVector};

/// How the Newton iteration ended.
#[derive(Debug, Clone)]
pub struct NewtonOutcome {
    /// The centre (free variables).
    pub v: Vec<f64>,
    /// Newton iterations taken.
    pub iterations: usize,
    /// Final Newton decrement `λ`.
    pub decrement: f64,
    /// Barrier value at the centre.
    pub barrier: f64,
}

/// Why the Newton iteration failed.
#[derive(Debug, Clone, PartialEq)]
pub enum NewtonError {
    /// The starting point is not strictly feasible (`block` is the first failing LMI).
    InfeasibleStart {
        /// Index of the first block that is not positive definite.
        block: usize,
    },
    /// The Hessian is singular: the feasible set is unbounded in some direction.
    SingularHessian,
    /// No convergence within the iteration limit.
    NoConvergence {
        /// Decrement at the last iterate.
        decrement: f64,
    },
}

struct Eval {
    barrier: f64,
    grad: DVector<f64>,
    hess: DMatrix<f64>,
}

/// `Some(−log det F)` when `F ≻ 0`, plus `F⁻¹`.
fn chol_inverse(f: DMatrix<f64>) -> Option<(f64, DMatrix<f64>)> {
    let ch = nalgebra::Cholesky::new(f)?;
    let l = ch.l_dirty();
    let mut logdet = 0.0;
    for i in 0..l.nrows() {
        let d = l[(i, i)];
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        logdet += 2.0 * d.ln();
    }
    Some((-logdet, ch.inverse()))
}

/// Whether every block is positive definite at `v` (first failing block otherwise).
pub fn strictly_feasible(blocks: &[AffineLmi], v: &[f64]) -> Result<f64, usize> {
    let mut phi = 0.0;
    for (i, b) in blocks.iter().enumerate() {
        match nalgebra::Cholesky::new(b.eval(v)) {
            Some(ch) => {
                let l = ch.l_dirty();
                for j in 0..l.nrows() {
                    let d = l[(j, j)];
                    if !(d > 0.0 && d.is_finite()) {
                        return Err(i);
                    }
                    phi -= 2.0 * d.ln();
                }
            }
            None => return Err(i),
        }
    }
    Ok(phi)
}

fn evaluate(blocks: &[AffineLmi], v: &[f64], n: usize) -> Result<Eval, usize> {
    let mut grad = DVector::zeros(n);
    let mut hess = DMatrix::zeros(n, n);
    let mut barrier = 0.0;
    for (bi, b) in blocks.iter().enumerate() {
        let (phi, w) = chol_inverse(b.eval(v)).ok_or(bi)?;
        barrier += phi;
        let m = w.nrows();
        // T_k = W B_k W for every term of this block.
        let mut tk: Vec<DMatrix<f64>> = Vec::with_capacity(b.terms.len());
        for (k, entries) in &b.terms {
            let mut t = DMatrix::<f64>::zeros(m, m);
            let mut g = 0.0;
            for &(r, c, val) in entries {
                if r == c {
                    g += val * w[(r, r)];
                    // val · W[:, r] W[r, :]
                    for q in 0..m {
                        let wq = val * w[(r, q)];
                        if wq == 0.0 {
                            continue;
                        }
                        for p in 0..m {
                            t[(p, q)] += w[(p, r)] * wq;
                        }
                    }
                } else {
                    g += 2.0 * val * w[(r, c)];
                    // val · (W[:, r] W[c, :] + W[:, c] W[r, :])
                    for q in 0..m {
                        let a = val * w[(c, q)];
                        let bb = val * w[(r, q)];
                        for p in 0..m {
                            t[(p, q)] += w[(p, r)] * a + w[(p, c)] * bb;
                        }
                    }
                }
            }
            grad[*k] -= g;
            tk.push(t);
        }
        for (a, (k, _)) in b.terms.iter().enumerate() {
            let t = &tk[a];
            for (l, entries) in b.terms.iter().skip(a) {
                let mut h = 0.0;
                for &(r, c, val) in entries {
                    h += if r == c {
                        val * t[(r, r)]
                    } else {
                        2.0 * val * t[(r, c)]
                    };
                }
                hess[(*k, *l)] += h;
                if k != l {
                    hess[(*l, *k)] += h;
                }
            }
        }
    }
    Ok(Eval {
        barrier,
        grad,
        hess,
    })
}

/// Runs damped Newton from the strictly feasible point `start` until the
/// decrement falls below `tol` (then takes one more full step) or `max_iter`.
pub fn analytic_center(
    blocks: &[AffineLmi],
    start: &[f64],
    tol: f64,
    max_iter: usize,
) -> Result<NewtonOutcome, NewtonError> {
    let n = start.len();
    let mut v = start.to_vec();
    if let Err(block) = strictly_feasible(blocks, &v) {
        return Err(NewtonError::InfeasibleStart { block });
    }
    let mut polish = 0;
    let mut last_dec = f64::INFINITY;
    for it in 0..max_iter {
        let e = evaluate(blocks, &v, n).map_err(|block| NewtonError::InfeasibleStart { block })?;
        // Solve H Δ = −g with a Jacobi-scaled Cholesky (the variables span many decades).
        let d: Vec<f64> = (0..n)
            .map(|i| {
                let h = e.hess[(i, i)];
                if h > 0.0 {
                    1.0 / h.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        let mut hs = e.hess.clone();
        for i in 0..n {
            for j in 0..n {
                hs[(i, j)] *= d[i] * d[j];
            }
        }
        let gs = DVector::from_iterator(n, (0..n).map(|i| -e.grad[i] * d[i]));
        let ch = nalgebra::Cholesky::new(hs).ok_or(NewtonError::SingularHessian)?;
        let ds = ch.solve(&gs);
        let dx: Vec<f64> = (0..n).map(|i| ds[i] * d[i]).collect();
        let dec2: f64 = -(0..n).map(|i| e.grad[i] * dx[i]).sum::<f64>();
        let dec = dec2.max(0.0).sqrt();
        if !dec.is_finite() {
            return Err(NewtonError::SingularHessian);
        }
        if dec < tol {
            polish += 1;
        }
        // Stop after two full steps below tolerance, or when rounding stalls it.
        if polish > 2 || (dec < tol && dec >= last_dec) {
            return Ok(NewtonOutcome {
                v,
                iterations: it,
                decrement: dec,
                barrier: e.barrier,
            });
        }
        last_dec = dec;
        let mut alpha = if dec > 0.25 { 1.0 / (1.0 + dec) } else { 1.0 };
        loop {
            let trial: Vec<f64> = v.iter().zip(&dx).map(|(a, b)| a + alpha * b).collect();
            match strictly_feasible(blocks, &trial) {
                Ok(phi) if phi <= e.barrier + 1e-12 * e.barrier.abs().max(1.0) || alpha < 1.0 => {
                    v = trial;
                    break;
                }
                _ => {
                    alpha *= 0.5;
                    if alpha < 1e-12 {
                        return Err(NewtonError::NoConvergence { decrement: dec });
                    }
                }
            }
        }
    }
    let e = evaluate(blocks, &v, n).map_err(|block| NewtonError::InfeasibleStart { block })?;
    let dec = e.grad.norm();
    Err(NewtonError::NoConvergence { decrement: dec })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Centre of the interval 0 < x < 1 written as two 1×1 LMIs x > 0, 1 − x > 0: x = 1/2.
    #[test]
    fn interval_centre() {
        let b1 = AffineLmi {
            constant: DMatrix::zeros(1, 1),
            terms: vec![(0, vec![(0, 0, 1.0)])],
        };
        let b2 = AffineLmi {
            constant: DMatrix::from_element(1, 1, 1.0),
            terms: vec![(0, vec![(0, 0, -1.0)])],
        };
        let out = analytic_center(&[b1, b2], &[0.01], 1e-12, 100).unwrap();
        assert!((out.v[0] - 0.5).abs() < 1e-12);
    }

    /// Centre of {[[1, x], [x, 1]] ≻ 0} is x = 0; of {[[a, x],[x, 1]] ≻ 0, 2 − a > 0}:
    /// maximize log(a − x²) + log(2 − a) ⇒ x = 0, a = 1.
    #[test]
    fn matrix_centre() {
        let b1 = AffineLmi {
            constant: DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 1.0]),
            terms: vec![(0, vec![(0, 0, 1.0)]), (1, vec![(1, 0, 1.0)])],
        };
        let b2 = AffineLmi {
            constant: DMatrix::from_element(1, 1, 2.0),
            terms: vec![(0, vec![(0, 0, -1.0)])],
        };
        let out = analytic_center(&[b1, b2], &[1.9, 0.5], 1e-12, 100).unwrap();
        assert!(
            (out.v[0] - 1.0).abs() < 1e-10 && out.v[1].abs() < 1e-10,
            "{:?}",
            out.v
        );
        assert_eq!(
            analytic_center(
                &[AffineLmi {
                    constant: DMatrix::zeros(1, 1),
                    terms: vec![(0, vec![(0, 0, 1.0)])]
                }],
                &[-1.0],
                1e-9,
                10
            )
            .unwrap_err(),
            NewtonError::InfeasibleStart { block: 0 }
        );
    }
}
