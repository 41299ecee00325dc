//! A generic 2-D panel (lines, bands, scatter, rules; linear or log axes, ticks, legend) and
//! the data hygiene and colours every figure shares.

use plotters::chart::SeriesAnno;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::output::{DrawResult, FONT};

// ------------------------------------------------------------------------------------------
// Data hygiene
// ------------------------------------------------------------------------------------------

/// Whether a value can be plotted: finite and not absurdly large.
pub(super) fn ok(v: f64) -> bool {
    v.is_finite() && v.abs() < 1e15
}

/// Splits a polyline into runs of consecutive valid points (breaking it at invalid ones).
pub(super) fn runs<I>(pts: I, valid: impl Fn(f64, f64) -> bool) -> Vec<Vec<(f64, f64)>>
where
    I: IntoIterator<Item = (f64, f64)>,
{
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for (x, y) in pts {
        if ok(x) && ok(y) && valid(x, y) {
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

/// A piecewise-constant signal as a polyline: `u\[k\]` is held from `t\[k\]` to `t\[k + 1\]`; the
/// last value is held for one more (median) step.
pub(super) fn step_points(t: &[f64], u: impl Fn(usize) -> Option<f64>) -> Vec<(f64, f64)> {
    let n = t.len();
    let mut dts: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| ok(*d) && *d > 0.0)
        .collect();
    dts.sort_by(f64::total_cmp);
    let last_dt = dts.get(dts.len() / 2).copied().unwrap_or(0.0);
    let mut pts = Vec::with_capacity(2 * n);
    for k in 0..n {
        let Some(v) = u(k) else { break };
        let t0 = t[k];
        let t1 = if k + 1 < n { t[k + 1] } else { t0 + last_dt };
        if ok(v) && ok(t0) && ok(t1) {
            pts.push((t0, v));
            pts.push((t1, v));
        } else {
            pts.push((f64::NAN, f64::NAN));
        }
    }
    pts
}

/// The extent of some data, ignoring invalid values.
#[derive(Debug, Clone, Copy)]
pub(super) struct Span {
    lo: f64,
    hi: f64,
}

impl Span {
    pub(super) fn new() -> Span {
        Span {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }

    pub(super) fn add(&mut self, v: f64) {
        if ok(v) {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    pub(super) fn is_empty(&self) -> bool {
        self.lo > self.hi
    }

    /// `(lo, hi)` widened by `frac` of the width on each side; `default` when empty; a
    /// degenerate span is opened around its value.
    pub(super) fn padded(&self, frac: f64, default: (f64, f64)) -> (f64, f64) {
        if self.is_empty() {
            return default;
        }
        let (lo, hi) = (self.lo, self.hi);
        let w = hi - lo;
        if w <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) || w < 1e-300 {
            let half = (lo.abs() * 0.05).max(0.5);
            return (lo - half, hi + half);
        }
        (lo - frac * w, hi + frac * w)
    }

    /// Tight range (no padding), for time axes.
    pub(super) fn tight(&self, default: (f64, f64)) -> (f64, f64) {
        let (lo, hi) = self.padded(0.0, default);
        if hi > lo {
            (lo, hi)
        } else {
            default
        }
    }
}

// ------------------------------------------------------------------------------------------
// A generic 2-D panel
// ------------------------------------------------------------------------------------------

/// Colours (matplotlib's tab10, reordered).
pub(super) const TAB_BLUE: RGBColor = RGBColor(31, 119, 180);
pub(super) const TAB_ORANGE: RGBColor = RGBColor(255, 127, 14);
pub(super) const TAB_GREEN: RGBColor = RGBColor(44, 160, 44);
pub(super) const TAB_RED: RGBColor = RGBColor(214, 39, 40);
pub(super) const TAB_PURPLE: RGBColor = RGBColor(148, 103, 189);
pub(super) const TAB_GRAY: RGBColor = RGBColor(110, 110, 110);
pub(super) const PALETTE: [RGBColor; 8] = [
    TAB_RED,
    TAB_BLUE,
    TAB_GREEN,
    TAB_ORANGE,
    TAB_PURPLE,
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

pub(super) fn palette(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

/// A polyline.
pub(super) struct Line {
    pub pts: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub dashed: bool,
    pub width: u32,
    pub label: Option<String>,
}

impl Line {
    pub(super) fn solid(pts: Vec<(f64, f64)>, color: RGBColor) -> Line {
        Line {
            pts,
            color,
            dashed: false,
            width: 2,
            label: None,
        }
    }

    pub(super) fn dashed(pts: Vec<(f64, f64)>, color: RGBColor) -> Line {
        Line {
            dashed: true,
            ..Line::solid(pts, color)
        }
    }

    pub(super) fn label(mut self, label: impl Into<String>) -> Line {
        self.label = Some(label.into());
        self
    }
}

/// A shaded band between `lo` and `hi` over `x`.
pub(super) struct Band {
    pub x: Vec<f64>,
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    pub color: RGBColor,
    pub label: Option<String>,
}

/// Scattered points.
pub(super) struct Scatter {
    pub pts: Vec<(f64, f64)>,
    pub color: RGBColor,
    pub alpha: f64,
    pub radius: u32,
    pub label: Option<String>,
}

/// A horizontal or vertical rule across the whole panel.
pub(super) struct Rule {
    pub value: f64,
    pub color: RGBColor,
    pub dashed: bool,
    pub label: Option<String>,
}

/// One panel (one chart) of a figure.
pub(super) struct Panel {
    pub title: String,
    pub x_desc: String,
    pub y_desc: String,
    pub lines: Vec<Line>,
    pub bands: Vec<Band>,
    pub scatter: Vec<Scatter>,
    /// Markers drawn on top of everything (filled circles with a black edge).
    pub markers: Vec<((f64, f64), RGBColor)>,
    pub hrules: Vec<Rule>,
    pub vrules: Vec<Rule>,
    /// Draw a legend (placed in the corner that hides the least data).
    pub legend: bool,
    pub log_y: bool,
    /// Use the data's x extent without padding (time axes).
    pub tight_x: bool,
    /// Extra x values the axis must cover (e.g. the whole time span of a flight).
    pub x_extent: Vec<f64>,
}

impl Panel {
    pub(super) fn new(title: &str, x_desc: &str, y_desc: &str) -> Panel {
        Panel {
            title: title.to_string(),
            x_desc: x_desc.to_string(),
            y_desc: y_desc.to_string(),
            lines: Vec::new(),
            bands: Vec::new(),
            scatter: Vec::new(),
            markers: Vec::new(),
            hrules: Vec::new(),
            vrules: Vec::new(),
            legend: false,
            log_y: false,
            tight_x: true,
            x_extent: Vec::new(),
        }
    }

    /// On a log axis only positive values can be shown (and absurdly small ones are dropped
    /// too, which bounds the number of decades).
    fn valid_y(&self, y: f64) -> bool {
        !self.log_y || y > 1e-200
    }

    fn spans(&self) -> (Span, Span) {
        let mut xs = Span::new();
        let mut ys = Span::new();
        let add = |x: f64, y: f64, xs: &mut Span, ys: &mut Span| {
            if ok(x) && ok(y) && self.valid_y(y) {
                xs.add(x);
                ys.add(y);
            }
        };
        for l in &self.lines {
            for &(x, y) in &l.pts {
                add(x, y, &mut xs, &mut ys);
            }
        }
        for b in &self.bands {
            for ((&x, &lo), &hi) in b.x.iter().zip(&b.lo).zip(&b.hi) {
                if ok(lo) && ok(hi) {
                    add(x, lo, &mut xs, &mut ys);
                    add(x, hi, &mut xs, &mut ys);
                }
            }
        }
        for s in &self.scatter {
            for &(x, y) in &s.pts {
                add(x, y, &mut xs, &mut ys);
            }
        }
        for &((x, y), _) in &self.markers {
            add(x, y, &mut xs, &mut ys);
        }
        for r in &self.hrules {
            if self.valid_y(r.value) {
                ys.add(r.value);
            }
        }
        for r in &self.vrules {
            xs.add(r.value);
        }
        for &x in &self.x_extent {
            xs.add(x);
        }
        (xs, ys)
    }

    fn has_legend_entries(&self) -> bool {
        self.lines.iter().any(|l| l.label.is_some())
            || self.bands.iter().any(|b| b.label.is_some())
            || self.scatter.iter().any(|s| s.label.is_some())
            || self.hrules.iter().any(|r| r.label.is_some())
            || self.vrules.iter().any(|r| r.label.is_some())
    }
}

/// Formats log-axis ticks compactly (`0.002`, `0.01`, `1`, `20`, `1e-5`, `2.5e6`).
fn log_tick(v: &f64) -> String {
    let v = *v;
    if !(v > 0.0 && v.is_finite()) {
        return String::new();
    }
    let e = v.log10().floor();
    let m = (v / 10f64.powf(e) * 10.0).round() / 10.0;
    let frac_digits = if m.fract().abs() > 1e-9 { 1.0 } else { 0.0 };
    if (-4.0..5.0).contains(&e) {
        let decimals = (frac_digits - e).max(0.0) as usize;
        format!("{:.*}", decimals, m * 10f64.powf(e))
    } else {
        format!("{:.*}e{}", frac_digits as usize, m, e)
    }
}

/// Tick marks of a log axis over `y0..y1` (both > 0): labelled (bold) ticks at 1, 2, 5 × 10^k
/// (fewer when the range spans many decades) and grid lines at 1..9 × 10^k.
fn log_key_points(y0: f64, y1: f64) -> (Vec<f64>, Vec<f64>) {
    let (k0, k1) = (y0.log10().floor() as i32, y1.log10().ceil() as i32);
    let decades = (y1 / y0).log10();
    let mantissas: &[f64] = if decades <= 3.6 {
        &[1.0, 2.0, 5.0]
    } else {
        &[1.0]
    };
    let every = ((decades / 8.0).ceil() as i32).max(1);
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    for k in k0..=k1 {
        let p = 10f64.powi(k);
        for m in 1..10 {
            let v = f64::from(m) * p;
            if v < y0 || v > y1 {
                continue;
            }
            if mantissas.contains(&f64::from(m)) && k.rem_euclid(every) == 0 {
                bold.push(v);
            } else if decades <= 6.0 {
                light.push(v);
            }
        }
    }
    if bold.len() < 2 {
        // Less than a decade without a 1, 2 or 5: label every grid line.
        bold.append(&mut light);
        bold.sort_by(f64::total_cmp);
    }
    (bold, light)
}

/// The fewest decimals that print every key point of `lo..hi` (as plotters picks them) exactly.
fn tick_decimals(lo: f64, hi: f64, n: usize) -> usize {
    let kp = RangedCoordf64::from(lo..hi).key_points(n);
    let step = kp
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .fold(f64::INFINITY, f64::min);
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        (hi - lo).abs().max(1e-12)
    };
    (0..8)
        .find(|&d| {
            let q = 10f64.powi(d as i32);
            kp.iter()
                .all(|v| ((v * q).round() / q - v).abs() < step * 1e-6)
        })
        .unwrap_or(8)
}

fn fmt_decimals(v: f64, d: usize) -> String {
    let v = if v.abs() < 0.5 * 10f64.powi(-(d as i32)) {
        0.0
    } else {
        v
    };
    format!("{v:.d$}")
}

const X_LABELS: usize = 8;
const Y_LABELS: usize = 7;
const Y_AREA: u32 = 64;
const X_AREA: u32 = 42;

/// Draws a panel into `area`.
pub(super) fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    p: &Panel,
) -> DrawResult<DB> {
    let (xs, ys) = p.spans();
    let (x0, x1) = if p.tight_x {
        xs.tight((0.0, 1.0))
    } else {
        xs.padded(0.02, (0.0, 1.0))
    };
    let mut builder = ChartBuilder::on(area);
    builder
        .margin(8)
        .margin_right(16)
        .x_label_area_size(X_AREA)
        .y_label_area_size(Y_AREA);
    if !p.title.is_empty() {
        builder.caption(&p.title, (FONT, 17));
    }
    let dx = tick_decimals(x0, x1, X_LABELS);
    let fx = move |v: &f64| fmt_decimals(*v, dx);
    if p.log_y {
        let (y0, y1) = if ys.is_empty() {
            (1e-3, 1.0)
        } else {
            let (lo, hi) = (ys.lo, ys.hi);
            let (lo, hi) = if hi / lo < 1.5 {
                (lo / 1.5, hi * 1.5)
            } else {
                (lo, hi)
            };
            let r = (hi / lo).powf(0.05);
            (lo / r, hi * r)
        };
        let (bold, light) = log_key_points(y0, y1);
        let y_coord = (y0..y1)
            .log_scale()
            .with_key_points(bold)
            .with_light_points(light);
        let mut chart = builder.build_cartesian_2d(x0..x1, y_coord)?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.1))
            .x_desc(&p.x_desc)
            .y_desc(&p.y_desc)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .x_labels(X_LABELS)
            .x_label_formatter(&fx)
            .y_label_formatter(&log_tick)
            .draw()?;
        draw_content(&mut chart, p, (x0, x1), (y0, y1))
    } else {
        let (y0, y1) = ys.padded(0.06, (0.0, 1.0));
        let dy = tick_decimals(y0, y1, Y_LABELS);
        let fy = move |v: &f64| fmt_decimals(*v, dy);
        let mut chart = builder.build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .light_line_style(BLACK.mix(0.04))
            .bold_line_style(BLACK.mix(0.12))
            .x_desc(&p.x_desc)
            .y_desc(&p.y_desc)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .x_labels(X_LABELS)
            .y_labels(Y_LABELS)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .draw()?;
        draw_content(&mut chart, p, (x0, x1), (y0, y1))
    }
}

/// Indices of the points of a pixel polyline to keep: consecutive duplicates are dropped and
/// the rest simplified (Douglas-Peucker, `tol` pixels). Thick lines in plotters' bitmap
/// backend grow spikes at the joints of very short segments; this avoids them (and is faster).
pub(super) fn simplify(px: &[(i32, i32)], tol: f64) -> Vec<usize> {
    let mut idx: Vec<usize> = Vec::with_capacity(px.len());
    for (i, p) in px.iter().enumerate() {
        if idx.last().is_none_or(|&j| px[j] != *p) {
            idx.push(i);
        }
    }
    if idx.len() <= 2 {
        return idx;
    }
    let f = |p: (i32, i32)| (f64::from(p.0), f64::from(p.1));
    let seg_dist = |p: (f64, f64), a: (f64, f64), b: (f64, f64)| -> f64 {
        let (vx, vy) = (b.0 - a.0, b.1 - a.1);
        let l2 = vx * vx + vy * vy;
        let t = if l2 > 0.0 {
            (((p.0 - a.0) * vx + (p.1 - a.1) * vy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        ((p.0 - a.0 - t * vx).powi(2) + (p.1 - a.1 - t * vy).powi(2)).sqrt()
    };
    let last = idx.len() - 1;
    let mut keep = vec![false; idx.len()];
    keep[0] = true;
    keep[last] = true;
    let mut stack = vec![(0, last)];
    while let Some((a, b)) = stack.pop() {
        if b <= a + 1 {
            continue;
        }
        let (pa, pb) = (f(px[idx[a]]), f(px[idx[b]]));
        let (mut m, mut dmax) = (a, -1.0);
        for k in a + 1..b {
            let d = seg_dist(f(px[idx[k]]), pa, pb);
            if d > dmax {
                dmax = d;
                m = k;
            }
        }
        if dmax > tol {
            keep[m] = true;
            stack.push((a, m));
            stack.push((m, b));
        }
    }
    idx.into_iter()
        .zip(keep)
        .filter_map(|(i, k)| k.then_some(i))
        .collect()
}

/// The corner for the legend that covers the fewest data samples.
fn pick_legend(
    p: &Panel,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    plot_px: (f64, f64),
) -> SeriesLabelPosition {
    let nx = |x: f64| (x - x0) / (x1 - x0);
    let ny = |y: f64| {
        if p.log_y {
            (y.ln() - y0.ln()) / (y1.ln() - y0.ln())
        } else {
            (y - y0) / (y1 - y0)
        }
    };
    let mut samples: Vec<(f64, f64)> = Vec::new();
    let polyline = |pts: &[(f64, f64)], samples: &mut Vec<(f64, f64)>| {
        for run in runs(pts.iter().copied(), |_, y| p.valid_y(y)) {
            let run: Vec<(f64, f64)> = run.iter().map(|&(x, y)| (nx(x), ny(y))).collect();
            samples.push(run[0]);
            for w in run.windows(2) {
                let n = (((w[1].0 - w[0].0).hypot(w[1].1 - w[0].1)) / 0.005)
                    .ceil()
                    .min(400.0) as usize;
                for i in 1..=n.max(1) {
                    let s = i as f64 / n.max(1) as f64;
                    samples.push((
                        w[0].0 + s * (w[1].0 - w[0].0),
                        w[0].1 + s * (w[1].1 - w[0].1),
                    ));
                }
            }
        }
    };
    for l in &p.lines {
        polyline(&l.pts, &mut samples);
    }
    for b in &p.bands {
        let n = b.x.len().min(b.lo.len()).min(b.hi.len());
        let lo: Vec<(f64, f64)> = (0..n).map(|k| (b.x[k], b.lo[k])).collect();
        let hi: Vec<(f64, f64)> = (0..n).map(|k| (b.x[k], b.hi[k])).collect();
        polyline(&lo, &mut samples);
        polyline(&hi, &mut samples);
    }
    for r in &p.hrules {
        polyline(&[(x0, r.value), (x1, r.value)], &mut samples);
    }
    for r in &p.vrules {
        polyline(&[(r.value, y0), (r.value, y1)], &mut samples);
    }
    for s in &p.scatter {
        samples.extend(
            s.pts
                .iter()
                .filter(|&&(x, y)| ok(x) && ok(y) && p.valid_y(y))
                .map(|&(x, y)| (nx(x), ny(y))),
        );
    }
    let labels: Vec<&String> = p
        .lines
        .iter()
        .filter_map(|l| l.label.as_ref())
        .chain(p.bands.iter().filter_map(|b| b.label.as_ref()))
        .chain(p.scatter.iter().filter_map(|s| s.label.as_ref()))
        .chain(p.hrules.iter().filter_map(|r| r.label.as_ref()))
        .chain(p.vrules.iter().filter_map(|r| r.label.as_ref()))
        .collect();
    let chars = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0) as f64;
    let (pw, ph) = (plot_px.0.max(50.0), plot_px.1.max(50.0));
    let w = ((chars * 7.5 + 60.0) / pw).min(1.0);
    let h = ((labels.len() as f64 * 19.0 + 16.0) / ph).min(1.0);
    let candidates = [
        (SeriesLabelPosition::UpperRight, (1.0 - w, 1.0 - h)),
        (SeriesLabelPosition::UpperLeft, (0.0, 1.0 - h)),
        (SeriesLabelPosition::LowerRight, (1.0 - w, 0.0)),
        (SeriesLabelPosition::LowerLeft, (0.0, 0.0)),
        (SeriesLabelPosition::UpperMiddle, (0.5 - w / 2.0, 1.0 - h)),
        (SeriesLabelPosition::LowerMiddle, (0.5 - w / 2.0, 0.0)),
    ];
    let mut best = (usize::MAX, SeriesLabelPosition::UpperRight);
    for (pos, (u0, v0)) in candidates {
        let count = samples
            .iter()
            .filter(|&&(u, v)| u >= u0 && u <= u0 + w && v >= v0 && v <= v0 + h)
            .count();
        if count < best.0 {
            best = (count, pos);
        }
    }
    best.1
}

fn legend_line<'a, DB: DrawingBackend + 'a>(
    chart_anno: &mut SeriesAnno<'a, DB>,
    label: &str,
    style: ShapeStyle,
    dashed: bool,
) {
    let anno = chart_anno.label(label);
    if dashed {
        anno.legend(move |(x, y)| DashedPathElement::new(vec![(x, y), (x + 22, y)], 5, 3, style));
    } else {
        anno.legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 22, y)], style));
    }
}

