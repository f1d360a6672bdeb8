//! The simulation figures: `spatial`, `formation_error`, `paths`, and the writer of all four (`theta` is drawn in `theta.rs`).

use super::*;

/// Facts shared by the simulation figures.
pub(super) struct SimInfo {
    pub(super) ny: usize,
    /// Number of agents of the run.
    pub(super) total_agents: usize,
    /// Record columns drawn.
    pub(super) shown: usize,
    /// The agent (0-based) of each drawn column.
    pub(super) drawn_agents: Vec<usize>,
    /// Time range over all runs.
    pub(super) t_range: Range<f64>,
}

impl SimInfo {
    pub(super) fn new(runs: &[Run<'_>], drawn: &Drawn<'_>) -> Result<Self> {
        let ny = runs[0].record.ny;
        if let Some(r) = runs.iter().find(|r| r.record.ny != ny) {
            bail!(
                "runs disagree on the output dimension ({} has ny = {}, {} has ny = {ny})",
                label(r.estimator),
                r.record.ny,
                label(runs[0].estimator)
            );
        }
        let columns = runs.iter().map(|r| agents_of(r.record)).max().unwrap_or(0);
        let mut tb = Bounds::new();
        for r in runs {
            if let (Some(a), Some(b)) = (r.record.t.first(), r.record.t.last()) {
                tb.add(*a);
                tb.add(*b);
            }
        }
        let t_range = if !tb.is_empty() && tb.hi > tb.lo {
            tb.lo..tb.hi
        } else {
            tb.padded()
        };
        let shown = columns.min(MAX_AGENTS);
        Ok(SimInfo {
            ny,
            total_agents: drawn.total.max(columns),
            shown,
            drawn_agents: (0..shown).map(|c| drawn.agent(c)).collect(),
            t_range,
        })
    }

    /// Caption suffix when agents are left out: which ones are drawn.
    pub(super) fn agents_note(&self) -> String {
        if self.shown < self.total_agents {
            format!(
                " — agents {}",
                crate::select::describe(&self.drawn_agents, self.total_agents)
            )
        } else {
            String::new()
        }
    }
}

/// Mesh styling shared by every panel.
pub(super) fn style_mesh<DB: DrawingBackend, X: Ranged, Y: Ranged>(
    m: &mut plotters::chart::MeshStyle<'_, '_, X, Y, DB>,
) {
    m.label_style(font(TICK_SIZE))
        .axis_desc_style(font(AXIS_DESC_SIZE))
        .light_line_style(RGBColor(235, 235, 235))
        .bold_line_style(RGBColor(210, 210, 210));
}

pub(super) struct Spatial<'r, 'a> {
    pub(super) caption: String,
    pub(super) runs: &'r [Run<'a>],
    pub(super) info: &'r SimInfo,
}

impl Figure for Spatial<'_, '_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        let (w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        let comps: Vec<(usize, &str)> = if self.info.ny >= 2 {
            vec![(0, "x [m]"), (1, "y [m]")]
        } else {
            vec![(0, "p [m]")]
        };
        // One column per estimator, one row per component; shared y per row.
        let cols = self.runs.len().max(1);
        let panels = plot.split_evenly((comps.len(), cols));
        for (row, &(c, desc)) in comps.iter().enumerate() {
            let mut series = Vec::new();
            let mut yb = Bounds::new();
            for run in self.runs {
                let n = agents_of(run.record).min(self.info.shown);
                let lines: Vec<(usize, Vec<(f64, f64)>)> = (0..n)
                    .map(|a| (a, position_series(run.record, a, c)))
                    .collect();
                lines.iter().flat_map(|l| &l.1).for_each(|p| yb.add(p.1));
                series.push(lines);
            }
            let yr = yb.padded();
            for (col, (run, lines)) in self.runs.iter().zip(&series).enumerate() {
                let panel = &panels[row * cols + col];
                let mut b = ChartBuilder::on(panel);
                b.margin_left(8)
                    .margin_right(24)
                    .margin_top(6)
                    .margin_bottom(4)
                    .x_label_area_size(45)
                    .y_label_area_size(if col == 0 { 70 } else { 45 });
                if row == 0 {
                    b.caption(label(run.estimator), font(PANEL_TITLE_SIZE));
                }
                let mut chart = b
                    .build_cartesian_2d(self.info.t_range.clone(), yr.clone())
                    .map_err(pe)?;
                let (tf, yf) = (tick_fmt(&self.info.t_range), tick_fmt(&yr));
                let mut mesh = chart.configure_mesh();
                mesh.x_desc("t [s]")
                    .x_labels(6)
                    .y_labels(8)
                    .x_label_formatter(&tf)
                    .y_label_formatter(&yf);
                if col == 0 {
                    mesh.y_desc(desc);
                }
                style_mesh(&mut mesh);
                mesh.draw().map_err(pe)?;
                for (a, s) in lines {
                    let color = agent_color(self.info.drawn_agents[*a]);
                    for seg in segments(s) {
                        chart
                            .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                            .map_err(pe)?;
                    }
                }
            }
        }
        let items = agent_legend(self.info, self.runs, false);
        draw_legend(&legend, &items)
    }
}

