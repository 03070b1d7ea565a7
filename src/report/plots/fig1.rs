//! The paper's Fig. 1: state trajectories per controller and state.

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// The colour of the setpoint line on output panels.
const SETPOINT_BLACK: RGBColor = RGBColor(20, 20, 20);

/// The realization counts of the title: (K drawn, N in the study). N is the study's total
/// when known, else the number kept.
fn run_counts(data: &FigureData) -> (usize, usize) {
    let drawn = data
        .controllers
        .iter()
        .map(|c| shown_runs(c.runs.len()).len())
        .max()
        .unwrap_or(0);
    let kept = data
        .controllers
        .iter()
        .map(|c| c.kept_runs.max(c.runs.len()))
        .max()
        .unwrap_or(0);
    let total = if data.total_runs > 0 {
        data.total_runs
    } else {
        kept
    };
    (drawn, total.max(drawn))
}

/// The title's account of what is drawn: "K of N realizations shown (thin), mean of all N
/// (thick)".
fn runs_phrase(drawn: usize, total: usize) -> String {
    let of = if total == 1 {
        "1 realization".to_string()
    } else {
        format!("{total} realizations")
    };
    if drawn == 0 {
        format!("0 of {of} shown (none kept), mean of all {total}")
    } else {
        format!("{drawn} of {of} shown (thin), mean of all {total} (thick)")
    }
}

/// The per-state y-range shared by every controller's panel of that state, so that the rows
/// can be compared: the drawn realizations, the means, the setpoints of the outputs on that
/// state and the single-state constraint bounds (with room for their labels).
fn shared_range(data: &FigureData, state: usize) -> Result<(f64, f64), PlotError> {
    let mut span = Span::new();
    for c in &data.controllers {
        for r in shown_runs(c.runs.len()) {
            if let Some(v) = c.runs.get(r).and_then(|run| run.get(state)) {
                v.iter().for_each(|&x| span.add(x));
            }
        }
        if let Some(m) = c.mean.get(state) {
            m.iter().for_each(|&x| span.add(x));
        }
    }
    if span.is_empty() {
        return Err(PlotError::Invalid(format!(
            "no controller has a finite value of {}",
            state_name(data, state)
        )));
    }
    for o in data.outputs.iter().filter(|o| o.state == Some(state)) {
        o.setpoint.iter().for_each(|&x| span.add(x));
    }
    // A bound far from the data (more than twice the data's span away) would flatten every
    // trajectory into a line; it is left off the scale, and the caption says so.
    let data_span = span;
    let bounds: Vec<(f64, bool)> = state_bounds(data, state)
        .into_iter()
        .filter(|&(b, _)| bound_in_scale(data_span, b))
        .collect();
    bounds.iter().for_each(|(b, _)| span.add(*b));
    // Room for each bound's label on its infeasible side.
    let room = 0.12 * (span.hi - span.lo).max(1e-9 * span.hi.abs().max(1.0));
    for &(b, upper) in &bounds {
        span.add(if upper { b + room } else { b - room });
    }
    span.padded(0.05)
}

/// Whether a constraint bound `b` is close enough to the data's range to be drawn (within
/// twice the data's span of it).
fn bound_in_scale(data: Span, b: f64) -> bool {
    let w = (data.hi - data.lo).max(1e-9 * data.hi.abs().max(data.lo.abs()).max(1.0));
    b >= data.lo - 2.0 * w && b <= data.hi + 2.0 * w
}

/// A bound of a constraint on one state: (bound, is upper bound).
type Bound = (f64, bool);

/// The bounds of the state constraints on `state` alone: (bound, is upper bound).
fn state_bounds(data: &FigureData, state: usize) -> Vec<(f64, bool)> {
    data.state_constraints
        .iter()
        .filter_map(single_bound)
        .filter(|(i, _, _)| *i == state)
        .map(|(_, b, up)| (b, up))
        .collect()
}

