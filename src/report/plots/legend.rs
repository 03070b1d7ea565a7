//! Legends: a framed column beside a plot or a row under a title.

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// The sample drawn in front of a legend text.
#[derive(Debug, Clone, Copy)]
pub(super) enum Sample {
    /// No sample (a heading).
    None,
    /// A line, optionally dashed (dash, gap) and with a white halo.
    Line {
        color: RGBAColor,
        width: u32,
        dash: Option<(i32, i32)>,
        halo: bool,
    },
    /// A controller in Fig. 1: a thin light line (its realizations) over a thick dark one
    /// (its mean), in the colours the panels use.
    RunsAndMean { runs: RGBColor, mean: RGBColor },
    /// Short vertical ticks (the plan's bounds along the horizon in the phase plane).
    Tick { color: RGBColor },
    /// A line with a marker in the middle.
    LineMarker { color: RGBColor, marker: Marker },
    /// A marker alone, outlined in black.
    Marker { color: RGBColor, marker: Marker },
    /// A semi-transparent filled box.
    Fill { color: RGBColor },
    /// An outlined box, solid or dashed (dash, gap).
    Outline {
        color: RGBColor,
        dash: Option<(u32, u32)>,
    },
    /// A shaded and hatched box.
    Hatch { color: RGBColor },
}

/// One legend row.
#[derive(Debug, Clone)]
pub(super) struct Entry {
    pub(super) sample: Sample,
    pub(super) text: String,
    pub(super) bold: bool,
    pub(super) indent: bool,
}

impl Entry {
    pub(super) fn new(sample: Sample, text: impl Into<String>) -> Self {
        Entry {
            sample,
            text: xml_safe(&text.into()),
            bold: false,
            indent: false,
        }
    }

    pub(super) fn header(text: impl Into<String>) -> Self {
        Entry {
            sample: Sample::None,
            text: xml_safe(&text.into()),
            bold: true,
            indent: false,
        }
    }

    pub(super) fn indented(mut self) -> Self {
        self.indent = true;
        self
    }
}

/// Legend font size (plotters units; the SVG gets size / 1.24).
pub(super) const LEGEND_FONT: f64 = 19.0;
/// Width of a legend sample in pixels.
pub(super) const SAMPLE_W: i32 = 36;

/// A rough width in pixels of a text in a sans-serif font of the given plotters size.
pub(super) fn text_width(text: &str, size: f64, bold: bool) -> f64 {
    let em = size / 1.24;
    let per = if bold { 0.6 } else { 0.55 };
    text.chars().count() as f64 * em * per
}

/// The width of a legend column that holds all entries.
pub(super) fn legend_width(entries: &[Entry]) -> u32 {
    let widest = entries
        .iter()
        .map(|e| {
            let indent = if e.indent { 16.0 } else { 0.0 };
            let sample = if matches!(e.sample, Sample::None) {
                0.0
            } else {
                f64::from(SAMPLE_W) + 10.0
            };
            indent + sample + text_width(&e.text, LEGEND_FONT, e.bold)
        })
        .fold(0.0, f64::max);
    ((widest + 48.0).clamp(220.0, 520.0) / 10.0).ceil() as u32 * 10
}

