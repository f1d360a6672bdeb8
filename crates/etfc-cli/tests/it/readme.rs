//! README is the binary's output: every ```` ```console ```` block of README.md
//! is run and compared with what the real `etfc` prints, so a stale example
//! fails CI.
//!
//! A console block is a sequence of `$ COMMAND` lines, each followed by its
//! expected standard output. `COMMAND` is `etfc ARGS…` (arguments split on
//! whitespace, no shell quoting), optionally piped into one of the `jq`
//! filters of [`JQ_FILTERS`] (evaluated here, so CI needs no `jq`). Commands run
//! in an empty temporary directory.
//!
//! Before comparing, both sides go through [`mask`], which hides what is
//! legitimately different between runs and machines — timings, and the few
//! figures that come from Clarabel, whose last digits depend on the BLAS
//! kernel — and nothing else. On a mismatch the test prints a unified diff
//! (README → binary) of every stale block and the binary's raw output, ready to
//! paste into README.md.

use crate::common::*;
use regex::Regex;
use serde_json::Value;
use std::sync::LazyLock;

/// The masks: `(pattern, replacement, why)`. Applied in order to both the
/// README text and the binary's output.
const MASKS: &[(&str, &str, &str)] = &[
    (
        r"(?-u:\b)[0-9]+\.[0-9]+ ?(?:ms|µs|s)(?-u:\b)|(?-u:\b)[0-9]+ ?(?:ms|µs)(?-u:\b)",
        "<time>",
        "a duration (\"solved in 57.5 ms\", \"0.25 s\"; whole seconds such as \"T = 10 s\" \
         are kept): varies by machine and load",
    ),
    (
        r"(PASS gains-only certificate .*smallest Jacobi-scaled eigenvalue )[0-9.e+-]+",
        "${1}<clarabel>",
        "Clarabel's interior point of the gains-only certificate: its last digits depend \
         on the OpenBLAS kernel (4.064e-4 default, 4.061e-4 with OPENBLAS_CORETYPE=Prescott)",
    ),
];

/// The `jq` filters README may pipe into, with their equivalent here.
/// A jq filter README uses, reproduced in Rust.
type JqFilter = fn(&Value) -> Value;

const JQ_FILTERS: &[(&str, JqFilter)] =
    &[(".estimators | map_values([.mean_eta, .events])", |v| {
        let est = v["estimators"]
            .as_object()
            .expect("`estimators` is an object");
        Value::Object(
            est.iter()
                .map(|(k, e)| {
                    (
                        k.clone(),
                        Value::Array(vec![e["mean_eta"].clone(), e["events"].clone()]),
                    )
                })
                .collect(),
        )
    })];

/// Masks the volatile parts of `text` (see [`MASKS`]) and drops trailing
/// whitespace of every line and trailing blank lines.
fn mask(text: &str) -> String {
    static RES: LazyLock<Vec<(Regex, &'static str)>> = LazyLock::new(|| {
        MASKS
            .iter()
            .map(|(p, r, _)| (Regex::new(p).expect("valid mask"), *r))
            .collect()
    });
    let mut out = String::new();
    for line in text.lines() {
        let mut l = line.trim_end().to_string();
        for (re, r) in RES.iter() {
            l = re.replace_all(&l, *r).into_owned();
        }
        out.push_str(&l);
        out.push('\n');
    }
    while out.ends_with("\n\n") {
        out.pop();
    }
    out
}

/// One `$ command` of a console block and the output README shows for it.
struct Example {
    /// 1-based line of the `$` line in README.md.
    line: usize,
    command: String,
    expected: String,
}

/// Every `$ command` of every ```` ```console ```` block of `readme`.
fn examples(readme: &str) -> Vec<Example> {
    let mut out: Vec<Example> = Vec::new();
    let mut in_console = false;
    let mut in_other = false;
    for (i, line) in readme.lines().enumerate() {
        let fence = line.trim_start().starts_with("```");
        if in_console {
            if fence {
                in_console = false;
            } else if let Some(cmd) = line.strip_prefix("$ ") {
                out.push(Example {
                    line: i + 1,
                    command: cmd.trim().to_string(),
                    expected: String::new(),
                });
            } else {
                let ex = out.last_mut().unwrap_or_else(|| {
                    panic!(
                        "README.md line {}: a console block must start with a `$ command` line",
                        i + 1
                    )
                });
                ex.expected.push_str(line);
                ex.expected.push('\n');
            }
        } else if in_other {
            in_other = !fence;
        } else if fence {
            if line.trim() == "```console" {
                in_console = true;
            } else {
                in_other = true;
            }
        }
    }
    assert!(
        !in_console && !in_other,
        "README.md: an unclosed code fence"
    );
    out
}

