//! The per-step violation rate against ε.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// Draws the per-step violation rate (in %) of every controller against k, with the allowed rate
/// 100·ε (dashed), the optional binomial band (dotted) and the start of a persistent disturbance
/// (vertical dashed grey line; not drawn when it lies beyond the last step).
pub fn write_violation(path: &Path, data: &FigureData) -> Result<(), PlotError> {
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
    let styles = series_styles(&data.controllers);
    let last_k = data
        .controllers
        .iter()
        .map(|c| c.violation_rate_any.len().saturating_sub(1))
        .max()
        .unwrap_or(0);
    let x_hi = (last_k as f64).max(1.0);
    let disturbance = data.disturbance_step.filter(|&k| k <= last_k);

    let mut entries: Vec<Entry> = data
        .controllers
        .iter()
        .zip(&styles)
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
    if let Some(k) = disturbance {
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
    let legend_w = legend_width(&entries);
    let width = 920 + legend_w;
    let height = 720;
    let title = fig_title(&data.title, "per-step state-constraint violation rate");

    render(path, (width, height), |root| {
        let (title_area, rest) = root.split_vertically(56);
        draw_title(&title_area, &title)?;
        let (plot_area, legend_area) = rest.split_horizontally(width - legend_w);
        let mut chart = ChartBuilder::on(&plot_area)
            .margin(14)
            .margin_right(24)
            .x_label_area_size(56)
            .y_label_area_size(76)
            .build_cartesian_2d(0.0..x_hi, 0.0..100.0)
            .pe()?;
        chart
            .configure_mesh()
            .x_desc("k")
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
        let eps = 100.0 * data.epsilon;
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(0.0, eps), (x_hi, eps)],
                9,
                5,
                CONSTRAINT_RED.stroke_width(2),
            )))
            .pe()?;
        if let Some(b) = data.epsilon_band {
            let b = (100.0 * b).min(100.0);
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    vec![(0.0, b), (x_hi, b)],
                    2,
                    4,
                    CONSTRAINT_RED.mix(0.8).stroke_width(2),
                )))
                .pe()?;
        }
        if let Some(k) = disturbance {
            let k = k as f64;
            chart
                .draw_series(std::iter::once(DashedPathElement::new(
                    vec![(k, 0.0), (k, 100.0)],
                    6,
                    4,
                    MARKER_GREY.stroke_width(2),
                )))
                .pe()?;
            let right = k < 0.7 * x_hi;
            let (dx, h) = if right {
                (6, HPos::Left)
            } else {
                (-6, HPos::Right)
            };
            let style = TextStyle::from((FONT, 17).into_font())
                .color(&MARKER_GREY)
                .pos(Pos::new(h, VPos::Top));
            chart
                .draw_series(std::iter::once(
                    EmptyElement::at((k, 100.0))
                        + Text::new("persistent disturbance".to_string(), (dx, 6), style),
                ))
                .pe()?;
        }
        for (c, s) in data.controllers.iter().zip(&styles) {
            let pts: Vec<(f64, f64)> = c
                .violation_rate_any
                .iter()
                .enumerate()
                .map(|(k, &v)| (k as f64, 100.0 * v))
                .collect();
            for seg in finite_segments(&pts) {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        seg,
                        s.color.stroke_width(2),
                    )))
                    .pe()?;
            }
            let every = pts.len().div_ceil(50).max(1);
            let marks: Vec<(f64, f64)> = pts
                .iter()
                .step_by(every)
                .copied()
                .filter(|p| p.1.is_finite())
                .collect();
            draw_markers(
                &mut chart,
                &marks,
                s.marker,
                4.0,
                s.color.filled(),
                WHITE.stroke_width(1),
            )?;
        }
        draw_legend_column(&legend_area, &entries)?;
        Ok(())
    })
}