pub(super) struct FormationError<'r, 'a> {
    pub(super) caption: String,
    pub(super) runs: &'r [Run<'a>],
    pub(super) info: &'r SimInfo,
}

impl Figure for FormationError<'_, '_> {
    /// Size: about 145 lines: one plotters builder chain per block (‖η‖, messages per step,
    /// event raster) of each estimator's column, in drawing order; the blocks share the
    /// column's x range and styles, which split functions would pass around by the handful.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        // Shared y ranges so the estimators compare at a glance.
        let mut eb = Bounds::new();
        let mut max_msgs = 0u32;
        let mut prepared = Vec::new();
        for run in self.runs {
            let rec = run.record;
            let n = steps_of(rec).min(rec.eta_norm.len());
            let eta = decimate(n, MAX_POINTS, |k| (rec.t[k], rec.eta_norm[k]));
            eta.iter().for_each(|p| eb.add(p.1));
            let nm = rec.t.len().min(rec.messages.len());
            let stems = stems_of(&rec.t[..nm], &rec.messages[..nm]);
            max_msgs = max_msgs.max(stems.iter().map(|s| s.1).max().unwrap_or(0));
            let events: u64 = rec.messages.iter().map(|&m| u64::from(m)).sum();
            let finite: Vec<f64> = rec
                .eta_norm
                .iter()
                .copied()
                .filter(|v| v.is_finite())
                .collect();
            let mean = if finite.is_empty() {
                f64::NAN
            } else {
                finite.iter().sum::<f64>() / finite.len() as f64
            };
            prepared.push((run, eta, stems, events, mean));
        }
        let eta_range = eb.padded_from_zero();
        let stem_top = i64::from(max_msgs.max(1)) + 1;
        let shown = self.info.shown;
        let blocks = body.split_evenly((prepared.len().max(1), 1));
        for ((run, eta, stems, events, mean), block) in prepared.iter().zip(blocks.iter()) {
            let est = run.estimator;
            let color = estimator_color(est);
            let (_, h) = block.dim_in_pixel();
            let h = f64::from(h);
            let (top, rest) = block.split_vertically((h * 0.45) as u32);
            let (mid, bottom) = rest.split_vertically((h * 0.22) as u32);
            let mean_txt = if mean.is_finite() {
                format!(", mean ‖η‖₂ = {mean:.4}")
            } else {
                String::new()
            };
            // ‖η‖ (no x tick labels: the panels below carry the time axis).
            let mut chart = ChartBuilder::on(&top)
                .caption(
                    format!("{} — {events} trigger events{mean_txt}", label(est)),
                    font(PANEL_TITLE_SIZE),
                )
                .margin_left(12)
                .margin_right(30)
                .margin_top(4)
                .x_label_area_size(6)
                .y_label_area_size(75)
                .build_cartesian_2d(self.info.t_range.clone(), eta_range.clone())
                .map_err(pe)?;
            let yf = tick_fmt(&eta_range);
            let none = |_: &f64| String::new();
            let mut mesh = chart.configure_mesh();
            mesh.y_desc("‖η‖₂")
                .y_labels(5)
                .x_label_formatter(&none)
                .y_label_formatter(&yf);
            style_mesh(&mut mesh);
            mesh.draw().map_err(pe)?;
            for seg in segments(eta) {
                chart
                    .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                    .map_err(pe)?;
            }
            // Messages per step (whole network).
            let mut sc = ChartBuilder::on(&mid)
                .margin_left(12)
                .margin_right(30)
                .margin_top(8)
                .x_label_area_size(6)
                .y_label_area_size(75)
                .build_cartesian_2d(self.info.t_range.clone(), 0i64..stem_top)
                .map_err(pe)?;
            let int = |v: &i64| v.to_string();
            let mut mesh = sc.configure_mesh();
            mesh.y_desc("msgs")
                .y_labels(3)
                .x_label_formatter(&none)
                .y_label_formatter(&int);
            style_mesh(&mut mesh);
            mesh.draw().map_err(pe)?;
            sc.draw_series(stems.iter().map(|&(t, m)| {
                PathElement::new(vec![(t, 0i64), (t, i64::from(m))], color.stroke_width(1))
            }))
            .map_err(pe)?;
            // Event raster: who sent when (drawn agents, top = first).
            let rows = shown.max(1) as f64;
            let mut rc = ChartBuilder::on(&bottom)
                .margin_left(12)
                .margin_right(30)
                .margin_top(8)
                .margin_bottom(4)
                .x_label_area_size(40)
                .y_label_area_size(75)
                .build_cartesian_2d(self.info.t_range.clone(), 0.0..rows)
                .map_err(pe)?;
            let ids = self.info.drawn_agents.clone();
            let agent_tick = move |v: &f64| {
                let r = (rows - v - 0.5).round();
                if (rows - v - 0.5 - r).abs() < 1e-6 && r >= 0.0 && (r as usize) < ids.len() {
                    format!("{}", ids[r as usize] + 1)
                } else {
                    String::new()
                }
            };
            let tf = tick_fmt(&self.info.t_range);
            let mut mesh = rc.configure_mesh();
            mesh.x_desc("t [s]")
                .y_desc("agent")
                .x_labels(8)
                .y_labels(shown.min(12) * 2 + 1)
                .x_label_formatter(&tf)
                .y_label_formatter(&agent_tick)
                .disable_y_mesh();
            style_mesh(&mut mesh);
            mesh.draw().map_err(pe)?;
            let rec = run.record;
            let nk = rec.t.len().min(rec.sent.len());
            let mut marks = Vec::new();
            for k in 0..nk {
                for (c, &sent) in rec.sent[k].iter().enumerate().take(shown) {
                    if sent && rec.t[k].is_finite() {
                        let y0 = rows - c as f64 - 0.9;
                        marks.push((rec.t[k], y0, y0 + 0.8, c));
                    }
                }
            }
            rc.draw_series(marks.into_iter().map(|(t, a, b, c)| {
                PathElement::new(
                    vec![(t, a), (t, b)],
                    agent_color(self.info.drawn_agents[c]).stroke_width(1),
                )
            }))
            .map_err(pe)?;
        }
        Ok(())
    }
}

