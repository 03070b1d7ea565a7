//! Tests of the figures on synthetic data.

use super::*;
use std::path::{Path, PathBuf};

use super::fig1::shown_runs;
use super::geometry::*;
use super::style::*;
use super::svg::*;

/// A small deterministic generator (no extra dependency).
struct Lcg(u64);

impl Lcg {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }

    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-12);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// One controller on a damped 2-state system from x0 = (-2.5, 2.6) towards (1.6, 0.4),
/// with a persistent disturbance from k = 20.
fn controller(
    name: &str,
    label: &str,
    runs: usize,
    steps: usize,
    gain: f64,
    seed: u64,
) -> ControllerSeries {
    let mut rng = Lcg(seed);
    let bounds = [2.0, 3.0];
    let mut all = Vec::with_capacity(runs);
    for _ in 0..runs {
        let mut x = [-2.5, 2.6];
        let mut traj = vec![Vec::with_capacity(steps + 1), Vec::with_capacity(steps + 1)];
        for k in 0..=steps {
            traj[0].push(x[0]);
            traj[1].push(x[1]);
            let d = if k >= 20 { 0.15 } else { 0.0 };
            let target = [1.6, 0.4];
            x[0] += gain * (target[0] - x[0]) + 0.12 * rng.normal() + d;
            x[1] += 0.8 * gain * (target[1] - x[1]) + 0.1 * rng.normal();
        }
        all.push(traj);
    }
    let len = steps + 1;
    let mut mean = vec![vec![0.0; len]; 2];
    let mut viol = vec![0.0; len];
    for run in &all {
        for k in 0..len {
            for i in 0..2 {
                mean[i][k] += run[i][k] / runs as f64;
            }
            if (0..2).any(|i| run[i][k] > bounds[i]) {
                viol[k] += 1.0 / runs as f64;
            }
        }
    }
    ControllerSeries {
        name: name.to_string(),
        label: label.to_string(),
        runs: all,
        mean,
        violation_rate_any: viol,
        ..ControllerSeries::default()
    }
}

fn x_le(i: usize, b: f64) -> Halfplane {
    let mut h = vec![0.0; 2];
    h[i] = 1.0;
    Halfplane { h, f: b }
}

fn synthetic(runs: usize) -> FigureData {
    let eps: f64 = 0.2;
    let mut a = controller("dsrmpc", "DS-RMPC (proposed)", runs, 40, 0.18, 1);
    // A hand-made nominal trajectory for the tube (z_k a little inside the mean).
    a.nominal_mean = a
        .mean
        .iter()
        .map(|v| v.iter().map(|x| 0.9 * x).collect())
        .collect();
    let b = controller("rtmpc", "Robust tube MPC", runs, 40, 0.3, 2);
    let square = vec![[-0.3, -0.25], [0.3, -0.25], [0.3, 0.25], [-0.3, 0.25]];
    let terminal = vec![
        [0.9, 0.0],
        [1.6, -0.5],
        [2.0, 0.1],
        [1.9, 0.8],
        [1.3, 1.0],
        [0.9, 0.6],
    ];
    FigureData {
        title: "Synthetic scenario".to_string(),
        controllers: vec![a, b],
        state_constraints: vec![x_le(0, 2.0), x_le(1, 3.0)],
        epsilon: eps,
        epsilon_band: Some(eps + 3.0 * (eps * (1.0 - eps) / runs as f64).sqrt()),
        disturbance_step: Some(20),
        phase: vec![
            PhaseExtras {
                tightened: vec![("X ⊖ E".to_string(), vec![x_le(0, 1.7), x_le(1, 2.75)])],
                tube: square.clone(),
                terminal: terminal.clone(),
                ..PhaseExtras::default()
            },
            PhaseExtras {
                tightened: vec![(
                    "X ⊖ Z".to_string(),
                    vec![
                        x_le(0, 1.4),
                        Halfplane {
                            h: vec![1.0, 1.0],
                            f: 4.2,
                        },
                    ],
                )],
                tube: vec![],
                terminal: vec![],
                ..PhaseExtras::default()
            },
        ],
        ..FigureData::default()
    }
}

fn out_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join("helper_plots_test");
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir.join(name)
}