/// Draws the paper's Fig. 1: one row per controller, one column per state (x1, x2; the first two
/// states when there are more), each panel with the kept realizations as thin light lines (at
/// most 200, evenly spread), the mean over all realizations as a thick line, the bound of every
/// state constraint on that state alone as a dashed red line and, where an output equals the
/// state, its setpoint and the mean-output offset. All panels of a state share one y-range.
/// Without kept realizations only the means are drawn.
pub fn fig1_svg(data: &FigureData) -> Result<String, PlotError> {
    let dims = validate(data)?;
    let styles = series_styles(&data.controllers);
    let rows = data.controllers.len();
    let cols = dims.iter().map(|d| d.n_states.min(2)).max().unwrap_or(1);
    let ranges = (0..cols)
        .map(|i| shared_range(data, i))
        .collect::<Result<Vec<_>, _>>()?;
    let width: u32 = if cols >= 2 { 1200 } else { 760 };
    let title_h: u32 = 56;
    let strip_h: u32 = 72;
    let row_h: u32 = 330;
    let missing = non_finite_count(data);
    let foot_h: u32 = if missing > 0 { 30 } else { 0 };
    let height = (title_h + strip_h + foot_h)
        .saturating_add(row_h.saturating_mul(u32::try_from(rows).unwrap_or(u32::MAX)));
    let (drawn, total) = run_counts(data);
    let title = fig_title(&data.title, &runs_phrase(drawn, total));
    let has_setpoint = data
        .outputs
        .iter()
        .any(|o| o.state.is_some_and(|i| i < cols) && !o.setpoint.is_empty());

    render_svg((width, height), |root| {
        let (title_area, rest) = root.split_vertically(title_h);
        draw_title(&title_area, &title)?;
        let (strip, rest) = rest.split_vertically(strip_h);
        let (grid, foot) = rest.split_vertically(height - title_h - strip_h - foot_h);
        let (strip_a, strip_b) = strip.split_vertically(strip_h / 2);
        draw_legend_row(&strip_a, &controller_entries(data, &styles))?;
        draw_legend_row(&strip_b, &line_entries(data, has_setpoint))?;

        let panels = grid.split_evenly((rows, cols));
        for (ci, c) in data.controllers.iter().enumerate() {
            let shown = shown_runs(c.runs.len());
            for (state, &range) in ranges.iter().enumerate() {
                let Some(panel) = panels.get(ci * cols + state) else {
                    continue;
                };
                if state < dims[ci].n_states {
                    let panel_data = Panel {
                        c,
                        style: styles[ci],
                        state,
                        shown: &shown,
                        range,
                    };
                    draw_state_panel(panel, data, &panel_data)?;
                }
            }
        }
        if missing > 0 {
            draw_note(&foot, &non_finite_note(missing))?;
        }
        Ok(())
    })
}

/// The first legend row: the controllers. The swatches are drawn exactly as the panels draw
/// the lines: the controller's light colour for the realizations over its dark shade for the
/// mean.
fn controller_entries(data: &FigureData, styles: &[SeriesStyle]) -> Vec<Entry> {
    data.controllers
        .iter()
        .zip(styles)
        .map(|(c, s)| {
            Entry::new(
                Sample::RunsAndMean {
                    runs: s.color,
                    mean: darken(s.color, MEAN_SHADE),
                },
                c.label.clone(),
            )
        })
        .collect()
}

/// The second legend row: the state constraint, the setpoint (when one is drawn) and the
/// persistent disturbance (when it starts within the steps drawn).
fn line_entries(data: &FigureData, has_setpoint: bool) -> Vec<Entry> {
    let mut strip_entries = vec![Entry::new(
        Sample::Line {
            color: CONSTRAINT_RED.mix(1.0),
            width: 2,
            dash: Some((9, 5)),
            halo: false,
        },
        "state constraint",
    )];
    if has_setpoint {
        strip_entries.push(Entry::new(
            Sample::Line {
                color: SETPOINT_BLACK.mix(1.0),
                width: 2,
                dash: Some((3, 3)),
                halo: false,
            },
            "setpoint of the output",
        ));
    }
    let last_k = data
        .controllers
        .iter()
        .map(|c| c.mean.first().map_or(0, Vec::len).saturating_sub(1))
        .max()
        .unwrap_or(0);
    if let Some(k) = data.disturbance_step.filter(|&k| k <= last_k) {
        strip_entries.push(Entry::new(
            Sample::Line {
                color: MARKER_GREY.mix(1.0),
                width: 1,
                dash: Some((6, 4)),
                halo: false,
            },
            format!("persistent disturbance from k = {k}"),
        ));
    }
    strip_entries
}

