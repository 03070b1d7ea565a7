//! Drawing helpers on the SVG backend and the post-processing of the SVG text.

use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// The root drawing area of a figure.
pub(super) type Root<'a> = DrawingArea<SVGBackend<'a>, Shift>;
/// A 2-D chart with f64 axes.
pub(super) type Chart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// Converts `plotters`' errors.
pub(super) trait PlotResult<T> {
    fn pe(self) -> Result<T, PlotError>;
}

impl<T, E: std::fmt::Display> PlotResult<T> for Result<T, E> {
    fn pe(self) -> Result<T, PlotError> {
        self.map_err(|e| PlotError::Plot(e.to_string()))
    }
}

/// Draws into an in-memory SVG of the given size and post-processes it.
pub(super) fn render_svg<F>(size: (u32, u32), draw: F) -> Result<String, PlotError>
where
    F: FnOnce(&Root<'_>) -> Result<(), PlotError>,
{
    let mut buf = String::new();
    {
        let root = SVGBackend::with_string(&mut buf, size).into_drawing_area();
        root.fill(&WHITE).pe()?;
        draw(&root)?;
        root.present().pe()?;
    }
    Ok(stroke_opacity(&group_opacity(&buf)))
}

/// Turns plotters' element `opacity` on unfilled polylines into `stroke-opacity`. For a lone
/// stroke the two draw the same, but an element opacity makes a renderer composite the element
/// in a layer of its own: with fig1's thousands of pale realization lines, resvg spent about a
/// second on those layers per figure, and `stroke-opacity` is drawn directly.
pub(super) fn stroke_opacity(svg: &str) -> String {
    svg.replace(
        "<polyline fill=\"none\" opacity=\"",
        "<polyline fill=\"none\" stroke-opacity=\"",
    )
}

/// Writes a file, naming it in the error; atomically (a temporary file renamed into place),
/// like every output of a run, so that an interrupted job leaves no half-written figure.
pub(super) fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    crate::report::write_atomic_bytes(path, bytes)
        .map_err(|e| PlotError::Plot(format!("cannot write {}: {e}", path.display())))
}

/// "scenario: what", or just "what" without a scenario name.
pub(super) fn fig_title(scenario: &str, what: &str) -> String {
    let scenario = scenario.trim();
    if scenario.is_empty() {
        let mut c = what.chars();
        c.next()
            .map(|f| f.to_uppercase().chain(c).collect())
            .unwrap_or_default()
    } else {
        format!(
            "{}: {what}",
            xml_safe(&super::shortened(scenario, 2 * super::MAX_LABEL_CHARS))
        )
    }
}

