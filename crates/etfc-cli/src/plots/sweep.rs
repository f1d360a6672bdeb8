//! The sweep figures: `tradeoff` (against σ) and `loss` (against the loss probability).

use super::*;

/// Compact tick label for a log axis (σ): `1e-3`, `2.5e-4`.
pub(super) fn fmt_sigma(v: f64) -> String {
    let s = format!("{v:.2e}");
    match s.split_once('e') {
        Some((m, e)) => {
            let m = if m.contains('.') {
                m.trim_end_matches('0').trim_end_matches('.')
            } else {
                m
            };
            format!("{m}e{e}")
        }
        None => s,
    }
}

/// Compact tick label for a linear axis: `0`, `0.25`, `1e-4` for tiny steps.
pub(super) fn fmt_linear(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    if v.abs() < 1e-3 || v.abs() >= 1e6 {
        return fmt_sigma(v);
    }
    let s = format!("{v:.4}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

pub(super) struct Tradeoff<'p> {
    pub(super) points: &'p [SweepPoint],
    pub(super) axis: SweepAxis,
}

impl Tradeoff<'_> {
    /// Per estimator (sorted), the `(x, value)` segments between points without a
    /// result, sorted by x; x that the axis cannot draw are left out.
    #[allow(clippy::type_complexity)]
    pub(super) fn series(
        &self,
        value: impl Fn(&SweepPoint) -> Option<f64>,
    ) -> Vec<(EstimatorKind, Vec<Vec<(f64, f64)>>)> {
        let mut kinds: Vec<EstimatorKind> = self.points.iter().map(|p| p.estimator).collect();
        kinds.sort();
        kinds.dedup();
        kinds
            .into_iter()
            .map(|k| {
                let mut pts: Vec<&SweepPoint> = self
                    .points
                    .iter()
                    .filter(|p| p.estimator == k && self.axis.drawable(p.x))
                    .collect();
                pts.sort_by(|a, b| a.x.total_cmp(&b.x));
                let line: Vec<(f64, f64)> = pts
                    .iter()
                    .map(|p| (p.x, value(p).unwrap_or(f64::NAN)))
                    .collect();
                (k, segments(&line))
            })
            .collect()
    }

    /// The x range: padded by a factor on a log axis, by 5 % on a linear one.
    pub(super) fn x_range(&self) -> Range<f64> {
        let mut b = Bounds::new();
        for p in self.points {
            if self.axis.drawable(p.x) {
                b.add(p.x);
            }
        }
        if !self.axis.log {
            return b.padded();
        }
        if b.is_empty() {
            1e-4..1e-2
        } else if b.hi / b.lo < 1.0 + 1e-9 {
            (b.lo / 2.0)..(b.hi * 2.0)
        } else {
            let f = (b.hi / b.lo).powf(0.04);
            (b.lo / f)..(b.hi * f)
        }
    }
}

