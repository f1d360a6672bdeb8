//! Fonts, sizes, colors, tick labels, and writing one figure to PNG and SVG.

use super::*;

pub(super) const FONT: &str = "sans-serif";
pub(super) static FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

pub(super) const CAPTION_SIZE: u32 = 26;
pub(super) const PANEL_TITLE_SIZE: u32 = 20;
pub(super) const AXIS_DESC_SIZE: u32 = 19;
pub(super) const TICK_SIZE: u32 = 15;
pub(super) const LEGEND_SIZE: u32 = 17;

/// Width of every figure, pixels.
pub(super) const WIDTH: u32 = 1200;
/// Height of the ordinary figures, pixels.
pub(super) const HEIGHT: u32 = 800;
/// Height of one estimator's block in `formation_error`, pixels.
pub(super) const BLOCK_HEIGHT: u32 = 340;
/// Width of the legend column of `spatial` and `paths`, pixels.
pub(super) const LEGEND_WIDTH: u32 = 210;

/// Registers the embedded font once; fails if it could not be parsed.
pub(crate) fn ensure_font() -> Result<()> {
    static ONCE: Once = Once::new();
    static OK: AtomicBool = AtomicBool::new(false);
    ONCE.call_once(|| {
        let ok = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok();
        OK.store(ok, Ordering::SeqCst);
    });
    if OK.load(Ordering::SeqCst) {
        Ok(())
    } else {
        bail!("the embedded font assets/DejaVuSans.ttf could not be loaded")
    }
}

/// Agent colors (tab10 and two more).
pub(super) const AGENT_COLORS: [RGBColor; 12] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(0, 0, 128),
    RGBColor(128, 0, 0),
];

pub(super) fn agent_color(i: usize) -> RGBColor {
    AGENT_COLORS[i % AGENT_COLORS.len()]
}

/// The color of agent `i` (0-based) as RGB bytes, shared with the recordings.
pub fn agent_rgb(i: usize) -> (u8, u8, u8) {
    let c = agent_color(i);
    (c.0, c.1, c.2)
}

pub(super) fn estimator_color(e: EstimatorKind) -> RGBColor {
    match e {
        EstimatorKind::Zoh => RGBColor(31, 119, 180),
        EstimatorKind::Ole => RGBColor(230, 110, 0),
        EstimatorKind::Cle => RGBColor(34, 139, 34),
        // An estimator the library added after these figures were styled.
        _ => RGBColor(90, 90, 90),
    }
}

/// The error of a figure asked to draw an estimator it has no line style for
/// (`EstimatorKind` is `#[non_exhaustive]`: the library may add one).
pub(super) fn no_line_style(e: EstimatorKind) -> anyhow::Error {
    anyhow!("the figures have no line style for the estimator `{e}`")
}

/// Upper-case legend label of an estimator.
pub(super) fn label(e: EstimatorKind) -> String {
    e.name().to_uppercase()
}

pub(super) fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// A tick formatter for a linear f64 axis over `range`: as many decimals as the
/// tick spacing needs, no trailing `.`, and never `-0`.
pub(super) fn tick_fmt(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let span = (range.end - range.start).abs();
    let step = if span.is_finite() && span > 0.0 {
        span / 10.0
    } else {
        1.0
    };
    let decimals = (-step.log10().floor()).clamp(0.0, 12.0) as usize;
    move |v: &f64| fmt_tick(*v, decimals)
}

/// `v` with `decimals` decimals, trailing zeros and `.` trimmed, `-0` as `0`;
/// large magnitudes in scientific notation.
pub(super) fn fmt_tick(v: f64, decimals: usize) -> String {
    if v.abs() >= 1e5 {
        return fmt_sigma(v);
    }
    let mut s = format!("{v:.decimals$}");
    if s.contains('.') {
        s = s.trim_end_matches('0').trim_end_matches('.').to_string();
    }
    if s == "-0" {
        s = "0".into();
    }
    s
}

/// A plotters error as an `anyhow` error.
pub(super) fn pe<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow!("plotting failed: {e}")
}

pub(super) fn with_prefix(title: &str, rest: &str) -> String {
    if title.trim().is_empty() {
        rest.to_string()
    } else {
        format!("{title}: {rest}")
    }
}

// ---------------------------------------------------------------------------
// Writing one figure to PNG and SVG
// ---------------------------------------------------------------------------

/// Something drawable on any backend.
pub(super) trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>;
}

/// Draws `fig` into `dir/stem.png` and `dir/stem.svg`, appending the paths to `out`.
pub(super) fn write_figure(
    dir: &Path,
    stem: &str,
    size: (u32, u32),
    fig: &impl Figure,
    out: &mut Vec<PathBuf>,
) -> Result<()> {
    let png = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(pe)
            .and_then(|_| fig.draw(&root))
            .and_then(|_| root.present().map_err(pe))
            .with_context(|| format!("writing {}", png.display()))?;
    }
    out.push(png);
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        root.fill(&WHITE)
            .map_err(pe)
            .and_then(|_| fig.draw(&root))
            .and_then(|_| root.present().map_err(pe))
            .with_context(|| format!("writing {}", svg.display()))?;
    }
    out.push(svg);
    Ok(())
}

pub(super) fn prepare_dir(dir: &Path) -> Result<()> {
    ensure_font()?;
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))
}
