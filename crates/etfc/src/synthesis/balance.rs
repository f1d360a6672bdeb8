//! Balancing a badly scaled model before solving, and mapping the answer back.
//!
//! The change of coordinates `x̃ = T x` (diagonal `T`) with every output-space
//! signal scaled by one scalar `c` (`ỹ = c y`, and with it `r`, `e`, `ζ`, the
//! filter state, `z` and `w`) maps the agent to
//!
//! ```text
//! Ã = T A T⁻¹,   B̃_u = T B_u,   B̃_w = T B_w / c,   C̃_y = c C_y T⁻¹,
//! ```
//!
//! and the LMI (M4i1) of the original model to an *exactly equivalent* one: with
//! `T_ψ = diag(T, c I, c I)` and `D = diag(T_ψ, cI, cI, T_ψ, cI, cI)`,
//! `F̃(S̃, G̃, K̃, t) = c⁻² D F(S, G, K, t) Dᵀ` for
//!
//! ```text
//! S̃ = T_ψ S T_ψᵀ / c²,   G̃ = T_ψ G T_ψᵀ / c²,   K̃ = K T_ψᵀ / c²,   t̃ = t,
//! ```
//!
//! (and `Q̃ = T₁ Q T₁ᵀ / c²`, `T₁ = diag(T, c I)`, for the agreement LMIs), so
//! the gains are `F_x = F̃_x T`, `F_ζ = c F̃_ζ` and `γ` is unchanged. A congruence
//! by a positive diagonal does not change the Jacobi-scaled eigenvalues that the
//! independent check certifies, nor any spectral radius: the answer is rechecked
//! in the original coordinates and passes there exactly when it passes in the
//! balanced ones (up to rounding).
//!
//! **The scaling** is an Osborne-type balancing of the state indices of the
//! element-wise largest (over the vertices) `|A − diag A|`, `|B_u|`, `|C_y|`: for
//! each state the norm of its row `[Ã_i,: (off-diagonal), B̃_u,i,:]` is equalized
//! with that of its column `[Ã_:,i (off-diagonal); C̃_y,:,i]`, and `c` brings
//! `max |C̃_y|` to 1. Every factor is a power of 2, so scaling and unscaling are
//! exact in floating point.
//!
//! **When.** Only when some factor is beyond `2^±`[`DEADBAND_LOG2`] (a spread of
//! more than 10³): well-scaled models, the paper's unicycle among them (factors
//! ≤ 2³), are solved as given, bit for bit as before.

use super::lmi::Certificate;
use crate::model::LpvModel;
use nalgebra::DMatrix;
use serde::Serialize;

/// Balancing is applied only when some factor exceeds `2^DEADBAND_LOG2` or is
/// below `2^−DEADBAND_LOG2`.
pub const DEADBAND_LOG2: i32 = 10;

/// The diagonal scaling of a model (module documentation).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Balancing {
    /// `T_i` per state (`x̃_i = T_i x_i`), powers of 2.
    pub state: Vec<f64>,
    /// `c` of the output space (`ỹ = c y`), a power of 2.
    pub output: f64,
}

fn pow2(e: f64) -> f64 {
    2f64.powi(e.round().clamp(-1000.0, 1000.0) as i32)
}

