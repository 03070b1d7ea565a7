//! Colours and markers: every controller keeps its style in all figures.

use plotters::prelude::*;

use super::*;

/// Marker shapes, one per colour slot, so that the series stay apart in grey-scale print.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Marker {
    Circle,
    Triangle,
    Square,
    Diamond,
    Plus,
}

/// A controller's colour and marker.
#[derive(Debug, Clone, Copy)]
pub(super) struct SeriesStyle {
    pub(super) color: RGBColor,
    pub(super) marker: Marker,
    /// The dash pattern (dash, gap) of its outlines, e.g. of its terminal set; `None` is solid.
    pub(super) dash: Option<(u32, u32)>,
}

/// Outline dash patterns by colour slot, so that overlapping outlines differ by more than a
/// pale colour.
const DASHES: [Option<(u32, u32)>; 6] = [
    None,
    Some((12, 5)),
    Some((3, 4)),
    Some((18, 4)),
    Some((7, 3)),
    Some((2, 7)),
];

/// Colour-blind safe colours (Okabe–Ito based), without red.
pub(super) const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),   // blue
    RGBColor(230, 159, 0),   // orange
    RGBColor(0, 158, 115),   // bluish green
    RGBColor(117, 112, 179), // purple
    RGBColor(86, 180, 233),  // sky blue
    RGBColor(204, 121, 167), // reddish purple
    RGBColor(140, 86, 75),   // brown
    RGBColor(64, 64, 64),    // dark grey
];

/// Markers by colour slot.
pub(super) const MARKERS: [Marker; 5] = [
    Marker::Circle,
    Marker::Triangle,
    Marker::Square,
    Marker::Diamond,
    Marker::Plus,
];

/// The fixed colour slot of a known controller name.
pub(super) fn known_slot(name: &str) -> Option<usize> {
    match name.trim().to_ascii_lowercase().as_str() {
        "dsrmpc" | "ds-rmpc" => Some(0),
        "rtmpc" | "rt-mpc" | "tube" | "tmpc" => Some(1),
        "smpc" => Some(2),
        "nominal" | "mpc" => Some(3),
        "dsrmpc_recursive" => Some(4),
        "dsrmpc_first_step" => Some(5),
        _ => None,
    }
}

/// One style per controller: known names keep their slot, others take the free slots in order.
pub(super) fn series_styles(controllers: &[ControllerSeries]) -> Vec<SeriesStyle> {
    let mut used = [false; PALETTE.len()];
    let mut slots: Vec<Option<usize>> = vec![None; controllers.len()];
    for (slot, c) in slots.iter_mut().zip(controllers) {
        if let Some(s) = known_slot(&c.name) {
            if !used[s] {
                used[s] = true;
                *slot = Some(s);
            }
        }
    }
    for (i, slot) in slots.iter_mut().enumerate() {
        if slot.is_none() {
            let free = used.iter().position(|u| !u);
            let s = free.unwrap_or(i % PALETTE.len());
            if let Some(u) = used.get_mut(s) {
                *u = true;
            }
            *slot = Some(s);
        }
    }
    slots
        .into_iter()
        .map(|s| {
            let s = s.unwrap_or(0) % PALETTE.len();
            SeriesStyle {
                color: PALETTE[s],
                marker: MARKERS[s % MARKERS.len()],
                dash: DASHES[s % DASHES.len()],
            }
        })
        .collect()
}

/// A darker shade of a colour (factor < 1).
pub(super) fn darken(c: RGBColor, factor: f64) -> RGBColor {
    let f = |v: u8| (f64::from(v) * factor).round().clamp(0.0, 255.0) as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

/// The shade of a controller's colour for its mean line (darker than its realizations).
pub(super) const MEAN_SHADE: f64 = 0.7;
