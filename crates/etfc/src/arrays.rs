//! Compact array files that a scenario references instead of inline TOML
//! arrays (`[simulation].reference_file`, `initial_state_file`,
//! `[graph].edges_file`): CSV text or NumPy `.npy`, read in memory
//! proportional to the data.
//!
//! An inline TOML array of a million rows takes about 50 times its size
//! while it is parsed (every number a TOML value); these readers stream the
//! file into one flat `Vec<f64>`, so the peak is the data itself plus the
//! rows the scenario keeps.
//!
//! - **CSV** (`.csv`, `.txt`): one row per line, values separated by commas
//!   (or whitespace); blank lines and lines starting with `#` are skipped, and
//!   so is a first line that is not numbers (a header).
//! - **NumPy** (`.npy`, format versions 1–3): a 1-D or 2-D array of
//!   little-endian `float64`, `float32`, `int64` or `int32`, C or Fortran
//!   order (`numpy.save`).
//!
//! Both are capped by [`crate::limits::max_input_bytes`] like every input file.

use crate::error::{Error, Result};
use std::io::{BufRead, Read};
use std::path::Path;

/// A 2-D array of numbers, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// The values, row after row (`rows · cols` of them).
    pub data: Vec<f64>,
}

impl Array {
    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// The rows as vectors (the scenario's representation); the flat data is
    /// freed as soon as they are built.
    pub fn into_rows(self) -> Vec<Vec<f64>> {
        if self.cols == 0 {
            return vec![Vec::new(); self.rows];
        }
        self.data.chunks(self.cols).map(<[f64]>::to_vec).collect()
    }
}

/// Reads the array file `path`; `key` (e.g. `[simulation].reference_file`)
/// names it in errors. The format comes from the extension: `.npy` is NumPy,
/// anything else CSV.
pub fn read_array(path: &Path, key: &str) -> Result<Array> {
    let shown = path.display().to_string();
    let bad = |msg: String| Error::Scenario(format!("{key} = \"{shown}\": {msg}"));
    let io = |e: std::io::Error| Error::Io {
        path: shown.clone(),
        source: e,
    };
    let f = std::fs::File::open(path).map_err(io)?;
    let meta = f.metadata().map_err(io)?;
    if meta.is_dir() {
        return Err(bad("is a directory, expected a .csv or .npy file".into()));
    }
    let limit = crate::limits::max_input_bytes();
    if meta.len() > limit {
        return Err(Error::Limit(format!(
            "{key} = \"{shown}\": {} is larger than the input limit of {} (set \
             ETFC_MAX_INPUT_MB to raise it)",
            crate::limits::human_bytes(meta.len() as f64),
            crate::limits::human_bytes(limit as f64)
        )));
    }
    let mut reader = std::io::BufReader::new(f.take(limit + 1));
    let npy = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("npy"));
    let parsed = if npy {
        read_npy(&mut reader, meta.len())
    } else {
        read_csv(&mut reader)
    };
    // A device or pipe has no length up front: the cap is found by reading.
    if reader.into_inner().limit() == 0 {
        return Err(Error::Limit(format!(
            "{key} = \"{shown}\": more than the input limit of {} could be read (a device \
             or a pipe that does not end?); set ETFC_MAX_INPUT_MB to raise the limit",
            crate::limits::human_bytes(limit as f64)
        )));
    }
    let a = parsed.map_err(bad)?;
    if a.rows == 0 {
        return Err(bad(
            "holds no rows of numbers (empty, or only comments and a header line)".into(),
        ));
    }
    Ok(a)
}

/// The longest CSV line [`read_csv`] reads (1 MiB): a line of numbers for one
/// agent or edge is a few hundred bytes, so anything longer is not such a file.
pub const CSV_LINE_MAX: usize = 1 << 20;

/// Parses CSV text (see the module documentation).
///
/// Size: about 80 lines: one pass over the lines (header, separators, numbers,
/// row widths), every check with its own message.
pub fn read_csv(mut r: impl BufRead) -> std::result::Result<Array, String> {
    let mut data = Vec::new();
    let mut cols = None;
    let mut rows = 0usize;
    let mut line = String::new();
    let mut lineno = 0usize;
    let mut seen_first = false;
    loop {
        line.clear();
        let n = r
            .by_ref()
            .take(CSV_LINE_MAX as u64 + 1)
            .read_line(&mut line)
            .map_err(|e| format!("line {}: {e}", lineno + 1))?;
        if n == 0 {
            break;
        }
        lineno += 1;
        if n > CSV_LINE_MAX {
            return Err(format!(
                "line {lineno} is longer than {}: not a CSV file of numbers",
                crate::limits::human_bytes(CSV_LINE_MAX as f64)
            ));
        }
        let t = line.trim();
        if let Some(c) = t.chars().find(|&c| c.is_control() && c != '\t') {
            return Err(format!(
                "line {lineno} holds the control character {}: not a text file of numbers",
                c.escape_unicode()
            ));
        }
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let first = !seen_first;
        seen_first = true;
        let start = data.len();
        let mut ok = true;
        for field in t
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
        {
            match field.parse::<f64>() {
                Ok(v) => data.push(v),
                Err(_) => {
                    ok = false;
                    if !first {
                        return Err(format!(
                            "line {lineno}: `{}` is not a number",
                            crate::text::escape(field)
                        ));
                    }
                    break;
                }
            }
        }
        if !ok {
            // A header line.
            data.truncate(start);
            continue;
        }
        let width = data.len() - start;
        match cols {
            None => cols = Some(width),
            Some(c) if c != width => {
                return Err(format!(
                    "line {lineno} has {width} values, the rows before it {c}"
                ))
            }
            _ => {}
        }
        rows += 1;
    }
    data.shrink_to_fit();
    Ok(Array {
        rows,
        cols: cols.unwrap_or(0),
        data,
    })
}

