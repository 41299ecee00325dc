//! The static figures (PNG + SVG).

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::output::{save_png_svg, DrawResult, Figure};
use super::panel::{
    draw_panel, draw_title, ok, palette, step_points, Band, Line, Panel, Rule, Scatter, TAB_BLUE,
    TAB_GRAY, TAB_GREEN, TAB_ORANGE, TAB_PURPLE, TAB_RED,
};
use super::{Flight, GateSeries, LearningCurve, PlanSeries, PlotError, PolicyTrace};

const AXIS: [&str; 3] = ["x", "y", "z"];
const AXIS_COLORS: [RGBColor; 3] = [TAB_RED, TAB_GREEN, TAB_BLUE];

// ------------------------------------------------------------------------------------------
// Learning curves (Fig. 3)
// ------------------------------------------------------------------------------------------

/// Writes the learning curves, like Fig. 3 of the paper, to `<stem>.png` and `<stem>.svg`.
///
/// Left panel: the mean reward per iteration of each curve (one per β0), with a shaded band
/// mean ± std over seeds. Right panel (only when `distribution` is given): the policy's
/// distribution over iterations, as a μ ± σ band around μ, with the drawn samples as points.
pub fn learning_curves(
    stem: &Path,
    curves: &[LearningCurve],
    distribution: Option<&PolicyTrace>,
) -> Result<(), PlotError> {
    save_png_svg(
        stem,
        &LearningFig {
            curves,
            distribution,
        },
    )
}

struct LearningFig<'a> {
    curves: &'a [LearningCurve],
    distribution: Option<&'a PolicyTrace>,
}

impl Figure for LearningFig<'_> {
    fn size(&self) -> (u32, u32) {
        if self.distribution.is_some() {
            (1400, 520)
        } else {
            (760, 520)
        }
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let mut left = Panel::new("Learning curves", "Iteration", "Mean reward");
        left.legend = true;
        for (i, c) in self.curves.iter().enumerate() {
            let color = palette(i);
            let x: Vec<f64> = (0..c.mean.len()).map(|k| k as f64).collect();
            let n = c.mean.len().min(c.std.len());
            left.bands.push(Band {
                x: x[..n].to_vec(),
                lo: (0..n).map(|k| c.mean[k] - c.std[k].abs()).collect(),
                hi: (0..n).map(|k| c.mean[k] + c.std[k].abs()).collect(),
                color,
                label: None,
            });
            let pts = x.iter().copied().zip(c.mean.iter().copied()).collect();
            left.lines.push(Line::solid(pts, color).label(&c.label));
        }
        let Some(d) = self.distribution else {
            return draw_panel(root, &left);
        };
        let (w, _) = root.dim_in_pixel();
        let (a, b) = root.split_horizontally(w / 2);
        draw_panel(&a, &left)?;

        let mut right = Panel::new("Policy distribution", "Iteration", "Traversal time [s]");
        right.legend = true;
        let n = d.mu.len().min(d.sigma.len());
        right.bands.push(Band {
            x: (0..n).map(|k| k as f64).collect(),
            lo: (0..n).map(|k| d.mu[k] - d.sigma[k].abs()).collect(),
            hi: (0..n).map(|k| d.mu[k] + d.sigma[k].abs()).collect(),
            color: TAB_BLUE,
            label: Some("μ ± σ".to_string()),
        });
        right.scatter.push(Scatter {
            pts: d
                .samples
                .iter()
                .enumerate()
                .flat_map(|(k, s)| s.iter().map(move |&v| (k as f64, v)))
                .collect(),
            color: TAB_ORANGE,
            alpha: 0.35,
            radius: 2,
            label: Some("samples".to_string()),
        });
        let mu =
            d.mu.iter()
                .enumerate()
                .map(|(k, &v)| (k as f64, v))
                .collect();
        right.lines.push(Line::solid(mu, TAB_BLUE).label("μ"));
        draw_panel(&b, &right)
    }
}

// ------------------------------------------------------------------------------------------
// Planned trajectories (Fig. 4)
// ------------------------------------------------------------------------------------------

/// Writes planned trajectories, like Fig. 4 of the paper, to `<stem>.png` and `<stem>.svg`.
///
/// Top row: px, py, pz against time for each plan (solid, one colour per plan) and the gate
/// centre (black, dashed). Bottom row: the four inputs (thrust c \[m/s²\], ωx, ωy, ωz \[rad/s\])
/// of each plan as step lines, with `input_bounds = (lower, upper)` as dashed horizontal lines.
/// A vertical grey line marks `traversal_time` in every panel.
pub fn planned_trajectories(
    stem: &Path,
    plans: &[PlanSeries],
    gate: &GateSeries,
    input_bounds: ([f64; 4], [f64; 4]),
    traversal_time: Option<f64>,
) -> Result<(), PlotError> {
    save_png_svg(
        stem,
        &PlansFig {
            plans,
            gate,
            bounds: input_bounds,
            traversal_time,
        },
    )
}