/// Steps with trigger events as `(t, count)`; over [`MAX_POINTS`] steps the
/// maximum of each bucket is kept.
pub(super) fn stems_of(t: &[f64], messages: &[u32]) -> Vec<(f64, u32)> {
    let n = t.len().min(messages.len());
    let buckets = if n > MAX_POINTS { MAX_POINTS } else { n };
    let mut out = Vec::new();
    for b in 0..buckets {
        let lo = b * n / buckets;
        let hi = ((b + 1) * n / buckets).clamp(lo + 1, n);
        let best = (lo..hi).max_by_key(|&k| messages[k]).unwrap_or(lo);
        if messages[best] > 0 && t[best].is_finite() {
            out.push((t[best], messages[best]));
        }
    }
    out
}

pub(super) struct Paths<'r, 'a> {
    pub(super) caption: String,
    pub(super) runs: &'r [Run<'a>],
    pub(super) info: &'r SimInfo,
    pub(super) drawn: &'r Drawn<'a>,
}

impl Paths<'_, '_> {
    /// The target formation of a run: the references of the drawn agents moved
    /// to the centroid of their final positions (the formation is defined up to
    /// a common offset).
    pub(super) fn targets(&self, rec: &Recorder) -> Option<Vec<(f64, f64)>> {
        let n = agents_of(rec).min(self.info.shown);
        let last = rec.positions.last()?;
        let refs = self.drawn.references;
        if n == 0 || refs.len() < n || refs.iter().take(n).any(|r| r.len() < 2) {
            return None;
        }
        let (mut px, mut py, mut rx, mut ry) = (0.0, 0.0, 0.0, 0.0);
        for a in 0..n {
            px += last[a * rec.ny];
            py += last[a * rec.ny + 1];
            rx += refs[a][0];
            ry += refs[a][1];
        }
        let (dx, dy) = ((px - rx) / n as f64, (py - ry) / n as f64);
        let t: Vec<(f64, f64)> = (0..n).map(|a| (refs[a][0] + dx, refs[a][1] + dy)).collect();
        t.iter()
            .all(|p| p.0.is_finite() && p.1.is_finite())
            .then_some(t)
    }
}