/// The element types [`read_npy`] reads.
#[derive(Debug, Clone, Copy)]
enum Dtype {
    F8,
    F4,
    I8,
    I4,
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::F8 | Dtype::I8 => 8,
            Dtype::F4 | Dtype::I4 => 4,
        }
    }

    fn value(self, b: &[u8]) -> f64 {
        match self {
            Dtype::F8 => f64::from_le_bytes(b.try_into().expect("8 bytes")),
            Dtype::F4 => f64::from(f32::from_le_bytes(b.try_into().expect("4 bytes"))),
            Dtype::I8 => i64::from_le_bytes(b.try_into().expect("8 bytes")) as f64,
            Dtype::I4 => f64::from(i32::from_le_bytes(b.try_into().expect("4 bytes"))),
        }
    }
}

/// The value of `'key': VALUE` in a `.npy` header dictionary.
fn header_value<'a>(h: &'a str, key: &str) -> Option<&'a str> {
    let i = h.find(&format!("'{key}'"))?;
    let rest = h[i + key.len() + 2..].trim_start().strip_prefix(':')?;
    Some(rest.trim_start())
}

/// Parses a NumPy `.npy` file of `len` bytes (see the module documentation).
///
/// Size: about 100 lines: the header (magic, version, dictionary keys, shape)
/// and the data, every check with its own message, in file order.
pub fn read_npy(mut r: impl Read, len: u64) -> std::result::Result<Array, String> {
    let mut magic = [0u8; 8];
    r.read_exact(&mut magic)
        .map_err(|_| "too short for a .npy file".to_string())?;
    if &magic[..6] != b"\x93NUMPY" {
        return Err("not a .npy file (no \\x93NUMPY magic): save it with numpy.save".into());
    }
    let (major, header_len) = match magic[6] {
        1 => {
            let mut b = [0u8; 2];
            r.read_exact(&mut b).map_err(|e| e.to_string())?;
            (1, u64::from(u16::from_le_bytes(b)))
        }
        2 | 3 => {
            let mut b = [0u8; 4];
            r.read_exact(&mut b).map_err(|e| e.to_string())?;
            (magic[6], u64::from(u32::from_le_bytes(b)))
        }
        v => {
            return Err(format!(
                ".npy format version {v} is not supported (1, 2 or 3)"
            ))
        }
    };
    let prefix = if major == 1 { 10 } else { 12 };
    if header_len > 1 << 20 || prefix + header_len > len {
        return Err(format!(
            "header of {header_len} bytes does not fit the file"
        ));
    }
    let mut h = vec![0u8; header_len as usize];
    r.read_exact(&mut h).map_err(|e| e.to_string())?;
    let h = String::from_utf8_lossy(&h);
    let descr = header_value(&h, "descr")
        .and_then(|v| v.strip_prefix('\''))
        .and_then(|v| v.split('\'').next())
        .ok_or("header has no 'descr'")?;
    let dtype = match descr {
        "<f8" | "=f8" => Dtype::F8,
        "<f4" | "=f4" => Dtype::F4,
        "<i8" | "=i8" => Dtype::I8,
        "<i4" | "=i4" => Dtype::I4,
        other => {
            return Err(format!(
                "element type '{}' is not supported (little-endian float64, float32, int64 \
                 or int32)",
                crate::text::escape(other)
            ))
        }
    };
    let fortran = header_value(&h, "fortran_order")
        .ok_or("header has no 'fortran_order'")?
        .starts_with("True");
    let shape = header_value(&h, "shape")
        .and_then(|v| v.strip_prefix('('))
        .and_then(|v| v.split(')').next())
        .ok_or("header has no 'shape'")?;
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("shape ({shape}) is not a list of sizes"))?;
    let (rows, cols) = match dims[..] {
        [n] => (n, 1),
        [n, m] => (n, m),
        _ => {
            return Err(format!(
                "shape ({shape}): expected a 1-D or 2-D array (one row per agent or edge)"
            ))
        }
    };
    let count = rows
        .checked_mul(cols)
        .ok_or_else(|| format!("shape ({shape}) is too large"))?;
    let bytes = (count as u64).saturating_mul(dtype.size() as u64);
    if prefix + header_len + bytes != len {
        return Err(format!(
            "shape ({shape}) of {descr} needs {bytes} bytes of data, the file has {}",
            len.saturating_sub(prefix + header_len)
        ));
    }
    let mut data = Vec::with_capacity(count);
    let mut buf = vec![0u8; 64 * 1024 - 64 * 1024 % dtype.size()];
    let mut left = bytes as usize;
    while left > 0 {
        let n = left.min(buf.len());
        r.read_exact(&mut buf[..n]).map_err(|e| e.to_string())?;
        data.extend(buf[..n].chunks_exact(dtype.size()).map(|b| dtype.value(b)));
        left -= n;
    }
    if fortran && rows > 1 && cols > 1 {
        let mut c = vec![0.0; count];
        for j in 0..cols {
            for i in 0..rows {
                c[i * cols + j] = data[j * rows + i];
            }
        }
        data = c;
    }
    Ok(Array { rows, cols, data })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `.npy` file as `numpy.save` writes it (format 1.0).
    pub(crate) fn npy(descr: &str, fortran: bool, shape: &str, payload: &[u8]) -> Vec<u8> {
        let mut h = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
            if fortran { "True" } else { "False" }
        );
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        let mut v = b"\x93NUMPY\x01\x00".to_vec();
        v.extend((h.len() as u16).to_le_bytes());
        v.extend(h.as_bytes());
        v.extend(payload);
        v
    }

    fn f8(xs: &[f64]) -> Vec<u8> {
        xs.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    #[test]
    fn npy_c_and_fortran_order_give_the_same_rows() {
        let c = npy("<f8", false, "(2, 3)", &f8(&[1., 2., 3., 4., 5., 6.]));
        let f = npy("<f8", true, "(2, 3)", &f8(&[1., 4., 2., 5., 3., 6.]));
        let a = read_npy(&c[..], c.len() as u64).unwrap();
        let b = read_npy(&f[..], f.len() as u64).unwrap();
        assert_eq!((a.rows, a.cols), (2, 3));
        assert_eq!(a.row(1), &[4., 5., 6.]);
        assert_eq!(a, b);
    }

    #[test]
    fn npy_integers_and_1d() {
        let p: Vec<u8> = [1i64, 2, 3].iter().flat_map(|x| x.to_le_bytes()).collect();
        let v = npy("<i8", false, "(3,)", &p);
        let a = read_npy(&v[..], v.len() as u64).unwrap();
        assert_eq!((a.rows, a.cols), (3, 1));
        assert_eq!(a.data, vec![1., 2., 3.]);
    }

    #[test]
    fn npy_refuses_what_it_cannot_read() {
        let v = npy(">f8", false, "(1,)", &f8(&[1.0]));
        assert!(read_npy(&v[..], v.len() as u64)
            .unwrap_err()
            .contains("not supported"));
        let v = npy("<f8", false, "(2, 2)", &f8(&[1.0, 2.0, 3.0]));
        assert!(read_npy(&v[..], v.len() as u64)
            .unwrap_err()
            .contains("needs 32 bytes"));
        let v = npy("<f8", false, "(1, 1, 1)", &f8(&[1.0]));
        assert!(read_npy(&v[..], v.len() as u64)
            .unwrap_err()
            .contains("1-D or 2-D"));
        assert!(read_npy(&b"hello world"[..], 11)
            .unwrap_err()
            .contains("magic"));
    }

    #[test]
    fn csv_rows_header_comments() {
        let a = read_csv(&b"# refs\nx,y\n1, 2\n\n3 4\n"[..]).unwrap();
        assert_eq!((a.rows, a.cols), (2, 2));
        assert_eq!(a.into_rows(), vec![vec![1., 2.], vec![3., 4.]]);
        let e = read_csv(&b"1,2\n3\n"[..]).unwrap_err();
        assert!(e.contains("line 2 has 1 values"), "{e}");
        let e = read_csv(&b"1,2\n3,x\n"[..]).unwrap_err();
        assert!(e.contains("line 2: `x` is not a number"), "{e}");
    }

    #[test]
    fn csv_refuses_binary_and_endless_lines() {
        let e = read_csv(&b"1,2\n\0\0\0\n"[..]).unwrap_err();
        assert!(
            e.contains("line 2 holds the control character \\u{0}"),
            "{e}"
        );
        let long = vec![b'1'; CSV_LINE_MAX + 10];
        let e = read_csv(&long[..]).unwrap_err();
        assert!(e.contains("line 1 is longer than 1"), "{e}");
        // Exactly at the cap is still read.
        let mut ok = vec![b' '; CSV_LINE_MAX - 2];
        ok.extend(b"7\n");
        assert_eq!(read_csv(&ok[..]).unwrap().data, vec![7.0]);
    }

    #[test]
    fn array_files_that_are_empty_or_endless_are_refused() {
        let dir = std::env::temp_dir().join(format!("etfc-arrays-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("empty.csv");
        std::fs::write(&p, "# nothing\nx,y\n").unwrap();
        let e = read_array(&p, "[simulation].reference_file")
            .unwrap_err()
            .to_string();
        assert!(e.contains("reference_file") && e.contains("no rows"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        if std::path::Path::new("/dev/zero").exists() {
            let e = read_array(std::path::Path::new("/dev/zero"), "k")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("longer than") || e.contains("input limit"),
                "{e}"
            );
        }
    }
}