/// The first plan is drawn wider, so it stays visible where a later plan covers it.
fn plan_line(pts: Vec<(f64, f64)>, i: usize) -> Line {
    Line {
        width: if i == 0 { 4 } else { 2 },
        ..Line::solid(pts, palette(i))
    }
}

struct PlansFig<'a> {
    plans: &'a [PlanSeries],
    gate: &'a GateSeries,
    bounds: ([f64; 4], [f64; 4]),
    traversal_time: Option<f64>,
}

impl Figure for PlansFig<'_> {
    fn size(&self) -> (u32, u32) {
        (1600, 860)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let (_, h) = root.dim_in_pixel();
        let (top, bottom) = root.split_vertically(h / 2);
        let traversal = |first: bool| Rule {
            value: self.traversal_time.unwrap_or(f64::NAN),
            color: TAB_GRAY,
            dashed: false,
            label: first.then(|| "traversal time".to_string()),
        };

        for (axis, area) in top.split_evenly((1, 3)).iter().enumerate() {
            let mut p = Panel::new(
                &format!("Position {}", AXIS[axis]),
                "Time [s]",
                &format!("p{} [m]", AXIS[axis]),
            );
            for (i, plan) in self.plans.iter().enumerate() {
                let pts = plan
                    .t
                    .iter()
                    .zip(&plan.pos)
                    .map(|(&t, x)| (t, x[axis]))
                    .collect();
                let line = plan_line(pts, i);
                p.lines.push(if axis == 0 {
                    line.label(&plan.label)
                } else {
                    line
                });
            }
            let gate = self
                .gate
                .t
                .iter()
                .zip(&self.gate.pos)
                .map(|(&t, x)| (t, x[axis]))
                .collect();
            let gate = Line::dashed(gate, BLACK);
            p.lines
                .push(if axis == 0 { gate.label("gate") } else { gate });
            if self.traversal_time.is_some() {
                p.vrules.push(traversal(axis == 0));
            }
            if axis == 0 {
                p.lines.push(
                    Line {
                        width: 1,
                        ..Line::dashed(Vec::new(), BLACK)
                    }
                    .label("input bounds"),
                );
                p.legend = true;
            }
            draw_panel(area, &p)?;
        }

        let names = [
            ("Thrust c", "c [m/s²]"),
            ("Body rate ωx", "ωx [rad/s]"),
            ("Body rate ωy", "ωy [rad/s]"),
            ("Body rate ωz", "ωz [rad/s]"),
        ];
        for (j, area) in bottom.split_evenly((1, 4)).iter().enumerate() {
            let mut p = Panel::new(names[j].0, "Time [s]", names[j].1);
            for (i, plan) in self.plans.iter().enumerate() {
                let pts = step_points(&plan.t_input, |k| plan.input.get(k).map(|u| u[j]));
                p.lines.push(plan_line(pts, i));
            }
            for value in [self.bounds.0[j], self.bounds.1[j]] {
                p.hrules.push(Rule {
                    value,
                    color: BLACK,
                    dashed: true,
                    label: None,
                });
            }
            if self.traversal_time.is_some() {
                p.vrules.push(traversal(false));
            }
            draw_panel(area, &p)?;
        }
        Ok(())
    }
}

// ------------------------------------------------------------------------------------------
// Training loss
// ------------------------------------------------------------------------------------------

/// Writes the training and validation loss (MSE, log-scale y axis) against the epoch to
/// `<stem>.png` and `<stem>.svg`.
///
/// Epoch `i` is the `i`-th element of `train` / `validation` (0-based); `best_epoch`, an index
/// into the same slices, is marked by a dashed vertical line and a dot on the validation curve.
/// Values that are not positive cannot be shown on a log axis and are skipped.
pub fn loss_curve(
    stem: &Path,
    train: &[f64],
    validation: &[f64],
    best_epoch: Option<usize>,
) -> Result<(), PlotError> {
    save_png_svg(
        stem,
        &LossFig {
            train,
            validation,
            best_epoch,
        },
    )
}

struct LossFig<'a> {
    train: &'a [f64],
    validation: &'a [f64],
    best_epoch: Option<usize>,
}

impl Figure for LossFig<'_> {
    fn size(&self) -> (u32, u32) {
        (820, 520)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let mut p = Panel::new("Training loss", "Epoch", "MSE");
        p.log_y = true;
        p.legend = true;
        let series = |v: &[f64]| v.iter().enumerate().map(|(i, &y)| (i as f64, y)).collect();
        p.lines
            .push(Line::solid(series(self.train), TAB_BLUE).label("training"));
        p.lines
            .push(Line::solid(series(self.validation), TAB_ORANGE).label("validation"));
        if let Some(k) = self.best_epoch {
            p.vrules.push(Rule {
                value: k as f64,
                color: TAB_GRAY,
                dashed: true,
                label: Some(format!("best (epoch {k})")),
            });
            if let Some(&v) = self.validation.get(k) {
                p.markers.push(((k as f64, v), TAB_ORANGE));
            }
        }
        draw_panel(root, &p)
    }
}

