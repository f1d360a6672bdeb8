//! Styled lines and the legend column.

use super::*;

/// One agent's polyline of one run: `(estimator, agent, points)`.
pub(super) type AgentLine = (EstimatorKind, usize, Vec<(f64, f64)>);

/// How one sweep panel reads its value out of a point.
pub(super) type SweepValue = Box<dyn Fn(&SweepPoint) -> Option<f64>>;

pub(super) type F64Chart<'a, DB> =
    ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Draws a polyline in the estimator's line style and the given color.
pub(super) fn draw_styled<DB: DrawingBackend>(
    chart: &mut F64Chart<'_, DB>,
    points: &[(f64, f64)],
    est: EstimatorKind,
    color: RGBColor,
) -> Result<()> {
    for seg in segments(points) {
        match est {
            EstimatorKind::Zoh => {
                chart
                    .draw_series(LineSeries::new(seg, color.mix(0.45).stroke_width(5)))
                    .map_err(pe)?;
            }
            EstimatorKind::Ole => {
                chart
                    .draw_series(std::iter::once(DashedPathElement::new(
                        seg,
                        10,
                        6,
                        color.stroke_width(2),
                    )))
                    .map_err(pe)?;
            }
            EstimatorKind::Cle => {
                chart
                    .draw_series(std::iter::once(DashedPathElement::new(
                        seg,
                        2,
                        4,
                        color.stroke_width(2),
                    )))
                    .map_err(pe)?;
            }
            other => return Err(no_line_style(other)),
        }
    }
    Ok(())
}

/// One line of the legend column.
pub(super) enum LegendItem {
    /// A bold-ish heading.
    Header(String),
    /// A solid line in an agent color.
    Agent(usize),
    /// A sample of the estimator's line style.
    Estimator(EstimatorKind),
    /// Start marker (hollow circle).
    Start,
    /// End marker (filled circle).
    End,
    /// Target formation marker (hollow square).
    Target,
    /// A graph edge (dashed gray).
    Edge,
    /// The scheduling box Θ (shaded, dashed bounds).
    ThetaBox,
    /// A step where some θ lay outside Θ (red tick).
    Outside,
    /// Plain text.
    Note(String),
}

/// Size: about 115 lines: one `match` arm per kind of legend entry, each drawing its own
/// small glyph; the arms share the cursor and the font.
pub(super) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    items: &[LegendItem],
) -> Result<()> {
    let step = 25;
    let mut y = 30;
    let (x0, x1, xt) = (10, 52, 60);
    for item in items {
        let mid = y + LEGEND_SIZE as i32 / 2;
        match item {
            LegendItem::Header(s) => {
                area.draw(&Text::new(s.clone(), (x0, y), font(LEGEND_SIZE + 1)))
                    .map_err(pe)?;
            }
            LegendItem::Agent(i) => {
                area.draw(&PathElement::new(
                    vec![(x0, mid), (x1, mid)],
                    agent_color(*i).stroke_width(3),
                ))
                .map_err(pe)?;
                area.draw(&Text::new(
                    format!("agent {}", i + 1),
                    (xt, y),
                    font(LEGEND_SIZE),
                ))
                .map_err(pe)?;
            }
            LegendItem::Estimator(e) => {
                let pts = vec![(x0, mid), (x1, mid)];
                let c = RGBColor(40, 40, 40);
                match e {
                    EstimatorKind::Zoh => area
                        .draw(&PathElement::new(pts, c.mix(0.45).stroke_width(5)))
                        .map_err(pe)?,
                    EstimatorKind::Ole => area
                        .draw(&DashedPathElement::new(pts, 10, 6, c.stroke_width(2)))
                        .map_err(pe)?,
                    EstimatorKind::Cle => area
                        .draw(&DashedPathElement::new(pts, 2, 4, c.stroke_width(2)))
                        .map_err(pe)?,
                    other => return Err(no_line_style(*other)),
                }
                area.draw(&Text::new(label(*e), (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Start => {
                area.draw(&Circle::new(((x0 + x1) / 2, mid), 6, BLACK.stroke_width(2)))
                    .map_err(pe)?;
                area.draw(&Text::new("start", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::End => {
                area.draw(&Circle::new(((x0 + x1) / 2, mid), 6, BLACK.filled()))
                    .map_err(pe)?;
                area.draw(&Text::new("end", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Target => {
                let c = ((x0 + x1) / 2, mid);
                area.draw(&Rectangle::new(
                    [(c.0 - 7, c.1 - 7), (c.0 + 7, c.1 + 7)],
                    BLACK.stroke_width(2),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("target", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Edge => {
                area.draw(&DashedPathElement::new(
                    vec![(x0, mid), (x1, mid)],
                    6,
                    4,
                    RGBColor(150, 150, 150).stroke_width(1),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("graph edge", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::ThetaBox => {
                area.draw(&Rectangle::new(
                    [(x0, mid - 7), (x1, mid + 7)],
                    RGBColor(60, 160, 90).mix(0.12).filled(),
                ))
                .map_err(pe)?;
                area.draw(&DashedPathElement::new(
                    vec![(x0, mid - 7), (x1, mid - 7)],
                    6,
                    4,
                    RGBColor(40, 120, 60).stroke_width(2),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("Θ (box)", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Outside => {
                let c = (x0 + x1) / 2;
                area.draw(&PathElement::new(
                    vec![(c, mid - 8), (c, mid + 8)],
                    RED.stroke_width(2),
                ))
                .map_err(pe)?;
                area.draw(&Text::new("some θ ∉ Θ", (xt, y), font(LEGEND_SIZE)))
                    .map_err(pe)?;
            }
            LegendItem::Note(s) => {
                area.draw(&Text::new(s.clone(), (x0, y), font(LEGEND_SIZE - 2)))
                    .map_err(pe)?;
            }
        }
        y += step;
        if matches!(item, LegendItem::Header(_)) {
            y += 2;
        }
    }
    Ok(())
}

/// Legend items shared by `spatial` and `paths`.
pub(super) fn agent_legend(info: &SimInfo, runs: &[Run<'_>], styles: bool) -> Vec<LegendItem> {
    let mut items = vec![LegendItem::Header("Agents".into())];
    items.extend(
        (0..info.shown).map(|c| LegendItem::Agent(info.drawn_agents.get(c).copied().unwrap_or(c))),
    );
    if info.shown < info.total_agents {
        items.push(LegendItem::Note(format!(
            "({} of {}, spread",
            info.shown, info.total_agents
        )));
        items.push(LegendItem::Note("over the formation)".into()));
    }
    if info.shown == 0 {
        items.push(LegendItem::Note("(no agents)".into()));
    }
    if styles {
        items.push(LegendItem::Header("Estimators".into()));
        let mut kinds: Vec<EstimatorKind> = runs.iter().map(|r| r.estimator).collect();
        kinds.sort();
        kinds.dedup();
        items.extend(kinds.into_iter().map(LegendItem::Estimator));
    }
    items
}
