//! The per-step violation rate against ε.

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// Draws the per-step violation rate (in %) of every controller against k, with the allowed rate
/// 100·ε (dashed), the optional binomial band (dotted) and the start of a persistent disturbance
/// (vertical dashed grey line; not drawn when it lies beyond the last step).
pub fn violation_svg(data: &FigureData) -> Result<String, PlotError> {
    validate_violation(data)?;
    let styles = series_styles(&data.controllers);
    let last_k = data
        .controllers
        .iter()
        .map(|c| c.violation_rate_any.len().saturating_sub(1))
        .max()
        .unwrap_or(0);
    let x_hi = (last_k as f64).max(1.0);
    let disturbance = data.disturbance_step.filter(|&k| k <= last_k);
    let (y_top, off_scale) = violation_scale(data);
    let scene = ViolationScene {
        data,
        styles: &styles,
        x_hi,
        y_top,
        disturbance,
    };
    let entries = violation_legend(&scene);
    let legend_w = legend_width(&entries);
    let width = 920 + legend_w;
    let height = 720;
    let title = fig_title(&data.title, "per-step state-constraint violation rate");

    render_svg((width, height), |root| {
        let (title_area, rest) = root.split_vertically(56);
        draw_title(&title_area, &title)?;
        let (plot_area, legend_area) = rest.split_horizontally(width - legend_w);
        let mut chart = violation_chart(&plot_area, &scene)?;
        draw_reference_lines(&mut chart, &scene)?;
        draw_rates(&mut chart, &scene)?;
        if let Some(note) = &off_scale {
            draw_off_scale_note(&mut chart, note, y_top)?;
        }
        draw_legend_column(&legend_area, &entries)?;
        Ok(())
    })
}

/// What the drawing steps of the violation figure share.
struct ViolationScene<'a> {
    /// The figure's data.
    data: &'a FigureData,
    /// Per controller its colour and marker.
    styles: &'a [SeriesStyle],
    /// The last step on the k axis (at least 1).
    x_hi: f64,
    /// The top of the rate axis, in %.
    y_top: f64,
    /// The start of the persistent disturbance, when it lies within the steps drawn.
    disturbance: Option<usize>,
}

/// Checks what the violation figure needs beyond [`validate`]: every controller's rates, ε a
/// probability and the band finite and non-negative.
fn validate_violation(data: &FigureData) -> Result<(), PlotError> {
    validate(data)?;
    for (ci, c) in data.controllers.iter().enumerate() {
        if c.violation_rate_any.is_empty() {
            return Err(PlotError::Invalid(format!(
                "{}: `violation_rate_any` is empty",
                who(ci, c)
            )));
        }
    }
    if !(data.epsilon.is_finite() && (0.0..=1.0).contains(&data.epsilon)) {
        return Err(PlotError::Invalid(format!(
            "epsilon = {} is not a probability in [0, 1]",
            data.epsilon
        )));
    }
    if let Some(b) = data.epsilon_band {
        if !(b.is_finite() && b >= 0.0) {
            return Err(PlotError::Invalid(format!(
                "epsilon_band = {b} is not a finite non-negative probability"
            )));
        }
    }
    Ok(())
}

/// The legend: the controllers, ε, its band and the disturbance.
fn violation_legend(scene: &ViolationScene<'_>) -> Vec<Entry> {
    let data = scene.data;
    let mut entries: Vec<Entry> = data
        .controllers
        .iter()
        .zip(scene.styles)
        .map(|(c, s)| {
            Entry::new(
                Sample::LineMarker {
                    color: s.color,
                    marker: s.marker,
                },
                c.label.clone(),
            )
        })
        .collect();
    entries.push(Entry::new(
        Sample::Line {
            color: CONSTRAINT_RED.mix(1.0),
            width: 2,
            dash: Some((9, 5)),
            halo: false,
        },
        format!("ε = {}", fmt_pct(100.0 * data.epsilon)),
    ));
    if let Some(b) = data.epsilon_band {
        entries.push(Entry::new(
            Sample::Line {
                color: CONSTRAINT_RED.mix(0.8),
                width: 2,
                dash: Some((2, 4)),
                halo: false,
            },
            format!("ε + 3σ (binomial) = {}", fmt_pct(100.0 * b)),
        ));
    }
    if let Some(k) = scene.disturbance {
        entries.push(Entry::new(
            Sample::Line {
                color: MARKER_GREY.mix(1.0),
                width: 2,
                dash: Some((6, 4)),
                halo: false,
            },
            format!("persistent disturbance (k = {k})"),
        ));
    }
    entries
}

