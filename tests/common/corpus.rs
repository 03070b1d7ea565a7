//! The design corpus: deterministic scenario texts for a wide range of linear systems.
//!
//! Every case is a complete scenario file (TOML), so a test parses it with
//! `Scenario::from_toml_str` and the same validation as `dsmpc design` runs. The families:
//!
//! - `di_textbook_*`: the double integrator of Raković et al. (2005), A = [[1, 1], [0, 1]],
//!   B = [[1], [1]], K = −[1.17, 1.03], w uniform on [−1, 1]², D = {0}, |x_i| ≤ f, |u| ≤ f for
//!   f ∈ {1e-2, …, 1e3} (tightened with the scenario approach);
//! - `di_scaled_{two,one}_*`: the same loop with D = W = ±0.01 f boxes, so the problem keeps its
//!   shape at every scale, with two-sided (±e_i) and one-sided (+e_i) state rows;
//! - `di_probe_{two,one}_*`: the probe of issue 8, D = W = ±0.01 and f = g ∈ {1, …, 1e5};
//! - `di_lqr_*`: the double integrator with the LQR gain instead of K;
//! - `integrator_*`: A = I, B = I for n = 1, 2, 3, LQR and explicit K = −0.5 I;
//! - `chain_*`: chains of n = 3, 4 integrators driven at the end, two constraint scales;
//! - `osc_*`: lightly damped oscillators ρ·R(θ) with ρ ∈ {0.95, 0.99, 1.0} (eigenvalues near and
//!   on the unit circle) and a pair of undamped oscillators with two inputs;
//! - `unstable_*`: open-loop unstable A with spectral radius 1.05 to 1.2, real and complex;
//! - `random_n*_m*`: seeded random stabilizable (A, B) for n ∈ {2, 4, 8, 12, 16},
//!   m ∈ {1, 2, 4}, m ≤ n, A scaled to spectral radius 0.9, 1.0 or 1.1, box constraints;
//! - `illcond_*`: B with nearly parallel columns, or with columns scaled 1e-3 and 1e3.
//!
//! Horizons are 5 to 10; the terminal and RPI settings are the defaults; the stochastic
//! tightening is the Chebyshev bound (sample-free) except where a family says otherwise.

use dsmpc::linalg::{is_stabilizable, spectral_radius};
use nalgebra::DMatrix;

/// A matrix as rows.
pub type Rows = Vec<Vec<f64>>;

/// One system of the corpus, as a scenario file.
#[derive(Debug, Clone)]
pub struct Case {
    /// Unique name (`family_parameters`).
    pub name: String,
    /// The family (the prefix of the name).
    pub family: &'static str,
    /// States.
    pub n: usize,
    /// Inputs.
    pub m: usize,
    /// The scenario text.
    pub toml: String,
}

/// How K is chosen.
#[derive(Debug, Clone)]
enum Gain {
    Lqr,
    Explicit(Rows),
}

/// How η^w, μ^w are computed.
#[derive(Debug, Clone, Copy)]
enum Tightening {
    /// The Chebyshev bound (14).
    Chebyshev,
    /// The scenario approach with the sample count derived from ε and β (the default).
    Scenario,
    /// The scenario approach with a fixed sample count.
    ScenarioSamples(usize),
}

/// Everything a corpus scenario states.
#[derive(Debug, Clone)]
struct Spec {
    name: String,
    family: &'static str,
    a: Rows,
    b: Rows,
    c: Rows,
    /// Half-widths of the box D = [−d, d]; `None`: D = {0}.
    d_half: Option<Vec<f64>>,
    /// Half-widths of the box W = [−w, w] (w uniform on W).
    w_half: Vec<f64>,
    /// State rows (h_j, f_j).
    state: Vec<(Vec<f64>, f64)>,
    eps_x: f64,
    g: Rows,
    g_rhs: Vec<f64>,
    eps_u: f64,
    horizon: usize,
    q: Rows,
    r: Rows,
    gain: Gain,
    tightening: Tightening,
}

/// A float as TOML (`{:?}` always prints a decimal point or an exponent).
fn num(v: f64) -> String {
    assert!(v.is_finite(), "corpus: non-finite number {v}");
    format!("{v:?}")
}

fn vec_toml(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|&x| num(x)).collect();
    format!("[{}]", items.join(", "))
}

