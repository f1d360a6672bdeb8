//! Assembly of the synthesis LMI (M4i1) with the data of (M4i3), one per vertex
//! `l` and Laplacian eigenvalue `λ ∈ {λ2, λN}`.
//!
//! Block rows/columns: `[ψ (nψ) | e (ny) | f (nf) | ψ⁺ (nψ) | η̂ (ny) | z (ny)]`,
//! `nψ = nx + 2·ny`, `nf = ny` (`f = r`) or `ny + nw` (`f = [r; w]`).
//!
//! ```text
//! ⎡ G+Gᵀ−S/r²                                   ⎤
//! ⎢ 0          I                    *           ⎥
//! ⎢ 0          0      t·I                       ⎥  ≻ 0
//! ⎢ A_OL G+B_F K  B_e   B_f     S               ⎥
//! ⎢ C_η̂ G      D_η̂e  D_η̂f    0    σ⁻¹ I        ⎥
//! ⎣ C_z G      0      0       0    0      I     ⎦
//! ```
//! with `G = diag(G1, G2)`, `K = [K1 0]`, and `r = 1` for the published LMI.
//!
//! # The agreement LMI (optional, beyond the paper)
//!
//! With [`LmiProblem::with_agreement`] the problem also certifies that the
//! agreement mode (λ1 = 0, the formation's centroid), `A(θ) + B_u(θ) F_x(θ)`, is
//! Schur, which (M4i1) at λ2, λN does not constrain. In the paper's variables
//! (`(F_x^j F_ζ^j) = K1^j (G1^j)⁻¹`) and one new symmetric `Q` ((nx+ny)²), for
//! every vertex pair `(i, j)` of [`LmiProblem::agreement`]:
//!
//! ```text
//! ⎡ G1 + G1ᵀ − Q        (Ā G1 + B̄ K1)ᵀ ⎤
//! ⎣ Ā G1 + B̄ K1        Q              ⎦  ≻ 0,    Ā = diag(A^i, c·I_ny),  B̄ = [B_u^i; 0],
//! ```
//!
//! with `G1 = G1^j`, `K1 = K1^j`, `c` = [`AGREEMENT_ZETA_POLE`]. Since
//! `Ā G1 + B̄ K1 = M G1` with `M = [[A^i + B_u^i F_x^j, B_u^i F_ζ^j], [0, c·I]]`
//! and `G1 + G1ᵀ − Q ⪯ G1ᵀ Q⁻¹ G1` (the relaxation the paper uses for (M4i1)),
//! the congruence `diag(G1⁻¹, I)` gives `[[Q⁻¹, Mᵀ], [M, Q]] ≻ 0`, i.e.
//! `Q − M Q Mᵀ ≻ 0`: `M` is Schur, and its eigenvalues are those of
//! `A^i + B_u^i F_x^j` and `c`. The ζ row of `M` is fictitious (in the agreement
//! mode ζ's centroid is constant): it only lets the LMI use the whole `G1`, as
//! `F_x` alone is not linear in `(G1, K1)`. `Q` is common to all pairs, so
//! `ξᵀ Q⁻¹ ξ` is a common Lyapunov function of `ξ⁺ = M ξ`: `[[Q⁻¹, Mᵀ], [M, Q]] ≻ 0`
//! is affine in `M`, hence holds for every convex combination of the pairs' `M`,
//! i.e. for `M(θ)` with `A(θ) + B_u(θ) F_x(θ)` at every (time-varying) `θ ∈ Θ`
//! (`ξ = (e, 0)`: `e⁺ = (A(θ) + B_u(θ) F_x(θ)) e`). The pairs needed for
//! that are `(l, l)` when `B_u` is the same at every vertex (then
//! `A(θ) + B_u F_x(θ) = Σ_l α_l (A^l + B_u F_x^l)`, the pairing (M4i1) uses), and
//! all `(i, j)` otherwise (`B_u(θ) F_x(θ) = Σ_ij α_i α_j B_u^i F_x^j`).