/// Runs one README command; its stdout, or why it could not run.
fn run_example(command: &str) -> Result<String, String> {
    let (cmd, filter) = match command.split_once('|') {
        Some((c, pipe)) => {
            let pipe = pipe.trim();
            let filter = pipe
                .strip_prefix("jq -c '")
                .and_then(|f| f.strip_suffix('\''))
                .ok_or_else(|| format!("only `| jq -c 'FILTER'` is supported, not `| {pipe}`"))?;
            let f = JQ_FILTERS
                .iter()
                .find(|(text, _)| *text == filter)
                .map(|(_, f)| *f)
                .ok_or_else(|| {
                    format!("jq filter `{filter}` has no equivalent in JQ_FILTERS: add one")
                })?;
            (c.trim(), Some(f))
        }
        None => (command, None),
    };
    let mut words = cmd.split_whitespace();
    if words.next() != Some("etfc") {
        return Err("the command must start with `etfc`".into());
    }
    let args: Vec<&str> = words.collect();
    if args
        .iter()
        .any(|a| a.contains(['\'', '"', '\\', '$', '>', '<']))
    {
        return Err("no shell quoting or redirection in README commands".into());
    }
    let tmp = Tmp::new("readme");
    let o = std::process::Command::new(BIN)
        .args(&args)
        .current_dir(&tmp.0)
        .env("RUST_BACKTRACE", "0")
        .stdin(std::process::Stdio::null())
        .output()
        .map_err(|e| format!("cannot run etfc: {e}"))?;
    if !o.status.success() {
        return Err(format!(
            "exit code {:?}; stderr:\n{}",
            o.status.code(),
            stderr(&o)
        ));
    }
    match filter {
        None => Ok(stdout(&o)),
        Some(f) => {
            let v: Value = serde_json::from_slice(&o.stdout)
                .map_err(|e| format!("stdout is not JSON ({e})"))?;
            Ok(serde_json::to_string(&f(&v)).expect("JSON serializes") + "\n")
        }
    }
}

#[test]
fn masks_hide_only_what_they_say() {
    let m = mask(
        "solved in 57.5 ms (62 Newton steps, 42.3 ms, gap 8.1e-10)  \n\
         T = 10 s, 0.25–0.41 s per estimator\n\
         PASS gains-only certificate   x: smallest Jacobi-scaled eigenvalue 4.064e-4 (needs > 1e-10)\n\
         PASS synthesis certificate    y: smallest Jacobi-scaled eigenvalue 4.711e-3\n\n\n",
    );
    assert_eq!(
        m,
        "solved in <time> (62 Newton steps, <time>, gap 8.1e-10)\n\
         T = 10 s, 0.25–<time> per estimator\n\
         PASS gains-only certificate   x: smallest Jacobi-scaled eigenvalue <clarabel> (needs > 1e-10)\n\
         PASS synthesis certificate    y: smallest Jacobi-scaled eigenvalue 4.711e-3\n"
    );
}

#[test]
fn examples_are_found_with_their_output() {
    let ex =
        examples("text\n```sh\n$ not run\n```\n```console\n$ etfc a\nout 1\n\n$ etfc b\n```\n");
    assert_eq!(ex.len(), 2);
    assert_eq!((ex[0].line, ex[0].command.as_str()), (6, "etfc a"));
    assert_eq!(ex[0].expected, "out 1\n\n");
    assert_eq!(
        (ex[1].line, ex[1].command.as_str(), ex[1].expected.as_str()),
        (9, "etfc b", "")
    );
}

#[test]
fn readme_console_examples_are_the_binary_output() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md");
    let readme = std::fs::read_to_string(path).expect("read README.md");
    let examples = examples(&readme);
    // README's examples: `etfc paper`, `etfc verify`, `etfc launch`/`simulate`.
    assert!(
        examples.len() >= 4,
        "only {} console examples in README.md",
        examples.len()
    );
    let mut failures = Vec::new();
    for ex in &examples {
        let net = ex.command.starts_with("etfc launch") || ex.command.starts_with("etfc agent");
        if net && !cfg!(feature = "net") {
            eprintln!(
                "README.md line {}: `{}` skipped (no `net` feature)",
                ex.line, ex.command
            );
            continue;
        }
        match run_example(&ex.command) {
            Err(e) => failures.push(format!("README.md line {}: `{}`: {e}", ex.line, ex.command)),
            Ok(actual) => {
                let (want, got) = (mask(&ex.expected), mask(&actual));
                if want == got {
                    eprintln!("README.md line {}: `{}` matches", ex.line, ex.command);
                } else {
                    let diff = similar::TextDiff::from_lines(&want, &got)
                        .unified_diff()
                        .header(
                            &format!("README.md line {} (masked)", ex.line),
                            &format!("$ {} (masked)", ex.command),
                        )
                        .to_string();
                    failures.push(format!(
                        "README.md line {}: `{}` is stale:\n{diff}\nthe binary printed:\n{actual}",
                        ex.line, ex.command
                    ));
                }
            }
        }
    }
    assert!(
        failures.is_empty(),
        "{} of {} README examples differ from the binary (masks: {}):\n\n{}",
        failures.len(),
        examples.len(),
        MASKS
            .iter()
            .map(|(_, r, why)| format!("{r} = {why}"))
            .collect::<Vec<_>>()
            .join("; "),
        failures.join("\n\n")
    );
}
