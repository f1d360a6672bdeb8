//! Cache prefetch hints for the loops that gather neighbors' data (the
//! simulator's trigger test and first round, the Lanczos product): a leaf
//! module, so that `graph` and `kernel` both use it without depending on each
//! other.

/// How many agents (rows) ahead the gathering loops ask for their
/// neighbors' data ([`prefetch`]): a random 6-regular graph of 10^6 agents
/// touches about 6 cache lines per agent outside the caches, and a few agents
/// ahead keeps a few dozen of those loads in flight instead of six.
pub(crate) const PREFETCH_AHEAD: usize = 4;

/// Asks the CPU to start loading the cache line of `v[i]` (nothing when `i`
/// is out of range, and a no-op off x86-64). A prefetch is a hint: it reads
/// nothing the program sees and changes no result, only when the data
/// arrives.
#[inline(always)]
pub(crate) fn prefetch<T>(v: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    if let Some(x) = v.get(i) {
        use core::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // SAFETY: `_mm_prefetch` needs SSE, which every x86-64 CPU has; a
        // prefetch never faults and the address is that of a live element.
        unsafe { _mm_prefetch::<_MM_HINT_T0>((x as *const T).cast::<i8>()) }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (v, i);
}
