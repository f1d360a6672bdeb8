//! The etfc library's integration tests, one binary (issue 12: one test
//! binary per crate, so clarabel is linked once). Each module is one area;
//! run one with `cargo test --release -p etfc --test it -- synthesis::`.

mod common;

mod agents;
mod agreement;
mod barrier;
mod campaign;
mod dense_reference;
mod graph;
mod honesty;
mod pbh;
mod properties;
mod recording;
mod scenario;
mod simulation;
mod synthesis;
mod threads;
mod verify;