fn read_svg(path: &Path) -> String {
    assert!(path.exists(), "{} was not written", path.display());
    let s = std::fs::read_to_string(path).expect("read svg");
    assert!(
        s.starts_with("<svg") || s.starts_with("<?xml"),
        "not an SVG: {}",
        &s[..s.len().min(80)]
    );
    assert!(s.trim_end().ends_with("</svg>"));
    assert!(!s.contains(GROUP_SENTINEL), "sentinel left in the SVG");
    s
}

#[test]
fn fig1_is_written() {
    let data = synthetic(30);
    let path = out_path("fig1.svg");
    write_fig1(&path, &data).expect("fig1");
    let s = read_svg(&path);
    assert!(s.contains("Synthetic scenario"));
    assert!(s.contains("30 of 30 realizations shown"));
    assert!(s.contains("DS-RMPC (proposed): x1"));
    assert!(s.contains("Robust tube MPC: x2"));
    assert!(s.contains("x1 ≤ 2"));
    assert!(s.contains("x2 ≤ 3"));
    assert!(s.contains("persistent disturbance"));
}

#[test]
fn fig1_subsamples_many_runs() {
    let mut data = synthetic(450);
    data.controllers.truncate(1);
    let path = out_path("fig1_subsampled.svg");
    write_fig1(&path, &data).expect("fig1");
    let s = read_svg(&path);
    // every 3rd of 450 realizations
    assert!(
        s.contains("150 of 450 realizations shown"),
        "title count missing"
    );
    assert_eq!(shown_runs(1000).len(), 200);
    assert_eq!(shown_runs(1000)[1], 5);
    assert_eq!(shown_runs(201).len(), 101);
    assert_eq!(shown_runs(200).len(), 200);
}

#[test]
fn violation_is_written() {
    let data = synthetic(30);
    let path = out_path("violation.svg");
    write_violation(&path, &data).expect("violation");
    let s = read_svg(&path);
    assert!(s.contains("Synthetic scenario"));
    assert!(s.contains("DS-RMPC (proposed)"));
    assert!(s.contains("Robust tube MPC"));
    assert!(s.contains("ε = 20%"));
    assert!(s.contains("ε + 3σ"));
    assert!(s.contains("persistent disturbance"));
}

#[test]
fn phase_is_written() {
    let data = synthetic(30);
    let path = out_path("phase.svg");
    write_phase(&path, &data).expect("phase");
    let s = read_svg(&path);
    assert!(s.contains("Synthetic scenario"));
    assert!(s.contains("DS-RMPC (proposed)"));
    assert!(s.contains("Robust tube MPC"));
    assert!(s.contains("x1 ≤ 2"));
    assert!(s.contains("x2 ≤ 3"));
    assert!(s.contains("X ⊖ E"));
    assert!(s.contains("terminal set (projection)"));
    assert!(s.contains("<g opacity=\"0.16\">"), "tube group missing");
    assert_eq!(s.matches("<g ").count(), s.matches("</g>").count());
}

#[test]
fn four_controllers_and_1000_runs() {
    let mut data = synthetic(1000);
    data.controllers
        .push(controller("smpc", "Stochastic MPC", 1000, 40, 0.25, 3));
    data.controllers
        .push(controller("nominal", "Nominal MPC", 1000, 40, 0.4, 4));
    data.phase.push(PhaseExtras::default());
    data.phase.push(PhaseExtras {
        tightened: vec![],
        tube: vec![[-0.1, -0.1], [0.1, -0.1], [0.0, 0.15]],
        terminal: vec![],
        ..PhaseExtras::default()
    });
    let path = out_path("fig1_four.svg");
    write_fig1(&path, &data).expect("fig1");
    let s = read_svg(&path);
    assert!(s.contains("200 of 1000 realizations shown"));
    assert!(s.contains("Nominal MPC: x2"));
    // 4 controllers × 2 states × 200 realizations stay well under 2 MB.
    assert!(s.len() < 2_000_000, "fig1 is {} bytes", s.len());
    write_violation(&out_path("violation_four.svg"), &data).expect("violation");
    write_phase(&out_path("phase_four.svg"), &data).expect("phase");
}

#[test]
fn colours_are_consistent() {
    let data = synthetic(5);
    let a = series_styles(&data.controllers);
    let mut rev = data.controllers.clone();
    rev.reverse();
    let b = series_styles(&rev);
    assert_eq!(a[0].color, b[1].color);
    assert_eq!(a[1].color, b[0].color);
    let unknown = vec![
        ControllerSeries {
            name: "foo".into(),
            ..Default::default()
        },
        ControllerSeries {
            name: "dsrmpc".into(),
            ..Default::default()
        },
    ];
    let s = series_styles(&unknown);
    assert_eq!(s[1].color, PALETTE[0]);
    assert_ne!(s[0].color, PALETTE[0]);
}

