//! The (x1, x2) phase plane.

use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::*;

/// Draws the (x1, x2) phase plane: the state constraints as lines with the infeasible side shaded
/// and hatched, and per controller its mean trajectory (line with markers, start marked by a
/// larger square), its tightened constraints (dashed), its tube translated along the mean
/// trajectory (semi-transparent) and its terminal-set projection (outlined). The axis ranges come
/// from the trajectories and polygons; the bound of a constraint on one state alone is included
/// when it lies within 75% of the data span of that range. Half-planes that involve states other
/// than x1 and x2 cannot be drawn in the plane and are left out.
pub fn phase_svg(data: &FigureData) -> Result<String, PlotError> {
    validate_phase(data)?;
    let styles = series_styles(&data.controllers);
    let no_extras = PhaseExtras::default();
    let extras: Vec<&PhaseExtras> = (0..data.controllers.len())
        .map(|i| data.phase.get(i).unwrap_or(&no_extras))
        .collect();
    let rect = phase_window(data, &extras)?;
    // Only the constraints whose line crosses the window are drawn and listed: a legend entry
    // for a line that is not in the picture would send the reader looking for it.
    let drawable_constraints: Vec<&Halfplane> = data
        .state_constraints
        .iter()
        .filter(|hp| boundary_segment(hp, rect).is_some())
        .collect();
    let scene = PhaseScene {
        data,
        styles: &styles,
        extras: &extras,
        constraints: &drawable_constraints,
        rect,
    };
    let entries = phase_legend(&scene);
    let legend_w = legend_width(&entries);
    let width = 960 + legend_w;
    let height = 900;
    let title = fig_title(&data.title, "mean trajectories in the (x1, x2) plane");

    render_svg((width, height), |root| {
        let (title_area, rest) = root.split_vertically(56);
        draw_title(&title_area, &title)?;
        let (plot_area, legend_area) = rest.split_horizontally(width - legend_w);
        let mut chart = phase_chart(&plot_area, &scene)?;
        let (pw, ph) = chart.plotting_area().dim_in_pixel();
        let frame = Frame {
            rect,
            pw: f64::from(pw.max(1)),
            ph: f64::from(ph.max(1)),
        };
        draw_infeasible_sides(&mut chart, &scene, &frame)?;
        draw_tubes(root, &mut chart, &scene)?;
        let tags = draw_terminal_sets(&mut chart, &scene, &frame)?;
        draw_state_constraints(&mut chart, &scene)?;
        draw_step_ticks(&mut chart, &scene, &frame)?;
        draw_tightened(&mut chart, &scene)?;
        draw_mean_trajectories(&mut chart, &scene)?;
        draw_start_markers(&mut chart, &scene)?;
        draw_tags(&mut chart, &tags, &frame)?;
        draw_legend_column(&legend_area, &entries)?;
        Ok(())
    })
}

/// What the drawing steps of the phase plane share.
struct PhaseScene<'a> {
    /// The figure's data.
    data: &'a FigureData,
    /// Per controller its colour, marker and dash pattern.
    styles: &'a [SeriesStyle],
    /// Per controller its extras (empty ones where `data.phase` has none).
    extras: &'a [&'a PhaseExtras],
    /// The state constraints whose line crosses the window.
    constraints: &'a [&'a Halfplane],
    /// The window [x0, x1, y0, y1] in data units.
    rect: [f64; 4],
}

impl<'a> PhaseScene<'a> {
    /// Per controller: its series, style and extras.
    fn series(
        &self,
    ) -> impl Iterator<Item = (&'a ControllerSeries, &'a SeriesStyle, &'a PhaseExtras)> {
        self.data
            .controllers
            .iter()
            .zip(self.styles)
            .zip(self.extras)
            .map(|((c, s), e)| (c, s, *e))
    }
}

/// A terminal-set tag: its text, colour and anchor (the set's top-left vertex) in pixels.
type Tag = (String, RGBColor, (f64, f64));

/// Checks what the phase plane needs beyond [`validate`]: at least two states, one `phase`
/// entry per controller (or none) and well-formed extras.
fn validate_phase(data: &FigureData) -> Result<(), PlotError> {
    let dims = validate(data)?;
    for (ci, (c, d)) in data.controllers.iter().zip(&dims).enumerate() {
        if d.n_states < 2 {
            return Err(PlotError::Invalid(format!(
                "{}: the phase plane needs at least 2 states, it has {}",
                who(ci, c),
                d.n_states
            )));
        }
    }
    let n_states = dims.first().map(|d| d.n_states).unwrap_or(2);
    if !data.phase.is_empty() && data.phase.len() != data.controllers.len() {
        return Err(PlotError::Invalid(format!(
            "`phase` has {} entries for {} controllers (give one per controller or none)",
            data.phase.len(),
            data.controllers.len()
        )));
    }
    for (ci, p) in data.phase.iter().enumerate() {
        check_extras(ci, p, n_states)?;
    }
    Ok(())
}