// ------------------------------------------------------------------------------------------
// Robustness curves
// ------------------------------------------------------------------------------------------

/// One controller's pass rate against a perturbation's level, with its interval.
#[derive(Clone, Debug, PartialEq)]
pub struct RateCurve {
    /// The controller.
    pub name: String,
    /// `(level, pass rate, interval low, interval high)` per level.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// Writes the pass rate of each controller against the level of one perturbation to
/// `<stem>.png` and `<stem>.svg`: a line per controller, its 95 % interval shaded.
pub fn rate_curves(
    stem: &Path,
    title: &str,
    x_desc: &str,
    curves: &[RateCurve],
) -> Result<(), PlotError> {
    save_png_svg(
        stem,
        &RateFig {
            title,
            x_desc,
            curves,
        },
    )
}

struct RateFig<'a> {
    title: &'a str,
    x_desc: &'a str,
    curves: &'a [RateCurve],
}

impl Figure for RateFig<'_> {
    fn size(&self) -> (u32, u32) {
        (820, 520)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let mut p = Panel::new(self.title, self.x_desc, "pass rate (95 % interval)");
        p.legend = true;
        let colors = [TAB_RED, TAB_BLUE, TAB_GREEN, TAB_ORANGE, TAB_PURPLE];
        for (c, color) in self.curves.iter().zip(colors.iter().cycle()) {
            p.bands.push(Band {
                x: c.points.iter().map(|q| q.0).collect(),
                lo: c.points.iter().map(|q| q.2).collect(),
                hi: c.points.iter().map(|q| q.3).collect(),
                color: *color,
                label: None,
            });
            let pts = c.points.iter().map(|q| (q.0, q.1)).collect();
            p.lines.push(Line::solid(pts, *color).label(c.name.clone()));
            for q in &c.points {
                p.markers.push(((q.0, q.1), *color));
            }
        }
        p.hrules.push(Rule {
            value: 1.0,
            color: TAB_GRAY,
            dashed: true,
            label: None,
        });
        draw_panel(root, &p)
    }
}

// ------------------------------------------------------------------------------------------
// Flight panels
// ------------------------------------------------------------------------------------------

/// Writes the time histories of a flight to `<stem>.png` and `<stem>.svg`, like the panels of
/// the reference code's animation.
///
/// Six panels: position, velocity (quadrotor solid, gate centre dashed, x/y/z in red/green/blue),
/// attitude (roll/pitch/yaw solid, the gate's swing angle θ dashed), thrust c, body rates
/// ωx/ωy/ωz (step lines) and the distance from the quadrotor to the gate centre. The crossing
/// time is marked by a dashed vertical line in every panel and by dots on the position and
/// distance curves; the title ends with PASS or MISS when `passed` is known.
pub fn flight_panels(stem: &Path, flight: &Flight) -> Result<(), PlotError> {
    save_png_svg(stem, &FlightFig { f: flight })
}

struct FlightFig<'a> {
    f: &'a Flight,
}

/// Linear interpolation of `y` over `t` (sorted) at `tc`.
pub(super) fn interp(t: &[f64], y: impl Fn(usize) -> Option<f64>, tc: f64) -> Option<f64> {
    if !ok(tc) {
        return None;
    }
    for k in 0..t.len().saturating_sub(1) {
        let (t0, t1) = (t[k], t[k + 1]);
        if ok(t0) && ok(t1) && t0 <= tc && tc <= t1 {
            let (y0, y1) = (y(k)?, y(k + 1)?);
            let s = if t1 > t0 { (tc - t0) / (t1 - t0) } else { 0.0 };
            let v = y0 + s * (y1 - y0);
            return ok(v).then_some(v);
        }
    }
    None
}

/// The title of a flight with its outcome.
pub(super) fn flight_title(f: &Flight) -> String {
    let outcome = match f.passed {
        Some(true) => "PASS",
        Some(false) => "MISS",
        None => "",
    };
    match (f.title.is_empty(), outcome.is_empty()) {
        (_, true) => f.title.clone(),
        (true, false) => outcome.to_string(),
        (false, false) => format!("{} — {outcome}", f.title),
    }
}