fn assert_invalid(r: Result<(), PlotError>) {
    match r {
        Err(PlotError::Invalid(_)) => {}
        other => panic!("expected Invalid, got {other:?}"),
    }
}

fn all_three(data: &FigureData, stem: &str) -> [Result<(), PlotError>; 3] {
    [
        write_fig1(&out_path(&format!("{stem}_fig1.svg")), data),
        write_violation(&out_path(&format!("{stem}_viol.svg")), data),
        write_phase(&out_path(&format!("{stem}_phase.svg")), data),
    ]
}

#[test]
fn empty_controllers_are_errors() {
    let mut data = synthetic(3);
    data.controllers.clear();
    data.phase.clear();
    for r in all_three(&data, "empty") {
        assert_invalid(r);
    }
    let mut data = synthetic(3);
    data.controllers[0].mean.clear();
    for r in all_three(&data, "nomean") {
        assert_invalid(r);
    }
}

#[test]
fn mismatched_lengths_are_errors() {
    let base = synthetic(4);

    let mut d = base.clone();
    d.controllers[1].runs[2][0].pop();
    for r in all_three(&d, "runlen") {
        assert_invalid(r);
    }

    let mut d = base.clone();
    d.controllers[0].runs[1].pop();
    for r in all_three(&d, "runstates") {
        assert_invalid(r);
    }

    let mut d = base.clone();
    d.controllers[0].mean[1].push(0.0);
    for r in all_three(&d, "meanlen") {
        assert_invalid(r);
    }

    let mut d = base.clone();
    d.controllers[1].violation_rate_any.pop();
    for r in all_three(&d, "viollen") {
        assert_invalid(r);
    }

    let mut d = base.clone();
    d.state_constraints[0].h.push(0.0);
    for r in all_three(&d, "hlen") {
        assert_invalid(r);
    }

    let mut d = base.clone();
    d.phase.pop();
    assert_invalid(write_phase(&out_path("phaselen.svg"), &d));

    let mut d = base.clone();
    d.phase[0].tube.truncate(2);
    assert_invalid(write_phase(&out_path("tube2.svg"), &d));

    let mut d = base.clone();
    d.controllers[0].violation_rate_any.clear();
    assert_invalid(write_violation(&out_path("violempty.svg"), &d));

    let mut d = base.clone();
    d.controllers[0].violation_rate_any[3] = 12.0; // a percentage passed by mistake
    assert_invalid(write_violation(&out_path("violpct.svg"), &d));

    let mut d = base;
    d.epsilon = f64::NAN;
    assert_invalid(write_violation(&out_path("epsnan.svg"), &d));
}

#[test]
fn odd_but_valid_data_is_drawn() {
    // Non-finite values, no runs, one step, disturbance beyond the horizon, no phase extras,
    // 3 states with a constraint on x3, unknown controller names.
    let mut data = synthetic(3);
    data.phase.clear();
    data.disturbance_step = Some(500);
    data.epsilon_band = Some(1.4);
    for c in &mut data.controllers {
        c.name = "custom".to_string();
        c.mean.push(vec![0.5; c.mean[0].len()]);
        c.nominal_mean.clear();
        for run in &mut c.runs {
            run.push(vec![0.5; run[0].len()]);
        }
    }
    data.state_constraints = vec![
        Halfplane {
            h: vec![1.0, 0.0, 0.0],
            f: 2.0,
        },
        Halfplane {
            h: vec![0.0, 0.0, -1.0],
            f: 1.0,
        },
        Halfplane {
            h: vec![1.0, -0.5, 1.0],
            f: 3.0,
        },
    ];
    data.controllers[0].runs[0][0][5] = f64::NAN;
    data.controllers[0].mean[1][7] = f64::INFINITY;
    data.controllers[1].runs.clear();
    for r in all_three(&data, "odd") {
        r.expect("odd data must be drawn");
    }
    // The disturbance at k = 500 lies beyond the 40 steps: not drawn, not in the legend.
    for f in ["odd_fig1.svg", "odd_viol.svg"] {
        let s = read_svg(&out_path(f));
        assert!(!s.contains("persistent disturbance"), "{f}");
    }

    let mut one = synthetic(2);
    for c in &mut one.controllers {
        for v in c.mean.iter_mut() {
            v.truncate(1);
        }
        for v in c.nominal_mean.iter_mut() {
            v.truncate(1);
        }
        for run in &mut c.runs {
            for v in run.iter_mut() {
                v.truncate(1);
            }
        }
        c.violation_rate_any.truncate(1);
    }
    for r in all_three(&one, "onestep") {
        r.expect("a single step must be drawn");
    }
}