/// Draws a figure title centred in its area.
pub(super) fn draw_title(area: &Root<'_>, title: &str) -> Result<(), PlotError> {
    let (w, h) = area.dim_in_pixel();
    let style = TextStyle::from((FONT, 30, FontStyle::Bold).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    area.draw(&Text::new(
        title.to_string(),
        ((w / 2) as i32, (h / 2) as i32 + 2),
        style,
    ))
    .pe()
}

/// Starts a group of elements drawn with one common opacity (see [`group_opacity`]).
pub(super) fn group_begin(root: &Root<'_>, opacity: f64) -> Result<(), PlotError> {
    sentinel(root, &format!("{GROUP_SENTINEL}:begin:{opacity:.3}"))
}

/// Ends a group started by [`group_begin`].
pub(super) fn group_end(root: &Root<'_>) -> Result<(), PlotError> {
    sentinel(root, &format!("{GROUP_SENTINEL}:end"))
}

/// Writes an (all but invisible) text element carrying a sentinel for the post-processing.
pub(super) fn sentinel(root: &Root<'_>, text: &str) -> Result<(), PlotError> {
    let style = TextStyle::from((FONT, 1).into_font()).color(&WHITE);
    root.draw(&Text::new(text.to_string(), (0, 0), style)).pe()
}

/// Replaces the sentinel text elements by `<g opacity="...">` and `</g>`, so that overlapping
/// opaque shapes inside a group are composited once with the group's opacity.
pub(super) fn group_opacity(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len());
    let mut rest = svg;
    let mut depth = 0usize;
    while let Some(pos) = rest.find(GROUP_SENTINEL) {
        let Some(start) = rest[..pos].rfind("<text") else {
            break;
        };
        let Some(end_rel) = rest[pos..].find("</text>") else {
            break;
        };
        let mut end = pos + end_rel + "</text>".len();
        if rest[end..].starts_with('\n') {
            end += 1;
        }
        let tag = &rest[pos + GROUP_SENTINEL.len()..pos + end_rel];
        let tag = tag.trim();
        out.push_str(&rest[..start]);
        if let Some(op) = tag.strip_prefix(":begin:") {
            let op: f64 = op.trim().parse().unwrap_or(1.0);
            out.push_str(&format!("<g opacity=\"{op}\">\n"));
            depth += 1;
        } else if depth > 0 {
            out.push_str("</g>\n");
            depth -= 1;
        }
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// The vertices of a marker around (0, 0) in pixels (y down).
pub(super) fn marker_shape(m: Marker, r: f64) -> Vec<(i32, i32)> {
    let pt = |x: f64, y: f64| (x.round() as i32, y.round() as i32);
    match m {
        Marker::Circle => (0..16)
            .map(|i| {
                let a = std::f64::consts::TAU * f64::from(i) / 16.0;
                pt(r * a.cos(), r * a.sin())
            })
            .collect(),
        Marker::Triangle => {
            let r = r * 1.25;
            vec![pt(0.0, -r), pt(0.866 * r, 0.5 * r), pt(-0.866 * r, 0.5 * r)]
        }
        Marker::Square => {
            let r = r * 0.9;
            vec![pt(-r, -r), pt(r, -r), pt(r, r), pt(-r, r)]
        }
        Marker::Diamond => {
            let r = r * 1.25;
            vec![pt(0.0, -r), pt(r, 0.0), pt(0.0, r), pt(-r, 0.0)]
        }
        Marker::Plus => {
            let a = r * 1.2;
            let b = (r * 0.4).max(1.0);
            vec![
                pt(-b, -a),
                pt(b, -a),
                pt(b, -b),
                pt(a, -b),
                pt(a, b),
                pt(b, b),
                pt(b, a),
                pt(-b, a),
                pt(-b, b),
                pt(-a, b),
                pt(-a, -b),
                pt(-b, -b),
            ]
        }
    }
}

/// A closed copy of a polygon's vertex list.
pub(super) fn closed(mut v: Vec<(i32, i32)>) -> Vec<(i32, i32)> {
    if let Some(&first) = v.first() {
        v.push(first);
    }
    v
}

/// Draws markers at data points: filled shape with an outline.
pub(super) fn draw_markers(
    chart: &mut Chart<'_, '_>,
    pts: &[(f64, f64)],
    m: Marker,
    r: f64,
    fill: ShapeStyle,
    outline: ShapeStyle,
) -> Result<(), PlotError> {
    let shape = marker_shape(m, r);
    chart
        .draw_series(pts.iter().map(|&p| {
            EmptyElement::at(p)
                + Polygon::new(shape.clone(), fill)
                + PathElement::new(closed(shape.clone()), outline)
        }))
        .pe()?;
    Ok(())
}

/// "n non-finite values left out": what a figure says when NaN or ±∞ values were skipped.
pub(super) fn non_finite_note(count: usize) -> String {
    if count == 1 {
        "1 value that is not finite (NaN or ±∞) is left out".to_string()
    } else {
        format!("{count} values that are not finite (NaN or ±∞) are left out")
    }
}

/// Draws a one-line note at the left of its area (a figure's footer).
pub(super) fn draw_note(area: &Root<'_>, text: &str) -> Result<(), PlotError> {
    let (_, h) = area.dim_in_pixel();
    let style = TextStyle::from((FONT, 17).into_font())
        .color(&MARKER_GREY)
        .pos(Pos::new(HPos::Left, VPos::Center));
    area.draw(&Text::new(text.to_string(), (16, (h / 2) as i32), style))
        .pe()
}

/// Draws a polyline solid (`dash` = `None`) or dashed (dash, gap in pixels).
pub(super) fn draw_dashed(
    chart: &mut Chart<'_, '_>,
    pts: &[(f64, f64)],
    dash: Option<(u32, u32)>,
    style: ShapeStyle,
) -> Result<(), PlotError> {
    match dash {
        None => chart
            .draw_series(std::iter::once(PathElement::new(pts.to_vec(), style)))
            .pe()
            .map(|_| ()),
        Some((d, g)) => chart
            .draw_series(std::iter::once(DashedPathElement::new(
                pts.to_vec(),
                d,
                g,
                style,
            )))
            .pe()
            .map(|_| ()),
    }
}
