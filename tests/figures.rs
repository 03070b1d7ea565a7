//! The figures of issue 12, checked in the written SVG (and PNG): consistent counts, shared
//! y-ranges, setpoint lines and offsets, legend colours, the violation plot's scale and single
//! disturbance label, the phase plane's tube around the nominal state and its window, PNGs
//! with text, `--keep 0`, the serde form of `FigureData` and the scenario's state names.

use std::collections::BTreeMap;
use std::path::PathBuf;

use dsmpc::report::plots::{
    fig1_svg, phase_svg, violation_svg, ControllerSeries, FigureData, Halfplane, OutputInfo,
    PhaseExtras,
};
use dsmpc::report::{
    figure_frame, fill_runs, fill_statistics, write_figure_files, write_figures, KeptRun,
};
use dsmpc::scenario::{Scenario, DEFAULT_SCENARIO};
use dsmpc::sim::MonteCarloOptions;
use dsmpc::study::Study;

/// One `<text>` element: position and content.
#[derive(Debug, Clone)]
struct SvgText {
    x: f64,
    y: f64,
    text: String,
}

fn attr(tag: &str, name: &str) -> Option<String> {
    let key = format!(" {name}=\"");
    let start = tag.find(&key)? + key.len();
    let end = tag[start..].find('"')? + start;
    Some(tag[start..end].to_string())
}

fn texts(svg: &str) -> Vec<SvgText> {
    let mut out = Vec::new();
    let mut rest = svg;
    while let Some(p) = rest.find("<text") {
        let after = &rest[p..];
        let Some(close) = after.find('>') else { break };
        let Some(end) = after.find("</text>") else {
            break;
        };
        let tag = &after[..close];
        out.push(SvgText {
            x: attr(tag, "x")
                .and_then(|v| v.parse().ok())
                .unwrap_or(f64::NAN),
            y: attr(tag, "y")
                .and_then(|v| v.parse().ok())
                .unwrap_or(f64::NAN),
            text: after[close + 1..end].trim().to_string(),
        });
        rest = &after[end..];
    }
    out
}

/// One `<polyline>`: stroke colour, stroke width, dash array (if any) and points.
#[derive(Debug, Clone)]
struct SvgLine {
    stroke: String,
    width: String,
    points: Vec<(f64, f64)>,
}

fn polylines(svg: &str) -> Vec<SvgLine> {
    svg.split("<polyline")
        .skip(1)
        .filter_map(|s| {
            let tag = &s[..s.find("/>")?];
            let points = attr(tag, "points")?
                .split_whitespace()
                .filter_map(|p| {
                    let (a, b) = p.split_once(',')?;
                    Some((a.parse().ok()?, b.parse().ok()?))
                })
                .collect();
            Some(SvgLine {
                stroke: attr(tag, "stroke")?,
                width: attr(tag, "stroke-width").unwrap_or_default(),
                points,
            })
        })
        .collect()
}

fn x_le(n: usize, i: usize, b: f64) -> Halfplane {
    let mut h = vec![0.0; n];
    h[i] = 1.0;
    Halfplane { h, f: b }
}

/// A controller whose x1 and x2 relax from (2.5, 2.8) to (scale, scale/2) with ripples.
fn series(name: &str, label: &str, scale: f64, runs: usize, offset: f64) -> ControllerSeries {
    let len = 41;
    let traj = |r: usize, i: usize| -> Vec<f64> {
        (0..len)
            .map(|k| {
                let t = (-(k as f64) / 6.0).exp();
                let target = if i == 0 { scale } else { scale / 2.0 };
                let start = if i == 0 { 2.5 } else { 2.8 };
                target + (start - target) * t + 0.05 * ((r * 7 + k * 3 + i) as f64).sin()
            })
            .collect()
    };
    let all: Vec<Vec<Vec<f64>>> = (0..runs).map(|r| vec![traj(r, 0), traj(r, 1)]).collect();
    let mean: Vec<Vec<f64>> = (0..2)
        .map(|i| {
            (0..len)
                .map(|k| all.iter().map(|r| r[i][k]).sum::<f64>() / runs.max(1) as f64)
                .collect()
        })
        .collect();
    let mut viol = vec![0.0; len];
    viol[0] = 1.0;
    viol[6] = 0.08;
    ControllerSeries {
        name: name.into(),
        label: label.into(),
        kept_runs: runs,
        run_ids: (0..runs).collect(),
        runs: all,
        mean_output: vec![mean[1].clone()],
        mean_output_offset: vec![offset],
        mean,
        violation_rate_any: viol,
        ..ControllerSeries::default()
    }
}