pub use crate::certificate::Certificate;
use crate::model::LpvModel;
use nalgebra::DMatrix;

impl Certificate {
    /// Whether the matrix sizes fit `p` (vertex count, `S`, `G1`, `G2`, `K1`).
    pub fn fits(&self, p: &LmiProblem) -> bool {
        let n1 = p.nx + p.ny;
        self.s.shape() == (p.npsi, p.npsi)
            && self.g1.len() == p.s
            && self.g2.len() == p.s
            && self.k1.len() == p.s
            && self.g1.iter().all(|m| m.shape() == (n1, n1))
            && self.g2.iter().all(|m| m.shape() == (p.ny, p.ny))
            && self.k1.iter().all(|m| m.shape() == (p.nu, n1))
    }
}

/// The fictitious ζ pole `c` of the agreement LMI's augmented matrix
/// `Ā = diag(A^i, c·I)` (module documentation). Every `c ∈ [0, 1)` makes the
/// LMI imply "`A^i + B_u^i F_x^j` is Schur"; `c` only changes how conservative
/// the relaxation is, because `G1` is shared with (M4i1), whose ζ rows have a 1 on
/// the diagonal. Measured γ_min(r) with the agreement LMIs (unicycle, complete
/// graph λ = 0.6, r = 0.75, α_z = −0.5; without them 0.5444): c = 0 → 0.6591,
/// 0.5 → 0.5812, 0.8 → 0.5653, 0.9 → 0.5645, 0.95 → 0.5912, 0.98 → 0.6745; on a
/// scalar integrator the best c was 0.7 (0.9 within 0.4 %).
pub const AGREEMENT_ZETA_POLE: f64 = 0.9;

/// The fixed matrices of the agreement LMI for one vertex pair (module
/// documentation): the model at vertex `i`, the gains of vertex `j`.
#[derive(Debug, Clone)]
pub struct AgreementData {
    /// Vertex `i` (0-based) of the model matrices `A^i`, `B_u^i`.
    pub model_vertex: usize,
    /// Vertex `j` (0-based) of the variables `G1^j`, `K1^j` (the gains `F^j`).
    pub gain_vertex: usize,
    /// `Ā = diag(A^i, c·I_ny)` ((nx+ny) × (nx+ny)).
    pub a_aug: DMatrix<f64>,
    /// `B̄ = [B_u^i; 0]` ((nx+ny) × nu).
    pub b_aug: DMatrix<f64>,
}

/// The fixed matrices of (M4i3) at one vertex pair and one `λ`: the model
/// matrices of vertex `vertex`, the variables (`G`, `K`, hence the gains) of
/// `gain_vertex` (the two are equal unless `B_u` varies; see
/// [`LmiProblem::new`]).
#[derive(Debug, Clone)]
pub struct LmiData {
    /// Vertex index `l` (0-based) of the model matrices.
    pub vertex: usize,
    /// Vertex index (0-based) of the variables `G^j`, `K^j` (the gains `F^j`).
    pub gain_vertex: usize,
    /// Laplacian eigenvalue `λ_i`.
    pub lambda: f64,
    /// `A_OL^{li}` (nψ × nψ).
    pub a_ol: DMatrix<f64>,
    /// `B_F^l = [B_u^l; 0]` (nψ × nu).
    pub b_f_u: DMatrix<f64>,
    /// `B_e^i` (nψ × ny).
    pub b_e: DMatrix<f64>,
    /// `B_f^{li}` (nψ × nf).
    pub b_f: DMatrix<f64>,
    /// `C_η̂^{li}` (ny × nψ).
    pub c_eta: DMatrix<f64>,
    /// `D_η̂e^i` (ny × ny).
    pub d_eta_e: DMatrix<f64>,
    /// `D_η̂f^i` (ny × nf).
    pub d_eta_f: DMatrix<f64>,
    /// `C_z^i` (ny × nψ).
    pub c_z: DMatrix<f64>,
}

