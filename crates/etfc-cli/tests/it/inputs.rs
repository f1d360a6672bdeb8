//! Compact array inputs (`reference_file`, `initial_state_file`,
//! `[graph].edges_file`, CSV or NumPy `.npy`): the same scenario as inline
//! TOML, errors that name the key, and a 20 MB input parsed in memory
//! proportional to the data (the peak RSS of the child process, from
//! `wait4`, not a timing).

use crate::common::*;
use std::path::Path;

/// The LPV agent of these scenarios (nx = 2, ny = 1).
const AGENT: &str = r#"[agent]
model = "lpv"
ts = 0.1
theta_min = [-1.0]
theta_max = [1.0]
A = [[[1.0, 0.1], [0.0, 0.9]], [[1.0, 0.1], [0.0, 0.7]]]
Bu = [[0.0], [0.1]]
Bw = [[0.1], [0.0]]
Cy = [[1.0, 0.0]]
scheduling = [[0.0, 0.0]]
"#;

/// A `.npy` file (format 1.0, little-endian float64, C order) as `numpy.save`
/// writes it.
fn write_npy(path: &Path, rows: usize, cols: usize, value: impl Fn(usize) -> f64) {
    use std::io::Write;
    let mut h = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    while (10 + h.len() + 1) % 64 != 0 {
        h.push(' ');
    }
    h.push('\n');
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    f.write_all(b"\x93NUMPY\x01\x00").unwrap();
    f.write_all(&(h.len() as u16).to_le_bytes()).unwrap();
    f.write_all(h.as_bytes()).unwrap();
    for k in 0..rows * cols {
        f.write_all(&value(k).to_le_bytes()).unwrap();
    }
    f.flush().unwrap();
}

#[test]
fn array_files_give_the_inline_scenario() {
    let t = Tmp::new("arrays");
    let graph = "[graph]\nkind = \"path\"\nagents = 4\n";
    let inline = t.write(
        "inline.toml",
        &format!(
            "name = \"a\"\n{AGENT}{graph}[simulation]\nt_final = 5.0\n\
             reference = [[0.0], [1.0], [2.0], [3.0]]\n\
             initial_state = [[0.5, 0.0], [0.0, 0.1], [0.0, 0.0], [-0.5, 0.0]]\n"
        ),
    );
    let x0 = [0.5, 0.0, 0.0, 0.1, 0.0, 0.0, -0.5, 0.0];
    write_npy(&t.path("x0.npy"), 4, 2, |k| x0[k]);
    t.write(
        "refs.csv",
        "# reference, one row per agent\nr\n0\n1\n2\n3\n",
    );
    let files = t.write(
        "files.toml",
        &format!(
            "name = \"a\"\n{AGENT}{graph}[simulation]\nt_final = 5.0\n\
             reference_file = \"refs.csv\"\ninitial_state_file = \"x0.npy\"\n"
        ),
    );
    let a = ok_json(&run([
        "simulate",
        s(&inline),
        "--estimator",
        "zoh",
        "--json",
    ]));
    let b = ok_json(&run([
        "simulate",
        s(&files),
        "--estimator",
        "zoh",
        "--json",
    ]));
    assert_eq!(strip_times(&a), strip_times(&b));

    // An edge list with weights: the file and the inline keys.
    let sim = "[simulation]\nt_final = 5.0\nreference = [[0.0], [1.0], [2.0], [3.0]]\n\
               initial_state = [[0.5, 0.0], [0.0, 0.1], [0.0, 0.0], [-0.5, 0.0]]\n";
    let graph = |keys: &str| {
        format!("name = \"a\"\n{AGENT}[graph]\nkind = \"edges\"\nagents = 4\n{keys}\n{sim}")
    };
    let inline = t.write(
        "edges-inline.toml",
        &graph("edges = [[1, 2], [2, 3], [3, 4], [4, 1]]\nweights = [1.0, 0.5, 2.0, 1.0]"),
    );
    t.write("edges.csv", "i,j,w\n1,2,1\n2,3,0.5\n3,4,2\n4,1,1\n");
    let file = t.write("edges-file.toml", &graph("edges_file = \"edges.csv\""));
    let c = ok_json(&run([
        "simulate",
        s(&inline),
        "--estimator",
        "zoh",
        "--json",
    ]));
    let d = ok_json(&run(["simulate", s(&file), "--estimator", "zoh", "--json"]));
    assert!(c["estimators"]["zoh"]["events"].as_u64().is_some(), "{c}");
    assert_eq!(strip_times(&c), strip_times(&d));
}