/// Checks the polygons and half-planes of `phase[ci]`.
fn check_extras(ci: usize, p: &PhaseExtras, n_states: usize) -> Result<(), PlotError> {
    check_polygon(&p.tube, &format!("phase[{ci}].tube"))?;
    check_polygon(&p.terminal, &format!("phase[{ci}].terminal"))?;
    for (i, hps) in p.tightened_steps.iter().enumerate() {
        for (hi, hp) in hps.iter().enumerate() {
            check_halfplane(
                hp,
                n_states,
                &format!("phase[{ci}].tightened_steps[{i}] half-plane {hi}"),
            )?;
        }
    }
    for (ti, (_, hps)) in p.tightened.iter().enumerate() {
        for (hi, hp) in hps.iter().enumerate() {
            check_halfplane(
                hp,
                n_states,
                &format!("phase[{ci}].tightened[{ti}] half-plane {hi}"),
            )?;
        }
    }
    Ok(())
}

/// The ranges of x1 and x2 over the mean trajectories and the tubes around the mean nominal
/// states.
fn trajectory_spans(data: &FigureData, extras: &[&PhaseExtras]) -> Result<(Span, Span), PlotError> {
    let mut sx = Span::new();
    let mut sy = Span::new();
    for (c, e) in data.controllers.iter().zip(extras) {
        // The window fits the trajectories and the tubes around them; terminal sets and
        // constraint lines far from them are clipped rather than allowed to squeeze the data
        // into a corner.
        for (x, y) in mean_points(c) {
            sx.add(x);
            sy.add(y);
        }
        for (x, y) in nominal_points(c) {
            sx.add(x);
            sy.add(y);
            if !(x.is_finite() && y.is_finite()) {
                continue;
            }
            for v in &e.tube {
                sx.add(x + v[0]);
                sy.add(y + v[1]);
            }
        }
    }
    if sx.is_empty() || sy.is_empty() {
        return Err(PlotError::Invalid(
            "the mean trajectories have no finite (x1, x2) point".to_string(),
        ));
    }
    Ok((sx, sy))
}

/// The window [x0, x1, y0, y1]: the trajectories' ranges widened to the single-state bounds
/// (state and tightened constraints) near them, then padded.
fn phase_window(data: &FigureData, extras: &[&PhaseExtras]) -> Result<[f64; 4], PlotError> {
    let (mut sx, mut sy) = trajectory_spans(data, extras)?;
    let data_x = sx;
    let data_y = sy;
    let all_hps = data.state_constraints.iter().chain(
        extras
            .iter()
            .flat_map(|e| e.tightened.iter().flat_map(|(_, h)| h.iter())),
    );
    for hp in all_hps {
        if let Some((i, b, _)) = single_bound(hp) {
            let (span, target) = if i == 0 {
                (&data_x, &mut sx)
            } else if i == 1 {
                (&data_y, &mut sy)
            } else {
                continue;
            };
            let w = (span.hi - span.lo).max(1e-9);
            if b >= span.lo - 0.3 * w && b <= span.hi + 0.3 * w {
                target.add(b);
            }
        }
    }
    let (x0, x1) = sx.padded(0.08)?;
    let (y0, y1) = sy.padded(0.08)?;
    Ok([x0, x1, y0, y1])
}

/// The legend: the drawn state constraints, then per controller what is drawn of it, then the
/// start marker.
fn phase_legend(scene: &PhaseScene<'_>) -> Vec<Entry> {
    let mut entries = Vec::new();
    for hp in scene.constraints {
        entries.push(Entry::new(
            Sample::Line {
                color: CONSTRAINT_RED.mix(1.0),
                width: 2,
                dash: None,
                halo: false,
            },
            format_halfplane(hp),
        ));
    }
    if !scene.constraints.is_empty() {
        entries.push(Entry::new(
            Sample::Hatch {
                color: CONSTRAINT_RED,
            },
            "infeasible side",
        ));
    }
    for (c, s, e) in scene.series() {
        push_controller_entries(&mut entries, c, s, e, scene.rect);
    }
    entries.push(Entry::new(
        Sample::Marker {
            color: RGBColor(255, 255, 255),
            marker: Marker::Square,
        },
        "start x(0)",
    ));
    entries
}

