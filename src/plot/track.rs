//! Figures of a track of gates: the reward landscape over two traversal times as a heat map,
//! and flights through every gate seen from the side and from above.

use super::output::{save_png_svg, DrawResult, Figure};
use super::panel::{draw_panel, draw_title, ok, palette, Line, Panel, Rule, TAB_GRAY};
use super::PlotError;
use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A reward landscape over `(x, y)` = two traversal times.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Landscape {
    /// Title.
    pub title: String,
    /// Axis names.
    pub x_desc: String,
    /// Axis names.
    pub y_desc: String,
    /// Grid values of x (increasing).
    pub xs: Vec<f64>,
    /// Grid values of y (increasing).
    pub ys: Vec<f64>,
    /// `values[j][i]` at `(xs[i], ys[j])`; non-finite cells are drawn grey.
    pub values: Vec<Vec<f64>>,
    /// Labelled points drawn on top (e.g. the maxima the search found).
    pub marks: Vec<(String, f64, f64)>,
}

/// Writes the landscape as a heat map to `<stem>.png` and `<stem>.svg` (yellow high, dark low).
pub fn reward_heatmap(stem: &Path, landscape: &Landscape) -> Result<(), PlotError> {
    save_png_svg(stem, &HeatFig { l: landscape })
}

struct HeatFig<'a> {
    l: &'a Landscape,
}

/// A perceptually ordered ramp (viridis-like) at `s ∈ [0, 1]`.
fn ramp(s: f64) -> RGBColor {
    const STOPS: [(f64, (u8, u8, u8)); 5] = [
        (0.0, (68, 1, 84)),
        (0.25, (59, 82, 139)),
        (0.5, (33, 145, 140)),
        (0.75, (94, 201, 98)),
        (1.0, (253, 231, 37)),
    ];
    let s = s.clamp(0.0, 1.0);
    for w in STOPS.windows(2) {
        let ((a, ca), (b, cb)) = (w[0], w[1]);
        if s <= b {
            let f = (s - a) / (b - a);
            let mix = |x: u8, y: u8| (x as f64 + f * (y as f64 - x as f64)).round() as u8;
            return RGBColor(mix(ca.0, cb.0), mix(ca.1, cb.1), mix(ca.2, cb.2));
        }
    }
    RGBColor(253, 231, 37)
}

impl Figure for HeatFig<'_> {
    fn size(&self) -> (u32, u32) {
        (760, 620)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let l = self.l;
        let (nx, ny) = (l.xs.len(), l.ys.len());
        let (title_area, area) = root.split_vertically(40);
        draw_title(&title_area, &l.title, 20)?;
        if nx < 2 || ny < 2 {
            return Ok(());
        }
        let finite: Vec<f64> = l
            .values
            .iter()
            .flatten()
            .copied()
            .filter(|v| ok(*v))
            .collect();
        let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let span = if hi > lo { hi - lo } else { 1.0 };
        let (x0, x1) = (l.xs[0], l.xs[nx - 1]);
        let (y0, y1) = (l.ys[0], l.ys[ny - 1]);
        let (dx, dy) = ((x1 - x0) / (nx - 1) as f64, (y1 - y0) / (ny - 1) as f64);
        let mut chart = ChartBuilder::on(&area)
            .margin(12)
            .x_label_area_size(44)
            .y_label_area_size(56)
            .build_cartesian_2d(x0 - dx / 2.0..x1 + dx / 2.0, y0 - dy / 2.0..y1 + dy / 2.0)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(l.x_desc.as_str())
            .y_desc(l.y_desc.as_str())
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 16))
            .draw()?;
        let cells = l.values.iter().enumerate().flat_map(|(j, row)| {
            row.iter().enumerate().filter_map(move |(i, v)| {
                let (x, y) = (*l.xs.get(i)?, *l.ys.get(j)?);
                let color = if ok(*v) {
                    ramp((v - lo) / span)
                } else {
                    RGBColor(200, 200, 200)
                };
                Some(Rectangle::new(
                    [(x - dx / 2.0, y - dy / 2.0), (x + dx / 2.0, y + dy / 2.0)],
                    color.filled(),
                ))
            })
        });
        chart.draw_series(cells)?;
        for (label, x, y) in &l.marks {
            if ok(*x) && ok(*y) {
                chart.draw_series(std::iter::once(Circle::new(
                    (*x, *y),
                    6,
                    ShapeStyle::from(&RED).stroke_width(2),
                )))?;
                chart.draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (*x + dx, *y + dy),
                    ("sans-serif", 15).into_font().color(&WHITE),
                )))?;
            }
        }
        let caption = format!("reward from {lo:.2} (dark) to {hi:.2} (yellow)");
        area.draw(&Text::new(
            caption,
            (70, 4),
            ("sans-serif", 14).into_font().color(&BLACK),
        ))?;
        Ok(())
    }
}

