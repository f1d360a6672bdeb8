//! OpenBLAS's idle worker threads.
//!
//! OpenBLAS (the pthread build) starts one worker per core when it is loaded,
//! and again after a multi-threaded call; each spins (`sched_yield`) for about
//! 2²⁸ cycles waiting for work. The library calls BLAS single-threaded (the
//! conic solver sets one thread before Clarabel's first call), so until then
//! the workers only burn CPU: `etfc synthesize scenarios/paper.toml` took
//! 40–55 ms of task-clock with them and 27–28 ms with `OPENBLAS_NUM_THREADS=1`
//! (2-core EPYC; docs/performance.md, "Synthesis speed"). [`stop_idle_threads`]
//! joins them; the command line calls it at start, the Python module when it
//! is imported.

/// Stops OpenBLAS's idle worker threads (its `blas_thread_shutdown_`, the
/// handler it runs before a fork); a later multi-threaded BLAS call starts
/// them again. Returns whether that function was found: an OpenBLAS without
/// the pthread server (serial, OpenMP), another BLAS or a platform other than
/// Linux is left alone (`false`).
///
/// The function is looked up by name in the global scope (the command line),
/// else in the library that holds the BLAS routine `dgemm_` this crate links
/// to (found with `dladdr`): a Python extension module and its libraries are
/// loaded privately (`RTLD_LOCAL`), out of the global scope.
pub fn stop_idle_threads() -> bool {
    #[cfg(target_os = "linux")]
    {
        linux::stop_idle_threads()
    }
    #[cfg(not(target_os = "linux"))]
    {
        false
    }
}

#[cfg(target_os = "linux")]
mod linux {
    use std::ffi::{c_int, c_void, CStr};

    extern "C" {
        // Any BLAS has it; only its address is taken, to find its library.
        fn dgemm_();
    }

    const SHUTDOWN: &CStr = c"blas_thread_shutdown_";

    /// `blas_thread_shutdown_` of the library holding `dgemm_`, or null.
    fn shutdown_in_blas_library() -> *mut c_void {
        let addr = dgemm_ as unsafe extern "C" fn() as *const c_void;
        // SAFETY: dladdr writes into a zeroed `Dl_info` and reads nothing of
        // ours but the address; dlopen with RTLD_NOLOAD only returns a handle
        // to a library already loaded (it loads nothing), and its name is the
        // NUL-terminated path dladdr gave; the handle is closed again (the
        // library stays loaded: this process linked it).
        unsafe {
            let mut info: libc::Dl_info = std::mem::zeroed();
            if libc::dladdr(addr, &mut info) == 0 || info.dli_fname.is_null() {
                return std::ptr::null_mut();
            }
            let handle = libc::dlopen(info.dli_fname, libc::RTLD_LAZY | libc::RTLD_NOLOAD);
            if handle.is_null() {
                return std::ptr::null_mut();
            }
            let f = libc::dlsym(handle, SHUTDOWN.as_ptr());
            libc::dlclose(handle);
            f
        }
    }

    pub(super) fn stop_idle_threads() -> bool {
        // SAFETY: dlsym with RTLD_DEFAULT and a NUL-terminated name.
        let mut f = unsafe { libc::dlsym(libc::RTLD_DEFAULT, SHUTDOWN.as_ptr()) };
        if f.is_null() {
            f = shutdown_in_blas_library();
        }
        if f.is_null() {
            return false;
        }
        // SAFETY: the symbol is OpenBLAS's `int blas_thread_shutdown_(void)`,
        // which joins the idle workers (safe to call with none running).
        unsafe {
            let shutdown = std::mem::transmute::<*mut c_void, extern "C" fn() -> c_int>(f);
            shutdown();
        }
        true
    }
}

#[cfg(test)]
mod tests {
    /// The library links OpenBLAS (pthread build) in this project's builds:
    /// the function is found, and a second call (no workers left) is harmless.
    #[cfg(target_os = "linux")]
    #[test]
    fn openblas_workers_are_found_and_stopped() {
        assert!(super::stop_idle_threads());
        assert!(super::stop_idle_threads());
    }
}
