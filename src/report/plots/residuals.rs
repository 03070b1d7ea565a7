//! The W fit of `dsmpc identify`: per residual component a histogram of
//! the centred residuals as a density, with the identified distribution's marginal density
//! over it and W's bounds.

use std::path::{Path, PathBuf};

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::*;

/// One residual component.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualPanel {
    /// Its name, e.g. "x1".
    pub name: String,
    /// The centred residuals.
    pub samples: Vec<f64>,
    /// W's half-width in this component.
    pub half_width: f64,
    /// σ of the Gaussian before truncation (a truncated Gaussian); `None`: uniform, or none
    /// drawn for the empirical distribution.
    pub sigma: Option<f64>,
}

/// The figure's data.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualFigure {
    /// The title's scenario part.
    pub title: String,
    /// `uniform`, `truncated_gaussian` or `empirical`.
    pub distribution: String,
    /// One panel per component.
    pub panels: Vec<ResidualPanel>,
}

/// Histogram bins per panel: about √N, between 10 and 60.
fn bins(n: usize) -> usize {
    ((n as f64).sqrt().round() as usize).clamp(10, 60)
}

/// Checks that there are panels, each with finite residuals, a positive finite half-width and,
/// if any, a positive finite σ.
fn check(fig: &ResidualFigure) -> Result<(), PlotError> {
    if fig.panels.is_empty() {
        return Err(PlotError::Invalid("no residual components".into()));
    }
    for p in &fig.panels {
        if p.samples.is_empty()
            || p.samples
                .iter()
                .any(|v| !v.is_finite() || v.abs() > MAX_ABS)
        {
            return Err(PlotError::Invalid(format!(
                "{}: the residuals are empty or not finite",
                p.name
            )));
        }
        if !(p.half_width > 0.0 && p.half_width.is_finite()) {
            return Err(PlotError::Invalid(format!(
                "{}: half-width {}",
                p.name, p.half_width
            )));
        }
        if p.sigma.is_some_and(|s| !(s > 0.0 && s.is_finite())) {
            return Err(PlotError::Invalid(format!(
                "{}: sigma {:?}",
                p.name, p.sigma
            )));
        }
    }
    Ok(())
}

/// The marginal density of the fitted distribution at x.
fn density(p: &ResidualPanel, distribution: &str, x: f64) -> Option<f64> {
    let c = p.half_width;
    if x.abs() > c {
        return Some(0.0);
    }
    match (distribution, p.sigma) {
        ("uniform", _) => Some(0.5 / c),
        ("truncated_gaussian", Some(s)) => {
            // The normaliser ∫_{-c}^{c} φ(t/σ) dt by Simpson (smooth, 400 panels).
            let k = 400;
            let h = 2.0 * c / k as f64;
            let z: f64 = (0..=k)
                .map(|i| {
                    let t = -c + h * i as f64;
                    let w = if i == 0 || i == k {
                        1.0
                    } else if i % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    w * (-0.5 * (t / s).powi(2)).exp()
                })
                .sum::<f64>()
                * h
                / 3.0;
            Some((-0.5 * (x / s).powi(2)).exp() / z)
        }
        _ => None,
    }
}

/// The SVG text of the figure.
pub fn residuals_svg(fig: &ResidualFigure) -> Result<String, PlotError> {
    check(fig)?;
    let n = fig.panels.len();
    let cols = n.min(3);
    let rows = n.div_ceil(cols);
    let (pw, ph) = (520u32, 380u32);
    let (width, height) = (pw * cols as u32, 56 + 40 + ph * rows as u32);
    let title = fig_title(&fig.title, "identified W against the residuals");
    let label = match fig.distribution.as_str() {
        "uniform" => "uniform on W",
        "truncated_gaussian" => "truncated Gaussian",
        _ => "empirical (resampling the residuals)",
    };
    render_svg((width, height), |root| {
        let (title_area, rest) = root.split_vertically(56);
        draw_title(&title_area, &title)?;
        let (legend_area, grid) = rest.split_vertically(40);
        draw_legend_row(&legend_area, &residual_entries(fig, label))?;
        let areas = grid.split_evenly((rows, cols));
        for (p, area) in fig.panels.iter().zip(areas) {
            draw_residual_panel(&area, p, &fig.distribution)?;
        }
        Ok(())
    })
}

/// The legend row: the histogram, the fitted density (not for the empirical distribution,
/// which has none; `label` names the distribution) and W's bounds.
fn residual_entries(fig: &ResidualFigure, label: &str) -> Vec<Entry> {
    let mut entries = vec![
        Entry::new(
            Sample::Line {
                color: PALETTE[0].mix(1.0),
                width: 6,
                dash: None,
                halo: false,
            },
            "residuals e_k (density)",
        ),
        Entry::new(
            Sample::Line {
                color: CONSTRAINT_RED.mix(1.0),
                width: 2,
                dash: Some((9, 5)),
                halo: false,
            },
            "bounds of W",
        ),
    ];
    if fig.distribution != "empirical" {
        entries.insert(
            1,
            Entry::new(
                Sample::Line {
                    color: BLACK.mix(1.0),
                    width: 3,
                    dash: None,
                    halo: false,
                },
                format!("fitted density: {label}"),
            ),
        );
    }
    entries
}

