//! Fuzz target: `Gains::from_json` on arbitrary UTF-8 and, when it parses,
//! `Gains::validate_for` against the paper's unicycle.
//!
//! Properties: no panic, no hang; every error is `Error::Gains`.
#![no_main]

use etfc::gains::Gains;
use etfc::model::{LpvModel, UnicycleParams};
use etfc::Error;
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn paper_model() -> &'static LpvModel {
    static M: OnceLock<LpvModel> = OnceLock::new();
    M.get_or_init(|| LpvModel::unicycle(&UnicycleParams::default()).unwrap())
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Gains::from_json(text) {
        Ok((g, _cert)) => match g.validate_for(paper_model()) {
            Ok(()) | Err(Error::Gains(_)) => {}
            Err(e) => panic!("validate_for: not an Error::Gains: {e:?}"),
        },
        Err(Error::Gains(m)) => assert!(!m.is_empty()),
        Err(e) => panic!("from_json: not an Error::Gains: {e:?}"),
    }
});
