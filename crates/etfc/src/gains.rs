//! Vertex gains and the gains file, the interchange format of docs/method.md §8.
//!
//! ```json
//! {"vertices": [{"theta": [-1.0], "Fx": [[...], [...]], "Fzeta": [[...], [...]]},
//!               {"theta": [1.0],  "Fx": [[...], [...]], "Fzeta": [[...], [...]]}],
//!  "gamma": 12.3, "sigma": 0.001}
//! ```
//!
//! One entry per vertex in the vertex order of [`crate::model`], matrices
//! row-major (`nu` rows; `Fx` has `nx` columns, `Fzeta` has `ny`). Files written by
//! etfc also carry the synthesis certificate `(S, G1, G2, K1, t)` so that anyone
//! can re-check them; readers ignore fields they do not know.

use crate::certificate::Certificate;
use crate::error::{Error, Result};
use crate::model::LpvModel;
use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// The gains `(F_x^l, F_ζ^l) = K_1^l (G_1^l)⁻¹` at one vertex (Theorem 1).
#[derive(Debug, Clone, PartialEq)]
pub struct VertexGains {
    /// The vertex's scheduling vector.
    pub theta: Vec<f64>,
    /// `F_x^l` (nu × nx).
    pub fx: DMatrix<f64>,
    /// `F_ζ^l` (nu × ny).
    pub fzeta: DMatrix<f64>,
}

/// A gain-scheduled controller: vertex gains plus what they were designed for.
#[derive(Debug, Clone, PartialEq)]
pub struct Gains {
    /// One entry per vertex.
    pub vertices: Vec<VertexGains>,
    /// The ℓ2 bound `γ` the synthesis certified (NaN when unknown).
    pub gamma: f64,
    /// The trigger level `σ` the gains were designed for.
    pub sigma: f64,
}

type Rows = Vec<Vec<f64>>;

#[derive(Serialize, Deserialize)]
struct VertexFile {
    theta: Vec<f64>,
    #[serde(rename = "Fx")]
    fx: Rows,
    #[serde(rename = "Fzeta")]
    fzeta: Rows,
}

#[derive(Serialize, Deserialize)]
struct CertificateFile {
    #[serde(rename = "S")]
    s: Rows,
    #[serde(rename = "G1")]
    g1: Vec<Rows>,
    #[serde(rename = "G2")]
    g2: Vec<Rows>,
    #[serde(rename = "K1")]
    k1: Vec<Rows>,
    t: f64,
}

#[derive(Serialize, Deserialize)]
struct GainsFile {
    vertices: Vec<VertexFile>,
    /// `null` or absent when unknown (NaN in memory).
    #[serde(default)]
    gamma: Option<f64>,
    /// `null` or absent when unknown (NaN in memory).
    #[serde(default)]
    sigma: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    certificate: Option<CertificateFile>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    synthesis: Option<serde_json::Value>,
}

impl GainsFile {
    /// Parses the JSON of a gains file; a syntax or shape error names its line and column.
    fn parse(text: &str) -> Result<GainsFile> {
        serde_json::from_str(text).map_err(|e| {
            Error::Gains(format!(
                "not a gains file (line {}, column {}): {e}",
                e.line(),
                e.column()
            ))
        })
    }
}