/// Draws a legend sample with its left end at (x, y) (y is the row's centre).
pub(super) fn draw_sample(
    area: &Root<'_>,
    sample: Sample,
    x: i32,
    y: i32,
) -> Result<(), PlotError> {
    let x1 = x + SAMPLE_W;
    match sample {
        Sample::None => {}
        Sample::Line {
            color,
            width,
            dash,
            halo,
        } => draw_line_sample(area, x, y, color, width, dash, halo)?,
        Sample::RunsAndMean { runs, mean } => {
            area.draw(&PathElement::new(
                vec![(x, y - 6), (x1, y - 6)],
                runs.mix(0.5).stroke_width(2),
            ))
            .pe()?;
            area.draw(&PathElement::new(
                vec![(x, y + 3), (x1, y + 3)],
                mean.stroke_width(4),
            ))
            .pe()?;
        }
        Sample::Tick { color } => {
            for dx in [6, 14, 20, 24, 27, 29] {
                area.draw(&PathElement::new(
                    vec![(x + dx, y - 8), (x + dx, y + 4)],
                    color.stroke_width(2),
                ))
                .pe()?;
            }
        }
        Sample::LineMarker { color, marker } => draw_line_marker_sample(area, x, y, color, marker)?,
        Sample::Marker { color, marker } => {
            let shape = marker_shape(marker, 6.0);
            area.draw(
                &(EmptyElement::at(((x + x1) / 2, y))
                    + Polygon::new(shape.clone(), color.filled())
                    + PathElement::new(closed(shape), BLACK.stroke_width(2))),
            )
            .pe()?;
        }
        Sample::Fill { color } => {
            area.draw(&Rectangle::new(
                [(x + 4, y - 8), (x1 - 4, y + 8)],
                color.mix(0.25).filled(),
            ))
            .pe()?;
        }
        Sample::Outline { color, dash } => draw_outline_sample(area, x, y, color, dash)?,
        Sample::Hatch { color } => draw_hatch_sample(area, x, y, color)?,
    }
    Ok(())
}

/// A [`Sample::Line`] with its left end at (x, y): the line, solid or dashed, over an optional
/// white halo two pixels wider.
fn draw_line_sample(
    area: &Root<'_>,
    x: i32,
    y: i32,
    color: RGBAColor,
    width: u32,
    dash: Option<(i32, i32)>,
    halo: bool,
) -> Result<(), PlotError> {
    let x1 = x + SAMPLE_W;
    if halo {
        area.draw(&PathElement::new(
            vec![(x, y), (x1, y)],
            WHITE.stroke_width(width + 2),
        ))
        .pe()?;
    }
    let style = color.stroke_width(width);
    match dash {
        Some((d, g)) => area
            .draw(&DashedPathElement::new(vec![(x, y), (x1, y)], d, g, style))
            .pe()?,
        None => area
            .draw(&PathElement::new(vec![(x, y), (x1, y)], style))
            .pe()?,
    }
    Ok(())
}

/// A [`Sample::LineMarker`] with its left end at (x, y): the line with the marker, outlined in
/// white, in its middle.
fn draw_line_marker_sample(
    area: &Root<'_>,
    x: i32,
    y: i32,
    color: RGBColor,
    marker: Marker,
) -> Result<(), PlotError> {
    let x1 = x + SAMPLE_W;
    area.draw(&PathElement::new(
        vec![(x, y), (x1, y)],
        color.stroke_width(2),
    ))
    .pe()?;
    let shape = marker_shape(marker, 4.0);
    area.draw(
        &(EmptyElement::at(((x + x1) / 2, y))
            + Polygon::new(shape.clone(), color.filled())
            + PathElement::new(closed(shape), WHITE.stroke_width(1))),
    )
    .pe()?;
    Ok(())
}

/// A [`Sample::Outline`] with its left end at (x, y): a box outline, solid or dashed.
fn draw_outline_sample(
    area: &Root<'_>,
    x: i32,
    y: i32,
    color: RGBColor,
    dash: Option<(u32, u32)>,
) -> Result<(), PlotError> {
    let x1 = x + SAMPLE_W;
    let (bx0, by0, bx1, by1) = (x + 4, y - 8, x1 - 4, y + 8);
    let outline = vec![(bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1), (bx0, by0)];
    let style = color.stroke_width(2);
    match dash {
        None => area.draw(&PathElement::new(outline, style)).pe()?,
        Some((d, g)) => area
            .draw(&DashedPathElement::new(outline, d, g, style))
            .pe()?,
    }
    Ok(())
}

