//! The paper's Fig. 1: state trajectories per controller and state.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// Draws the paper's Fig. 1: one row per controller, one column per state (x1, x2; the first two
/// states when there are more), each panel with every realization as a thin light line (at most
/// 200, every ⌈N/200⌉-th, when there are more), the mean as a thick line and the bound of every
/// state constraint on that state alone as a dashed red line.
pub fn write_fig1(path: &Path, data: &FigureData) -> Result<(), PlotError> {
    let dims = validate(data)?;
    let styles = series_styles(&data.controllers);
    let rows = data.controllers.len();
    let cols = dims.iter().map(|d| d.n_states.min(2)).max().unwrap_or(1);
    let width: u32 = if cols >= 2 { 1200 } else { 700 };
    let title_h: u32 = 56;
    let strip_h: u32 = 40;
    let row_h: u32 = 330;
    let height = (title_h + strip_h)
        .saturating_add(row_h.saturating_mul(u32::try_from(rows).unwrap_or(u32::MAX)));
    let title = fig_title(&data.title, "state trajectories of all realizations");

    render(path, (width, height), |root| {
        let (title_area, rest) = root.split_vertically(title_h);
        draw_title(&title_area, &title)?;
        let (strip, grid) = rest.split_vertically(strip_h);
        let mut strip_entries = vec![
            Entry::new(
                Sample::Line {
                    color: MARKER_GREY.mix(0.6),
                    width: 1,
                    dash: None,
                    halo: false,
                },
                "realizations (thin, light)",
            ),
            Entry::new(
                Sample::Line {
                    color: RGBColor(60, 60, 60).mix(1.0),
                    width: 3,
                    dash: None,
                    halo: false,
                },
                "mean over realizations (thick)",
            ),
            Entry::new(
                Sample::Line {
                    color: CONSTRAINT_RED.mix(1.0),
                    width: 2,
                    dash: Some((9, 5)),
                    halo: false,
                },
                "state constraint",
            ),
        ];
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
        draw_legend_row(&strip, &strip_entries)?;

        let panels = grid.split_evenly((rows, cols));
        for (ci, c) in data.controllers.iter().enumerate() {
            let shown = shown_runs(c.runs.len());
            for state in 0..cols {
                let Some(panel) = panels.get(ci * cols + state) else {
                    continue;
                };
                if state < dims[ci].n_states {
                    draw_state_panel(panel, data, c, styles[ci], state, &shown)?;
                }
            }
        }
        Ok(())
    })
}

// ---------------------------------------------------------------------------------------------
// Figure 1 panels

/// The realizations drawn: all up to [`MAX_RUNS_SHOWN`], else every ⌈N/200⌉-th.
pub(super) fn shown_runs(n: usize) -> Vec<usize> {
    if n <= MAX_RUNS_SHOWN {
        (0..n).collect()
    } else {
        (0..n).step_by(n.div_ceil(MAX_RUNS_SHOWN)).collect()
    }
}

/// Draws one panel of Fig. 1: state `state` of controller `c`.
pub(super) fn draw_state_panel(
    panel: &Root<'_>,
    data: &FigureData,
    c: &ControllerSeries,
    style: SeriesStyle,
    state: usize,
    shown: &[usize],
) -> Result<(), PlotError> {
    let mean = c.mean.get(state).map(Vec::as_slice).unwrap_or(&[]);
    let len = mean.len();
    let x_hi = (len.saturating_sub(1) as f64).max(1.0);
    let bounds: Vec<(f64, bool)> = data
        .state_constraints
        .iter()
        .filter_map(single_bound)
        .filter(|(i, _, _)| *i == state)
        .map(|(_, b, up)| (b, up))
        .collect();

    let mut span = Span::new();
    for &r in shown {
        if let Some(v) = c.runs.get(r).and_then(|run| run.get(state)) {
            v.iter().for_each(|&x| span.add(x));
        }
    }
    mean.iter().for_each(|&x| span.add(x));
    if span.is_empty() {
        return Err(PlotError::Invalid(format!(
            "controller '{}' has no finite value of x{}",
            c.name,
            state + 1
        )));
    }
    bounds.iter().for_each(|(b, _)| span.add(*b));
    // Room for each bound's label on its infeasible side.
    let room = 0.12 * (span.hi - span.lo).max(1e-9 * span.hi.abs().max(1.0));
    for &(b, upper) in &bounds {
        span.add(if upper { b + room } else { b - room });
    }
    let (y0, y1) = span.padded(0.05)?;
    let fmt_y = move |v: &f64| fmt_axis(*v, y1 - y0);

    let n_runs = c.runs.len();
    let caption = if shown.len() < n_runs {
        format!(
            "{}: x{} ({} of {} shown)",
            c.label,
            state + 1,
            shown.len(),
            n_runs
        )
    } else if n_runs == 1 {
        format!("{}: x{} (1 realization)", c.label, state + 1)
    } else {
        format!("{}: x{} ({} realizations)", c.label, state + 1, n_runs)
    };
    let y_desc = format!("x{}", state + 1);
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
        .x_desc("k")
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

    // Realizations.
    let thin = style.color.mix(0.15).stroke_width(1);
    let mut lines = Vec::new();
    for &r in shown {
        if let Some(v) = c.runs.get(r).and_then(|run| run.get(state)) {
            let pts: Vec<(f64, f64)> = v.iter().enumerate().map(|(k, &x)| (k as f64, x)).collect();
            lines.extend(finite_segments(&pts));
        }
    }
    chart
        .draw_series(lines.into_iter().map(|seg| PathElement::new(seg, thin)))
        .pe()?;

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

    // Mean: white halo, then a thick darker line.
    let pts: Vec<(f64, f64)> = mean
        .iter()
        .enumerate()
        .map(|(k, &x)| (k as f64, x))
        .collect();
    let dark = darken(style.color, 0.7);
    for seg in finite_segments(&pts) {
        chart
            .draw_series(std::iter::once(PathElement::new(
                seg.clone(),
                WHITE.mix(0.85).stroke_width(6),
            )))
            .pe()?;
        if seg.len() == 1 {
            draw_markers(
                &mut chart,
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
    // Constraint labels on a white box, at the end (left or right) where fewer points lie
    // beside the line on the label's side.
    let (_, ph) = chart.plotting_area().dim_in_pixel();
    let label_h = 24.0 * (y1 - y0) / f64::from(ph.max(1));
    for &(b, upper) in &bounds {
        let rel = if upper { "≤" } else { "≥" };
        let label = format!("x{} {rel} {}", state + 1, fmt_num(b));
        let near = |k0: f64, k1: f64| {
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
            for &r in shown {
                if let Some(v) = c.runs.get(r).and_then(|run| run.get(state)) {
                    count(v);
                }
            }
            count(mean);
            n
        };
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
