//! Shared helpers of the CLI's integration tests: the binary, temporary
//! directories and assertions on its exit code and output.
#![allow(dead_code)]

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A small LPV scenario on a ring of 4 agents (not complete: no cle), as a
/// literal for `concat!`; the fixture the library's tests share
/// (`crates/etfc/tests/fixtures/ring_lpv.toml`).
#[macro_export]
macro_rules! ring_lpv {
    () => {
        include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../etfc/tests/fixtures/ring_lpv.toml"
        ))
    };
}

/// The `etfc` binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_etfc");

/// A temporary directory under `std::env::temp_dir()`, removed on drop.
pub struct Tmp(pub PathBuf);

impl Tmp {
    pub fn new(tag: &str) -> Tmp {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let k = COUNTER.fetch_add(1, Ordering::SeqCst);
        let p =
            std::env::temp_dir().join(format!("etfc-cli-test-{}-{k}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        Tmp(p)
    }
    pub fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path(name);
        std::fs::write(&p, text).expect("write temp file");
        p
    }
}

impl Drop for Tmp {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

pub fn run<I, S>(args: I) -> Output
where
    I: IntoIterator<Item = S>,
    S: AsRef<std::ffi::OsStr>,
{
    Command::new(BIN)
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .stdin(Stdio::null())
        .output()
        .expect("run etfc")
}

/// A path as a command-line argument (temp paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts the exit code and that nothing panicked.
#[track_caller]
pub fn assert_code(o: &Output, code: i32) {
    let err = stderr(o);
    assert!(!err.contains("panicked"), "etfc panicked:\n{err}");
    assert_eq!(
        o.status.code(),
        Some(code),
        "exit code; stdout:\n{}\nstderr:\n{err}",
        stdout(o)
    );
}

/// Exit 0; returns stdout parsed as JSON.
#[track_caller]
pub fn ok_json(o: &Output) -> Value {
    assert_code(o, 0);
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}):\n{}", stdout(o)))
}

/// Exit 2 (bad input), and stderr contains every one of `parts`.
#[track_caller]
pub fn assert_bad_input(o: &Output, parts: &[&str]) {
    assert_code(o, 2);
    let err = stderr(o);
    for p in parts {
        assert!(err.contains(p), "stderr lacks {p:?}:\n{err}");
    }
}

/// `v` without the keys that end in "seconds" (wall times), recursively.
pub fn strip_times(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !k.ends_with("seconds"))
                .map(|(k, x)| (k.clone(), strip_times(x)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(strip_times).collect()),
        x => x.clone(),
    }
}

/// A free loopback port for an agent, a router or a live view to listen on later, from below the
/// kernel's ephemeral range: a port taken from that range (bind to port 0,
/// then dropped) can be handed to any outgoing connection before the agent
/// binds it (another test's 64 agents connecting to their router, or a
/// session connecting to it early, which on loopback can even connect to
/// itself), so the agent's listen failed now and then. Below the range the
/// kernel never hands out a port by itself; each call of this process takes
/// a new one (a counter), starting at an offset of the process id so that
/// concurrent test runs rarely meet, and a port in use is skipped.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let low = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range")
        .ok()
        .and_then(|t| t.split_whitespace().next()?.parse::<u32>().ok())
        .unwrap_or(32768)
        .clamp(12000, 65535);
    let (first, span) = (10000u32, low - 10000);
    let offset = std::process::id() * 97;
    loop {
        let i = NEXT.fetch_add(1, Ordering::Relaxed);
        assert!(i < span, "no free loopback port below {low}");
        let port = (first + (offset + i) % span) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
}
