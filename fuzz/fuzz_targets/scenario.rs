//! Fuzz target: `Scenario::from_toml_str` on arbitrary UTF-8.
//!
//! Properties: no panic, no hang; every error is `Error::Scenario` naming the
//! file; every accepted scenario passes the simulator's and the design's own
//! validation for each of its estimators.
#![no_main]

use etfc::scenario::Scenario;
use etfc::Error;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Scenario::from_toml_str(text, "fuzz.toml") {
        Ok(s) => {
            s.design.validate().expect("accepted an invalid design");
            s.model.validate().expect("accepted an invalid model");
            assert!(!s.estimators.is_empty());
            for &e in &s.estimators {
                if let Err(err) = s.sim.validate(&s.model, &s.graph, e) {
                    panic!("accepted, but the simulator rejects it ({e}): {err}");
                }
            }
        }
        Err(Error::Scenario(m)) => assert!(m.starts_with("fuzz.toml: "), "{m}"),
        Err(e) => panic!("not an Error::Scenario: {e:?}"),
    }
});