fn draw_polyline<DB, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
    pts: Vec<(f64, f64)>,
    style: ShapeStyle,
    dashed: bool,
) -> DrawResult<DB>
where
    DB: DrawingBackend,
    Y: Ranged<ValueType = f64>,
{
    if pts.len() < 2 {
        if let Some(&p) = pts.first() {
            // A lone valid point between invalid ones: show it as a dot.
            chart.draw_series(std::iter::once(Circle::new(p, 2, style.filled())))?;
        }
        return Ok(());
    }
    let px: Vec<(i32, i32)> = pts.iter().map(|p| chart.backend_coord(p)).collect();
    let pts: Vec<(f64, f64)> = simplify(&px, 0.8).into_iter().map(|i| pts[i]).collect();
    if dashed {
        chart.draw_series(DashedLineSeries::new(pts, 7, 4, style))?;
    } else {
        chart.draw_series(std::iter::once(PathElement::new(pts, style)))?;
    }
    Ok(())
}

fn draw_content<'a, DB, Y>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    p: &Panel,
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
) -> DrawResult<DB>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64>,
{
    let valid = |_x: f64, y: f64| p.valid_y(y);
    let none = std::iter::empty::<PathElement<(f64, f64)>>;

    for b in &p.bands {
        let triples =
            b.x.iter()
                .zip(&b.lo)
                .zip(&b.hi)
                .map(|((&x, &lo), &hi)| (x, lo, hi));
        let mut run: Vec<(f64, f64, f64)> = Vec::new();
        let mut polys: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut flush = |run: &mut Vec<(f64, f64, f64)>| {
            if run.len() >= 2 {
                let mut poly: Vec<(f64, f64)> = run.iter().map(|&(x, _, hi)| (x, hi)).collect();
                poly.extend(run.iter().rev().map(|&(x, lo, _)| (x, lo)));
                polys.push(poly);
            }
            run.clear();
        };
        for (x, lo, hi) in triples {
            if ok(x) && ok(lo) && ok(hi) && p.valid_y(lo) && p.valid_y(hi) {
                run.push((x, lo, hi));
            } else {
                flush(&mut run);
            }
        }
        flush(&mut run);
        let fill = b.color.mix(0.22).filled();
        chart.draw_series(polys.into_iter().map(|poly| Polygon::new(poly, fill)))?;
        if let Some(label) = &b.label {
            let anno = chart.draw_series(none())?;
            anno.label(label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 22, y + 5)], fill));
        }
    }

    for s in &p.scatter {
        let style = s.color.mix(s.alpha).filled();
        let radius = s.radius;
        chart.draw_series(
            s.pts
                .iter()
                .filter(|&&(x, y)| ok(x) && ok(y) && p.valid_y(y))
                .map(|&pt| Circle::new(pt, radius, style)),
        )?;
        if let Some(label) = &s.label {
            let anno = chart.draw_series(none())?;
            anno.label(label)
                .legend(move |(x, y)| Circle::new((x + 11, y), radius + 1, style));
        }
    }

    for l in &p.lines {
        let style = l.color.stroke_width(l.width);
        for run in runs(l.pts.iter().copied(), valid) {
            draw_polyline(chart, run, style, l.dashed)?;
        }
        if let Some(label) = &l.label {
            let anno = chart.draw_series(none())?;
            legend_line(anno, label, style, l.dashed);
        }
    }

    for r in &p.hrules {
        if !(ok(r.value) && p.valid_y(r.value)) {
            continue;
        }
        let style = r.color.mix(0.8).stroke_width(1);
        draw_polyline(chart, vec![(x0, r.value), (x1, r.value)], style, r.dashed)?;
        if let Some(label) = &r.label {
            let anno = chart.draw_series(none())?;
            legend_line(anno, label, style, r.dashed);
        }
    }
    for r in &p.vrules {
        if !ok(r.value) {
            continue;
        }
        let style = r.color.mix(0.8).stroke_width(2);
        draw_polyline(chart, vec![(r.value, y0), (r.value, y1)], style, r.dashed)?;
        if let Some(label) = &r.label {
            let anno = chart.draw_series(none())?;
            legend_line(anno, label, style, r.dashed);
        }
    }

    for &((x, y), color) in &p.markers {
        if ok(x) && ok(y) && p.valid_y(y) {
            chart.draw_series(std::iter::once(Circle::new((x, y), 5, color.filled())))?;
            chart.draw_series(std::iter::once(Circle::new(
                (x, y),
                5,
                BLACK.stroke_width(1),
            )))?;
        }
    }

    if p.legend && p.has_legend_entries() {
        let (w, h) = chart.plotting_area().dim_in_pixel();
        let pos = pick_legend(p, (x0, x1), (y0, y1), (f64::from(w), f64::from(h)));
        chart
            .configure_series_labels()
            .position(pos)
            .margin(8)
            .legend_area_size(28)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font((FONT, 13))
            .draw()?;
    }
    Ok(())
}

/// Draws `text` centred in `area` (a title strip).
pub(super) fn draw_title<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    size: u32,
) -> DrawResult<DB> {
    let (w, h) = area.dim_in_pixel();
    let style = TextStyle::from((FONT, size).into_font()).color(&BLACK).pos(
        plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ),
    );
    area.draw(&Text::new(
        text.to_string(),
        ((w / 2) as i32, (h / 2) as i32),
        style,
    ))
}
