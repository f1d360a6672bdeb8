//! `etfc`: the command-line interface (a thin layer over the `etfc` library).
#![allow(dead_code)]
mod plots;

fn main() {}