impl LmiData {
    /// `vertex l` (1-based), or `model vertex i with the gains of vertex j` for
    /// a cross pair.
    pub fn label(&self) -> String {
        if self.vertex == self.gain_vertex {
            format!("vertex {}", self.vertex + 1)
        } else {
            format!(
                "model vertex {} with the gains of vertex {}",
                self.vertex + 1,
                self.gain_vertex + 1
            )
        }
    }
}

/// All LMIs of one synthesis problem and the layout of its variable vector.
#[derive(Debug, Clone)]
pub struct LmiProblem {
    /// State dimension.
    pub nx: usize,
    /// Input dimension.
    pub nu: usize,
    /// Output dimension.
    pub ny: usize,
    /// `nψ = nx + 2 ny`.
    pub npsi: usize,
    /// `nf`: `ny` or `ny + nw`.
    pub nf: usize,
    /// Number of vertices.
    pub s: usize,
    /// Trigger level `σ`.
    pub sigma: f64,
    /// Decay rate `r` (None: the published LMI, `r = 1`).
    pub decay_rate: Option<f64>,
    /// One entry per (vertex, distinct λ).
    pub lmis: Vec<LmiData>,
    /// The agreement LMIs, one per vertex pair (empty unless
    /// [`Self::with_agreement`]; beyond the paper). When present, the packed
    /// variables also hold `Q` (between the vertex variables and `t`).
    pub agreement: Vec<AgreementData>,
}

/// Whether `B_u` is the same at every vertex (then one LMI per vertex suffices;
/// else one per vertex pair, [`LmiProblem::new`]).
pub fn same_input_matrix(model: &LpvModel) -> bool {
    model.vertices.iter().all(|v| v.bu == model.vertices[0].bu)
}

/// One lower-triangle non-zero `(row, col, value)` of a coefficient matrix.
pub type Entry = (usize, usize, f64);

/// An affine symmetric matrix function `F(v) = C + Σ_k v_k B_k`, with each `B_k`
/// stored as its lower-triangle non-zeros `(row, col, value)`, `row ≥ col`.
#[derive(Debug, Clone)]
pub struct AffineLmi {
    /// Constant part `C`.
    pub constant: DMatrix<f64>,
    /// `(variable index, lower-triangle entries)` for every variable that appears.
    pub terms: Vec<(usize, Vec<Entry>)>,
}

impl AffineLmi {
    /// Size of the (square) matrix.
    pub fn dim(&self) -> usize {
        self.constant.nrows()
    }

    /// Evaluates `F(v)` densely.
    pub fn eval(&self, v: &[f64]) -> DMatrix<f64> {
        let mut f = self.constant.clone();
        for (k, entries) in &self.terms {
            let x = v[*k];
            if x == 0.0 {
                continue;
            }
            for &(r, c, b) in entries {
                f[(r, c)] += x * b;
                if r != c {
                    f[(c, r)] += x * b;
                }
            }
        }
        f
    }

    /// Substitutes variable `k = value` into the constant and removes it.
    pub fn fix_variable(&mut self, k: usize, value: f64) {
        if let Some(pos) = self.terms.iter().position(|(j, _)| *j == k) {
            let (_, entries) = self.terms.remove(pos);
            for (r, c, b) in entries {
                self.constant[(r, c)] += value * b;
                if r != c {
                    self.constant[(c, r)] += value * b;
                }
            }
        }
    }
}