fn synthetic() -> FigureData {
    FigureData {
        title: "synthetic".into(),
        controllers: vec![
            series("dsrmpc", "DS-RMPC (proposed)", 0.5, 30, 0.0),
            series("smpc", "Stochastic MPC", 1.5, 30, 0.37),
        ],
        state_constraints: vec![x_le(2, 0, 2.0), x_le(2, 1, 3.0)],
        epsilon: 0.2,
        epsilon_band: Some(0.25),
        disturbance_step: Some(5),
        state_names: vec!["inductor current".into(), "output voltage".into()],
        outputs: vec![OutputInfo {
            name: "voltage".into(),
            state: Some(1),
            setpoint: vec![0.7; 41],
        }],
        total_runs: 1000,
        ..FigureData::default()
    }
}

fn out_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("dsmpc_figures_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

#[test]
fn fig1_title_counts_match_and_labels_name_the_states() {
    let svg = fig1_svg(&synthetic()).expect("fig1");
    let all: Vec<String> = texts(&svg).into_iter().map(|t| t.text).collect();
    assert!(
        all.iter()
            .any(|t| t.contains("30 of 1000 realizations shown") && t.contains("mean of all 1000")),
        "{all:?}"
    );
    assert!(!svg.contains("all realizations"));
    // The count is said once, in the title: no panel contradicts it.
    assert_eq!(all.iter().filter(|t| t.contains(" shown")).count(), 1);
    assert!(all.iter().any(|t| t == "x1: inductor current"));
    assert!(all.iter().any(|t| t == "x2: output voltage"));
    assert!(all.iter().any(|t| t == "time step k"));
    assert!(all
        .iter()
        .any(|t| t == "DS-RMPC (proposed): output voltage"));
}

#[test]
fn fig1_panels_of_a_state_share_one_y_range() {
    let data = synthetic();
    let svg = fig1_svg(&data).expect("fig1");
    // The y tick labels of each column, per row (row by the panel's vertical band).
    let (top, row_h) = (56.0 + 72.0, 330.0);
    let mut ticks: BTreeMap<(usize, usize), Vec<String>> = BTreeMap::new();
    for t in texts(&svg) {
        if t.text.parse::<f64>().is_err() || !t.y.is_finite() || t.y < top {
            continue;
        }
        // y labels are right-aligned left of the axis: x < 80 (column 0) or 600..680.
        let col = if t.x < 80.0 {
            0
        } else if (600.0..680.0).contains(&t.x) {
            1
        } else {
            continue;
        };
        let row = ((t.y - top) / row_h) as usize;
        ticks.entry((col, row)).or_default().push(t.text);
    }
    for col in 0..2 {
        let a = ticks.get(&(col, 0)).expect("row 0 ticks");
        let b = ticks.get(&(col, 1)).expect("row 1 ticks");
        assert!(a.len() >= 3, "{a:?}");
        assert_eq!(a, b, "column {col}: the controllers' panels differ");
    }
}

#[test]
fn fig1_output_panels_show_setpoint_and_offset() {
    let svg = fig1_svg(&synthetic()).expect("fig1");
    // The setpoint is a dashed black line in both controllers' x2 panels (x > 600).
    let setpoint_segments: Vec<SvgLine> = polylines(&svg)
        .into_iter()
        .filter(|l| l.stroke == "#141414" && l.points.iter().all(|p| p.0 > 600.0))
        .collect();
    let rows: std::collections::BTreeSet<usize> = setpoint_segments
        .iter()
        .map(|l| ((l.points[0].1 - 128.0) / 330.0) as usize)
        .collect();
    assert_eq!(rows.len(), 2, "setpoint line missing in a panel: {rows:?}");
    let all: Vec<String> = texts(&svg).into_iter().map(|t| t.text).collect();
    assert!(
        all.iter().any(|t| t == "voltage: mean offset +0.0000"),
        "{all:?}"
    );
    assert!(
        all.iter().any(|t| t == "voltage: mean offset +0.3700"),
        "{all:?}"
    );
    assert!(all.iter().any(|t| t == "setpoint of the output"));
}

#[test]
fn fig1_legend_swatches_have_the_line_colours() {
    let svg = fig1_svg(&synthetic()).expect("fig1");
    let lines = polylines(&svg);
    let legend: std::collections::BTreeSet<&str> = lines
        .iter()
        .filter(|l| l.width == "4" && l.points.iter().all(|p| p.1 < 128.0))
        .map(|l| l.stroke.as_str())
        .collect();
    let means: std::collections::BTreeSet<&str> = lines
        .iter()
        .filter(|l| l.width == "3" && l.points.len() > 10 && l.points[0].1 > 128.0)
        .map(|l| l.stroke.as_str())
        .collect();
    assert_eq!(legend.len(), 2, "{legend:?}");
    assert_eq!(legend, means);
    assert!(
        !legend.iter().any(|c| c.starts_with("#6E6E6E")),
        "grey swatch"
    );
}

#[test]
fn violation_scale_ignores_k0_and_labels_the_disturbance_once() {
    let svg = violation_svg(&synthetic()).expect("violation");
    assert_eq!(svg.matches("persistent disturbance").count(), 1);
    let all = texts(&svg);
    assert!(all
        .iter()
        .any(|t| t.text.contains("k = 0 (off scale)") && t.text.contains("100%")));
    // k ≥ 1 peaks at 8 %, ε + 3σ at 25 %: the axis ends at 50, not 100.
    let ticks: Vec<f64> = all
        .iter()
        .filter(|t| t.x < 100.0)
        .filter_map(|t| t.text.parse().ok())
        .collect();
    let top = ticks.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!((25.0..100.0).contains(&top), "axis top {top}: {ticks:?}");
}

#[test]
fn phase_tube_follows_the_nominal_trajectory_and_window_fits_the_data() {
    let mut data = synthetic();
    let square = vec![[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]];
    data.phase = vec![
        PhaseExtras {
            tube: square.clone(),
            // A terminal set far below the data must not stretch the window.
            terminal: vec![[0.0, -6.0], [1.0, -6.0], [1.0, -5.0], [0.0, -5.0]],
            ..PhaseExtras::default()
        },
        PhaseExtras::default(),
    ];
    // Without a nominal trajectory no tube is drawn.
    let svg = phase_svg(&data).expect("phase");
    assert!(!svg.contains("<g opacity"));
    assert!(!svg.contains("around the mean nominal state"));
    let ticks: Vec<f64> = texts(&svg)
        .iter()
        .filter(|t| t.x < 100.0)
        .filter_map(|t| t.text.parse().ok())
        .collect();
    let low = ticks.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(low > -1.0, "the window reaches down to {low}: {ticks:?}");

    data.controllers[0].nominal_mean = data.controllers[0]
        .mean
        .iter()
        .map(|v| v.iter().map(|x| x - 0.3).collect())
        .collect();
    let svg = phase_svg(&data).expect("phase");
    assert!(svg.contains("<g opacity=\"0.16\">"));
    assert!(svg.contains("tube z ⊕ E around the mean nominal state"));
    let group = &svg[svg.find("<g opacity").unwrap()..svg.find("</g>").unwrap()];
    assert_eq!(
        group.matches("<polygon").count(),
        41,
        "one cross-section per step"
    );
}

#[test]
fn figure_files_include_pngs_with_text() {
    let dir = out_dir("png");
    let mut data = synthetic();
    data.phase.clear();
    let paths = write_figure_files(&dir, &data).expect("figures");
    let names: Vec<String> = paths
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "fig1.svg",
            "fig1.png",
            "violation.svg",
            "violation.png",
            "phase.svg",
            "phase.png"
        ]
    );
    for stem in ["fig1", "violation", "phase"] {
        let svg = std::fs::read_to_string(dir.join(format!("{stem}.svg"))).unwrap();
        let w: u32 = attr(&svg[..svg.find('>').unwrap()], "width")
            .unwrap()
            .parse()
            .unwrap();
        let h: u32 = attr(&svg[..svg.find('>').unwrap()], "height")
            .unwrap()
            .parse()
            .unwrap();
        let png = std::fs::read(dir.join(format!("{stem}.png"))).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let img = resvg::tiny_skia::Pixmap::decode_png(&png).expect("valid PNG");
        assert_eq!((img.width(), img.height()), (w, h), "{stem}");
        // Dark pixels in the title band (the top 56 rows): the title's text rendered.
        let dark = img
            .pixels()
            .iter()
            .take((w * 56) as usize)
            .filter(|p| p.red() < 80 && p.green() < 80 && p.blue() < 80)
            .count();
        assert!(dark > 500, "{stem}: {dark} dark title pixels");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn non_finite_values_are_counted_in_the_figure() {
    let mut data = synthetic();
    data.controllers[0].runs[3][0][7] = f64::NAN;
    data.controllers[1].mean[1][2] = f64::INFINITY;
    let svg = fig1_svg(&data).expect("fig1");
    assert!(svg.contains("2 values that are not finite (NaN or ±∞) are left out"));
}

#[test]
fn figure_data_round_trips_through_json() {
    let data = synthetic();
    let json = serde_json::to_string(&data).expect("json");
    let back: FigureData = serde_json::from_str(&json).expect("parse");
    assert_eq!(back, data);
    // Missing keys take their defaults (a shard written by an older version).
    let sparse: FigureData = serde_json::from_str(r#"{"title": "t"}"#).expect("defaults");
    assert_eq!(sparse.title, "t");
    assert!(sparse.controllers.is_empty());
}

fn small_study(keep: usize) -> (Scenario, Study) {
    let mut scenario = Scenario::from_toml_str(DEFAULT_SCENARIO, "<embedded>").expect("dcdc");
    scenario.simulation.runs = 40;
    let options = MonteCarloOptions {
        keep,
        ..MonteCarloOptions::default()
    };
    let study = dsmpc::study::Study::builder(&scenario)
        .options(options.clone())
        .run()
        .expect("study");
    (scenario, study)
}

#[test]
fn keep_zero_draws_from_the_statistics() {
    let (scenario, study) = small_study(0);
    let dir = out_dir("keep0");
    let paths = write_figures(&dir, &scenario, &study).expect("figures with --keep 0");
    assert_eq!(paths.len(), 6);
    let svg = std::fs::read_to_string(dir.join("fig1.svg")).unwrap();
    assert!(svg.contains("0 of 40 realizations shown (none kept), mean of all 40"));
    // No thin lines: every long polyline in the panels is a mean (width 3) or its halo.
    assert!(polylines(&svg)
        .iter()
        .filter(|l| l.points.len() > 10)
        .all(|l| l.width == "3" || l.width == "6"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn dcdc_frame_statistics_and_runs_compose() {
    let (scenario, study) = small_study(10);
    let mut data = figure_frame(&scenario, &study.designs);
    assert_eq!(data.controllers.len(), study.designs.len());
    assert!(data.controllers.iter().all(|c| c.mean.is_empty()));
    // DC-DC: y = x2, so the output panels are the x2 panels.
    assert_eq!(data.outputs.len(), 1);
    assert_eq!(data.outputs[0].state, Some(1));
    assert_eq!(
        data.outputs[0].setpoint.len(),
        scenario.simulation.steps + 1
    );
    fill_statistics(&mut data, &study.statistics, 40);
    assert!(data.epsilon_band.is_some());
    let kept: Vec<(String, Vec<KeptRun>)> = data
        .controllers
        .iter()
        .map(|c| {
            let runs = (0..3)
                .map(|j| KeptRun {
                    id: 10 * j + 1,
                    states: c.mean.clone(),
                })
                .collect();
            (c.name.clone(), runs)
        })
        .collect();
    fill_runs(&mut data, &kept);
    assert_eq!(data.controllers[0].run_ids, vec![1, 11, 21]);
    assert_eq!(data.controllers[0].kept_runs, 3);
    let svg = fig1_svg(&data).expect("fig1");
    assert!(svg.contains("3 of 40 realizations shown"));
    // Stochastic MPC keeps an offset on y = x2; it is printed on its panel.
    let smpc = study
        .statistics
        .iter()
        .find(|(n, _)| n == "smpc")
        .map(|(_, s)| s.mean_output_offset[0])
        .expect("smpc ran");
    assert!(svg.contains(&format!("y1: mean offset {smpc:+.4}")));
    // Phase: DS-RMPC's tightening along the horizon comes from its design.
    let ds = &data.phase[0];
    assert_eq!(
        ds.tightened_steps.len(),
        study.designs[0].state_backoff.len()
    );
    phase_svg(&data).expect("phase");
}

#[test]
fn state_and_output_names_are_validated() {
    // Insert the keys as the first lines of the [model] table.
    let with = |line: &str| {
        let mut out = String::new();
        for l in DEFAULT_SCENARIO.lines() {
            out.push_str(l);
            out.push('\n');
            if l.starts_with("[model]") {
                out.push_str(line);
                out.push('\n');
            }
        }
        out
    };
    let ok = Scenario::from_toml_str(
        &with("state_names = [\"current\", \"voltage\"]\noutput_names = [\"v_out\"]"),
        "t",
    )
    .expect("valid names");
    assert_eq!(ok.state_names, ["current", "voltage"]);
    assert_eq!(ok.output_names, ["v_out"]);
    let default = Scenario::from_toml_str(DEFAULT_SCENARIO, "t").unwrap();
    assert_eq!(default.state_names, ["x1", "x2"]);
    assert_eq!(default.output_names, ["y1"]);
    for (line, key, why) in [
        (
            "state_names = [\"a\"]",
            "model.state_names",
            "expected 2 names",
        ),
        (
            "state_names = [\"a\", \" \"]",
            "model.state_names",
            "name 2 is empty",
        ),
        (
            "state_names = [\"a\", \"a\"]",
            "model.state_names",
            "names 1 and 2 are both",
        ),
        (
            "state_names = [\"a\", \"b\\u0007\"]",
            "model.state_names",
            "control character",
        ),
        (
            "output_names = [\"y\", \"z\"]",
            "model.output_names",
            "expected 1 name (",
        ),
    ] {
        let err = Scenario::from_toml_str(&with(line), "t")
            .expect_err(line)
            .to_string();
        assert!(err.starts_with(key) && err.contains(why), "{line}: {err}");
    }
}

#[test]
fn far_bounds_and_window_filling_terminal_sets_do_not_flatten_the_data() {
    let mut data = synthetic();
    // Bounds 100 times the data's span away (the oscillating masses' |x| ≤ 4 around ±0.05).
    data.state_constraints = vec![x_le(2, 0, 300.0), x_le(2, 1, 3.0)];
    let svg = fig1_svg(&data).expect("fig1");
    let all: Vec<String> = texts(&svg).into_iter().map(|t| t.text).collect();
    assert!(
        all.iter()
            .any(|t| t == "DS-RMPC (proposed): inductor current (x1 ≤ 300 off scale)"),
        "{all:?}"
    );
    assert!(all.iter().any(|t| t == "x2 ≤ 3"), "a near bound is drawn");
    // A terminal set that contains the whole window is named, not outlined along the frame.
    data.phase = vec![
        PhaseExtras {
            terminal: vec![[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]],
            ..PhaseExtras::default()
        },
        PhaseExtras {
            terminal: vec![[0.4, 0.2], [0.6, 0.2], [0.6, 0.4]],
            ..PhaseExtras::default()
        },
    ];
    let svg = phase_svg(&data).expect("phase");
    let all: Vec<String> = texts(&svg).into_iter().map(|t| t.text).collect();
    assert!(all
        .iter()
        .any(|t| t == "terminal set (projection) covers this window"));
    assert!(!all.iter().any(|t| t == "Zf dsrmpc"));
    assert!(all.iter().any(|t| t == "Zf smpc"));
}

#[test]
fn phase_tags_do_not_overprint_and_the_legend_lists_only_visible_bounds() {
    let mut data = synthetic();
    // A bound far outside the window: not drawn, so not in the legend either.
    data.state_constraints.push(x_le(2, 0, 50.0));
    // Two terminal sets with the same top-left corner (the same setpoint), and a bound on
    // x1 + x2 along the horizon, which has no single-state tick position.
    let sum_le = |f: f64| Halfplane {
        h: vec![1.0, 1.0],
        f,
    };
    data.phase = vec![
        PhaseExtras {
            terminal: vec![[1.0, 1.5], [1.3, 1.5], [1.3, 2.0], [1.0, 2.0]],
            tightened_steps: (0..5)
                .map(|i| vec![sum_le(4.5 - 0.1 * f64::from(i))])
                .collect(),
            ..PhaseExtras::default()
        },
        PhaseExtras {
            // About one text line (18 px) higher: a fixed per-controller line offset below
            // each top vertex put the two tags on top of each other.
            terminal: vec![[1.0, 1.2], [1.8, 1.2], [1.8, 2.07], [1.0, 2.07]],
            ..PhaseExtras::default()
        },
    ];
    let svg = phase_svg(&data).expect("phase");
    let all = texts(&svg);
    let names: Vec<&str> = all.iter().map(|t| t.text.as_str()).collect();
    assert!(names.contains(&"x1 ≤ 2"), "{names:?}");
    assert!(!names.iter().any(|t| t.contains("≤ 50")), "{names:?}");
    let tag = |name: &str| {
        all.iter()
            .find(|t| t.text == name)
            .unwrap_or_else(|| panic!("no tag {name}: {names:?}"))
            .clone()
    };
    let (a, b) = (tag("Zf dsrmpc"), tag("Zf smpc"));
    // 16 px text: tags whose baselines are less than a line apart would overprint.
    assert!(
        (a.y - b.y).abs() >= 16.0,
        "tags at ({}, {}) and ({}, {})",
        a.x,
        a.y,
        b.x,
        b.y
    );
    // The x1 + x2 bounds get their ticks (14 px segments from the window's edge) and the legend
    // says so.
    assert!(names.iter().any(|t| t.starts_with("f − η_i")), "{names:?}");
    let ticks = polylines(&svg)
        .into_iter()
        .filter(|l| l.points.len() == 2 && l.width == "2")
        .filter(|l| {
            let (p, q) = (l.points[0], l.points[1]);
            ((p.0 - q.0).hypot(p.1 - q.1) - 14.0).abs() < 1.0
        })
        .count();
    assert!(ticks >= 5, "{ticks} ticks for 5 bounds on x1 + x2");
}
