//! The `theta` figure: θ_j(t) of the drawn agents against the box Θ.

use super::*;

/// θ_j(t) of the drawn agents, one row per scheduling coordinate and one column
/// per estimator, with the box [θ_min, θ_max] shaded and, along the bottom, the
/// steps where some agent's θ (of all N) lay outside Θ.
pub(super) struct Theta<'r, 'a> {
    pub(super) caption: String,
    pub(super) runs: &'r [Run<'a>],
    pub(super) info: &'r SimInfo,
    pub(super) drawn: &'r Drawn<'a>,
    pub(super) nt: usize,
}

/// Coordinate `j` of column `a`'s θ over time (`nt` per agent), decimated.
pub(super) fn theta_series(rec: &Recorder, a: usize, j: usize, nt: usize) -> Vec<(f64, f64)> {
    let n = rec.t.len().min(rec.theta.len());
    let idx = a * nt + j;
    decimate(n, MAX_POINTS, |k| {
        (rec.t[k], rec.theta[k].get(idx).copied().unwrap_or(f64::NAN))
    })
}

/// The times of the samples where some θ lay outside Θ, at most one per
/// [`MAX_POINTS`]-th of the run.
pub(super) fn outside_times(rec: &Recorder) -> Vec<f64> {
    let n = rec.t.len().min(rec.outside_theta.len());
    let buckets = n.min(MAX_POINTS);
    (0..buckets)
        .filter_map(|b| {
            let (lo, hi) = (
                b * n / buckets,
                ((b + 1) * n / buckets).max(b * n / buckets + 1),
            );
            (lo..hi.min(n))
                .find(|&k| rec.outside_theta[k])
                .map(|k| rec.t[k])
        })
        .filter(|t| t.is_finite())
        .collect()
}

impl Figure for Theta<'_, '_> {
    /// Size: about 95 lines: one plotters chart per (θ_j, estimator) panel, drawn layer by
    /// layer (the box Θ, its bounds, θ_j of every drawn agent, the outside ticks).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()> {
        let body = root.titled(&self.caption, font(CAPTION_SIZE)).map_err(pe)?;
        let (w, _) = body.dim_in_pixel();
        let (plot, legend) = body.split_horizontally(w.saturating_sub(LEGEND_WIDTH));
        let cols = self.runs.len().max(1);
        let panels = plot.split_evenly((self.nt, cols));
        for j in 0..self.nt {
            let (lo, hi) = (self.drawn.theta_min[j], self.drawn.theta_max[j]);
            let mut series = Vec::new();
            let mut yb = Bounds::new();
            yb.add(lo);
            yb.add(hi);
            for run in self.runs {
                let n = agents_of(run.record).min(self.info.shown);
                let lines: Vec<(usize, Vec<(f64, f64)>)> = (0..n)
                    .map(|a| (a, theta_series(run.record, a, j, self.nt)))
                    .collect();
                lines.iter().flat_map(|l| &l.1).for_each(|p| yb.add(p.1));
                series.push(lines);
            }
            let yr = yb.padded();
            let rug = 0.04 * (yr.end - yr.start);
            for (col, (run, lines)) in self.runs.iter().zip(&series).enumerate() {
                let outside = outside_times(run.record);
                let steps_out = run.record.outside_theta.iter().filter(|o| **o).count();
                let panel = &panels[j * cols + col];
                let mut b = ChartBuilder::on(panel);
                b.margin_left(8)
                    .margin_right(24)
                    .margin_top(6)
                    .margin_bottom(4)
                    .x_label_area_size(45)
                    .y_label_area_size(if col == 0 { 70 } else { 45 })
                    .caption(
                        format!("{} — {steps_out} samples with θ ∉ Θ", label(run.estimator)),
                        font(PANEL_TITLE_SIZE),
                    );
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
                    mesh.y_desc(format!("θ{} ", j + 1));
                }
                style_mesh(&mut mesh);
                mesh.draw().map_err(pe)?;
                let (t0, t1) = (self.info.t_range.start, self.info.t_range.end);
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(t0, lo), (t1, hi)],
                        RGBColor(60, 160, 90).mix(0.12).filled(),
                    )))
                    .map_err(pe)?;
                for bound in [lo, hi] {
                    chart
                        .draw_series(std::iter::once(DashedPathElement::new(
                            vec![(t0, bound), (t1, bound)],
                            6,
                            4,
                            RGBColor(40, 120, 60).stroke_width(2),
                        )))
                        .map_err(pe)?;
                }
                for (a, s) in lines {
                    let color = agent_color(self.info.drawn_agents[*a]);
                    for seg in segments(s) {
                        chart
                            .draw_series(LineSeries::new(seg, color.stroke_width(2)))
                            .map_err(pe)?;
                    }
                }
                chart
                    .draw_series(outside.iter().map(|&t| {
                        PathElement::new(
                            vec![(t, yr.start), (t, yr.start + rug)],
                            RED.stroke_width(1),
                        )
                    }))
                    .map_err(pe)?;
            }
        }
        let mut items = agent_legend(self.info, self.runs, false);
        items.push(LegendItem::Header("Scheduling".into()));
        items.push(LegendItem::ThetaBox);
        items.push(LegendItem::Outside);
        draw_legend(&legend, &items)
    }
}