fn rows_toml(m: &Rows) -> String {
    let items: Vec<String> = m.iter().map(|r| vec_toml(r)).collect();
    format!("[{}]", items.join(", "))
}

impl Spec {
    fn n(&self) -> usize {
        self.a.len()
    }

    fn m(&self) -> usize {
        self.b[0].len()
    }

    fn to_toml(&self) -> String {
        let (n, m, p) = (self.n(), self.m(), self.c.len());
        let mut t = String::new();
        t.push_str(&format!("name = \"{}\"\n\n[model]\n", self.name));
        t.push_str(&format!("A = {}\n", rows_toml(&self.a)));
        t.push_str(&format!("B = {}\n", rows_toml(&self.b)));
        t.push_str(&format!("C = {}\n", rows_toml(&self.c)));
        t.push_str(&format!("D = {}\n\n", rows_toml(&vec![vec![0.0; m]; p])));
        if let Some(d) = &self.d_half {
            let lo: Vec<f64> = d.iter().map(|x| -x).collect();
            t.push_str("[uncertainty.deterministic]\n");
            t.push_str(&format!(
                "lower = {}\nupper = {}\n\n",
                vec_toml(&lo),
                vec_toml(d)
            ));
        }
        let wlo: Vec<f64> = self.w_half.iter().map(|x| -x).collect();
        t.push_str("[uncertainty.stochastic]\ndistribution = \"uniform\"\n");
        t.push_str(&format!(
            "lower = {}\nupper = {}\n\n",
            vec_toml(&wlo),
            vec_toml(&self.w_half)
        ));
        for (h, f) in &self.state {
            t.push_str(&format!(
                "[[constraints.state]]\nh = {}\nf = {}\nepsilon = {}\n\n",
                vec_toml(h),
                num(*f),
                num(self.eps_x)
            ));
        }
        t.push_str(&format!(
            "[constraints.input]\nG = {}\ng = {}\nepsilon = {}\n\n",
            rows_toml(&self.g),
            vec_toml(&self.g_rhs),
            num(self.eps_u)
        ));
        t.push_str(&format!("[controller]\nhorizon = {}\n", self.horizon));
        t.push_str(&format!(
            "Q = {}\nR = {}\n",
            rows_toml(&self.q),
            rows_toml(&self.r)
        ));
        match &self.gain {
            Gain::Lqr => t.push_str("feedback = \"lqr\"\n"),
            Gain::Explicit(k) => t.push_str(&format!("feedback = {}\n", rows_toml(k))),
        }
        match self.tightening {
            Tightening::Chebyshev => t.push_str("tightening = { method = \"chebyshev\" }\n"),
            Tightening::Scenario => t.push_str("tightening = { method = \"scenario\" }\n"),
            Tightening::ScenarioSamples(s) => t.push_str(&format!(
                "tightening = {{ method = \"scenario\", samples = {s} }}\n"
            )),
        }
        t.push_str(&format!(
            "\n[simulation]\nx0 = {}\nsteps = 1\nruns = 1\nseed = 0\n",
            vec_toml(&vec![0.0; n])
        ));
        t
    }

    fn case(self) -> Case {
        Case {
            n: self.n(),
            m: self.m(),
            toml: self.to_toml(),
            name: self.name,
            family: self.family,
        }
    }
}

fn eye(n: usize) -> Rows {
    diag(&vec![1.0; n])
}

fn diag(d: &[f64]) -> Rows {
    let n = d.len();
    (0..n)
        .map(|i| (0..n).map(|j| if i == j { d[i] } else { 0.0 }).collect())
        .collect()
}

fn scaled(m: &Rows, s: f64) -> Rows {
    m.iter()
        .map(|r| r.iter().map(|v| v * s).collect())
        .collect()
}

fn unit(n: usize, i: usize, sign: f64) -> Vec<f64> {
    let mut e = vec![0.0; n];
    e[i] = sign;
    e
}

/// |x_i| ≤ f (two-sided: rows ±e_i) or x_i ≤ f (one-sided: rows +e_i).
fn state_box(n: usize, f: f64, two_sided: bool) -> Vec<(Vec<f64>, f64)> {
    let mut rows = Vec::new();
    for i in 0..n {
        rows.push((unit(n, i, 1.0), f));
        if two_sided {
            rows.push((unit(n, i, -1.0), f));
        }
    }
    rows
}