/// A [`Sample::Hatch`] with its left end at (x, y): a lightly shaded, hatched and outlined box.
fn draw_hatch_sample(area: &Root<'_>, x: i32, y: i32, color: RGBColor) -> Result<(), PlotError> {
    let x1 = x + SAMPLE_W;
    let (bx0, by0, bx1, by1) = (x + 4, y - 8, x1 - 4, y + 8);
    area.draw(&Rectangle::new(
        [(bx0, by0), (bx1, by1)],
        color.mix(0.08).filled(),
    ))
    .pe()?;
    // 45° hatching clipped to the box.
    let mut c = bx0 - (by1 - by0);
    while c < bx1 {
        let p = (c.max(bx0), by1 - (c.max(bx0) - c));
        let qx = (c + (by1 - by0)).min(bx1);
        let q = (qx, by1 - (qx - c));
        area.draw(&PathElement::new(vec![p, q], color.mix(0.4)))
            .pe()?;
        c += 6;
    }
    area.draw(&Rectangle::new(
        [(bx0, by0), (bx1, by1)],
        color.mix(0.5).stroke_width(1),
    ))
    .pe()?;
    Ok(())
}

/// Draws a framed legend column at the top of `area`.
pub(super) fn draw_legend_column(area: &Root<'_>, entries: &[Entry]) -> Result<(), PlotError> {
    if entries.is_empty() {
        return Ok(());
    }
    let (w, h) = area.dim_in_pixel();
    let (w, h) = (w as i32, h as i32);
    let top = 30;
    let pad = 12;
    let avail = (h - top - 2 * pad - 20).max(1);
    let row = (avail / entries.len() as i32).clamp(14, 30);
    let font = if row < 24 {
        LEGEND_FONT * f64::from(row) / 24.0
    } else {
        LEGEND_FONT
    };
    let box_h = row * entries.len() as i32 + 2 * pad;
    area.draw(&Rectangle::new(
        [(6, top), (w - 14, top + box_h)],
        WHITE.filled(),
    ))
    .pe()?;
    area.draw(&Rectangle::new(
        [(6, top), (w - 14, top + box_h)],
        RGBColor(150, 150, 150).stroke_width(1),
    ))
    .pe()?;
    for (i, e) in entries.iter().enumerate() {
        let y = top + pad + row * i as i32 + row / 2;
        let x = 18 + if e.indent { 16 } else { 0 };
        let tx = if matches!(e.sample, Sample::None) {
            x
        } else {
            draw_sample(area, e.sample, x, y)?;
            x + SAMPLE_W + 10
        };
        let style = if e.bold {
            TextStyle::from((FONT, font, FontStyle::Bold).into_font())
        } else {
            TextStyle::from((FONT, font).into_font())
        };
        let style = style.color(&BLACK).pos(Pos::new(HPos::Left, VPos::Center));
        area.draw(&Text::new(e.text.clone(), (tx, y), style)).pe()?;
    }
    Ok(())
}

/// Draws a centred row of legend entries (for the strip under a title).
pub(super) fn draw_legend_row(area: &Root<'_>, entries: &[Entry]) -> Result<(), PlotError> {
    let (w, h) = area.dim_in_pixel();
    let font = 18.0;
    let gap = 34.0;
    let widths: Vec<f64> = entries
        .iter()
        .map(|e| f64::from(SAMPLE_W) + 8.0 + text_width(&e.text, font, false))
        .collect();
    let total = widths.iter().sum::<f64>() + gap * (entries.len().saturating_sub(1)) as f64;
    let mut x = ((f64::from(w) - total) / 2.0).max(8.0);
    let y = (h / 2) as i32;
    for (e, ew) in entries.iter().zip(&widths) {
        draw_sample(area, e.sample, x.round() as i32, y)?;
        let style = TextStyle::from((FONT, font).into_font())
            .color(&BLACK)
            .pos(Pos::new(HPos::Left, VPos::Center));
        area.draw(&Text::new(
            e.text.clone(),
            ((x + f64::from(SAMPLE_W) + 8.0).round() as i32, y),
            style,
        ))
        .pe()?;
        x += ew + gap;
    }
    Ok(())
}