impl LmiProblem {
    /// Builds the problem for `model`, the distinct values of `{λ2, λN}`, the
    /// filter `(α_z, β_z)`, trigger level `σ`, and the choice of `f`.
    ///
    /// **Vertex pairs.** With `B_u` the same at every vertex (the paper's
    /// case), one LMI per vertex `l` with its own `G^l`, `K^l`: the closed loop
    /// `A(θ) + B_u F(θ) = Σ_l α_l (A^l + B_u F^l)` is affine in the convex
    /// coordinates, so the analysis inequality with the common `P = S⁻¹`, which
    /// is affine in the closed loop (Schur form), holds on the whole polytope.
    /// When `B_u` varies, `B_u(θ) F(θ) = Σ_ij α_i α_j B_u^i F^j` is not: the
    /// LMIs at `(l, l)` alone do not certify the scheduled loop between the
    /// vertices (measured: a random two-vertex agent with vertex LMIs only had
    /// a diverging ℓ2 simulation). Then every pair `(i, j)` gets an LMI, with the
    /// model matrices of vertex `i` and the variables of vertex `j`: it implies
    /// the analysis inequality for `Φ_ij` (`A^i + B_u^i F^j`, `C_y^i`), and
    /// `Φ(θ) = Σ_ij α_i α_j Φ_ij` is a convex combination of them.
    ///
    /// Size: about 85 lines: the matrices of (M4i3) for one (vertex pair, λ),
    /// written one after another in the order of the module documentation's
    /// blocks, so each can be read against the paper.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        model: &LpvModel,
        lambdas: &[f64],
        sigma: f64,
        alpha_z: f64,
        beta_z: f64,
        include_disturbance: bool,
        decay_rate: Option<f64>,
    ) -> Self {
        let (nx, nu, ny, nw) = (model.nx(), model.nu(), model.ny(), model.nw());
        let npsi = nx + 2 * ny;
        let nf = if include_disturbance { ny + nw } else { ny };
        let mut lams: Vec<f64> = Vec::new();
        for &l in lambdas {
            if !lams
                .iter()
                .any(|&m| (m - l).abs() <= 1e-12 * l.abs().max(1.0))
            {
                lams.push(l);
            }
        }
        let mut lmis = Vec::new();
        let s = model.n_vertices();
        let pairs: Vec<(usize, usize)> = if same_input_matrix(model) {
            (0..s).map(|l| (l, l)).collect()
        } else {
            (0..s).flat_map(|i| (0..s).map(move |j| (i, j))).collect()
        };
        for &(l, gain_vertex) in &pairs {
            let v = &model.vertices[l];
            for &lam in &lams {
                let iy = DMatrix::<f64>::identity(ny, ny);
                let mut a_ol = DMatrix::zeros(npsi, npsi);
                a_ol.view_mut((0, 0), (nx, nx)).copy_from(&v.a);
                a_ol.view_mut((nx, 0), (ny, nx)).copy_from(&(&v.cy * -lam));
                a_ol.view_mut((nx, nx), (ny, ny)).copy_from(&iy);
                a_ol.view_mut((nx + ny, 0), (ny, nx))
                    .copy_from(&(&v.cy * -beta_z));
                a_ol.view_mut((nx + ny, nx + ny), (ny, ny))
                    .copy_from(&(&iy * -alpha_z));
                let mut b_f_u = DMatrix::zeros(npsi, nu);
                b_f_u.view_mut((0, 0), (nx, nu)).copy_from(&v.bu);
                let mut b_e = DMatrix::zeros(npsi, ny);
                b_e.view_mut((nx, 0), (ny, ny)).copy_from(&(&iy * -lam));
                let mut b_f = DMatrix::zeros(npsi, nf);
                b_f.view_mut((nx, 0), (ny, ny)).copy_from(&(&iy * lam));
                b_f.view_mut((nx + ny, 0), (ny, ny))
                    .copy_from(&(&iy * beta_z));
                if include_disturbance {
                    b_f.view_mut((0, ny), (nx, nw)).copy_from(&v.bw);
                }
                let mut c_eta = DMatrix::zeros(ny, npsi);
                c_eta.view_mut((0, 0), (ny, nx)).copy_from(&(&v.cy * -lam));
                let d_eta_e = &iy * -lam;
                let mut d_eta_f = DMatrix::zeros(ny, nf);
                d_eta_f.view_mut((0, 0), (ny, ny)).copy_from(&(&iy * lam));
                let mut c_z = DMatrix::zeros(ny, npsi);
                c_z.view_mut((0, nx + ny), (ny, ny)).copy_from(&(&iy * lam));
                lmis.push(LmiData {
                    vertex: l,
                    gain_vertex,
                    lambda: lam,
                    a_ol,
                    b_f_u,
                    b_e,
                    b_f,
                    c_eta,
                    d_eta_e,
                    d_eta_f,
                    c_z,
                });
            }
        }
        LmiProblem {
            nx,
            nu,
            ny,
            npsi,
            nf,
            s: model.n_vertices(),
            sigma,
            decay_rate,
            lmis,
            agreement: Vec::new(),
        }
    }

    /// Adds the agreement LMIs (module documentation; beyond the paper): the
    /// pairs `(l, l)` if `B_u` is the same at every vertex of `model`, else every
    /// pair `(i, j)`. Adds `Q` to the variables.
    pub fn with_agreement(mut self, model: &LpvModel) -> Self {
        let (nx, ny, nu) = (self.nx, self.ny, self.nu);
        let n1 = nx + ny;
        let s = model.n_vertices();
        let pairs: Vec<(usize, usize)> = if same_input_matrix(model) {
            (0..s).map(|l| (l, l)).collect()
        } else {
            (0..s).flat_map(|i| (0..s).map(move |j| (i, j))).collect()
        };
        self.agreement = pairs
            .into_iter()
            .map(|(i, j)| {
                let v = &model.vertices[i];
                let mut a_aug = DMatrix::zeros(n1, n1);
                a_aug.view_mut((0, 0), (nx, nx)).copy_from(&v.a);
                for k in 0..ny {
                    a_aug[(nx + k, nx + k)] = AGREEMENT_ZETA_POLE;
                }
                let mut b_aug = DMatrix::zeros(n1, nu);
                b_aug.view_mut((0, 0), (nx, nu)).copy_from(&v.bu);
                AgreementData {
                    model_vertex: i,
                    gain_vertex: j,
                    a_aug,
                    b_aug,
                }
            })
            .collect();
        self
    }

    /// Size of each LMI: `2 nψ + 3 ny + nf`.
    pub fn lmi_dim(&self) -> usize {
        2 * self.npsi + 3 * self.ny + self.nf
    }

    /// Size of each agreement LMI: `2 (nx + ny)`.
    pub fn agreement_dim(&self) -> usize {
        2 * (self.nx + self.ny)
    }

    fn n_s(&self) -> usize {
        self.npsi * (self.npsi + 1) / 2
    }
    fn n_g1(&self) -> usize {
        (self.nx + self.ny).pow(2)
    }
    fn n_per_vertex(&self) -> usize {
        self.n_g1() + self.ny * self.ny + self.nu * (self.nx + self.ny)
    }
    /// Offset of vertex `l`'s variables in the packed vector.
    pub fn vertex_offset(&self, l: usize) -> usize {
        self.n_s() + l * self.n_per_vertex()
    }
    /// Number of scalar variables of `Q` (0 without agreement LMIs).
    fn n_q(&self) -> usize {
        if self.agreement.is_empty() {
            0
        } else {
            let n1 = self.nx + self.ny;
            n1 * (n1 + 1) / 2
        }
    }
    /// Offset of `Q` (upper triangle, column by column) in the packed vector.
    pub fn q_offset(&self) -> usize {
        self.n_s() + self.s * self.n_per_vertex()
    }
    /// Index of `t` in the packed variable vector (the last one).
    pub fn t_index(&self) -> usize {
        self.q_offset() + self.n_q()
    }
    /// Length of the packed variable vector.
    pub fn n_vars(&self) -> usize {
        self.t_index() + 1
    }

    /// Packs a certificate: `S` (upper triangle, column by column), then per vertex
    /// `G1`, `G2`, `K1` (column-major), then `Q` if there are agreement LMIs
    /// (zero here: see [`Self::pack_with_q`]), then `t`.
    pub fn pack(&self, c: &Certificate) -> Vec<f64> {
        self.pack_with_q(c, None)
    }

    /// [`Self::pack`] with the agreement LMIs' `Q` (ignored without agreement
    /// LMIs; `None` packs zeros).
    pub fn pack_with_q(&self, c: &Certificate, q: Option<&DMatrix<f64>>) -> Vec<f64> {
        let mut v = Vec::with_capacity(self.n_vars());
        for j in 0..self.npsi {
            for i in 0..=j {
                v.push(c.s[(i, j)]);
            }
        }
        for l in 0..self.s {
            v.extend(c.g1[l].iter());
            v.extend(c.g2[l].iter());
            v.extend(c.k1[l].iter());
        }
        if self.n_q() > 0 {
            let n1 = self.nx + self.ny;
            for j in 0..n1 {
                for i in 0..=j {
                    v.push(q.map_or(0.0, |q| q[(i, j)]));
                }
            }
        }
        v.push(c.t);
        v
    }

    /// The agreement LMIs' `Q` from a packed vector (None without agreement LMIs).
    pub fn unpack_q(&self, v: &[f64]) -> Option<DMatrix<f64>> {
        if self.n_q() == 0 {
            return None;
        }
        let n1 = self.nx + self.ny;
        let mut q = DMatrix::zeros(n1, n1);
        let mut k = self.q_offset();
        for j in 0..n1 {
            for i in 0..=j {
                q[(i, j)] = v[k];
                q[(j, i)] = v[k];
                k += 1;
            }
        }
        Some(q)
    }

    /// Inverse of [`Self::pack`].
    pub fn unpack(&self, v: &[f64]) -> Certificate {
        let n = self.npsi;
        let mut s = DMatrix::zeros(n, n);
        let mut k = 0;
        for j in 0..n {
            for i in 0..=j {
                s[(i, j)] = v[k];
                s[(j, i)] = v[k];
                k += 1;
            }
        }
        let n1 = self.nx + self.ny;
        let (mut g1, mut g2, mut k1) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..self.s {
            g1.push(DMatrix::from_column_slice(n1, n1, &v[k..k + n1 * n1]));
            k += n1 * n1;
            g2.push(DMatrix::from_column_slice(
                self.ny,
                self.ny,
                &v[k..k + self.ny * self.ny],
            ));
            k += self.ny * self.ny;
            k1.push(DMatrix::from_column_slice(
                self.nu,
                n1,
                &v[k..k + self.nu * n1],
            ));
            k += self.nu * n1;
        }
        Certificate {
            s,
            g1,
            g2,
            k1,
            t: v[k + self.n_q()],
        }
    }

    /// Rebuilds LMI `i` (M4i1) densely from a certificate. With `constants =
    /// false` only the part linear in the variables is kept.
    pub fn lmi_matrix(&self, i: usize, c: &Certificate, constants: bool) -> DMatrix<f64> {
        let d = &self.lmis[i];
        let (nx, ny, npsi, nf) = (self.nx, self.ny, self.npsi, self.nf);
        let l = d.gain_vertex;
        let n1 = nx + ny;
        let mut g = DMatrix::zeros(npsi, npsi);
        g.view_mut((0, 0), (n1, n1)).copy_from(&c.g1[l]);
        g.view_mut((n1, n1), (ny, ny)).copy_from(&c.g2[l]);
        let mut k = DMatrix::zeros(self.nu, npsi);
        k.view_mut((0, 0), (self.nu, n1)).copy_from(&c.k1[l]);
        let r2 = self.decay_rate.map_or(1.0, |r| r * r);

        let m = self.lmi_dim();
        let (o_e, o_f) = (npsi, npsi + ny);
        let (o_p, o_eta) = (npsi + ny + nf, 2 * npsi + ny + nf);
        let o_z = o_eta + ny;
        let mut f = DMatrix::zeros(m, m);
        let m11 = &g + g.transpose() - &c.s / r2;
        f.view_mut((0, 0), (npsi, npsi)).copy_from(&m11);
        for j in 0..nf {
            f[(o_f + j, o_f + j)] = c.t;
        }
        let m41 = &d.a_ol * &g + &d.b_f_u * &k;
        f.view_mut((o_p, 0), (npsi, npsi)).copy_from(&m41);
        f.view_mut((o_p, o_p), (npsi, npsi)).copy_from(&c.s);
        f.view_mut((o_eta, 0), (ny, npsi))
            .copy_from(&(&d.c_eta * &g));
        f.view_mut((o_z, 0), (ny, npsi)).copy_from(&(&d.c_z * &g));
        if constants {
            for j in 0..ny {
                f[(o_e + j, o_e + j)] = 1.0;
                f[(o_eta + j, o_eta + j)] = 1.0 / self.sigma;
                f[(o_z + j, o_z + j)] = 1.0;
            }
            f.view_mut((o_p, o_e), (npsi, ny)).copy_from(&d.b_e);
            f.view_mut((o_p, o_f), (npsi, nf)).copy_from(&d.b_f);
            f.view_mut((o_eta, o_e), (ny, ny)).copy_from(&d.d_eta_e);
            f.view_mut((o_eta, o_f), (ny, nf)).copy_from(&d.d_eta_f);
        }
        // Mirror the lower triangle (the blocks above were written below the diagonal).
        for jj in 0..m {
            for ii in jj + 1..m {
                let v = f[(ii, jj)];
                f[(jj, ii)] = v;
            }
        }
        f
    }

    /// The variables that can appear in LMI `i`: `S`, the gain vertex's `G`, `K`, and `t`.
    fn lmi_variables(&self, i: usize) -> Vec<usize> {
        let l = self.lmis[i].gain_vertex;
        let off = self.vertex_offset(l);
        (0..self.n_s())
            .chain(off..off + self.n_per_vertex())
            .chain(std::iter::once(self.t_index()))
            .collect()
    }

    /// LMI `i` as an affine function of the packed variables.
    pub fn affine_lmi(&self, i: usize) -> AffineLmi {
        let n = self.n_vars();
        let zero = self.unpack(&vec![0.0; n]);
        let constant = self.lmi_matrix(i, &zero, true);
        let mut unit = vec![0.0; n];
        let mut terms = Vec::new();
        for k in self.lmi_variables(i) {
            unit[k] = 1.0;
            let b = self.lmi_matrix(i, &self.unpack(&unit), false);
            unit[k] = 0.0;
            terms.push((k, lower_nonzeros(&b)));
        }
        terms.retain(|(_, e)| !e.is_empty());
        AffineLmi { constant, terms }
    }

    /// Rebuilds agreement LMI `k` densely from a certificate and `Q`:
    /// `[[G1 + G1ᵀ − Q, (Ā G1 + B̄ K1)ᵀ], [Ā G1 + B̄ K1, Q]]` with the gain
    /// vertex's `G1`, `K1` (linear in the variables: no constant part).
    pub fn agreement_matrix(&self, k: usize, c: &Certificate, q: &DMatrix<f64>) -> DMatrix<f64> {
        let d = &self.agreement[k];
        let n1 = self.nx + self.ny;
        let g1 = &c.g1[d.gain_vertex];
        let k1 = &c.k1[d.gain_vertex];
        let mut f = DMatrix::zeros(2 * n1, 2 * n1);
        let m11 = g1 + g1.transpose() - q;
        let m21 = &d.a_aug * g1 + &d.b_aug * k1;
        f.view_mut((0, 0), (n1, n1)).copy_from(&m11);
        f.view_mut((n1, 0), (n1, n1)).copy_from(&m21);
        f.view_mut((0, n1), (n1, n1)).copy_from(&m21.transpose());
        f.view_mut((n1, n1), (n1, n1)).copy_from(q);
        f
    }

    /// Agreement LMI `k` as an affine function of the packed variables.
    pub fn affine_agreement(&self, k: usize) -> AffineLmi {
        let n = self.n_vars();
        let j = self.agreement[k].gain_vertex;
        let eval = |v: &[f64]| {
            let c = self.unpack(v);
            let q = self.unpack_q(v).expect("agreement LMIs have Q");
            self.agreement_matrix(k, &c, &q)
        };
        let constant = eval(&vec![0.0; n]);
        let off = self.vertex_offset(j);
        // G1^j and K1^j (G2^j does not appear), then Q.
        let g1 = off..off + self.n_g1();
        let k1 = off + self.n_g1() + self.ny * self.ny..off + self.n_per_vertex();
        let mut unit = vec![0.0; n];
        let mut terms = Vec::new();
        for idx in g1.chain(k1).chain(self.q_offset()..self.t_index()) {
            unit[idx] = 1.0;
            let b = eval(&unit);
            unit[idx] = 0.0;
            terms.push((idx, lower_nonzeros(&b)));
        }
        terms.retain(|(_, e)| !e.is_empty());
        AffineLmi { constant, terms }
    }

    /// Every block of the synthesis, in the order the solvers get them: each LMI
    /// (M4i1), each agreement LMI (if any), then `S ≻ 0`.
    pub fn blocks(&self) -> Vec<AffineLmi> {
        let mut b: Vec<AffineLmi> = (0..self.lmis.len()).map(|i| self.affine_lmi(i)).collect();
        b.extend((0..self.agreement.len()).map(|k| self.affine_agreement(k)));
        b.push(self.affine_s());
        b
    }

    /// Directions `d` of the packed variables, known from the LMI's structure,
    /// along which every block of the published LMI (`r = 1`) can only grow:
    /// `Σ_k d_k B_jk ⪰ 0` for every block `j` (recession directions of the
    /// feasible set, for [`super::solver::farkas`]'s facial reduction). Two:
    /// - `t` (it enters as `t·I` on the `f` rows only);
    /// - the integrators: `S_ζζ = I` and `G1^l_ζζ = I` at every vertex `l`
    ///   (the ζ rows of `A_OL` are `[−λ C_y, I, 0]`, and `C_η̂`, `C_z` do not read
    ///   ζ), which adds `[[I, I], [I, I]]` on the (ψ_ζ, ψ⁺_ζ) rows of every LMI
    ///   and `I` on the ζ rows of `S`.
    ///
    /// At a decay rate `r < 1` the second is not one (`G + Gᵀ − S/r²` then
    /// loses `1/r² − 1`), nor with agreement LMIs (`Q` would have to follow):
    /// only `t` is returned then.
    pub fn recession_directions(&self) -> Vec<Vec<f64>> {
        let n = self.n_vars();
        let mut t = vec![0.0; n];
        t[self.t_index()] = 1.0;
        let mut out = vec![t];
        if self.decay_rate.is_some_and(|r| r != 1.0) || !self.agreement.is_empty() {
            return out;
        }
        let n1 = self.nx + self.ny;
        let mut d = vec![0.0; n];
        for i in self.nx..n1 {
            d[i * (i + 1) / 2 + i] = 1.0;
            for l in 0..self.s {
                d[self.vertex_offset(l) + i * n1 + i] = 1.0;
            }
        }
        out.push(d);
        out
    }

    /// `S` itself as an affine function of the packed variables (for `S ≻ 0`).
    pub fn affine_s(&self) -> AffineLmi {
        let n = self.npsi;
        let mut terms = Vec::new();
        let mut k = 0;
        for j in 0..n {
            for i in 0..=j {
                terms.push((k, vec![(j, i, 1.0)]));
                k += 1;
            }
        }
        AffineLmi {
            constant: DMatrix::zeros(n, n),
            terms,
        }
    }
}

fn lower_nonzeros(b: &DMatrix<f64>) -> Vec<(usize, usize, f64)> {
    let mut e = Vec::new();
    for c in 0..b.ncols() {
        for r in c..b.nrows() {
            let v = b[(r, c)];
            if v != 0.0 {
                e.push((r, c, v));
            }
        }
    }
    e
}