/// |u_i| ≤ g as the rows ±e_i.
fn input_box(m: usize, g: f64) -> (Rows, Vec<f64>) {
    let mut rows = Vec::new();
    for i in 0..m {
        rows.push(unit(m, i, 1.0));
        rows.push(unit(m, i, -1.0));
    }
    (rows, vec![g; 2 * m])
}

/// C = e_1' (the first state is the output).
fn first_state_output(n: usize) -> Rows {
    vec![unit(n, 0, 1.0)]
}

/// A spec with the defaults shared by the families: y = x_1, ε = 0.2, Q = I, R = I, LQR,
/// Chebyshev tightening, D = W = ±`dw` boxes, |x_i| ≤ `f`, |u_i| ≤ `g`.
#[allow(clippy::too_many_arguments)]
fn base(
    name: String,
    family: &'static str,
    a: Rows,
    b: Rows,
    dw: f64,
    f: f64,
    g: f64,
    horizon: usize,
) -> Spec {
    let (n, m) = (a.len(), b[0].len());
    let (gm, gv) = input_box(m, g);
    Spec {
        name,
        family,
        c: first_state_output(n),
        d_half: Some(vec![dw; n]),
        w_half: vec![dw; n],
        state: state_box(n, f, true),
        eps_x: 0.2,
        g: gm,
        g_rhs: gv,
        eps_u: 0.2,
        horizon,
        q: eye(n),
        r: eye(m),
        gain: Gain::Lqr,
        tightening: Tightening::Chebyshev,
        a,
        b,
    }
}

/// A compact, unique label of a positive number for case names (`0.01` → `1e-2`, `700` → `700`).
fn label(v: f64) -> String {
    if (1.0..1e4).contains(&v) && v.fract() == 0.0 {
        format!("{}", v as u64)
    } else {
        format!("{v:e}")
    }
}

/// The double integrator of Raković et al. (2005) with the explicit gain K = −[1.17, 1.03].
fn double_integrator(name: String, family: &'static str, d_w: f64, f: f64) -> Spec {
    let mut s = base(
        name,
        family,
        vec![vec![1.0, 1.0], vec![0.0, 1.0]],
        vec![vec![1.0], vec![1.0]],
        d_w,
        f,
        f,
        8,
    );
    s.gain = Gain::Explicit(vec![vec![-1.17, -1.03]]);
    s
}

const DI_SCALES: [f64; 7] = [1e-2, 1e-1, 1.0, 5.0, 10.0, 100.0, 1e3];
const PROBE_SCALES: [f64; 13] = [
    1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 700.0, 1000.0, 1e4, 1e5,
];

fn double_integrator_family(out: &mut Vec<Case>) {
    // The textbook loop: W = [−1, 1]², D = {0}, scenario tightening.
    for f in DI_SCALES {
        let mut s = double_integrator(format!("di_textbook_f{}", label(f)), "di_textbook", 1.0, f);
        s.d_half = None;
        s.tightening = Tightening::Scenario;
        out.push(s.case());
    }
    // D = W = ±0.01 f: the same problem at every scale.
    for two_sided in [true, false] {
        let side = if two_sided { "two" } else { "one" };
        for f in DI_SCALES {
            let mut s = double_integrator(
                format!("di_scaled_{side}_f{}", label(f)),
                "di_scaled",
                0.01 * f,
                f,
            );
            s.state = state_box(2, f, two_sided);
            out.push(s.case());
        }
    }
    // The probe of issue 8: D = W = ±0.01, f = g.
    for two_sided in [true, false] {
        let side = if two_sided { "two" } else { "one" };
        for f in PROBE_SCALES {
            let mut s = double_integrator(
                format!("di_probe_{side}_g{}", label(f)),
                "di_probe",
                0.01,
                f,
            );
            s.state = state_box(2, f, two_sided);
            out.push(s.case());
        }
    }
    // The LQR gain (Q = I, R = 0.01).
    for f in [1.0, 10.0, 100.0] {
        let mut s = double_integrator(format!("di_lqr_f{}", label(f)), "di_lqr", 0.01 * f, f);
        s.gain = Gain::Lqr;
        s.r = vec![vec![0.01]];
        out.push(s.case());
    }
}

fn integrator_family(out: &mut Vec<Case>) {
    for n in 1..=3 {
        for explicit in [false, true] {
            let tag = if explicit { "explicit" } else { "lqr" };
            let mut s = base(
                format!("integrator_n{n}_{tag}"),
                "integrator",
                eye(n),
                eye(n),
                0.01,
                1.0,
                0.5,
                5 + n,
            );
            if explicit {
                s.gain = Gain::Explicit(scaled(&eye(n), -0.5));
            }
            out.push(s.case());
        }
    }
}