/// The chart of steps 0..=x_hi against rates 0..=y_top in `area`, with its axes and grid drawn.
fn violation_chart<'a, 'b>(
    area: &'a Root<'b>,
    scene: &ViolationScene<'_>,
) -> Result<Chart<'a, 'b>, PlotError> {
    let (x_hi, y_top) = (scene.x_hi, scene.y_top);
    let mut chart = ChartBuilder::on(area)
        .margin(14)
        .margin_right(24)
        .x_label_area_size(56)
        .y_label_area_size(76)
        .build_cartesian_2d(0.0..x_hi, 0.0..y_top)
        .pe()?;
    chart
        .configure_mesh()
        .x_desc("time step k")
        .y_desc("violation rate [%]")
        .axis_desc_style((FONT, 21))
        .label_style((FONT, 17))
        .bold_line_style(GRID_GREY)
        .light_line_style(TRANSPARENT)
        .x_labels(k_labels(x_hi))
        .y_labels(11)
        .x_label_formatter(&fmt_k)
        .y_label_formatter(&fmt_tick)
        .draw()
        .pe()?;
    Ok(chart)
}

/// The lines of ε, of its band (capped at the top of the scale) and of the disturbance's start.
fn draw_reference_lines(
    chart: &mut Chart<'_, '_>,
    scene: &ViolationScene<'_>,
) -> Result<(), PlotError> {
    let (x_hi, y_top) = (scene.x_hi, scene.y_top);
    let eps = 100.0 * scene.data.epsilon;
    chart
        .draw_series(std::iter::once(DashedPathElement::new(
            vec![(0.0, eps), (x_hi, eps)],
            9,
            5,
            CONSTRAINT_RED.stroke_width(2),
        )))
        .pe()?;
    if let Some(b) = scene.data.epsilon_band {
        let b = (100.0 * b).min(y_top);
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(0.0, b), (x_hi, b)],
                2,
                4,
                CONSTRAINT_RED.mix(0.8).stroke_width(2),
            )))
            .pe()?;
    }
    // The disturbance is named once, in the legend.
    if let Some(k) = scene.disturbance {
        let k = k as f64;
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(k, 0.0), (k, y_top)],
                6,
                4,
                MARKER_GREY.stroke_width(2),
            )))
            .pe()?;
    }
    Ok(())
}

/// Every controller's rates: the line clipped to the scale, and its markers.
fn draw_rates(chart: &mut Chart<'_, '_>, scene: &ViolationScene<'_>) -> Result<(), PlotError> {
    let (x_hi, y_top) = (scene.x_hi, scene.y_top);
    let data = scene.data;
    let cuts = rect_cuts([0.0, x_hi, 0.0, y_top]);
    let n = data.controllers.len();
    for (ci, (c, s)) in data.controllers.iter().zip(scene.styles).enumerate() {
        let pts: Vec<(f64, f64)> = c
            .violation_rate_any
            .iter()
            .enumerate()
            .map(|(k, &v)| (k as f64, 100.0 * v))
            .collect();
        for seg in finite_segments(&pts) {
            // Clipped to the scale: points above it (k = 0) leave the plot at its top.
            let pieces: Vec<Vec<(f64, f64)>> = seg
                .windows(2)
                .filter_map(|w| clip_segment(w[0], w[1], &cuts))
                .map(|(p, q)| vec![p, q])
                .collect();
            chart
                .draw_series(
                    pieces
                        .into_iter()
                        .map(|p| PathElement::new(p, s.color.stroke_width(2))),
                )
                .pe()?;
        }
        let marks: Vec<(f64, f64)> = marker_steps(pts.len(), ci, n)
            .into_iter()
            .filter_map(|k| pts.get(k).copied())
            .filter(|p| p.1.is_finite() && p.1 <= y_top)
            .collect();
        draw_markers(
            chart,
            &marks,
            s.marker,
            5.0,
            s.color.filled(),
            WHITE.stroke_width(1),
        )?;
    }
    Ok(())
}

