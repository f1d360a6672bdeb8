//! Size limits, checked before anything large is allocated.
//!
//! Every limit here is an estimate of what a piece of work needs, compared
//! with what the machine can give it; a refusal names the input, the estimate
//! and how to raise the limit. The limits (documented in `docs/scenario.md`):
//!
//! - **input bytes**: a scenario or gains file (or standard input) is read up to
//!   [`max_input_bytes`], default [`DEFAULT_MAX_INPUT_BYTES`]; environment
//!   variable `ETFC_MAX_INPUT_MB` raises it.
//! - **memory**: the graph's adjacency (edges × bytes per edge) and the
//!   synthesis (the LMI's Newton system and the conic fallback's dense cone
//!   blocks, estimated by [`crate::ops::synthesis_estimate`]) must fit in [`memory_budget`]: half the memory the machine reports
//!   available, at most [`DEFAULT_MEMORY_BUDGET`]; `ETFC_MAX_MEMORY_MB` sets it.
//! - **the TOML parse** of a scenario: estimated from its tokens and values
//!   (what the scan of `crate::prescan` leaves to the parser) against the same
//!   [`memory_budget`], before `toml` builds anything.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::Path;

/// Default cap on the bytes read from one input file (32 MiB).
pub const DEFAULT_MAX_INPUT_BYTES: u64 = 32 << 20;
/// Default cap on the memory one estimated allocation may take (4 GiB).
pub const DEFAULT_MEMORY_BUDGET: u64 = 4 << 30;
/// Bytes per undirected edge while a graph is built (the edge list, the
/// two CSR slots with their edge index, the final adjacency).
pub(crate) const BYTES_PER_EDGE: u64 = 104;

fn env_mb(var: &str) -> Option<u64> {
    let v = std::env::var(var).ok()?;
    let mb: f64 = v.trim().parse().ok()?;
    (mb.is_finite() && mb > 0.0).then(|| (mb * 1048576.0).min(u64::MAX as f64) as u64)
}

/// Bytes one input file may have: `ETFC_MAX_INPUT_MB` (MiB) if set, else
/// [`DEFAULT_MAX_INPUT_BYTES`].
pub fn max_input_bytes() -> u64 {
    env_mb("ETFC_MAX_INPUT_MB").unwrap_or(DEFAULT_MAX_INPUT_BYTES)
}

/// Memory one estimated piece of work may take: `ETFC_MAX_MEMORY_MB` (MiB) if
/// set, else half of `MemAvailable` in `/proc/meminfo`, at most
/// [`DEFAULT_MEMORY_BUDGET`] (which is also the value where that file is absent).
pub fn memory_budget() -> u64 {
    if let Some(b) = env_mb("ETFC_MAX_MEMORY_MB") {
        return b;
    }
    let avail = std::fs::read_to_string("/proc/meminfo").ok().and_then(|m| {
        m.lines()
            .find(|l| l.starts_with("MemAvailable:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<u64>().ok())
            .map(|kb| kb.saturating_mul(1024))
    });
    avail.map_or(DEFAULT_MEMORY_BUDGET, |a| {
        (a / 2).min(DEFAULT_MEMORY_BUDGET)
    })
}

/// `bytes` for people: `3.6 GB`, `120 MB`, `12 kB`.
pub fn human_bytes(bytes: f64) -> String {
    let units = ["B", "kB", "MB", "GB", "TB", "PB", "EB"];
    let mut x = bytes;
    let mut u = 0;
    while x >= 1000.0 && u + 1 < units.len() {
        x /= 1000.0;
        u += 1;
    }
    if u == 0 {
        format!("{x:.0} B")
    } else {
        format!("{x:.1} {}", units[u])
    }
}

/// Checks an estimate against [`memory_budget`]; `what` says what needs it and
/// `fix` what to change. An [`Error::Limit`] on refusal.
pub fn check_memory(what: &str, bytes: f64, fix: &str) -> Result<()> {
    let budget = memory_budget();
    if bytes > budget as f64 {
        let whence = if env_mb("ETFC_MAX_MEMORY_MB").is_some() {
            "set by ETFC_MAX_MEMORY_MB".to_string()
        } else {
            format!(
                "half the available memory, at most {}; set ETFC_MAX_MEMORY_MB to change it",
                human_bytes(DEFAULT_MEMORY_BUDGET as f64)
            )
        };
        return Err(Error::Limit(format!(
            "{what} needs about {} of memory, more than the limit of {} ({whence}); {fix}",
            human_bytes(bytes),
            human_bytes(budget as f64),
        )));
    }
    Ok(())
}

/// Reads a UTF-8 input file, `-` for standard input, at most
/// [`max_input_bytes`] bytes (so `/dev/zero` ends at once); `what` names the
/// input in errors.
pub fn read_input(path: &Path, what: &str) -> Result<String> {
    let limit = max_input_bytes();
    let shown = path.display().to_string();
    let io = |e: std::io::Error| Error::Io {
        path: shown.clone(),
        source: e,
    };
    let mut buf = Vec::new();
    if path.as_os_str() == "-" {
        std::io::stdin()
            .lock()
            .take(limit + 1)
            .read_to_end(&mut buf)
            .map_err(io)?;
    } else {
        let f = std::fs::File::open(path).map_err(io)?;
        if f.metadata().map(|m| m.is_dir()).unwrap_or(false) {
            return Err(Error::Io {
                path: shown,
                source: std::io::Error::new(
                    std::io::ErrorKind::IsADirectory,
                    format!("is a directory, expected a {what}"),
                ),
            });
        }
        f.take(limit + 1).read_to_end(&mut buf).map_err(io)?;
    }
    if buf.len() as u64 > limit {
        return Err(Error::Limit(format!(
            "{shown}: the {what} is larger than the input limit of {} (set ETFC_MAX_INPUT_MB \
             to raise it)",
            human_bytes(limit as f64)
        )));
    }
    String::from_utf8(buf).map_err(|e| Error::Io {
        path: shown,
        source: std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!(
                "not UTF-8 text (invalid byte at offset {}); a {what} is text",
                e.utf8_error().valid_up_to()
            ),
        ),
    })
}

/// Estimated peak memory of the synthesis for a model of the given sizes with
/// `s` vertices and `n_lmis` LMIs of size `lmi_dim`, `n_vars` variables: the
/// barrier method's dense Newton system (`n_vars²`) and the conic fallback's
/// dense scaling, KKT and factor blocks per PSD cone (`3·(d(d+1)/2)²` each),
/// 8 bytes per number.
pub(crate) fn synthesis_bytes(n_vars: usize, n_lmis: usize, lmi_dim: usize) -> f64 {
    let m = n_vars as f64;
    let d = lmi_dim as f64;
    let svec = d * (d + 1.0) / 2.0;
    8.0 * (m * m + 3.0 * n_lmis as f64 * svec * svec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn human_sizes() {
        assert_eq!(human_bytes(512.0), "512 B");
        assert_eq!(human_bytes(3.6e9), "3.6 GB");
        assert_eq!(human_bytes(1.2e11), "120.0 GB");
    }

    #[test]
    fn synthesis_estimate_grows_with_the_model() {
        // The paper's agent (nx = 4): 141 variables, 4 LMIs of size 24: about 9 MB.
        assert!(synthesis_bytes(141, 4, 24) < 1e7);
        // A 60-state agent: gigabytes.
        assert!(synthesis_bytes(10_025, 4, 136) > 3e9);
    }
}