fn chain_family(out: &mut Vec<Case>) {
    for n in [3usize, 4] {
        // x_i⁺ = x_i + x_{i+1}, x_n⁺ = x_n + u.
        let a: Rows = (0..n)
            .map(|i| {
                (0..n)
                    .map(|j| if j == i || j == i + 1 { 1.0 } else { 0.0 })
                    .collect()
            })
            .collect();
        let b: Rows = (0..n)
            .map(|i| vec![if i + 1 == n { 1.0 } else { 0.0 }])
            .collect();
        for (f, g) in [(5.0, 1.0), (50.0, 10.0)] {
            out.push(
                base(
                    format!("chain_n{n}_f{}", label(f)),
                    "chain",
                    a.clone(),
                    b.clone(),
                    0.01,
                    f,
                    g,
                    10,
                )
                .case(),
            );
        }
    }
}

fn rotation(rho: f64, theta: f64) -> Rows {
    let (s, c) = theta.sin_cos();
    vec![vec![rho * c, -rho * s], vec![rho * s, rho * c]]
}

fn oscillator_family(out: &mut Vec<Case>) {
    for rho in [0.95, 0.99, 1.0] {
        for theta in [0.1, 0.6] {
            let mut s = base(
                format!("osc_r{rho}_t{theta}"),
                "osc",
                rotation(rho, theta),
                vec![vec![0.0], vec![1.0]],
                0.01,
                2.0,
                1.0,
                7,
            );
            s.tightening = Tightening::ScenarioSamples(2000);
            out.push(s.case());
        }
    }
    // Two undamped oscillators (θ = 0.3 and 0.9), coupled through two inputs.
    let (r1, r2) = (rotation(1.0, 0.3), rotation(1.0, 0.9));
    let mut a = vec![vec![0.0; 4]; 4];
    for i in 0..2 {
        for j in 0..2 {
            a[i][j] = r1[i][j];
            a[i + 2][j + 2] = r2[i][j];
        }
    }
    let b = vec![
        vec![0.0, 0.0],
        vec![1.0, 0.2],
        vec![0.0, 0.0],
        vec![0.3, 1.0],
    ];
    let mut s = base("osc_pair_r1".into(), "osc", a, b, 0.01, 2.0, 1.0, 7);
    s.tightening = Tightening::ScenarioSamples(2000);
    out.push(s.case());
}

fn unstable_family(out: &mut Vec<Case>) {
    let cases: Vec<(String, Rows, Rows, usize)> = vec![
        (
            "unstable_real_r1.05".into(),
            vec![vec![1.05, 0.1], vec![0.0, 0.9]],
            vec![vec![1.0], vec![0.5]],
            6,
        ),
        (
            "unstable_real_r1.2".into(),
            vec![vec![1.2, 0.1], vec![0.0, 0.9]],
            vec![vec![1.0], vec![0.5]],
            6,
        ),
        (
            "unstable_complex_r1.1".into(),
            rotation(1.1, 0.4),
            vec![vec![0.0], vec![1.0]],
            8,
        ),
        (
            "unstable_complex_r1.2".into(),
            rotation(1.2, 0.4),
            vec![vec![0.0], vec![1.0]],
            8,
        ),
        (
            "unstable_n3_r1.2".into(),
            vec![
                vec![1.2, 0.1, 0.0],
                vec![0.0, 1.1, 0.1],
                vec![0.0, 0.0, 0.8],
            ],
            vec![vec![0.0], vec![0.0], vec![1.0]],
            8,
        ),
        (
            "unstable_n4_r1.15".into(),
            vec![
                vec![1.15, 0.2, 0.0, 0.0],
                vec![-0.2, 1.0, 0.1, 0.0],
                vec![0.0, 0.0, 0.9, 0.3],
                vec![0.0, 0.0, -0.3, 0.9],
            ],
            vec![
                vec![1.0, 0.0],
                vec![0.0, 0.0],
                vec![0.0, 0.0],
                vec![0.2, 1.0],
            ],
            8,
        ),
    ];
    for (name, a, b, horizon) in cases {
        out.push(base(name, "unstable", a, b, 0.01, 5.0, 2.0, horizon).case());
    }
}