// ---------------------------------------------------------------------------------------------
// Figure 1 panels

/// The realizations drawn: all up to [`MAX_RUNS_SHOWN`], else every ⌈N/200⌉-th.
pub(crate) fn shown_runs(n: usize) -> Vec<usize> {
    if n <= MAX_RUNS_SHOWN {
        (0..n).collect()
    } else {
        (0..n).step_by(n.div_ceil(MAX_RUNS_SHOWN)).collect()
    }
}

/// What one panel of Fig. 1 draws.
struct Panel<'a> {
    c: &'a ControllerSeries,
    style: SeriesStyle,
    state: usize,
    shown: &'a [usize],
    /// The y-range shared by the panels of this state.
    range: (f64, f64),
}

/// Draws one panel of Fig. 1: state `p.state` of controller `p.c`.
fn draw_state_panel(panel: &Root<'_>, data: &FigureData, p: &Panel<'_>) -> Result<(), PlotError> {
    let (c, style, state) = (p.c, p.style, p.state);
    let mean = c.mean.get(state).map(Vec::as_slice).unwrap_or(&[]);
    let len = mean.len();
    let x_hi = (len.saturating_sub(1) as f64).max(1.0);
    let (y0, y1) = p.range;
    let (bounds, off): (Vec<Bound>, Vec<Bound>) = state_bounds(data, state)
        .into_iter()
        .partition(|&(b, _)| b >= y0 && b <= y1);
    let view = PanelView {
        p,
        mean,
        x_hi,
        y0,
        y1,
        dark: darken(style.color, MEAN_SHADE),
    };
    let mut chart = panel_chart(panel, data, &view, &off)?;
    draw_realizations(&mut chart, &view)?;

    // Disturbance marker.
    if let Some(k) = data.disturbance_step.filter(|&k| k < len) {
        let k = k as f64;
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(k, y0), (k, y1)],
                6,
                4,
                MARKER_GREY.stroke_width(1),
            )))
            .pe()?;
    }

    // Constraint bounds (lines now, labels last so that they stay on top).
    for &(b, _) in &bounds {
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(0.0, b), (x_hi, b)],
                9,
                5,
                CONSTRAINT_RED.stroke_width(2),
            )))
            .pe()?;
    }
    draw_panel_mean(&mut chart, &view)?;
    draw_panel_outputs(&mut chart, data, &view)?;
    draw_bound_labels(&mut chart, &view, &bounds)
}

/// One panel's data and scale, shared by the steps that draw it.
struct PanelView<'a> {
    /// What the panel draws.
    p: &'a Panel<'a>,
    /// The mean of the panel's state per step.
    mean: &'a [f64],
    /// The last step on the k axis (at least 1).
    x_hi: f64,
    /// The bottom of the y-range.
    y0: f64,
    /// The top of the y-range.
    y1: f64,
    /// The controller's dark shade, of the mean and of its offset label.
    dark: RGBColor,
}

