//! Clarabel's SDP support calls BLAS/LAPACK through `blas-src`/`lapack-src`
//! without choosing a provider; we link the system OpenBLAS
//! (Debian: `apt-get install libopenblas-dev`).
fn main() {
    // Without this, cargo reruns the script (and rebuilds the library and all
    // that depends on it) whenever any file of the package changes, tests included.
    println!("cargo:rerun-if-changed=build.rs");
    println!("cargo:rustc-link-lib=openblas");
}