/// SplitMix64: a tiny, portable, seeded generator (the corpus must not change with a crate
/// version).
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform on (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

fn to_rows(m: &DMatrix<f64>) -> Rows {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// A random (A, B) with ρ(A) = `rho`, stabilizable (redrawn otherwise), entries rounded to
/// 12 significant digits so the TOML text is short and exact.
fn random_system(rng: &mut SplitMix64, n: usize, m: usize, rho: f64) -> (Rows, Rows) {
    let round = |v: f64| format!("{v:.12e}").parse::<f64>().expect("rounded float");
    loop {
        let a0 = DMatrix::from_fn(n, n, |_, _| rng.normal() / (n as f64).sqrt());
        let b = DMatrix::from_fn(n, m, |_, _| round(rng.normal() / (n as f64).sqrt()));
        let r0 = spectral_radius(&a0);
        if r0.is_nan() || r0 <= 1e-3 {
            continue;
        }
        let a = a0.map(|v| round(v * rho / r0));
        if is_stabilizable(&a, &b) {
            return (to_rows(&a), to_rows(&b));
        }
    }
}

fn random_family(out: &mut Vec<Case>) {
    let mut rng = SplitMix64(0x00D5_3A9C_2024_0008);
    let radii = [0.9, 1.0, 1.1];
    let mut k = 0;
    for n in [2usize, 4, 8, 12, 16] {
        for m in [1usize, 2, 4] {
            if m > n {
                continue;
            }
            let rho = radii[k % radii.len()];
            let (a, b) = random_system(&mut rng, n, m, rho);
            out.push(
                base(
                    format!("random_n{n}_m{m}_r{rho}"),
                    "random",
                    a,
                    b,
                    0.01,
                    5.0,
                    2.0,
                    5 + k % 6,
                )
                .case(),
            );
            k += 1;
        }
    }
}

fn ill_conditioned_family(out: &mut Vec<Case>) {
    let di = vec![vec![1.0, 0.1], vec![0.0, 1.0]];
    for (tag, delta) in [("1e-3", 1e-3), ("1e-6", 1e-6)] {
        out.push(
            base(
                format!("illcond_parallel{tag}"),
                "illcond",
                di.clone(),
                vec![vec![1.0, 1.0], vec![1.0, 1.0 + delta]],
                0.01,
                5.0,
                1.0,
                6,
            )
            .case(),
        );
    }
    out.push(
        base(
            "illcond_scaled_1e-3_1e3".into(),
            "illcond",
            vec![vec![1.0, 1.0], vec![0.0, 1.0]],
            vec![vec![1e-3, 0.0], vec![0.0, 1e3]],
            0.01,
            5.0,
            1.0,
            6,
        )
        .case(),
    );
    out.push(
        base(
            "illcond_parallel_n3".into(),
            "illcond",
            vec![
                vec![1.0, 0.1, 0.0],
                vec![0.0, 1.0, 0.1],
                vec![0.0, 0.0, 0.95],
            ],
            vec![vec![1.0, 1.0], vec![1.0, 1.0], vec![1.0, 1.0 + 1e-4]],
            0.01,
            5.0,
            1.0,
            6,
        )
        .case(),
    );
}

/// The whole corpus, in a fixed order.
pub fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    double_integrator_family(&mut out);
    integrator_family(&mut out);
    chain_family(&mut out);
    oscillator_family(&mut out);
    unstable_family(&mut out);
    random_family(&mut out);
    ill_conditioned_family(&mut out);
    let mut names: Vec<&str> = out.iter().map(|c| c.name.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    assert_eq!(names.len(), out.len(), "corpus case names must be unique");
    out
}

/// The environment variable that restricts the corpus to the cases whose name contains its
/// value (e.g. `DSMPC_CORPUS_FILTER=di_probe_two`).
pub const FILTER_VAR: &str = "DSMPC_CORPUS_FILTER";

/// The corpus restricted by [`FILTER_VAR`] (all cases when it is unset or empty).
pub fn selected_cases() -> (Vec<Case>, Option<String>) {
    let filter = std::env::var(FILTER_VAR).ok().filter(|f| !f.is_empty());
    let all = cases();
    match &filter {
        Some(f) => (
            all.into_iter()
                .filter(|c| c.name.contains(f.as_str()))
                .collect(),
            filter,
        ),
        None => (all, None),
    }
}