impl Figure for Tradeoff<'_> {
    /// Size: about 115 lines: the caption's counts of points per estimator, then one plotters
    /// chart per panel drawn layer by layer (curves per estimator, × marks of the points
    /// without a result), in drawing order.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        // Count x values, not (x, estimator) pairs.
        let mut all: Vec<f64> = self.points.iter().map(|p| p.x).collect();
        all.sort_by(|a, b| a.total_cmp(b));
        all.dedup();
        // x values where every estimator has a result.
        let failed = |p: &SweepPoint| p.events.is_none() && p.mean_eta.is_none();
        let complete = all
            .iter()
            .filter(|&&x| !self.points.iter().any(|p| p.x == x && failed(p)))
            .count();
        let total = all.len();
        let ax = self.axis;
        let caption = format!("{}: trigger events and mean ‖η‖₂ vs {}", ax.title, ax.label);
        let body = root.titled(&caption, font(CAPTION_SIZE)).map_err(pe)?;
        // Second line: how many points ran, and which did not, per estimator.
        let mut kinds: Vec<EstimatorKind> = self.points.iter().map(|p| p.estimator).collect();
        kinds.sort();
        kinds.dedup();
        let mut missing = Vec::new();
        for k in &kinds {
            let mut by: Vec<(&str, usize)> = Vec::new();
            for p in self
                .points
                .iter()
                .filter(|p| p.estimator == *k && failed(p))
            {
                let why = p.failed.unwrap_or("no result");
                match by.iter_mut().find(|b| b.0 == why) {
                    Some(b) => b.1 += 1,
                    None => by.push((why, 1)),
                }
            }
            if !by.is_empty() {
                let parts: Vec<String> = by.iter().map(|(w, c)| format!("{c} {w}")).collect();
                missing.push(format!("{} {}", label(*k), parts.join(", ")));
            }
        }
        let mut counts = format!(
            "{complete} of {total} {} {} for every estimator",
            ax.values, ax.ok
        );
        if !missing.is_empty() {
            counts.push_str(&format!(
                "; without a result (× on the axis): {}",
                missing.join("; ")
            ));
        }
        let (bw, _) = body.dim_in_pixel();
        let (line, body) = body.split_vertically(30);
        line.draw(&Text::new(
            counts,
            (bw as i32 / 2, 4),
            font(LEGEND_SIZE).pos(plotters::style::text_anchor::Pos::new(
                plotters::style::text_anchor::HPos::Center,
                plotters::style::text_anchor::VPos::Top,
            )),
        ))
        .map_err(pe)?;
        let panels = body.split_evenly((1, 2));
        let xr = self.x_range();
        let specs: [(&str, SweepValue, SeriesLabelPosition); 2] = [
            (
                "trigger events",
                Box::new(|p: &SweepPoint| p.events.map(|e| e as f64)),
                SeriesLabelPosition::UpperRight,
            ),
            (
                "mean ‖η‖₂",
                Box::new(|p: &SweepPoint| p.mean_eta),
                SeriesLabelPosition::UpperLeft,
            ),
        ];
        for ((desc, value, pos), panel) in specs.iter().zip(panels.iter()) {
            let series = self.series(value);
            let mut yb = Bounds::new();
            for (_, segs) in &series {
                segs.iter().flatten().for_each(|p| yb.add(p.1));
            }
            let yr = yb.padded_from_zero();
            let legend = legend_position(&series, pos, &xr, &yr, ax.log);
            let mut builder = ChartBuilder::on(panel);
            builder
                .margin(15)
                .x_label_area_size(50)
                .y_label_area_size(80);
            let mut failures: Vec<(EstimatorKind, f64)> = self
                .points
                .iter()
                .filter(|p| failed(p) && ax.drawable(p.x))
                .map(|p| (p.estimator, p.x))
                .collect();
            failures.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
            let panel = TradeoffPanel {
                axis: ax,
                desc,
                series: &series,
                legend,
                failures: &failures,
                y0: yr.start,
            };
            if ax.log {
                let chart = builder
                    .build_cartesian_2d(xr.clone().log_scale(), yr)
                    .map_err(pe)?;
                panel.draw(chart)?;
            } else {
                let chart = builder.build_cartesian_2d(xr.clone(), yr).map_err(pe)?;
                panel.draw(chart)?;
            }
        }
        Ok(())
    }
}

/// Where the legend of a sweep panel goes: `preferred` unless the lines or
/// markers cross its box there, else the candidate place (corners, then the
/// middles of the sides) that the fewest samples of the lines fall into.
#[allow(clippy::type_complexity)]
pub(super) fn legend_position(
    series: &[(EstimatorKind, Vec<Vec<(f64, f64)>>)],
    preferred: &SeriesLabelPosition,
    xr: &Range<f64>,
    yr: &Range<f64>,
    log: bool,
) -> SeriesLabelPosition {
    use SeriesLabelPosition::*;
    // The line samples in plot coordinates, 0..1 on both axes.
    let fx = |x: f64| {
        if log {
            (x.ln() - xr.start.ln()) / (xr.end.ln() - xr.start.ln())
        } else {
            (x - xr.start) / (xr.end - xr.start)
        }
    };
    let fy = |y: f64| (y - yr.start) / (yr.end - yr.start);
    let mut samples = Vec::new();
    for seg in series.iter().flat_map(|(_, segs)| segs) {
        let pts: Vec<(f64, f64)> = seg.iter().map(|&(x, y)| (fx(x), fy(y))).collect();
        samples.extend(pts.iter().copied());
        for w in pts.windows(2) {
            for i in 1..16 {
                let t = i as f64 / 16.0;
                samples.push((
                    w[0].0 + t * (w[1].0 - w[0].0),
                    w[0].1 + t * (w[1].1 - w[0].1),
                ));
            }
        }
    }
    // The legend box (with a margin) as a fraction of the plot: about 110 px of
    // 490 wide, 25 px per line of 680 high.
    let (w, h) = (0.25, 0.05 + 0.04 * series.len() as f64);
    let hits = |p: &SeriesLabelPosition| {
        let x0 = match p {
            UpperLeft | MiddleLeft | LowerLeft => 0.0,
            UpperRight | MiddleRight | LowerRight => 1.0 - w,
            _ => 0.5 - w / 2.0,
        };
        let y0 = match p {
            UpperLeft | UpperMiddle | UpperRight => 1.0 - h,
            LowerLeft | LowerMiddle | LowerRight => 0.0,
            _ => 0.5 - h / 2.0,
        };
        let (xs, ys) = (x0..x0 + w, y0..y0 + h);
        samples
            .iter()
            .filter(|(x, y)| xs.contains(x) && ys.contains(y))
            .count()
    };
    let candidates = [
        preferred.clone(),
        UpperRight,
        UpperLeft,
        LowerRight,
        LowerLeft,
        MiddleRight,
        MiddleLeft,
        UpperMiddle,
        LowerMiddle,
    ];
    let mut best = (usize::MAX, preferred.clone());
    for c in candidates {
        let n = hits(&c);
        if n < best.0 {
            best = (n, c);
        }
        if best.0 == 0 {
            break;
        }
    }
    best.1
}