#[test]
fn unwritable_path_is_an_error() {
    let data = synthetic(3);
    let path = out_path("no_such_dir").join("sub").join("fig.svg");
    match write_fig1(&path, &data) {
        Err(PlotError::Plot(_)) => {}
        other => panic!("expected Plot error, got {other:?}"),
    }
}

#[test]
fn geometry_helpers() {
    let rect = [0.0, 4.0, 0.0, 4.0];
    let hp = Halfplane {
        h: vec![1.0, 1.0],
        f: 2.0,
    };
    let seg = boundary_segment(&hp, rect).expect("segment");
    for p in [seg.0, seg.1] {
        assert!((p.0 + p.1 - 2.0).abs() < 1e-9);
    }
    // The line is outside the rectangle.
    let far = Halfplane {
        h: vec![1.0, 0.0],
        f: 10.0,
    };
    assert!(boundary_segment(&far, rect).is_none());
    // The infeasible corner x + y >= 6 of [0, 4]^2 is a triangle.
    let tri = clip_polygon(&rect_polygon(rect), &[(-1.0, -1.0, -6.0)]);
    assert_eq!(tri.len(), 3);
    assert_eq!(fmt_num(2.0), "2");
    assert_eq!(fmt_num(-0.0), "0");
    assert_eq!(fmt_num(0.12345), "0.1235");
    assert_eq!(fmt_pct(20.0), "20%");
    assert_eq!(fmt_pct(32.65), "32.6%");
    assert_eq!(fmt_tick(&0.30000000000000004), "0.3");
    assert_eq!(fmt_axis(2.7755575615628914e-17, 1.8), "0");
    assert_eq!(fmt_axis(-0.2, 1.8), "-0.2");
    assert_eq!(
        format_halfplane(&Halfplane {
            h: vec![1.0, -0.5],
            f: 3.0
        }),
        "x1 - 0.5 x2 ≤ 3"
    );
    assert_eq!(format_halfplane(&x_le(1, 3.0)), "x2 ≤ 3");
    assert_eq!(fig_title("", "mean trajectories"), "Mean trajectories");
    assert_eq!(fig_title("DC-DC", "mean"), "DC-DC: mean");
    assert_eq!(
        format_halfplane(&Halfplane {
            h: vec![-2.0, 0.0],
            f: 4.0
        }),
        "x1 ≥ -2"
    );
    let g = group_opacity(&format!(
        "<svg>\n<text x=\"0\">\n{GROUP_SENTINEL}:begin:0.250\n</text>\n<polygon/>\n<text>\n{GROUP_SENTINEL}:end\n</text>\n</svg>\n"
    ));
    assert_eq!(g, "<svg>\n<g opacity=\"0.25\">\n<polygon/>\n</g>\n</svg>\n");
}

#[test]
fn tags_are_placed_apart_and_inside() {
    let disjoint =
        |a: &[f64; 4], b: &[f64; 4]| a[2] <= b[0] || b[2] <= a[0] || a[3] <= b[1] || b[3] <= a[1];
    // Three tags wanted at one corner, one near the bottom-right corner of a 400 x 300 area.
    let tags = [
        ((100.0, 50.0), 80.0, 19.0),
        ((100.0, 50.0), 60.0, 19.0),
        ((110.0, 55.0), 90.0, 19.0),
        ((390.0, 295.0), 80.0, 19.0),
    ];
    let boxes = place_tags(&tags, (400.0, 300.0));
    assert_eq!(boxes.len(), 4);
    assert_eq!(
        boxes[0],
        [103.0, 53.0, 183.0, 72.0],
        "the first keeps its place"
    );
    for (i, a) in boxes.iter().enumerate() {
        assert!(
            a[0] >= 0.0 && a[1] >= 0.0 && a[2] <= 400.0 && a[3] <= 300.0,
            "{a:?}"
        );
        for b in &boxes[..i] {
            assert!(disjoint(a, b), "{a:?} overlaps {b:?}");
        }
    }
    // A tag with no room below its competitor goes above it.
    let low = place_tags(
        &[((10.0, 280.0), 50.0, 19.0), ((12.0, 280.0), 50.0, 19.0)],
        (400.0, 300.0),
    );
    assert!(
        disjoint(&low[0], &low[1]) && low[1][3] <= low[0][1],
        "{low:?}"
    );
}