impl Figure for Paths<'_, '_> {
    /// Size: about 105 lines: one plotters chart, drawn layer by layer (graph edges, target
    /// formation, paths per estimator, start and end marks) in the order they overlap.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        let (w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        let mut lines: Vec<AgentLine> = Vec::new();
        let (mut xb, mut yb) = (Bounds::new(), Bounds::new());
        let mut targets = Vec::new();
        for run in self.runs {
            let n = agents_of(run.record).min(self.info.shown);
            for a in 0..n {
                let p = plane_path(run.record, a);
                for q in &p {
                    if q.0.is_finite() && q.1.is_finite() {
                        xb.add(q.0);
                        yb.add(q.1);
                    }
                }
                lines.push((run.estimator, a, p));
            }
            if let Some(t) = self.targets(run.record) {
                for q in &t {
                    xb.add(q.0);
                    yb.add(q.1);
                }
                targets.push((run.estimator, t));
            }
        }
        // Equal aspect: widen the tighter range to the pixel ratio of the plot area.
        const MARGIN: u32 = 15;
        const XLAB: u32 = 50;
        const YLAB: u32 = 75;
        let (pw, ph) = plot.dim_in_pixel();
        let pw = f64::from(pw.saturating_sub(2 * MARGIN + YLAB + 15).max(1));
        let ph = f64::from(ph.saturating_sub(2 * MARGIN + XLAB).max(1));
        let (xr, yr) = (xb.padded(), yb.padded());
        let (sx, sy) = (xr.end - xr.start, yr.end - yr.start);
        let scale = (sx / pw).max(sy / ph);
        let (cx, cy) = ((xr.start + xr.end) / 2.0, (yr.start + yr.end) / 2.0);
        let (hx, hy) = (scale * pw / 2.0, scale * ph / 2.0);
        let (xr, yr) = ((cx - hx)..(cx + hx), (cy - hy)..(cy + hy));
        let mut chart = ChartBuilder::on(&plot)
            .margin(MARGIN)
            .margin_right(MARGIN + 15)
            .x_label_area_size(XLAB)
            .y_label_area_size(YLAB)
            .build_cartesian_2d(xr.clone(), yr.clone())
            .map_err(pe)?;
        let (xf, yf) = (tick_fmt(&xr), tick_fmt(&yr));
        let mut mesh = chart.configure_mesh();
        mesh.x_desc("x [m]")
            .y_desc("y [m]")
            .x_label_formatter(&xf)
            .y_label_formatter(&yf);
        style_mesh(&mut mesh);
        mesh.draw().map_err(pe)?;
        // The graph among the drawn agents, on the first run's target formation.
        if let Some((_, t)) = targets.first() {
            for &(a, b) in self.drawn.edges {
                if a < t.len() && b < t.len() {
                    chart
                        .draw_series(std::iter::once(DashedPathElement::new(
                            vec![t[a], t[b]],
                            6,
                            4,
                            RGBColor(150, 150, 150).stroke_width(1),
                        )))
                        .map_err(pe)?;
                }
            }
        }
        let mut order: Vec<&AgentLine> = lines.iter().collect();
        order.sort_by_key(|l| l.0);
        for (est, a, p) in &order {
            draw_styled(&mut chart, p, *est, agent_color(self.info.drawn_agents[*a]))?;
        }
        for (_, a, p) in &order {
            if let Some((s, e)) = endpoints(p) {
                let c = agent_color(self.info.drawn_agents[*a]);
                chart
                    .draw_series([
                        Circle::new(s, 7, c.stroke_width(2)),
                        Circle::new(e, 6, c.filled()),
                    ])
                    .map_err(pe)?;
            }
        }
        for (_, t) in &targets {
            chart
                .draw_series(t.iter().enumerate().map(|(a, &q)| {
                    let c = agent_color(self.info.drawn_agents[a]);
                    EmptyElement::at(q) + Rectangle::new([(-9, -9), (9, 9)], c.stroke_width(2))
                }))
                .map_err(pe)?;
        }
        let mut items = agent_legend(self.info, self.runs, true);
        items.push(LegendItem::Header("Markers".into()));
        items.push(LegendItem::Start);
        items.push(LegendItem::End);
        if !targets.is_empty() {
            items.push(LegendItem::Target);
            if !self.drawn.edges.is_empty() {
                items.push(LegendItem::Edge);
            }
        }
        draw_legend(&legend, &items)
    }
}

