//! The integration tests of the `etfc` binary, in one test executable: every
//! test binary links zenoh and clarabel, so one binary instead of one per file
//! saves those links (docs/architecture.md, "Tests"). Each module was one test
//! file; shared helpers are in `tests/common`.

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod hostile;
mod inputs;
mod live;
mod loss;
mod mcap;
mod net;
mod ops;
mod plots;
mod readme;
mod record;
mod ros2;