/// Appends one controller's legend entries: a header, its mean trajectory and what of its
/// tightened constraints, tube and terminal set is drawn in the window `rect`.
fn push_controller_entries(
    entries: &mut Vec<Entry>,
    c: &ControllerSeries,
    s: &SeriesStyle,
    e: &PhaseExtras,
    rect: [f64; 4],
) {
    entries.push(Entry::header(c.label.clone()));
    entries.push(
        Entry::new(
            Sample::LineMarker {
                color: s.color,
                marker: s.marker,
            },
            "mean trajectory",
        )
        .indented(),
    );
    for (label, _) in &e.tightened {
        entries.push(
            Entry::new(
                Sample::Line {
                    color: s.color.mix(1.0),
                    width: 2,
                    dash: Some((8, 5)),
                    halo: false,
                },
                label.clone(),
            )
            .indented(),
        );
    }
    if e.tightened_steps
        .iter()
        .flatten()
        .any(|hp| boundary_segment(hp, rect).is_some())
    {
        entries.push(
            Entry::new(
                Sample::Tick { color: s.color },
                "f − η_i, i = 0 … N: ticks on the top and right edges",
            )
            .indented(),
        );
    }
    if !e.tube.is_empty() && !c.nominal_mean.is_empty() {
        entries.push(
            Entry::new(
                Sample::Fill { color: s.color },
                "tube z ⊕ E around the mean nominal state",
            )
            .indented(),
        );
    }
    match terminal_view(e, rect) {
        TerminalView::Outline(_) => entries.push(
            Entry::new(
                Sample::Outline {
                    color: s.color,
                    dash: s.dash,
                },
                format!("terminal set (projection), “Zf {}”", c.name),
            )
            .indented(),
        ),
        TerminalView::CoversWindow => entries.push(
            Entry::new(Sample::None, "terminal set (projection) covers this window").indented(),
        ),
        TerminalView::None => {}
    }
}

/// The chart of the window `scene.rect` in `area`, with its axes and grid drawn.
fn phase_chart<'a, 'b>(
    area: &'a Root<'b>,
    scene: &PhaseScene<'_>,
) -> Result<Chart<'a, 'b>, PlotError> {
    let [x0, x1, y0, y1] = scene.rect;
    let fmt_x = move |v: &f64| fmt_axis(*v, x1 - x0);
    let fmt_y = move |v: &f64| fmt_axis(*v, y1 - y0);
    let mut chart = ChartBuilder::on(area)
        .margin(14)
        .margin_right(24)
        .x_label_area_size(56)
        .y_label_area_size(80)
        .build_cartesian_2d(x0..x1, y0..y1)
        .pe()?;
    chart
        .configure_mesh()
        .x_desc(state_axis_label(scene.data, 0))
        .y_desc(state_axis_label(scene.data, 1))
        .axis_desc_style((FONT, 21))
        .label_style((FONT, 17))
        .bold_line_style(GRID_GREY)
        .light_line_style(TRANSPARENT)
        .x_labels(10)
        .y_labels(10)
        .x_label_formatter(&fmt_x)
        .y_label_formatter(&fmt_y)
        .draw()
        .pe()?;
    Ok(chart)
}

/// The infeasible sides of the state constraints: a light shade and hatching.
fn draw_infeasible_sides(
    chart: &mut Chart<'_, '_>,
    scene: &PhaseScene<'_>,
    frame: &Frame,
) -> Result<(), PlotError> {
    let rect = scene.rect;
    for hp in scene.constraints {
        let Some((a, b)) = plane_normal(hp) else {
            continue;
        };
        let infeasible = [(-a, -b, -hp.f)];
        let poly = clip_polygon(&rect_polygon(rect), &infeasible);
        if poly.len() >= 3 {
            chart
                .draw_series(std::iter::once(Polygon::new(
                    poly.clone(),
                    CONSTRAINT_RED.mix(0.06).filled(),
                )))
                .pe()?;
            let hatch = frame.hatch(&infeasible, 14.0);
            chart
                .draw_series(
                    hatch
                        .into_iter()
                        .map(|(p, q)| PathElement::new(vec![p, q], CONSTRAINT_RED.mix(0.3))),
                )
                .pe()?;
        }
    }
    Ok(())
}

