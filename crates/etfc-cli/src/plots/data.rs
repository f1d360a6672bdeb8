//! Data helpers: ranges, decimation, segments, a record's series.

use super::*;

/// Running minimum and maximum of the finite values seen.
#[derive(Debug, Clone, Copy)]
pub(super) struct Bounds {
    pub(super) lo: f64,
    pub(super) hi: f64,
}

impl Bounds {
    pub(super) fn new() -> Self {
        Bounds {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    pub(super) fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    pub(super) fn is_empty(&self) -> bool {
        // NaN-safe: an empty bound has lo = +inf > hi = -inf.
        self.lo > self.hi
    }

    /// A drawable range: 5 % padding, or a fixed padding for constant data,
    /// `0..1` when nothing was seen.
    pub(super) fn padded(&self) -> Range<f64> {
        if self.is_empty() {
            return 0.0..1.0;
        }
        let span = self.hi - self.lo;
        let scale = self.lo.abs().max(self.hi.abs());
        if span <= 1e-9 * scale || span == 0.0 {
            let pad = if scale > 0.0 { 0.1 * scale } else { 1.0 };
            return (self.lo - pad)..(self.hi + pad);
        }
        let pad = 0.05 * span;
        (self.lo - pad)..(self.hi + pad)
    }

    /// Like [`Bounds::padded`] but starting at 0 when all data are non-negative.
    pub(super) fn padded_from_zero(&self) -> Range<f64> {
        let mut b = *self;
        if b.is_empty() {
            return 0.0..1.0;
        }
        if b.lo >= 0.0 {
            b.lo = 0.0;
            let r = b.padded();
            return 0.0..r.end;
        }
        b.padded()
    }
}

/// The `n` samples `get(0..n)`, reduced to at most about `max` points by keeping,
/// per bucket, the samples with the smallest and the largest finite `y` (in time
/// order). A bucket without finite samples becomes one `NaN` point (a break).
pub(super) fn decimate(n: usize, max: usize, get: impl Fn(usize) -> (f64, f64)) -> Vec<(f64, f64)> {
    if n <= max {
        return (0..n).map(get).collect();
    }
    let buckets = (max / 2).max(1);
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = ((b + 1) * n / buckets).clamp(lo + 1, n);
        let mut ext: Option<((usize, f64), (usize, f64))> = None;
        for i in lo..hi {
            let y = get(i).1;
            if !y.is_finite() {
                continue;
            }
            ext = Some(match ext {
                None => ((i, y), (i, y)),
                Some((mn, mx)) => (
                    if y < mn.1 { (i, y) } else { mn },
                    if y > mx.1 { (i, y) } else { mx },
                ),
            });
        }
        match ext {
            Some(((a, _), (c, _))) => {
                let (first, second) = if a <= c { (a, c) } else { (c, a) };
                out.push(get(first));
                if second != first {
                    out.push(get(second));
                }
            }
            None => out.push((get(lo).0, f64::NAN)),
        }
    }
    out
}

/// Splits a polyline at non-finite points.
pub(super) fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Number of agents of a record (0 without positions).
pub(super) fn agents_of(rec: &Recorder) -> usize {
    if rec.ny == 0 {
        return 0;
    }
    rec.positions.first().map_or(0, |p| p.len() / rec.ny)
}

/// Number of usable samples of a record.
pub(super) fn steps_of(rec: &Recorder) -> usize {
    rec.t.len()
}

/// Component `c` of agent `a` over time, decimated.
pub(super) fn position_series(rec: &Recorder, a: usize, c: usize) -> Vec<(f64, f64)> {
    let n = rec.t.len().min(rec.positions.len());
    let idx = a * rec.ny + c;
    decimate(n, MAX_POINTS, |k| {
        (
            rec.t[k],
            rec.positions[k].get(idx).copied().unwrap_or(f64::NAN),
        )
    })
}

/// Agent `a`'s path in the plane (components 0 and 1), decimated by stride.
pub(super) fn plane_path(rec: &Recorder, a: usize) -> Vec<(f64, f64)> {
    let n = rec.positions.len();
    let stride = n.div_ceil(MAX_POINTS).max(1);
    let (ix, iy) = (a * rec.ny, a * rec.ny + 1);
    let get = |k: usize| {
        let p = &rec.positions[k];
        (
            p.get(ix).copied().unwrap_or(f64::NAN),
            p.get(iy).copied().unwrap_or(f64::NAN),
        )
    };
    let mut out: Vec<(f64, f64)> = (0..n).step_by(stride).map(get).collect();
    if n > 0 && !(n - 1).is_multiple_of(stride) {
        out.push(get(n - 1));
    }
    out
}

/// First and last finite point of a path.
pub(super) fn endpoints(path: &[(f64, f64)]) -> Option<((f64, f64), (f64, f64))> {
    let finite = |p: &&(f64, f64)| p.0.is_finite() && p.1.is_finite();
    let first = path.iter().find(finite)?;
    let last = path.iter().rev().find(finite)?;
    Some((*first, *last))
}