/// Row-major nested arrays of a matrix.
pub fn to_rows(m: &DMatrix<f64>) -> Rows {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// A matrix from row-major nested arrays; `what` names it in errors.
pub(crate) fn from_rows(rows: &Rows, what: &str) -> Result<DMatrix<f64>> {
    let nr = rows.len();
    let nc = rows.first().map_or(0, |r| r.len());
    for (i, r) in rows.iter().enumerate() {
        if r.len() != nc {
            return Err(Error::Gains(format!(
                "{what}: row {} has {} entries, row 1 has {nc}",
                i + 1,
                r.len()
            )));
        }
        if let Some(j) = r.iter().position(|v| !v.is_finite()) {
            return Err(Error::Gains(format!(
                "{what}: entry ({}, {}) is not finite",
                i + 1,
                j + 1
            )));
        }
    }
    Ok(DMatrix::from_fn(nr, nc, |i, j| rows[i][j]))
}

impl Gains {
    /// Checks that the gains fit `model`: vertex count, theta, matrix sizes.
    pub fn validate_for(&self, model: &LpvModel) -> Result<()> {
        let s = model.n_vertices();
        if self.vertices.len() != s {
            return Err(Error::Gains(format!(
                "{} vertices in the gains, but the model has {s}",
                self.vertices.len()
            )));
        }
        for (l, v) in self.vertices.iter().enumerate() {
            let want = model.vertex_theta(l);
            if v.theta.len() != want.len()
                || v.theta
                    .iter()
                    .zip(&want)
                    .any(|(a, b)| (a - b).abs() > 1e-9 * b.abs().max(1.0))
            {
                return Err(Error::Gains(format!(
                    "vertex {}: theta {:?} does not match the model's vertex {:?} (vertex order: \
                     first scheduling variable varies fastest, min before max)",
                    l + 1,
                    v.theta,
                    want
                )));
            }
            if v.fx.shape() != (model.nu(), model.nx()) {
                return Err(Error::Gains(format!(
                    "vertex {}: Fx is {}×{}, the model needs nu × nx = {}×{}",
                    l + 1,
                    v.fx.nrows(),
                    v.fx.ncols(),
                    model.nu(),
                    model.nx()
                )));
            }
            if v.fzeta.shape() != (model.nu(), model.ny()) {
                return Err(Error::Gains(format!(
                    "vertex {}: Fzeta is {}×{}, the model needs nu × ny = {}×{}",
                    l + 1,
                    v.fzeta.nrows(),
                    v.fzeta.ncols(),
                    model.nu(),
                    model.ny()
                )));
            }
        }
        Ok(())
    }

    /// Serializes to the docs/method.md §8 JSON, with the certificate and a free-form
    /// synthesis summary when given.
    pub fn to_json(
        &self,
        certificate: Option<&Certificate>,
        synthesis: Option<serde_json::Value>,
    ) -> String {
        let file = GainsFile {
            vertices: self
                .vertices
                .iter()
                .map(|v| VertexFile {
                    theta: v.theta.clone(),
                    fx: to_rows(&v.fx),
                    fzeta: to_rows(&v.fzeta),
                })
                .collect(),
            gamma: self.gamma.is_finite().then_some(self.gamma),
            sigma: self.sigma.is_finite().then_some(self.sigma),
            certificate: certificate.map(|c| CertificateFile {
                s: to_rows(&c.s),
                g1: c.g1.iter().map(to_rows).collect(),
                g2: c.g2.iter().map(to_rows).collect(),
                k1: c.k1.iter().map(to_rows).collect(),
                t: c.t,
            }),
            synthesis,
        };
        serde_json::to_string_pretty(&file).expect("gains serialize")
    }

    /// Parses a gains file (any tool's); returns the gains and the certificate if present.
    pub fn from_json(text: &str) -> Result<(Gains, Option<Certificate>)> {
        let f = GainsFile::parse(text)?;
        if f.vertices.is_empty() {
            return Err(Error::Gains("the vertex list is empty".into()));
        }
        // `null`/absent means unknown; a value must be a usable bound or level.
        for (key, v, what) in [
            ("gamma", f.gamma, "the ℓ2 bound γ"),
            ("sigma", f.sigma, "the trigger level σ"),
        ] {
            if let Some(x) = v {
                if !(x.is_finite() && x > 0.0) {
                    return Err(Error::Gains(format!(
                        "`{key}` = {x}: {what} must be finite and > 0 (or null when unknown)"
                    )));
                }
            }
        }
        let mut vertices = Vec::new();
        for (l, v) in f.vertices.iter().enumerate() {
            if v.theta.iter().any(|x| !x.is_finite()) {
                return Err(Error::Gains(format!(
                    "vertex {}: theta is not finite",
                    l + 1
                )));
            }
            vertices.push(VertexGains {
                theta: v.theta.clone(),
                fx: from_rows(&v.fx, &format!("vertex {} Fx", l + 1))?,
                fzeta: from_rows(&v.fzeta, &format!("vertex {} Fzeta", l + 1))?,
            });
        }
        let cert = match f.certificate {
            None => None,
            Some(c) => {
                let mats = |v: &Vec<Rows>, name: &str| -> Result<Vec<DMatrix<f64>>> {
                    v.iter()
                        .enumerate()
                        .map(|(l, m)| from_rows(m, &format!("certificate {name} {}", l + 1)))
                        .collect()
                };
                Some(Certificate {
                    s: from_rows(&c.s, "certificate S")?,
                    g1: mats(&c.g1, "G1")?,
                    g2: mats(&c.g2, "G2")?,
                    k1: mats(&c.k1, "K1")?,
                    t: c.t,
                })
            }
        };
        Ok((
            Gains {
                vertices,
                gamma: f.gamma.unwrap_or(f64::NAN),
                sigma: f.sigma.unwrap_or(f64::NAN),
            },
            cert,
        ))
    }

    /// The decay rate a gains file written by etfc records for its certificate
    /// (`synthesis.decay_rate`), so that the certificate is re-checked at the rate it was
    /// made at: a fallback step of `synthesize` may certify at another rate than the
    /// design's (the decay-rate search's, or the published LMI's `r = 1`).
    ///
    /// `None`: the file records none (another tool's file, or no `synthesis` entry):
    /// re-check at the design's rate. `Some(None)`: `null`, the published LMI (`r = 1`).
    /// `Some(Some(r))`: the rate `r`, which must lie in `(0, 1]`.
    pub fn recorded_decay_rate(text: &str) -> Result<Option<Option<f64>>> {
        let f = GainsFile::parse(text)?;
        let Some(entry) = f.synthesis.as_ref().and_then(|s| s.get("decay_rate")) else {
            return Ok(None);
        };
        if entry.is_null() {
            return Ok(Some(None));
        }
        match entry.as_f64() {
            Some(r) if r.is_finite() && r > 0.0 && r <= 1.0 => Ok(Some(Some(r))),
            _ => Err(Error::Gains(format!(
                "`synthesis.decay_rate` = {entry}: the certificate's decay rate must be a \
                 number in (0, 1] (or null for the published LMI, r = 1)"
            ))),
        }
    }

    /// `F_x(θ)` and `F_ζ(θ)` written into `fx`/`fz` for convex coordinates `alpha`.
    pub fn interpolate_into(&self, alpha: &[f64], fx: &mut DMatrix<f64>, fz: &mut DMatrix<f64>) {
        fx.fill(0.0);
        fz.fill(0.0);
        for (a, v) in alpha.iter().zip(&self.vertices) {
            *fx += &v.fx * *a;
            *fz += &v.fzeta * *a;
        }
    }
}