#[test]
fn bad_array_files_name_the_key() {
    let t = Tmp::new("arrays-bad");
    let sc = |name: &str, sim: &str| {
        t.write(
            name,
            &format!("{AGENT}[graph]\nkind = \"ring\"\nagents = 3\n[simulation]\n{sim}\n"),
        )
    };
    t.write("short.csv", "0\n1\n");
    let p = sc("short.toml", "reference_file = \"short.csv\"");
    assert_bad_input(
        &run(["check", s(&p)]),
        &["[simulation].reference", "2 rows", "N = 3"],
    );
    t.write("nan.csv", "0\nx\n1\n");
    let p = sc("nan.toml", "reference_file = \"nan.csv\"");
    assert_bad_input(
        &run(["check", s(&p)]),
        &["[simulation].reference_file", "line 2", "not a number"],
    );
    let p = sc("missing.toml", "initial_state_file = \"nope.npy\"");
    assert_bad_input(&run(["check", s(&p)]), &["initial_state_file", "nope.npy"]);
    std::fs::write(t.path("junk.npy"), b"not numpy at all").unwrap();
    let p = sc("junk.toml", "initial_state_file = \"junk.npy\"");
    assert_bad_input(
        &run(["check", s(&p)]),
        &["initial_state_file", "numpy.save"],
    );
    t.write("one.csv", "0\n1\n2\n");
    let p = sc(
        "both.toml",
        "reference = [[0.0], [1.0], [2.0]]\nreference_file = \"one.csv\"",
    );
    assert_bad_input(&run(["check", s(&p)]), &["reference_file", "not both"]);
}

/// Runs etfc and returns its output with its peak resident memory in bytes
/// (`ru_maxrss` of this child alone, from `wait4`).
// The child is reaped by wait4 (for its rusage), not by `Child::wait`.
#[allow(clippy::zombie_processes)]
fn run_with_peak_rss(args: &[&str]) -> (std::process::Output, u64) {
    use std::io::Read;
    let mut child = std::process::Command::new(BIN)
        .args(args)
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run etfc");
    let (mut so, mut se) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
    let out = std::thread::spawn(move || {
        let mut v = Vec::new();
        so.read_to_end(&mut v).unwrap();
        v
    });
    let err = std::thread::spawn(move || {
        let mut v = Vec::new();
        se.read_to_end(&mut v).unwrap();
        v
    });
    let mut status = 0;
    // SAFETY: an all-zero rusage is valid; wait4 fills it for this child,
    // which `child` never waits for itself.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let pid = unsafe { libc::wait4(child.id() as i32, &mut status, 0, &mut usage) };
    assert_eq!(pid, child.id() as i32, "wait4");
    use std::os::unix::process::ExitStatusExt;
    let output = std::process::Output {
        status: std::process::ExitStatus::from_raw(status),
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    };
    // Linux reports ru_maxrss in kilobytes.
    (output, usage.ru_maxrss as u64 * 1024)
}

#[test]
fn a_20_mb_array_file_is_parsed_in_memory_proportional_to_it() {
    let t = Tmp::new("arrays-rss");
    // 20 MiB of initial states: 1,310,720 agents × nx = 2 float64.
    let n = 20 * 1024 * 1024 / 16;
    let scenario = |name: &str, agents: usize| {
        write_npy(&t.path(&format!("{name}.npy")), agents, 2, |k| {
            (k % 1000) as f64 * 1e-3
        });
        t.write(
            &format!("{name}.toml"),
            &format!(
                "{AGENT}[graph]\nkind = \"complete\"\nagents = {agents}\n[simulation]\n\
                 t_final = 1.0\ninitial_state_file = \"{name}.npy\"\n"
            ),
        )
    };
    let small = scenario("small", 10);
    let big = scenario("big", n);
    let data = std::fs::metadata(t.path("big.npy")).unwrap().len();
    assert!(data >= 20 << 20, "{data}");
    let (o, base) = run_with_peak_rss(&["check", s(&small)]);
    assert_code(&o, 0);
    let (o, peak) = run_with_peak_rss(&["check", s(&big)]);
    assert_code(&o, 0);
    assert!(stdout(&o).contains(&format!("N = {n}")), "{}", stdout(&o));
    // What the data costs beyond the program itself: the file's bytes once
    // (read into one flat array) and the rows the scenario keeps (a vector
    // per agent: 24 B header + 16 B of values, the allocator rounding it to
    // 32) plus the default references (one row of ny = 1 per agent): about
    // 8× the file. Inline TOML took 45–50× (issue 13); 12× bounds what
    // the representation needs with room for allocator differences.
    let ratio = peak.saturating_sub(base) as f64 / data as f64;
    eprintln!(
        "peak RSS {} MB for a {} MB file (base {} MB): {ratio:.2}× the data",
        peak >> 20,
        data >> 20,
        base >> 20
    );
    assert!(ratio < 12.0, "parsing took {ratio:.1}× the file's size");
}