/// Writes the figures of a simulation into `dir` as PNG and SVG; returns the paths written.
///
/// Files (each as `.png` and `.svg`):
///
/// * `spatial`: paper Fig. 4, world x and y of every drawn agent over time, one
///   column of panels per estimator (one row `p [m]` when `ny == 1`), agents by
///   color, y ranges shared along a row; legend column on the right.
/// * `formation_error`: paper Fig. 5, one block per run: ‖η_k‖₂ over time, the
///   messages per step as stems, and an event raster (a tick per message of every
///   drawn agent); the block title names the estimator, its total events and its
///   mean ‖η‖₂. The y ranges are shared between blocks. The figure is 60 px +
///   340 px per run high (at least 800 px).
/// * `paths`: the agents' paths in the plane (x vs y, equal aspect), start marked
///   by a hollow circle and end by a filled one, estimators by line style; the
///   target formation (the references moved to the agents' final centroid) as
///   squares and the graph's edges among the drawn agents as dashed lines. Not
///   written when `ny == 1`.
///
/// The record columns are the agents `drawn.agents` (at most [`MAX_AGENTS`] are
/// drawn); the caption names them when some are left out. Series longer than
/// [`MAX_POINTS`] samples are decimated. `title` is a short caption prefix (e.g.
/// "paper scenario"). Fails when `runs` is empty, the runs disagree on `ny`, the
/// directory cannot be created or a file cannot be written.
pub fn write_simulation_figures(
    dir: &Path,
    title: &str,
    runs: &[Run<'_>],
    drawn: &Drawn<'_>,
) -> Result<Vec<PathBuf>> {
    if runs.is_empty() {
        bail!("no runs to plot");
    }
    prepare_dir(dir)?;
    let info = SimInfo::new(runs, drawn)?;
    let names: Vec<String> = runs.iter().map(|r| label(r.estimator)).collect();
    let names = names.join(", ");
    let note = info.agents_note();
    let mut out = Vec::new();

    let spatial = Spatial {
        caption: with_prefix(title, &format!("spatial response, {names}{note}")),
        runs,
        info: &info,
    };
    write_figure(dir, "spatial", (WIDTH, HEIGHT), &spatial, &mut out)?;

    let fe = FormationError {
        caption: with_prefix(
            title,
            &format!("formation error ‖η‖₂ (network), messages per step, events{note}"),
        ),
        runs,
        info: &info,
    };
    let fe_height = (60 + BLOCK_HEIGHT * runs.len() as u32).max(HEIGHT);
    write_figure(dir, "formation_error", (WIDTH, fe_height), &fe, &mut out)?;

    if info.ny >= 2 {
        let paths = Paths {
            caption: with_prefix(title, &format!("paths in the plane, {names}{note}")),
            runs,
            info: &info,
            drawn,
        };
        write_figure(dir, "paths", (WIDTH, HEIGHT), &paths, &mut out)?;
    }

    let nt = drawn.theta_min.len().min(drawn.theta_max.len());
    let has_theta = runs
        .iter()
        .any(|r| r.record.theta.iter().any(|th| !th.is_empty()));
    if nt > 0 && has_theta {
        let theta = Theta {
            caption: with_prefix(title, &format!("scheduling θ(t) against Θ, {names}{note}")),
            runs,
            info: &info,
            drawn,
            nt,
        };
        let height = (60 + 300 * nt as u32).max(HEIGHT);
        write_figure(dir, "theta", (WIDTH, height), &theta, &mut out)?;
    }
    Ok(out)
}