/// The panel's chart with its caption (naming the bounds `off` that lie off the scale), axes
/// and grid drawn.
fn panel_chart<'a, 'b>(
    panel: &'a Root<'b>,
    data: &FigureData,
    view: &PanelView<'_>,
    off: &[Bound],
) -> Result<Chart<'a, 'b>, PlotError> {
    let (c, state) = (view.p.c, view.p.state);
    let (x_hi, y0, y1) = (view.x_hi, view.y0, view.y1);
    let fmt_y = move |v: &f64| fmt_axis(*v, y1 - y0);
    let mut caption = format!("{}: {}", c.label, state_name(data, state));
    if !off.is_empty() {
        let list: Vec<String> = off
            .iter()
            .map(|&(b, up)| {
                format!(
                    "x{} {} {}",
                    state + 1,
                    if up { "≤" } else { "≥" },
                    fmt_num(b)
                )
            })
            .collect();
        caption.push_str(&format!(" ({} off scale)", list.join(", ")));
    }
    let y_desc = state_axis_label(data, state);
    let mut chart = ChartBuilder::on(panel)
        .caption(caption, (FONT, 22))
        .margin(10)
        .margin_right(22)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_hi, y0..y1)
        .pe()?;
    chart
        .configure_mesh()
        .x_desc("time step k")
        .y_desc(y_desc)
        .axis_desc_style((FONT, 20))
        .label_style((FONT, 16))
        .bold_line_style(GRID_GREY)
        .light_line_style(TRANSPARENT)
        .x_labels(k_labels(x_hi).min(9))
        .y_labels(7)
        .x_label_formatter(&fmt_k)
        .y_label_formatter(&fmt_y)
        .draw()
        .pe()?;
    Ok(chart)
}

/// The drawn realizations as thin light lines.
fn draw_realizations(chart: &mut Chart<'_, '_>, view: &PanelView<'_>) -> Result<(), PlotError> {
    let (c, state) = (view.p.c, view.p.state);
    let thin = view.p.style.color.mix(0.15).stroke_width(1);
    let mut lines = Vec::new();
    for &r in view.p.shown {
        if let Some(v) = c.runs.get(r).and_then(|run| run.get(state)) {
            let pts: Vec<(f64, f64)> = v.iter().enumerate().map(|(k, &x)| (k as f64, x)).collect();
            lines.extend(finite_segments(&pts));
        }
    }
    chart
        .draw_series(lines.into_iter().map(|seg| PathElement::new(seg, thin)))
        .pe()?;
    Ok(())
}

/// The mean: a white halo, then a thick darker line (a lone finite point as a marker).
fn draw_panel_mean(chart: &mut Chart<'_, '_>, view: &PanelView<'_>) -> Result<(), PlotError> {
    let pts: Vec<(f64, f64)> = view
        .mean
        .iter()
        .enumerate()
        .map(|(k, &x)| (k as f64, x))
        .collect();
    let dark = view.dark;
    for seg in finite_segments(&pts) {
        chart
            .draw_series(std::iter::once(PathElement::new(
                seg.clone(),
                WHITE.mix(0.85).stroke_width(6),
            )))
            .pe()?;
        if seg.len() == 1 {
            draw_markers(
                chart,
                &seg,
                Marker::Circle,
                4.0,
                dark.filled(),
                WHITE.stroke_width(1),
            )?;
        }
        chart
            .draw_series(std::iter::once(PathElement::new(seg, dark.stroke_width(3))))
            .pe()?;
    }
    Ok(())
}

/// The outputs equal to this state: the setpoint (step line) and the mean-output offset, the
/// number the controllers are compared by (stochastic and nominal MPC keep one under a
/// persistent disturbance, DS-RMPC does not).
fn draw_panel_outputs(
    chart: &mut Chart<'_, '_>,
    data: &FigureData,
    view: &PanelView<'_>,
) -> Result<(), PlotError> {
    for (j, o) in data.outputs.iter().enumerate() {
        if o.state != Some(view.p.state) || o.setpoint.is_empty() {
            continue;
        }
        let mut pts = Vec::with_capacity(2 * o.setpoint.len());
        for (k, &s) in o.setpoint.iter().enumerate() {
            if k > 0 {
                pts.push((k as f64, o.setpoint[k - 1]));
            }
            pts.push((k as f64, s));
        }
        for seg in finite_segments(&pts) {
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    seg,
                    3,
                    3,
                    SETPOINT_BLACK.stroke_width(2),
                )))
                .pe()?;
        }
        if let Some(off) = view.p.c.mean_output_offset.get(j).filter(|v| v.is_finite()) {
            draw_offset_label(chart, view, &o.name, *off)?;
        }
    }
    Ok(())
}

