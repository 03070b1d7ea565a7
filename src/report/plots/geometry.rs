//! Numbers, ranges and plane geometry of the figures.

use super::*;

/// A range of finite values.
#[derive(Debug, Clone, Copy)]
pub(super) struct Span {
    pub(super) lo: f64,
    pub(super) hi: f64,
}

impl Span {
    pub(super) fn new() -> Self {
        Span {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    /// Adds a value; non-finite values are ignored.
    pub(super) fn add(&mut self, v: f64) {
        if v.is_finite() {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    pub(super) fn is_empty(&self) -> bool {
        self.lo > self.hi
    }

    /// The range widened by `frac` of its span on each side (a minimal width for a point).
    pub(super) fn padded(&self, frac: f64) -> Result<(f64, f64), PlotError> {
        if self.is_empty() {
            return Err(PlotError::Invalid("no finite value to plot".to_string()));
        }
        if self.lo.abs() > MAX_ABS || self.hi.abs() > MAX_ABS {
            return Err(PlotError::Invalid(format!(
                "values up to {:e} are too large to plot",
                self.lo.abs().max(self.hi.abs())
            )));
        }
        let span = self.hi - self.lo;
        let scale = self.lo.abs().max(self.hi.abs()).max(1.0);
        let pad = if span > 1e-9 * scale {
            span * frac
        } else {
            (0.1 * scale).max(0.5)
        };
        Ok((self.lo - pad, self.hi + pad))
    }
}

/// Splits a polyline at non-finite points; segments of one point are kept (drawn as nothing).
pub(super) fn finite_segments(pts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut cur: Vec<(f64, f64)> = Vec::new();
    for &(x, y) in pts {
        if x.is_finite() && y.is_finite() {
            cur.push((x, y));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// The mean nominal trajectory in the (x1, x2) plane (empty when unavailable).
pub(super) fn nominal_points(c: &ControllerSeries) -> Vec<(f64, f64)> {
    match (c.nominal_mean.first(), c.nominal_mean.get(1)) {
        (Some(a), Some(b)) => a.iter().copied().zip(b.iter().copied()).collect(),
        _ => Vec::new(),
    }
}

/// The mean trajectory in the (x1, x2) plane.
pub(super) fn mean_points(c: &ControllerSeries) -> Vec<(f64, f64)> {
    match (c.mean.first(), c.mean.get(1)) {
        (Some(a), Some(b)) => a.iter().copied().zip(b.iter().copied()).collect(),
        _ => Vec::new(),
    }
}

/// Formats a tick of the step axis: integers only (other ticks stay unlabelled).
pub(super) fn fmt_k(v: &f64) -> String {
    if (v - v.round()).abs() < 1e-9 {
        fmt_num(v.round())
    } else {
        String::new()
    }
}

/// The number of labelled ticks wanted on a step axis ending at `x_hi`.
pub(super) fn k_labels(x_hi: f64) -> usize {
    (x_hi.round() as usize + 1).clamp(2, 11)
}

/// Formats a tick of an axis spanning `span`: values within 1e-9 of the span from zero are 0.
pub(super) fn fmt_axis(v: f64, span: f64) -> String {
    if v.abs() <= 1e-9 * span.abs() {
        "0".to_string()
    } else {
        fmt_tick(&v)
    }
}

/// Formats a tick value without floating-point noise.
pub(super) fn fmt_tick(v: &f64) -> String {
    let r: f64 = format!("{v:.10e}").parse().unwrap_or(*v);
    if r == 0.0 {
        "0".to_string()
    } else {
        format!("{r}")
    }
}

/// Formats a number with up to 4 significant digits, without trailing zeros.
pub(super) fn fmt_num(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    if v == v.round() && v.abs() < 1e9 {
        let s = format!("{v:.0}");
        return if s == "-0" { "0".to_string() } else { s };
    }
    let mag = v.abs().log10().floor();
    let decimals = (3.0 - mag).clamp(0.0, 8.0) as usize;
    let s = format!("{v:.decimals$}");
    let s = if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    };
    if s == "-0" {
        "0".to_string()
    } else {
        s
    }
}

/// Formats a percentage: "20%", "32.6%", "0.25%".
pub(super) fn fmt_pct(p: f64) -> String {
    if (p - p.round()).abs() < 1e-9 {
        format!("{}%", fmt_num(p.round()))
    } else if p.abs() >= 1.0 {
        let s = format!("{p:.1}");
        format!("{}%", s.trim_end_matches('0').trim_end_matches('.'))
    } else {
        format!("{}%", fmt_num(p))
    }
}

/// Formats a half-plane in the (x1, x2, ...) variables, e.g. "x1 ≤ 2" or "x1 - 0.5 x2 ≤ 3".
pub(super) fn format_halfplane(hp: &Halfplane) -> String {
    if let Some((i, b, upper)) = single_bound(hp) {
        let rel = if upper { "≤" } else { "≥" };
        return format!("x{} {rel} {}", i + 1, fmt_num(b));
    }
    let mut s = String::new();
    for (i, &a) in hp.h.iter().enumerate() {
        if a == 0.0 {
            continue;
        }
        let mag = a.abs();
        let coef = if (mag - 1.0).abs() < 1e-12 {
            String::new()
        } else {
            format!("{} ", fmt_num(mag))
        };
        if s.is_empty() {
            if a < 0.0 {
                s.push('-');
            }
        } else {
            s.push_str(if a < 0.0 { " - " } else { " + " });
        }
        s.push_str(&format!("{coef}x{}", i + 1));
    }
    if s.is_empty() {
        s.push('0');
    }
    format!("{s} ≤ {}", fmt_num(hp.f))
}

/// The normal (h1, h2) of a half-plane that involves x1 and x2 only (and not both zero).
pub(super) fn plane_normal(hp: &Halfplane) -> Option<(f64, f64)> {
    let a = *hp.h.first()?;
    let b = hp.h.get(1).copied().unwrap_or(0.0);
    if hp.h.iter().skip(2).any(|v| *v != 0.0) || (a == 0.0 && b == 0.0) {
        return None;
    }
    Some((a, b))
}

/// A constraint a x + b y <= c of the plane.
pub(super) type Cut = (f64, f64, f64);

/// The rectangle [x0, x1] × [y0, y1] as the cuts that bound it.
pub(super) fn rect_cuts(rect: [f64; 4]) -> [Cut; 4] {
    let [x0, x1, y0, y1] = rect;
    [
        (1.0, 0.0, x1),
        (-1.0, 0.0, -x0),
        (0.0, 1.0, y1),
        (0.0, -1.0, -y0),
    ]
}

/// The rectangle's vertices counter-clockwise.
pub(super) fn rect_polygon(rect: [f64; 4]) -> Vec<(f64, f64)> {
    let [x0, x1, y0, y1] = rect;
    vec![(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
}

/// Sutherland–Hodgman: the part of a polygon that satisfies every cut.
pub(super) fn clip_polygon(poly: &[(f64, f64)], cuts: &[Cut]) -> Vec<(f64, f64)> {
    let mut cur = poly.to_vec();
    for &(a, b, c) in cuts {
        if cur.is_empty() {
            break;
        }
        let val = |p: (f64, f64)| a * p.0 + b * p.1 - c;
        let mut next = Vec::with_capacity(cur.len() + 1);
        for i in 0..cur.len() {
            let p = cur[i];
            let q = cur[(i + 1) % cur.len()];
            let (vp, vq) = (val(p), val(q));
            if vp <= 0.0 {
                next.push(p);
            }
            if (vp < 0.0 && vq > 0.0) || (vp > 0.0 && vq < 0.0) {
                let t = vp / (vp - vq);
                next.push((p.0 + t * (q.0 - p.0), p.1 + t * (q.1 - p.1)));
            }
        }
        cur = next;
    }
    cur
}

/// Liang–Barsky: the part of the segment p–q that satisfies every cut.
pub(super) fn clip_segment(
    p: (f64, f64),
    q: (f64, f64),
    cuts: &[Cut],
) -> Option<((f64, f64), (f64, f64))> {
    let d = (q.0 - p.0, q.1 - p.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for &(a, b, c) in cuts {
        let num = c - (a * p.0 + b * p.1);
        let den = a * d.0 + b * d.1;
        if den.abs() < 1e-300 {
            if num < 0.0 {
                return None;
            }
        } else if den > 0.0 {
            t1 = t1.min(num / den);
        } else {
            t0 = t0.max(num / den);
        }
        if t0 > t1 {
            return None;
        }
    }
    Some((
        (p.0 + t0 * d.0, p.1 + t0 * d.1),
        (p.0 + t1 * d.0, p.1 + t1 * d.1),
    ))
}

/// The boundary line h'x = f of a plane half-plane inside the rectangle.
pub(super) fn boundary_segment(hp: &Halfplane, rect: [f64; 4]) -> Option<((f64, f64), (f64, f64))> {
    let (a, b) = plane_normal(hp)?;
    let n2 = a * a + b * b;
    let p0 = (a * hp.f / n2, b * hp.f / n2);
    let [x0, x1, y0, y1] = rect;
    let reach = (x1 - x0).abs() + (y1 - y0).abs() + (p0.0 - x0).abs() + (p0.1 - y0).abs();
    let n = n2.sqrt();
    let d = (-b / n * reach, a / n * reach);
    let seg = clip_segment(
        (p0.0 - d.0, p0.1 - d.1),
        (p0.0 + d.0, p0.1 + d.1),
        &rect_cuts(rect),
    )?;
    let len = ((seg.1 .0 - seg.0 .0).powi(2) + (seg.1 .1 - seg.0 .1).powi(2)).sqrt();
    (len > 0.0).then_some(seg)
}

/// The plot rectangle in data units and the plotting area's size in pixels.
pub(super) struct Frame {
    pub(super) rect: [f64; 4],
    pub(super) pw: f64,
    pub(super) ph: f64,
}

impl Frame {
    /// Pixel coordinates (right, down from the plotting area's top-left corner) of a data point.
    pub(super) fn to_pixel(&self, p: (f64, f64)) -> (f64, f64) {
        let [x0, x1, y0, y1] = self.rect;
        (
            (p.0 - x0) / (x1 - x0) * self.pw,
            (y1 - p.1) / (y1 - y0) * self.ph,
        )
    }

    /// The data point at pixel coordinates (right, down).
    pub(super) fn to_data(&self, q: (f64, f64)) -> (f64, f64) {
        let [x0, x1, y0, y1] = self.rect;
        (
            x0 + q.0 / self.pw * (x1 - x0),
            y1 - q.1 / self.ph * (y1 - y0),
        )
    }

    /// A tick of `len` pixels along the line of `hp` from where it leaves the window at the top
    /// or right (the end of its visible segment furthest up and right), in data coordinates; the
    /// same rule for any half-plane of the plane, so that a bound on x1 + x2 gets its ticks as a
    /// bound on x1 alone does (on the top edge, pointing down).
    pub(super) fn edge_tick(&self, hp: &Halfplane, len: f64) -> Option<((f64, f64), (f64, f64))> {
        let (p, q) = boundary_segment(hp, self.rect)?;
        let (pp, qp) = (self.to_pixel(p), self.to_pixel(q));
        let score = |a: (f64, f64)| a.0 - a.1;
        let (end, other) = if score(pp) >= score(qp) {
            (pp, qp)
        } else {
            (qp, pp)
        };
        let (dx, dy) = (other.0 - end.0, other.1 - end.1);
        let norm = dx.hypot(dy);
        if !(norm > 0.0) {
            return None;
        }
        let t = (len / norm).min(1.0);
        let inner = (end.0 + t * dx, end.1 + t * dy);
        Some((self.to_data(end), self.to_data(inner)))
    }

    /// 45° hatch lines (in pixels) spaced `step` pixels apart, clipped to the rectangle and the
    /// given cuts, in data coordinates.
    pub(super) fn hatch(&self, cuts: &[Cut], step: f64) -> Vec<((f64, f64), (f64, f64))> {
        let [x0, x1, y0, y1] = self.rect;
        let sx = (x1 - x0) / self.pw;
        let sy = (y1 - y0) / self.ph;
        // Pixel coordinates (u right, v up) from the lower-left corner: lines u - v = c.
        let to_data = |u: f64, v: f64| (x0 + u * sx, y0 + v * sy);
        let mut all: Vec<Cut> = rect_cuts(self.rect).to_vec();
        all.extend_from_slice(cuts);
        let mut out = Vec::new();
        let mut c = -self.ph;
        while c <= self.pw {
            let p = to_data(c.max(0.0), c.max(0.0) - c);
            let u_end = (c + self.ph).min(self.pw);
            let q = to_data(u_end, u_end - c);
            if let Some(seg) = clip_segment(p, q, &all) {
                out.push(seg);
            }
            c += step;
        }
        out
    }
}

/// A bound on one state alone: (state index, bound, is upper bound), when h has exactly one
/// nonzero entry.
pub(super) fn single_bound(hp: &Halfplane) -> Option<(usize, f64, bool)> {
    let mut nz = hp.h.iter().enumerate().filter(|(_, v)| **v != 0.0);
    let (i, &hi) = nz.next()?;
    if nz.next().is_some() {
        return None;
    }
    let b = hp.f / hi;
    b.is_finite().then_some((i, b, hi > 0.0))
}

/// The area of a simple polygon (shoelace formula).
pub(super) fn polygon_area(poly: &[(f64, f64)]) -> f64 {
    let n = poly.len();
    let twice: f64 = (0..n)
        .map(|i| {
            let (p, q) = (poly[i], poly[(i + 1) % n]);
            p.0 * q.1 - q.0 * p.1
        })
        .sum();
    0.5 * twice.abs()
}

/// Boxes `[left, top, right, bottom]` (pixels, y down) for tags of the given widths and heights,
/// each wanted just inside below-right of its anchor: a tag is moved down a line at a time until
/// it overlaps none placed before it, and kept inside the `(width, height)` area. Greedy in the
/// given order, so the first tag keeps its place.
pub(super) fn place_tags(tags: &[((f64, f64), f64, f64)], area: (f64, f64)) -> Vec<[f64; 4]> {
    let overlaps =
        |a: &[f64; 4], b: &[f64; 4]| a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3];
    let mut placed: Vec<[f64; 4]> = Vec::with_capacity(tags.len());
    for &((ax, ay), w, h) in tags {
        let left = (ax + 3.0).min(area.0 - w).max(0.0);
        let mut top = (ay + 3.0).clamp(0.0, (area.1 - h).max(0.0));
        let mut b = [left, top, left + w, top + h];
        // At most as many moves as there are tags before it, each past one of them.
        for _ in 0..=placed.len() {
            let Some(hit) = placed
                .iter()
                .filter(|p| overlaps(&b, p))
                .map(|p| p[3])
                .reduce(f64::max)
            else {
                break;
            };
            top = hit + 1.0;
            if top + h > area.1 {
                // No room below: go above the highest tag in the way instead.
                let above = placed
                    .iter()
                    .filter(|p| overlaps(&b, p))
                    .map(|p| p[1])
                    .fold(top, f64::min);
                top = (above - h - 1.0).max(0.0);
            }
            b = [left, top, left + w, top + h];
        }
        placed.push(b);
    }
    placed
}
