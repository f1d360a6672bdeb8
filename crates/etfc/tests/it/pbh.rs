//! The PBH tests before any LMI (issue 18, "Bad input"): a model with a
//! numerically uncontrollable unstable mode at one vertex is refused as input
//! (`Error::Model`, exit 2), naming the vertex, the test, the eigenvalue, the
//! singular values and the tolerance, whatever the units of its states; a
//! model whose mode is merely badly scaled is not.

use etfc::graph::Graph;
use etfc::model::{LpvModel, VertexMatrices, PBH_TOL};
use etfc::synthesis::{synthesize, Design};
use etfc::Error;
use nalgebra::{DMatrix, DVector};

/// A dense basis: the modes are not aligned with the states, so no diagonal
/// scaling of states, inputs or outputs can make the weak mode strong.
fn basis() -> DMatrix<f64> {
    DMatrix::from_row_slice(3, 3, &[1.0, 0.5, 0.3, 0.2, 1.0, 0.4, -0.3, 0.1, 1.0])
}

/// Two vertices, `A^l = V Λ_l V⁻¹`, `B_u = V b`, `C_y = e₁ᵀ V⁻¹`: the third
/// mode is reached by the input only through `b₃ = weak · 0.05`; it is stable
/// (0.97) at vertex 1 and unstable (1.05) at vertex 2. With `states`, the
/// model in other units: `x̃ = T x`, `T = diag(states)`.
fn weak_mode_model(weak: f64, states: [f64; 3]) -> LpvModel {
    let v = basis();
    let vi = v.clone().try_inverse().expect("an invertible basis");
    let t = DMatrix::from_diagonal(&DVector::from_row_slice(&states));
    let ti = DMatrix::from_diagonal(&DVector::from_iterator(3, states.iter().map(|s| 1.0 / s)));
    let b = &t * &v * DVector::from_row_slice(&[0.05, 0.04, 0.05 * weak]);
    let cy = DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]) * &vi * &ti;
    let vertex = |third: f64| VertexMatrices {
        a: &t
            * &v
            * DMatrix::from_diagonal(&DVector::from_row_slice(&[0.9, 0.95, third]))
            * &vi
            * &ti,
        bu: DMatrix::from_column_slice(3, 1, b.as_slice()),
        bw: DMatrix::identity(3, 3) * 0.05,
        cy: cy.clone(),
    };
    LpvModel::from_vertices(
        0.05,
        vec![-1.0],
        vec![1.0],
        vec![vertex(0.97), vertex(1.05)],
        DMatrix::from_row_slice(1, 3, &[1.0, 0.0, 0.0]),
        None,
    )
    .expect("a valid model")
}

/// The weak mode at `1e−14` relative (far below `PBH_TOL`): refused before any
/// LMI, as input, naming vertex 2 (where the mode is unstable, not vertex 1,
/// where it is stable), the test, the eigenvalue 1.05 and the numbers; the same
/// in units where the first state is in µm and the third in km (a diagonal
/// state scaling does not hide a mode the basis mixes into every state).
#[test]
fn a_numerically_uncontrollable_unstable_mode_is_refused_before_any_lmi() {
    let graph = Graph::ring(4).unwrap();
    for states in [[1.0, 1.0, 1.0], [1e6, 1.0, 1e-3]] {
        let m = weak_mode_model(1e-14, states);
        let e = synthesize(&m, &graph, &Design::default()).unwrap_err();
        assert!(
            matches!(e, Error::Model(_)) && e.is_input_error(),
            "{states:?}: not an input error: {e}"
        );
        let msg = e.to_string();
        for part in [
            "not stabilizable at vertex 2",
            "PBH test rank [A − μI, B_u]",
            "μ = 1.050000",
            "smallest/largest singular value",
            &format!("{PBH_TOL:e}"),
        ] {
            assert!(
                msg.contains(part),
                "{states:?}: the message lacks {part:?}: {msg}"
            );
        }
        assert_eq!(m.check_stabilizable().unwrap_err().to_string(), msg);
    }
}

/// The same model with the mode reached at `1e−3` relative passes the PBH
/// tests, in either units: weak, but a controller can use it.
#[test]
fn a_weak_but_usable_mode_passes_the_pbh_tests() {
    for states in [[1.0, 1.0, 1.0], [1e6, 1.0, 1e-3]] {
        let m = weak_mode_model(1e-3, states);
        assert!(
            m.check_stabilizable().is_ok(),
            "{states:?}: {:?}",
            m.check_stabilizable()
        );
    }
}