/// What one panel draws: the histogram over W and the fitted density.
struct PanelCurves {
    /// The left edge of the first bin (−c).
    lo: f64,
    /// The width of a bin.
    w: f64,
    /// The bins' heights as a density.
    heights: Vec<f64>,
    /// The fitted density at 201 points across W (empty without one).
    curve: Vec<(f64, f64)>,
    /// The top of the density axis.
    y_top: f64,
}

/// The histogram of `p`'s residuals and the fitted density of `distribution`.
fn panel_curves(p: &ResidualPanel, distribution: &str) -> PanelCurves {
    let c = p.half_width;
    let nb = bins(p.samples.len());
    let lo = -c;
    let w = 2.0 * c / nb as f64;
    let mut counts = vec![0usize; nb];
    for &v in &p.samples {
        let b = (((v - lo) / w).floor().max(0.0) as usize).min(nb - 1);
        counts[b] += 1;
    }
    let total = p.samples.len() as f64;
    let heights: Vec<f64> = counts.iter().map(|&k| k as f64 / (total * w)).collect();
    let curve: Vec<(f64, f64)> = (0..=200)
        .filter_map(|i| {
            let x = -c + 2.0 * c * i as f64 / 200.0;
            density(p, distribution, x).map(|d| (x, d))
        })
        .collect();
    let y_top = heights
        .iter()
        .copied()
        .chain(curve.iter().map(|q| q.1))
        .fold(0.0, f64::max)
        * 1.15;
    let y_top = if y_top > 0.0 { y_top } else { 1.0 };
    PanelCurves {
        lo,
        w,
        heights,
        curve,
        y_top,
    }
}

/// Draws one component's panel: the histogram, the fitted density and W's bounds.
fn draw_residual_panel(
    area: &Root<'_>,
    p: &ResidualPanel,
    distribution: &str,
) -> Result<(), PlotError> {
    let c = p.half_width;
    let PanelCurves {
        lo,
        w,
        heights,
        curve,
        y_top,
    } = panel_curves(p, distribution);
    let x_span = c * 1.15;
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .margin_right(22)
        .caption(
            format!("{} ({} residuals)", p.name, p.samples.len()),
            (FONT, 20),
        )
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(-x_span..x_span, 0.0..y_top)
        .pe()?;
    chart
        .configure_mesh()
        .x_desc(format!("e ({})", p.name))
        .y_desc("density")
        .axis_desc_style((FONT, 17))
        .label_style((FONT, 14))
        .bold_line_style(GRID_GREY)
        .light_line_style(TRANSPARENT)
        .x_labels(7)
        .y_labels(6)
        .x_label_formatter(&|v| fmt_axis(*v, 2.0 * x_span))
        .y_label_formatter(&|v| fmt_axis(*v, y_top))
        .draw()
        .pe()?;
    chart
        .draw_series(heights.iter().enumerate().map(|(b, &hgt)| {
            let x0 = lo + w * b as f64;
            Rectangle::new([(x0, 0.0), (x0 + w, hgt)], PALETTE[0].mix(0.55).filled())
        }))
        .pe()?;
    if !curve.is_empty() {
        chart
            .draw_series(std::iter::once(PathElement::new(
                curve,
                BLACK.stroke_width(3),
            )))
            .pe()?;
    }
    for x in [-c, c] {
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(x, 0.0), (x, y_top)],
                9,
                5,
                CONSTRAINT_RED.stroke_width(2),
            )))
            .pe()?;
    }
    Ok(())
}

/// Writes `identify_residuals.svg` and `.png` into `dir`.
pub fn write_residual_figure(dir: &Path, fig: &ResidualFigure) -> Result<Vec<PathBuf>, PlotError> {
    let svg = residuals_svg(fig)?;
    let png = svg_to_png(&svg)?;
    let s = dir.join("identify_residuals.svg");
    write_file(&s, svg.as_bytes())?;
    let p = dir.join("identify_residuals.png");
    write_file(&p, &png)?;
    Ok(vec![s, p])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(name: &str, sigma: Option<f64>) -> ResidualPanel {
        ResidualPanel {
            name: name.into(),
            samples: (0..500)
                .map(|k| ((k as f64 * 0.618).fract() - 0.5) * 0.2)
                .collect(),
            half_width: 0.1,
            sigma,
        }
    }

    #[test]
    fn draws_every_distribution_and_refuses_bad_data() {
        for (d, s) in [
            ("uniform", None),
            ("truncated_gaussian", Some(0.05)),
            ("empirical", None),
        ] {
            let fig = ResidualFigure {
                title: "t".into(),
                distribution: d.into(),
                panels: vec![panel("x1", s), panel("x2", s)],
            };
            let svg = residuals_svg(&fig).unwrap();
            assert!(svg.contains("x2 (500 residuals)"), "{d}");
            assert_eq!(svg.contains("fitted density"), d != "empirical");
        }
        // The truncated Gaussian's density integrates to 1 over W.
        let p = panel("x1", Some(0.05));
        let h = 0.2 / 1000.0;
        let mass: f64 = (0..1000)
            .map(|i| density(&p, "truncated_gaussian", -0.1 + h * (i as f64 + 0.5)).unwrap() * h)
            .sum();
        assert!((mass - 1.0).abs() < 1e-4, "{mass}");
        let mut bad = panel("x1", None);
        bad.samples[3] = f64::NAN;
        let fig = ResidualFigure {
            title: "t".into(),
            distribution: "uniform".into(),
            panels: vec![bad],
        };
        assert!(matches!(residuals_svg(&fig), Err(PlotError::Invalid(_))));
    }
}