/// One panel of a sweep figure: the mesh, one line with markers per estimator
/// and the legend, on a log or a linear x coordinate.
pub(super) struct TradeoffPanel<'s> {
    pub(super) axis: SweepAxis,
    pub(super) desc: &'s str,
    #[allow(clippy::type_complexity)]
    pub(super) series: &'s [(EstimatorKind, Vec<Vec<(f64, f64)>>)],
    pub(super) legend: SeriesLabelPosition,
    /// Points without a result: `(estimator, x)`, marked × on the x axis.
    pub(super) failures: &'s [(EstimatorKind, f64)],
    /// The bottom of the y range (where the × marks go).
    pub(super) y0: f64,
}

impl TradeoffPanel<'_> {
    pub(super) fn draw<'a, DB, X>(
        &self,
        mut chart: ChartContext<'a, DB, Cartesian2d<X, RangedCoordf64>>,
    ) -> Result<()>
    where
        DB: DrawingBackend + 'a,
        X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let int_fmt = |v: &f64| fmt_tick(*v, 0);
        let tick = |v: &f64| self.axis.tick(*v);
        let mut mesh = chart.configure_mesh();
        mesh.x_desc(self.axis.label)
            .y_desc(self.desc)
            .x_label_formatter(&tick)
            .label_style(font(TICK_SIZE))
            .axis_desc_style(font(AXIS_DESC_SIZE))
            .light_line_style(RGBColor(235, 235, 235))
            .bold_line_style(RGBColor(210, 210, 210));
        if self.desc == "trigger events" {
            mesh.y_label_formatter(&int_fmt);
        }
        mesh.draw().map_err(pe)?;
        for (k, segs) in self.series {
            let color = estimator_color(*k);
            let style = color.stroke_width(2);
            chart
                .draw_series(LineSeries::new(std::iter::empty(), style))
                .map_err(pe)?
                .label(label(*k))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], style));
            for seg in segs {
                chart
                    .draw_series(LineSeries::new(seg.iter().copied(), style))
                    .map_err(pe)?;
                let pts = seg.iter().copied();
                match k {
                    EstimatorKind::Zoh => chart
                        .draw_series(pts.map(|p| Circle::new(p, 5, color.filled())))
                        .map(|_| ()),
                    EstimatorKind::Ole => chart
                        .draw_series(pts.map(|p| TriangleMarker::new(p, 7, color.filled())))
                        .map(|_| ()),
                    EstimatorKind::Cle => chart
                        .draw_series(pts.map(|p| Cross::new(p, 6, color.stroke_width(2))))
                        .map(|_| ()),
                    other => return Err(no_line_style(*other)),
                }
                .map_err(pe)?;
            }
        }
        if !self.failures.is_empty() {
            let y0 = self.y0;
            chart
                .draw_series(
                    self.failures
                        .iter()
                        .map(|&(k, x)| Cross::new((x, y0), 7, estimator_color(k).stroke_width(3))),
                )
                .map_err(pe)?
                .label("no result")
                .legend(|(x, y)| Cross::new((x + 12, y), 6, RGBColor(90, 90, 90).stroke_width(3)));
        }
        if !self.series.is_empty() {
            chart
                .configure_series_labels()
                .position(self.legend.clone())
                .label_font(font(LEGEND_SIZE))
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(160, 160, 160))
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    }
}

/// Figure of a sweep: `{axis.stem}.{png,svg}` (1200×800), two panels: trigger
/// events vs x and mean ‖η‖₂ vs x, one line with markers per estimator (ZOH
/// circles, OLE triangles, CLE crosses); x on a log axis ([`SweepAxis::SIGMA`]:
/// `tradeoff`, points with σ ≤ 0 are ignored) or a linear one
/// ([`SweepAxis::LOSS`]: `loss`). Points without a result (`None`: an infeasible
/// σ, a diverged run) are left out and break the line. An empty sweep gives
/// empty axes. Returns the paths written.
pub fn write_sweep_figure(
    dir: &Path,
    points: &[SweepPoint],
    axis: SweepAxis,
) -> Result<Vec<PathBuf>> {
    prepare_dir(dir)?;
    let mut out = Vec::new();
    write_figure(
        dir,
        axis.stem,
        (WIDTH, HEIGHT),
        &Tradeoff { points, axis },
        &mut out,
    )?;
    Ok(out)
}
