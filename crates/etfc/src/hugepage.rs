//! Transparent huge pages for the large per-agent arrays (the simulator's
//! state, the graph's adjacency, the Lanczos vectors).
//!
//! At 10^6 agents the trigger test gathers six neighbors' blocks from a
//! 64 MB array at random: on 4 KiB pages nearly every such load also misses
//! the TLB and walks the page table. Linux in its default `madvise` mode backs
//! a range with 2 MiB pages only when asked, so the arrays built here are
//! advised with `madvise(MADV_HUGEPAGE)` before their first write. The advice
//! changes where the values live, never what they are: results are the same
//! bit for bit. Small arrays (below [`MIN_BYTES`]) and other operating
//! systems get a plain `Vec`.

/// Arrays smaller than this (4 MiB, two huge pages) are not advised: a huge
/// page needs an aligned 2 MiB inside the buffer, and small arrays sit in the
/// TLB's reach anyway.
pub(crate) const MIN_BYTES: usize = 4 << 20;

/// A vector of `n` copies of `value` whose buffer is advised for huge pages
/// before it is written (the same values as `vec![value; n]`).
pub(crate) fn filled<T: Clone>(n: usize, value: T) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    advise(&mut v);
    v.resize(n, value);
    v
}

/// A copy of `src` in a buffer advised for huge pages before it is written.
pub(crate) fn copied<T: Clone>(src: &[T]) -> Vec<T> {
    let mut v = Vec::with_capacity(src.len());
    advise(&mut v);
    v.extend_from_slice(src);
    v
}

/// The items of `it` (at most `cap` expected; more are still collected) in a
/// buffer of capacity `cap` advised for huge pages before it is written.
pub(crate) fn collect<T>(cap: usize, it: impl IntoIterator<Item = T>) -> Vec<T> {
    let mut v = Vec::with_capacity(cap);
    advise(&mut v);
    v.extend(it);
    v
}

/// Advises the whole capacity of `v` for transparent huge pages (Linux; a
/// no-op elsewhere and below [`MIN_BYTES`]). A hint: the values do not
/// change, and a kernel that refuses (THP disabled, an old kernel) leaves the
/// buffer as it was.
pub(crate) fn advise<T>(v: &mut Vec<T>) {
    let bytes = v.capacity().saturating_mul(std::mem::size_of::<T>());
    if bytes < MIN_BYTES {
        return;
    }
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        let start = v.as_mut_ptr() as usize;
        let first = start.next_multiple_of(PAGE);
        let end = (start + bytes) / PAGE * PAGE;
        if end > first {
            // SAFETY: `[first, end)` lies within the allocation of `v`, which
            // this function borrows mutably; MADV_HUGEPAGE only sets a flag on
            // the mapping (it reads and writes no memory and cannot fail in a
            // way that changes the contents); its result is a hint's, ignored.
            unsafe {
                libc::madvise(first as *mut libc::c_void, end - first, libc::MADV_HUGEPAGE);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_helpers_give_the_values_of_plain_vectors() {
        let n = MIN_BYTES / 8 + 3;
        assert_eq!(filled(n, 1.5f64), vec![1.5f64; n]);
        assert_eq!(filled(5, (1.0f64, 0.0f64)), vec![(1.0, 0.0); 5]);
        let src: Vec<u64> = (0..n as u64).collect();
        assert_eq!(copied(&src), src);
        assert_eq!(
            collect(n, src.iter().map(|x| x + 1)),
            (1..=n as u64).collect::<Vec<_>>()
        );
        // More items than the capacity guessed.
        assert_eq!(collect(2, 0..10u32), (0..10).collect::<Vec<_>>());
        let mut empty: Vec<f64> = Vec::new();
        advise(&mut empty);
        assert!(empty.is_empty());
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_large_array_is_advised_for_huge_pages() {
        // The mapping holding the buffer carries the `hg` flag in smaps once
        // advised (whether the kernel then backs it with huge pages depends on
        // its THP mode, so only the advice is checked).
        if !std::path::Path::new("/sys/kernel/mm/transparent_hugepage/enabled").exists() {
            return; // a kernel without THP: the advice is refused, harmlessly
        }
        let v = filled(2 * MIN_BYTES / 8, 0.25f64);
        let addr = v.as_ptr() as usize + MIN_BYTES;
        let Ok(smaps) = std::fs::read_to_string("/proc/self/smaps") else {
            return;
        };
        let mut inside = false;
        let mut flags = None;
        for line in smaps.lines() {
            if let Some((range, _)) = line.split_once(' ') {
                if let Some((a, b)) = range.split_once('-') {
                    if let (Ok(a), Ok(b)) =
                        (usize::from_str_radix(a, 16), usize::from_str_radix(b, 16))
                    {
                        inside = (a..b).contains(&addr);
                        continue;
                    }
                }
            }
            if inside {
                if let Some(f) = line.strip_prefix("VmFlags:") {
                    flags = Some(f.to_string());
                }
            }
        }
        let flags = flags.expect("the buffer's mapping is listed in /proc/self/smaps");
        assert!(
            flags.split_whitespace().any(|f| f == "hg"),
            "VmFlags:{flags}"
        );
        assert!(v.iter().all(|&x| x == 0.25));
    }
}