/// The tubes: every translated polygon opaque inside one semi-transparent group, so that
/// overlapping cross-sections do not darken.
fn draw_tubes(
    root: &Root<'_>,
    chart: &mut Chart<'_, '_>,
    scene: &PhaseScene<'_>,
) -> Result<(), PlotError> {
    let rect = scene.rect;
    // Robust tube MPC's tube is z_k ⊕ E around the nominal state z_k; without z_k there is
    // no tube to draw (a tube around the mean of x_k would be wrong).
    for (c, s, e) in scene.series() {
        if e.tube.is_empty() || c.nominal_mean.is_empty() {
            continue;
        }
        group_begin(root, 0.16)?;
        let cuts = rect_cuts(rect);
        let polys: Vec<Vec<(f64, f64)>> = nominal_points(c)
            .iter()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .map(|&(x, y)| {
                let p: Vec<(f64, f64)> = e.tube.iter().map(|v| (x + v[0], y + v[1])).collect();
                clip_polygon(&p, &cuts)
            })
            .filter(|p| p.len() >= 3)
            .collect();
        chart
            .draw_series(
                polys
                    .into_iter()
                    .map(|p| Polygon::new(p, s.color.mix(1.0).filled())),
            )
            .pe()?;
        group_end(root)?;
    }
    Ok(())
}

/// The terminal sets, clipped to the window: each controller's outline has its own dash
/// pattern and a name tag, so that overlapping projections stay apart. Returns the tags, which
/// are drawn after everything else ([`draw_tags`]).
fn draw_terminal_sets(
    chart: &mut Chart<'_, '_>,
    scene: &PhaseScene<'_>,
    frame: &Frame,
) -> Result<Vec<Tag>, PlotError> {
    let mut tags = Vec::new();
    for (c, s, e) in scene.series() {
        let TerminalView::Outline(mut outline) = terminal_view(e, scene.rect) else {
            continue;
        };
        // The top-left vertex: the tag goes just inside it.
        let corner = outline
            .iter()
            .copied()
            .fold((f64::NAN, f64::NEG_INFINITY), |a, p| {
                if p.1 > a.1 || (p.1 == a.1 && p.0 < a.0) {
                    p
                } else {
                    a
                }
            });
        if let Some(&first) = outline.first() {
            outline.push(first);
        }
        chart
            .draw_series(std::iter::once(Polygon::new(
                outline.clone(),
                s.color.mix(0.05).filled(),
            )))
            .pe()?;
        draw_dashed(chart, &outline, s.dash, s.color.stroke_width(2))?;
        tags.push((
            format!("Zf {}", c.name),
            darken(s.color, MEAN_SHADE),
            frame.to_pixel(corner),
        ));
    }
    Ok(tags)
}

/// The state constraints' lines.
fn draw_state_constraints(
    chart: &mut Chart<'_, '_>,
    scene: &PhaseScene<'_>,
) -> Result<(), PlotError> {
    for hp in scene.constraints {
        if let Some(seg) = boundary_segment(hp, scene.rect) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![seg.0, seg.1],
                    CONSTRAINT_RED.stroke_width(2),
                )))
                .pe()?;
        }
    }
    Ok(())
}

/// The plan's bounds f − η_i per prediction step i, as ticks on the top edge (bounds on x1)
/// and the right edge (bounds on x2): they run from the state constraint towards the
/// asymptotic f − η̄ without a line across the plot for every i.
fn draw_step_ticks(
    chart: &mut Chart<'_, '_>,
    scene: &PhaseScene<'_>,
    frame: &Frame,
) -> Result<(), PlotError> {
    for (s, e) in scene.styles.iter().zip(scene.extras) {
        let ticks: Vec<_> = e
            .tightened_steps
            .iter()
            .flatten()
            .filter_map(|hp| frame.edge_tick(hp, 14.0))
            .collect();
        chart
            .draw_series(
                ticks
                    .into_iter()
                    .map(|(p, q)| PathElement::new(vec![p, q], s.color.stroke_width(2))),
            )
            .pe()?;
    }
    Ok(())
}

/// The tightened constraints (asymptotic), dashed in the controller's colour.
fn draw_tightened(chart: &mut Chart<'_, '_>, scene: &PhaseScene<'_>) -> Result<(), PlotError> {
    for (s, e) in scene.styles.iter().zip(scene.extras) {
        for (_, hps) in &e.tightened {
            for hp in hps {
                if let Some(seg) = boundary_segment(hp, scene.rect) {
                    chart
                        .draw_series(std::iter::once(DashedPathElement::new(
                            vec![seg.0, seg.1],
                            8,
                            5,
                            s.color.stroke_width(2),
                        )))
                        .pe()?;
                }
            }
        }
    }
    Ok(())
}