/// The mean-output offset `off` of output `name`, on a white box at the right, in the vertical
/// half away from the mean's tail, so that it hides no data.
fn draw_offset_label(
    chart: &mut Chart<'_, '_>,
    view: &PanelView<'_>,
    name: &str,
    off: f64,
) -> Result<(), PlotError> {
    let (x_hi, y0, y1) = (view.x_hi, view.y0, view.y1);
    let text = format!("{}: mean offset {:+.4}", xml_safe(name), off);
    let ts = TextStyle::from((FONT, 18).into_font())
        .color(&view.dark)
        .pos(Pos::new(HPos::Right, VPos::Bottom));
    let tw = text_width(&text, 18.0, false).round() as i32;
    let tail = view.mean.iter().rev().take(10).filter(|v| v.is_finite());
    let (sum, cnt) = tail.fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
    let low = cnt > 0 && sum / (cnt as f64) < 0.5 * (y0 + y1);
    let at_y = if low {
        y0 + 0.6 * (y1 - y0)
    } else {
        y0 + 0.12 * (y1 - y0)
    };
    chart
        .draw_series(std::iter::once(
            EmptyElement::at((x_hi, at_y))
                + Rectangle::new([(-10 - tw, -26), (-2, -3)], WHITE.mix(0.85).filled())
                + Text::new(text, (-6, -6), ts),
        ))
        .pe()?;
    Ok(())
}

/// The number of points (drawn realizations and mean) at steps k0..=k1 that lie beside the
/// line of `bound` on its label's side, within `label_h` of it.
fn points_beside(view: &PanelView<'_>, bound: Bound, label_h: f64, k0: f64, k1: f64) -> usize {
    let (b, upper) = bound;
    let side = |y: f64| {
        if upper {
            y >= b && y <= b + label_h
        } else {
            y <= b && y >= b - label_h
        }
    };
    let mut n = 0usize;
    let mut count = |v: &[f64]| {
        for (k, &y) in v.iter().enumerate() {
            let k = k as f64;
            if k >= k0 && k <= k1 && side(y) {
                n += 1;
            }
        }
    };
    for &r in view.p.shown {
        if let Some(v) = view.p.c.runs.get(r).and_then(|run| run.get(view.p.state)) {
            count(v);
        }
    }
    count(view.mean);
    n
}

/// The constraint labels on a white box, at the end (left or right) where fewer points lie
/// beside the line on the label's side.
fn draw_bound_labels(
    chart: &mut Chart<'_, '_>,
    view: &PanelView<'_>,
    bounds: &[Bound],
) -> Result<(), PlotError> {
    let (x_hi, y0, y1) = (view.x_hi, view.y0, view.y1);
    let (_, ph) = chart.plotting_area().dim_in_pixel();
    let label_h = 24.0 * (y1 - y0) / f64::from(ph.max(1));
    for &(b, upper) in bounds {
        let rel = if upper { "≤" } else { "≥" };
        let label = format!("x{} {rel} {}", view.p.state + 1, fmt_num(b));
        let near = |k0: f64, k1: f64| points_beside(view, (b, upper), label_h, k0, k1);
        let left = near(0.0, 0.22 * x_hi) < near(0.78 * x_hi, x_hi);
        let tw = text_width(&label, 18.0, false).round() as i32;
        let th = 17;
        let (x_at, x_text, hpos, bx0, bx1) = if left {
            (0.0, 6, HPos::Left, 2, 10 + tw)
        } else {
            (x_hi, -6, HPos::Right, -10 - tw, -2)
        };
        // Upper bounds: the label goes above the line (infeasible side), lower bounds below.
        let (dy, vpos, by0, by1) = if upper {
            (-4, VPos::Bottom, -6 - th, -3)
        } else {
            (4, VPos::Top, 3, 6 + th)
        };
        let ts = TextStyle::from((FONT, 18).into_font())
            .color(&CONSTRAINT_RED)
            .pos(Pos::new(hpos, vpos));
        chart
            .draw_series(std::iter::once(
                EmptyElement::at((x_at, b))
                    + Rectangle::new([(bx0, by0), (bx1, by1)], WHITE.mix(0.85).filled())
                    + Text::new(label, (x_text, dy), ts),
            ))
            .pe()?;
    }
    Ok(())
}
