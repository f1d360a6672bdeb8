//! Clarabel's SDP support calls BLAS/LAPACK through `blas-src`/`lapack-src`
//! without choosing a provider; we link the system OpenBLAS
//! (Debian: `apt-get install libopenblas-dev`).
fn main() {
    println!("cargo:rustc-link-lib=openblas");
}
