//! The per-step `foxglove.SceneUpdate` of the drawn agents: arrows along the
//! headings, fading discs on recent senders, the references and the target
//! formation.

use super::proto::{
    ArrowPrimitive, Color, Duration, Pose, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp,
    Vector3,
};
use super::{RunRecorder, FLASH_SECONDS};
use etfc::metrics::StepView;

/// The agent palette (matches the figures), RGBA in [0, 1].
fn agent_color(i: usize, a: f64) -> Color {
    let (r, g, b) = crate::plots::agent_rgb(i);
    Color {
        r: f64::from(r) / 255.0,
        g: f64::from(g) / 255.0,
        b: f64::from(b) / 255.0,
        a,
    }
}

/// An empty entity `id` at time `ns` in frame `world`, shown until replaced.
fn entity(id: &str, ns: u64) -> SceneEntity {
    SceneEntity {
        timestamp: Some(Timestamp::from_nanos(ns)),
        frame_id: "world".into(),
        id: id.into(),
        lifetime: Some(Duration::default()),
        frame_locked: false,
        arrows: Vec::new(),
        spheres: Vec::new(),
    }
}

/// A sphere of diameter `d` at (x, y).
fn sphere(x: f64, y: f64, d: Vector3, color: Color) -> SpherePrimitive {
    SpherePrimitive {
        pose: Some(Pose::planar(x, y, 0.0)),
        size: Some(d),
        color: Some(color),
    }
}

impl RunRecorder<'_, '_> {
    /// The scene of step `v` (time `ns`) of `n` agents with outputs of size `ny`.
    pub(super) fn scene(&self, v: &StepView<'_>, ns: u64, n: usize, ny: usize) -> SceneUpdate {
        let size = self.marks.0;
        let mut refs = entity("references", ns);
        let mut targets = entity("targets", ns);
        let (sx, sy) = self.centroid_shift(v, n, ny);
        let ball = |d: f64| Vector3 { x: d, y: d, z: d };
        for &i in &self.rec.shown {
            let (x, y) = self.reference(i, ny);
            refs.spheres
                .push(sphere(x, y, ball(0.5 * size), agent_color(i, 0.35)));
            targets.spheres.push(sphere(
                x + sx,
                y + sy,
                ball(0.5 * size),
                agent_color(i, 0.6),
            ));
        }
        SceneUpdate {
            entities: vec![
                self.arrows(v, ns, ny, size),
                self.flashes(v, ns, ny, size),
                refs,
                targets,
            ],
        }
    }

    /// The size of the marks: a fraction of the references' spacing, at most 0.15.
    pub(super) fn mark_size(&self, n: usize, ny: usize) -> f64 {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for i in 0..n {
            let (rx, ry) = self.reference(i, ny);
            lo = [lo[0].min(rx), lo[1].min(ry)];
            hi = [hi[0].max(rx), hi[1].max(ry)];
        }
        let extent = (hi[0] - lo[0]).max(hi[1] - lo[1]);
        let spacing = if n > 1 {
            extent / (n as f64).sqrt()
        } else {
            extent
        };
        if spacing.is_finite() && spacing > 0.0 {
            (0.3 * spacing).min(0.15)
        } else {
            0.15
        }
    }

    fn reference(&self, i: usize, ny: usize) -> (f64, f64) {
        let x = self.refs[i * ny];
        let y = if ny > 1 { self.refs[i * ny + 1] } else { 0.0 };
        (x, y)
    }

    /// Σ_i r^i (x, y) over all N agents.
    pub(super) fn reference_sum(&self, n: usize, ny: usize) -> (f64, f64) {
        (0..n).fold((0.0, 0.0), |(sx, sy), i| {
            let (x, y) = self.reference(i, ny);
            (sx + x, sy + y)
        })
    }

    /// The agents' centroid minus the references' (over all N agents): where
    /// the target formation sits.
    fn centroid_shift(&self, v: &StepView<'_>, n: usize, ny: usize) -> (f64, f64) {
        let (mut cx, mut cy) = (0.0, 0.0);
        for i in 0..n {
            let (x, y) = Self::xy(v, i, ny);
            cx += x;
            cy += y;
        }
        let (rx, ry) = self.marks.1;
        let nf = n.max(1) as f64;
        ((cx - rx) / nf, (cy - ry) / nf)
    }

    /// Entity `agents`: an arrow per drawn agent along its heading.
    fn arrows(&self, v: &StepView<'_>, ns: u64, ny: usize, size: f64) -> SceneEntity {
        let mut e = entity("agents", ns);
        for &i in &self.rec.shown {
            let (x, y) = Self::xy(v, i, ny);
            e.arrows.push(ArrowPrimitive {
                pose: Some(Pose::planar(x, y, v.headings[i])),
                shaft_length: size,
                shaft_diameter: 0.25 * size,
                head_length: 0.6 * size,
                head_diameter: 0.6 * size,
                color: Some(agent_color(i, 1.0)),
            });
        }
        e
    }

    /// Entity `events`: a fading red disc on every drawn agent that sent
    /// within the last [`FLASH_SECONDS`].
    fn flashes(&self, v: &StepView<'_>, ns: u64, ny: usize, size: f64) -> SceneEntity {
        let flash = ((FLASH_SECONDS / self.rec.info.ts).round() as usize).max(1);
        let mut e = entity("events", ns);
        for &i in &self.rec.shown {
            let Some(last) = self.last_sent[i] else {
                continue;
            };
            let age = v.k - last;
            if age >= flash {
                continue;
            }
            let (x, y) = Self::xy(v, i, ny);
            let a = 0.8 * (1.0 - age as f64 / flash as f64);
            let disc = Vector3 {
                x: 1.6 * size,
                y: 1.6 * size,
                z: 0.2 * size,
            };
            let red = Color {
                r: 0.85,
                g: 0.1,
                b: 0.1,
                a: a.max(0.1),
            };
            e.spheres.push(sphere(x, y, disc, red));
        }
        e
    }
}