/// The mean trajectories: a white halo under each line, and markers on at most about 60 of
/// their points.
fn draw_mean_trajectories(
    chart: &mut Chart<'_, '_>,
    scene: &PhaseScene<'_>,
) -> Result<(), PlotError> {
    for (c, s) in scene.data.controllers.iter().zip(scene.styles) {
        let pts = mean_points(c);
        for seg in finite_segments(&pts) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    seg.clone(),
                    WHITE.mix(0.9).stroke_width(5),
                )))
                .pe()?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    seg,
                    s.color.stroke_width(2),
                )))
                .pe()?;
        }
        let every = pts.len().div_ceil(60).max(1);
        let marks: Vec<(f64, f64)> = pts
            .iter()
            .step_by(every)
            .copied()
            .filter(|p| p.0.is_finite() && p.1.is_finite())
            .collect();
        draw_markers(
            chart,
            &marks,
            s.marker,
            4.0,
            s.color.filled(),
            WHITE.stroke_width(1),
        )?;
    }
    Ok(())
}

/// The start of every mean trajectory (its first finite point), as a larger white square.
fn draw_start_markers(chart: &mut Chart<'_, '_>, scene: &PhaseScene<'_>) -> Result<(), PlotError> {
    for c in &scene.data.controllers {
        if let Some(&start) = mean_points(c)
            .iter()
            .find(|p| p.0.is_finite() && p.1.is_finite())
        {
            draw_markers(
                chart,
                &[start],
                Marker::Square,
                6.5,
                WHITE.filled(),
                BLACK.stroke_width(2),
            )?;
        }
    }
    Ok(())
}

/// The terminal-set tags, last, on a light backing, each moved down until it overlaps no
/// earlier tag: sets often share a corner (the same setpoint), and overprinted names cannot be
/// read.
fn draw_tags(chart: &mut Chart<'_, '_>, tags: &[Tag], frame: &Frame) -> Result<(), PlotError> {
    let boxes = place_tags(
        &tags
            .iter()
            .map(|(text, _, at)| (*at, tag_width(text, TAG_FONT), TAG_HEIGHT))
            .collect::<Vec<_>>(),
        (frame.pw, frame.ph),
    );
    for ((text, colour, _), b) in tags.iter().zip(&boxes) {
        let (p, q) = (frame.to_data((b[0], b[1])), frame.to_data((b[2], b[3])));
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [p, q],
                WHITE.mix(0.8).filled(),
            )))
            .pe()?;
        let ts = TextStyle::from((FONT, TAG_FONT).into_font())
            .color(colour)
            .pos(Pos::new(HPos::Left, VPos::Top));
        chart
            .draw_series(std::iter::once(
                EmptyElement::at(p) + Text::new(xml_safe(text), (2, 1), ts),
            ))
            .pe()?;
    }
    Ok(())
}

/// Font size of the terminal-set tags, in pixels.
const TAG_FONT: u32 = 16;
/// Height of a tag's box, in pixels.
const TAG_HEIGHT: f64 = 19.0;

/// The width of a tag's box: the legend's text-width estimate plus the backing's margins.
fn tag_width(text: &str, font: u32) -> f64 {
    text_width(text, f64::from(font), false) + 6.0
}

/// How a terminal set appears in the window.
enum TerminalView {
    /// No terminal set, or none of it in the window.
    None,
    /// It contains (nearly) the whole window: an outline along the frame would say nothing.
    CoversWindow,
    /// Its outline clipped to the window.
    Outline(Vec<(f64, f64)>),
}

/// The part of a controller's terminal set inside the window `rect`.
fn terminal_view(e: &PhaseExtras, rect: [f64; 4]) -> TerminalView {
    if e.terminal.is_empty() {
        return TerminalView::None;
    }
    let poly: Vec<(f64, f64)> = e.terminal.iter().map(|v| (v[0], v[1])).collect();
    let clipped = clip_polygon(&poly, &rect_cuts(rect));
    if clipped.len() < 3 {
        return TerminalView::None;
    }
    let window = (rect[1] - rect[0]) * (rect[3] - rect[2]);
    if polygon_area(&clipped) >= 0.98 * window {
        TerminalView::CoversWindow
    } else {
        TerminalView::Outline(clipped)
    }
}