impl Balancing {
    /// The balancing of `model`, or `None` when every factor lies within the
    /// dead band (then the model is solved as given).
    pub fn of(model: &LpvModel) -> Option<Self> {
        let (nx, nu, ny) = (model.nx(), model.nu(), model.ny());
        let mut aa = DMatrix::<f64>::zeros(nx, nx);
        let mut ba = DMatrix::<f64>::zeros(nx, nu);
        let mut ca = DMatrix::<f64>::zeros(ny, nx);
        for v in &model.vertices {
            aa.zip_apply(&v.a, |x, y| *x = x.max(y.abs()));
            ba.zip_apply(&v.bu, |x, y| *x = x.max(y.abs()));
            ca.zip_apply(&v.cy, |x, y| *x = x.max(y.abs()));
        }
        for i in 0..nx {
            aa[(i, i)] = 0.0;
        }
        let mut t = vec![1.0; nx];
        let mut c = 1.0;
        for _sweep in 0..50 {
            let mut changed = false;
            let cmax = (0..ny)
                .flat_map(|m| (0..nx).map(move |j| (m, j)))
                .map(|(m, j)| ca[(m, j)] / t[j])
                .fold(0.0, f64::max);
            if cmax > 0.0 && cmax.is_finite() {
                let nc = pow2(-cmax.log2());
                if nc != c {
                    c = nc;
                    changed = true;
                }
            }
            for i in 0..nx {
                let mut row = 0.0;
                let mut col = 0.0;
                for j in 0..nx {
                    row += (aa[(i, j)] * t[i] / t[j]).powi(2);
                    col += (aa[(j, i)] * t[j] / t[i]).powi(2);
                }
                for k in 0..nu {
                    row += (ba[(i, k)] * t[i]).powi(2);
                }
                for m in 0..ny {
                    col += (ca[(m, i)] * c / t[i]).powi(2);
                }
                if row > 0.0 && col > 0.0 && row.is_finite() && col.is_finite() {
                    let f = pow2(0.25 * (col / row).log2());
                    if f != 1.0 {
                        t[i] *= f;
                        changed = true;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        let limit = 2f64.powi(DEADBAND_LOG2);
        let outside = |x: f64| !(x <= limit && x >= 1.0 / limit);
        (t.iter().any(|&x| outside(x)) || outside(c)).then_some(Balancing {
            state: t,
            output: c,
        })
    }

    /// The model in balanced coordinates.
    pub fn apply(&self, model: &LpvModel) -> LpvModel {
        let (t, c) = (&self.state, self.output);
        let mut m = model.clone();
        for v in &mut m.vertices {
            for i in 0..v.a.nrows() {
                for j in 0..v.a.ncols() {
                    v.a[(i, j)] *= t[i] / t[j];
                }
                for k in 0..v.bu.ncols() {
                    v.bu[(i, k)] *= t[i];
                }
                for k in 0..v.bw.ncols() {
                    v.bw[(i, k)] *= t[i] / c;
                }
            }
            for r in 0..v.cy.nrows() {
                for j in 0..v.cy.ncols() {
                    v.cy[(r, j)] *= c / t[j];
                }
            }
        }
        for r in 0..m.c_theta.nrows() {
            for j in 0..m.c_theta.ncols() {
                m.c_theta[(r, j)] /= t[j];
            }
        }
        if let Some(h) = &mut m.heading_rate {
            for j in 0..h.len() {
                h[j] /= t[j];
            }
        }
        m
    }

    /// `T_ψ = diag(T, c I_ny, c I_ny)`.
    fn t_psi(&self, ny: usize) -> Vec<f64> {
        let mut d = self.state.clone();
        d.extend(std::iter::repeat_n(self.output, 2 * ny));
        d
    }

    /// The certificate (and agreement `Q`) of the balanced problem in the
    /// original coordinates (module documentation).
    pub fn unscale(
        &self,
        ny: usize,
        cert: &Certificate,
        q: Option<&DMatrix<f64>>,
    ) -> (Certificate, Option<DMatrix<f64>>) {
        let tp = self.t_psi(ny);
        let c2 = self.output * self.output;
        let sym = |m: &DMatrix<f64>| {
            DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| {
                c2 * m[(i, j)] / (tp[i] * tp[j])
            })
        };
        let n1 = self.state.len() + ny;
        let k1 = |m: &DMatrix<f64>| {
            DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| c2 * m[(i, j)] / tp[j])
        };
        let g2 = |m: &DMatrix<f64>| {
            DMatrix::from_fn(m.nrows(), m.ncols(), |i, j| {
                c2 * m[(i, j)] / (tp[n1 + i] * tp[n1 + j])
            })
        };
        (
            Certificate {
                s: sym(&cert.s),
                g1: cert.g1.iter().map(sym).collect(),
                g2: cert.g2.iter().map(g2).collect(),
                k1: cert.k1.iter().map(k1).collect(),
                t: cert.t,
            },
            q.map(sym),
        )
    }
}