#[test]
fn edge_ticks_start_at_the_top_or_right_edge() {
    let frame = Frame {
        rect: [0.0, 4.0, 0.0, 4.0],
        pw: 400.0,
        ph: 400.0,
    };
    let close = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
    // x1 ≤ 1: from the top edge, 14 px (0.14) down.
    let (p, q) = frame.edge_tick(&x_le(0, 1.0), 14.0).expect("tick");
    assert!(close(p, (1.0, 4.0)) && close(q, (1.0, 3.86)), "{p:?} {q:?}");
    // x2 ≤ 2: from the right edge, 14 px to the left.
    let (p, q) = frame.edge_tick(&x_le(1, 2.0), 14.0).expect("tick");
    assert!(close(p, (4.0, 2.0)) && close(q, (3.86, 2.0)), "{p:?} {q:?}");
    // x1 + x2 ≤ 6 leaves through the top-right corner region: along the line, 14 px long.
    let hp = Halfplane {
        h: vec![1.0, 1.0],
        f: 6.0,
    };
    let (p, q) = frame.edge_tick(&hp, 14.0).expect("tick");
    assert!((p.0 + p.1 - 6.0).abs() < 1e-9 && (q.0 + q.1 - 6.0).abs() < 1e-9);
    assert!(((p.0 - q.0).hypot(p.1 - q.1) - 0.14).abs() < 1e-9);
    assert!(
        p.0 == 4.0 || p.1 == 4.0,
        "{p:?} is on the top or right edge"
    );
    // Outside the window: none.
    assert!(frame.edge_tick(&x_le(0, 9.0), 14.0).is_none());
}

#[test]
fn stroke_opacity_draws_as_element_opacity() {
    // Crossing pale polylines (one crossing itself), as plotters writes them.
    let body = r##"<polyline fill="none" opacity="0.5" stroke="#0072B2" stroke-width="2" points="0,0 60,40 0,40 60,0 "/>
<polyline fill="none" opacity="0.3" stroke="#E69F00" stroke-width="3" points="0,20 60,20 "/>"##;
    let doc = |b: &str| {
        format!(
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="60" height="40"><rect width="60" height="40" fill="white"/>{b}</svg>"#
        )
    };
    let converted = stroke_opacity(body);
    assert_eq!(converted.matches("stroke-opacity=").count(), 2);
    let a = resvg::tiny_skia::Pixmap::decode_png(&svg_to_png(&doc(body)).unwrap()).unwrap();
    let b = resvg::tiny_skia::Pixmap::decode_png(&svg_to_png(&doc(&converted)).unwrap()).unwrap();
    let worst = a
        .pixels()
        .iter()
        .zip(b.pixels())
        .map(|(p, q)| {
            [
                p.red().abs_diff(q.red()),
                p.green().abs_diff(q.green()),
                p.blue().abs_diff(q.blue()),
            ]
            .into_iter()
            .max()
            .unwrap_or(0)
        })
        .max()
        .unwrap_or(0);
    assert!(worst <= 2, "pixels differ by up to {worst} levels");
}

/// Regression: a 5000-character state name ran over the neighbouring panel of fig1; names
/// drawn are cut to MAX_LABEL_CHARS with an ellipsis, short ones are kept.
#[test]
fn long_names_are_cut_to_the_room_of_a_label() {
    let long = "v".repeat(5000);
    let cut = shortened(&long, MAX_LABEL_CHARS);
    assert_eq!(cut.chars().count(), MAX_LABEL_CHARS);
    assert!(cut.ends_with('…'));
    assert_eq!(shortened("voltage", MAX_LABEL_CHARS), "voltage");
    let wide = "é".repeat(100);
    assert_eq!(shortened(&wide, 10).chars().count(), 10);
    let title = fig_title(&"s".repeat(500), "what");
    assert!(title.chars().count() <= 2 * MAX_LABEL_CHARS + 6, "{title}");
}