/// One flight along a track.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackFlight {
    /// Legend entry (the controller and the outcome).
    pub label: String,
    /// Quadrotor positions \[m\].
    pub pos: Vec<[f64; 3]>,
    /// Where the flight crossed each gate's plane (y, z) \[m\], when it did.
    pub crossings: Vec<Option<[f64; 3]>>,
}

/// The gates of the flights' track: each one's plane and its centre over the flight.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackGates {
    /// Each gate's centre over time \[m\] (one series per gate).
    pub centres: Vec<Vec<[f64; 3]>>,
    /// Goal \[m\].
    pub goal: [f64; 3],
}

/// Writes flights along a track to `<stem>.png` and `<stem>.svg`: the side view (x–z) and the
/// top view (x–y), one colour per flight, the gates' centre paths dashed grey, each crossing a
/// dot.
pub fn track_flights(
    stem: &Path,
    title: &str,
    flights: &[TrackFlight],
    gates: &TrackGates,
) -> Result<(), PlotError> {
    save_png_svg(
        stem,
        &FlightsFig {
            title,
            flights,
            gates,
        },
    )
}

/// Shortest segment of a drawn flight path \[m\]: the bitmap backend draws a thick polyline's
/// joins as miters, and a hook of a few millimetres (a start flying backwards for a step)
/// becomes a long spike; a path thinned to centimetre steps looks the same without it.
const MIN_PATH_STEP: f64 = 0.03;

/// The points of `pts` at least `min_step` from the last one kept (the first and the last
/// always kept).
fn thinned(pts: impl Iterator<Item = (f64, f64)>, min_step: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut last = None;
    for p in pts {
        match out.last() {
            Some(&q) if (p.0 - q.0).hypot(p.1 - q.1) < min_step => last = Some(p),
            _ => {
                out.push(p);
                last = None;
            }
        }
    }
    out.extend(last);
    out
}

struct FlightsFig<'a> {
    title: &'a str,
    flights: &'a [TrackFlight],
    gates: &'a TrackGates,
}

impl Figure for FlightsFig<'_> {
    fn size(&self) -> (u32, u32) {
        (1400, 560)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let (title_area, area) = root.split_vertically(40);
        draw_title(&title_area, self.title, 20)?;
        let (w, _) = area.dim_in_pixel();
        let (a, b) = area.split_horizontally(w / 2);
        for (axis, area, name) in [(2usize, a, "side view"), (1usize, b, "top view")] {
            let y_name = if axis == 2 { "z [m]" } else { "y [m]" };
            let mut p = Panel::new(name, "x [m]", y_name);
            p.legend = true;
            p.tight_x = false;
            for centres in &self.gates.centres {
                let pts = centres.iter().map(|c| (c[0], c[axis])).collect();
                p.lines.push(Line::dashed(pts, TAB_GRAY));
            }
            for (i, f) in self.flights.iter().enumerate() {
                let color = palette(i);
                let pts = thinned(f.pos.iter().map(|q| (q[0], q[axis])), MIN_PATH_STEP);
                p.lines.push(Line::solid(pts, color).label(f.label.clone()));
                for c in f.crossings.iter().flatten() {
                    p.markers.push(((c[0], c[axis]), color));
                }
            }
            p.markers.push((
                (self.gates.goal[0], self.gates.goal[axis]),
                RGBColor(0, 0, 0),
            ));
            for centres in &self.gates.centres {
                if let Some(c) = centres.first() {
                    p.vrules.push(Rule {
                        value: c[0],
                        color: TAB_GRAY,
                        dashed: true,
                        label: None,
                    });
                }
            }
            draw_panel(&area, &p)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::thinned;

    #[test]
    fn thinning_keeps_the_ends_and_every_step_longer_than_the_minimum() {
        let pts = [
            (0.0, 0.0),
            (0.01, 0.0),
            (-0.005, 0.0),
            (0.5, 0.0),
            (0.51, 0.0),
        ];
        assert_eq!(
            thinned(pts.into_iter(), 0.03),
            vec![(0.0, 0.0), (0.5, 0.0), (0.51, 0.0)]
        );
        let far = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)];
        assert_eq!(thinned(far.into_iter(), 0.03), far.to_vec());
        assert!(thinned(std::iter::empty(), 0.03).is_empty());
    }
}