impl Figure for FlightFig<'_> {
    fn size(&self) -> (u32, u32) {
        (1600, 900)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let f = self.f;
        let (title_area, body) = root.split_vertically(44);
        draw_title(&title_area, &flight_title(f), 22)?;
        let areas = body.split_evenly((2, 3));
        let t = &f.t;
        let series = |v: &dyn Fn(usize) -> Option<f64>| -> Vec<(f64, f64)> {
            t.iter()
                .enumerate()
                .map_while(|(k, &tk)| v(k).map(|y| (tk, y)))
                .collect()
        };
        let crossing = |label: bool| Rule {
            value: f.crossing_time.unwrap_or(f64::NAN),
            color: TAB_GRAY,
            dashed: true,
            label: label.then(|| "crossing".to_string()),
        };
        let tc = f.crossing_time.unwrap_or(f64::NAN);
        // Every panel spans the flight's whole time range, even where its data are missing.
        let (t_first, t_last) = (
            t.iter().copied().find(|v| ok(*v)),
            t.iter().copied().rev().find(|v| ok(*v)),
        );
        let extent: Vec<f64> = t_first.into_iter().chain(t_last).collect();
        let draw_panel_t = |area: &DrawingArea<DB, Shift>, p: &mut Panel| {
            p.x_extent = extent.clone();
            draw_panel(area, p)
        };

        // Position and velocity.
        for (panel, (name, unit, quad, gate)) in [
            ("Position", "[m]", &f.quad_pos, &f.gate_pos),
            ("Velocity", "[m/s]", &f.quad_vel, &f.gate_vel),
        ]
        .into_iter()
        .enumerate()
        {
            let mut p = Panel::new(name, "Time [s]", &format!("{} {unit}", name.to_lowercase()));
            for a in 0..3 {
                let color = AXIS_COLORS[a];
                let q = series(&|k| quad.get(k).map(|v| v[a]));
                p.lines.push(Line::solid(q, color).label(AXIS[a]));
                let g = series(&|k| gate.get(k).map(|v| v[a]));
                p.lines.push(Line::dashed(g, color));
                if panel == 0 {
                    if let Some(v) = interp(t, |k| quad.get(k).map(|v| v[a]), tc) {
                        p.markers.push(((tc, v), color));
                    }
                }
            }
            p.lines.push(Line::dashed(Vec::new(), BLACK).label("gate"));
            if f.crossing_time.is_some() {
                p.vrules.push(crossing(true));
            }
            p.legend = true;
            draw_panel_t(&areas[panel], &mut p)?;
        }

        // Attitude.
        let mut p = Panel::new("Attitude", "Time [s]", "angle [rad]");
        for (a, name) in ["roll", "pitch", "yaw"].into_iter().enumerate() {
            let q = series(&|k| f.quad_euler.get(k).map(|v| v[a]));
            p.lines.push(Line::solid(q, AXIS_COLORS[a]).label(name));
        }
        let g = series(&|k| f.gate_theta.get(k).copied());
        p.lines.push(Line::dashed(g, TAB_RED).label("gate θ"));
        if f.crossing_time.is_some() {
            p.vrules.push(crossing(false));
        }
        p.legend = true;
        draw_panel_t(&areas[2], &mut p)?;

        // Thrust.
        let mut p = Panel::new("Thrust", "Time [s]", "c [m/s²]");
        p.lines.push(Line::solid(
            step_points(t, |k| f.input.get(k).map(|u| u[0])),
            TAB_PURPLE,
        ));
        if f.crossing_time.is_some() {
            p.vrules.push(crossing(false));
        }
        draw_panel_t(&areas[3], &mut p)?;

        // Body rates.
        let mut p = Panel::new("Body rates", "Time [s]", "ω [rad/s]");
        for a in 0..3 {
            let pts = step_points(t, |k| f.input.get(k).map(|u| u[a + 1]));
            p.lines
                .push(Line::solid(pts, AXIS_COLORS[a]).label(format!("ω{}", AXIS[a])));
        }
        if f.crossing_time.is_some() {
            p.vrules.push(crossing(false));
        }
        p.legend = true;
        draw_panel_t(&areas[4], &mut p)?;

        // Distance to the gate centre.
        let dist = |k: usize| -> Option<f64> {
            let (q, g) = (f.quad_pos.get(k)?, f.gate_pos.get(k)?);
            Some(((q[0] - g[0]).powi(2) + (q[1] - g[1]).powi(2) + (q[2] - g[2]).powi(2)).sqrt())
        };
        let mut p = Panel::new("Distance to gate centre", "Time [s]", "distance [m]");
        p.lines.push(Line::solid(series(&dist), BLACK));
        if f.crossing_time.is_some() {
            p.vrules.push(crossing(false));
            if let Some(v) = interp(t, dist, tc) {
                let color = if f.passed == Some(false) {
                    TAB_RED
                } else {
                    TAB_GREEN
                };
                p.markers.push(((tc, v), color));
            }
        }
        draw_panel_t(&areas[5], &mut p)
    }
}