/// The note on the rates at k = 0 ([`violation_scale`]), on a white box at the top left.
fn draw_off_scale_note(chart: &mut Chart<'_, '_>, note: &str, y_top: f64) -> Result<(), PlotError> {
    let ts = TextStyle::from((FONT, 17).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Left, VPos::Top));
    let tw = text_width(note, 17.0, false).round() as i32;
    chart
        .draw_series(std::iter::once(
            EmptyElement::at((0.0, y_top))
                + Rectangle::new([(4, 4), (tw + 20, 28)], WHITE.mix(0.9).filled())
                + Text::new(note.to_string(), (12, 8), ts),
        ))
        .pe()?;
    Ok(())
}

/// The top of the violation axis (in %) and, when the rates at k = 0 lie above it, the note
/// that says so. At k = 0 every realization starts at the same x(0), so the rate there is 0 or
/// 100% for every controller alike; it says nothing about the controllers and would set the
/// scale for the steps that do, so the scale comes from k ≥ 1, ε and its band.
fn violation_scale(data: &FigureData) -> (f64, Option<String>) {
    let mut top: f64 = 100.0 * data.epsilon;
    if let Some(b) = data.epsilon_band {
        top = top.max(100.0 * b);
    }
    let single_step = data
        .controllers
        .iter()
        .all(|c| c.violation_rate_any.len() <= 1);
    let from = usize::from(!single_step);
    for c in &data.controllers {
        for v in c.violation_rate_any.iter().skip(from) {
            if v.is_finite() {
                top = top.max(100.0 * v);
            }
        }
    }
    let y_top = nice_ceil(1.12 * top).clamp(1.0, 100.0);
    let first: Vec<f64> = data
        .controllers
        .iter()
        .filter_map(|c| c.violation_rate_any.first().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let off = first.iter().any(|v| 100.0 * v > y_top);
    let all_same =
        first.len() == data.controllers.len() && first.iter().all(|v| (v - first[0]).abs() < 1e-12);
    let note = if single_step || first.is_empty() {
        None
    } else if all_same {
        Some(format!(
            "k = 0{}: x(0) violates a state constraint, {} for every controller",
            if off { " (off scale)" } else { "" },
            fmt_pct(100.0 * first[0])
        ))
    } else {
        Some(format!(
            "k = 0{}: x(0) violates a state constraint for some controllers",
            if off { " (off scale)" } else { "" },
        ))
    };
    (y_top, note)
}

/// The smallest of 1, 2, 2.5, 5 × 10^m that is at least `v` (v > 0), else 1.
fn nice_ceil(v: f64) -> f64 {
    if !(v.is_finite() && v > 0.0) {
        return 1.0;
    }
    let m = 10f64.powf(v.log10().floor());
    [1.0, 2.0, 2.5, 5.0, 10.0]
        .iter()
        .map(|f| f * m)
        .find(|c| *c >= v * (1.0 - 1e-12))
        .unwrap_or(10.0 * m)
}

/// The steps that carry series `ci`'s markers (of `n` series, `len` steps): every
/// `max(n, ⌈len/50⌉)`-th step from an offset that differs per series, so that series lying on
/// top of each other (all at 0%) still show every marker shape.
pub(super) fn marker_steps(len: usize, ci: usize, n: usize) -> Vec<usize> {
    let every = n.max(len.div_ceil(50)).max(1);
    let offset = if len > every { ci % every } else { 0 };
    (offset..len).step_by(every).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overlapping_series_get_disjoint_marker_steps() {
        let a = marker_steps(41, 0, 4);
        let b = marker_steps(41, 1, 4);
        assert!(a.iter().all(|k| !b.contains(k)));
        assert_eq!(a[..3], [0, 4, 8]);
        assert_eq!(b[..3], [1, 5, 9]);
        assert_eq!(marker_steps(41, 0, 1).len(), 41);
        assert_eq!(marker_steps(1, 3, 4), vec![0]);
    }

    #[test]
    fn nice_scale() {
        assert_eq!(nice_ceil(11.2), 20.0);
        assert_eq!(nice_ceil(22.4), 25.0);
        assert_eq!(nice_ceil(0.3), 0.5);
        assert_eq!(nice_ceil(100.0), 100.0);
        assert_eq!(nice_ceil(f64::NAN), 1.0);
    }
}
