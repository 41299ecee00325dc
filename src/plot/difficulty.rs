//! The difficulty map's figure: one panel per axis, the margin of each controller over the tuned
//! rule (pass-rate points) with its interval, and the lines at 0 and at the decisive margin.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;

use super::output::{save_png_svg, DrawResult, Figure};
use super::panel::{
    draw_panel, draw_title, Band, Line, Panel, Rule, TAB_BLUE, TAB_GRAY, TAB_GREEN, TAB_ORANGE,
    TAB_PURPLE, TAB_RED,
};
use super::PlotError;

/// One controller's margin along an axis: `(x, margin, lo, hi)` in points.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MarginCurve {
    /// Legend entry, e.g. `"high-search − heuristic:tuned"`.
    pub name: String,
    /// `(x, margin, interval low, interval high)`, by increasing x.
    pub points: Vec<(f64, f64, f64, f64)>,
}

/// One axis's panel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MarginPanel {
    /// The panel's title and x label (the axis's key).
    pub title: String,
    /// The curves.
    pub curves: Vec<MarginCurve>,
}

/// Writes the margins, one panel per axis (two columns), to `<stem>.png` and `<stem>.svg`; a
/// dashed grey line at 0 and a dashed red one at `decisive` points.
pub fn margin_curves(
    stem: &Path,
    title: &str,
    decisive: f64,
    panels: &[MarginPanel],
) -> Result<(), PlotError> {
    save_png_svg(
        stem,
        &MarginFig {
            title,
            decisive,
            panels,
        },
    )
}

struct MarginFig<'a> {
    title: &'a str,
    decisive: f64,
    panels: &'a [MarginPanel],
}

impl MarginFig<'_> {
    fn grid(&self) -> (usize, usize) {
        let cols = self.panels.len().clamp(1, 2);
        (self.panels.len().div_ceil(cols).max(1), cols)
    }
}

impl Figure for MarginFig<'_> {
    fn size(&self) -> (u32, u32) {
        let (rows, cols) = self.grid();
        (560 * cols as u32, 40 + 380 * rows as u32)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let (top, body) = root.split_vertically(40);
        draw_title(&top, self.title, 18)?;
        let (rows, cols) = self.grid();
        let areas = body.split_evenly((rows, cols));
        for (p, area) in self.panels.iter().zip(areas.iter()) {
            let mut panel = Panel::new(&p.title, &p.title, "margin [points]");
            panel.legend = true;
            for (i, c) in p.curves.iter().enumerate() {
                let color = [TAB_BLUE, TAB_ORANGE, TAB_GREEN, TAB_PURPLE][i % 4];
                panel.bands.push(Band {
                    x: c.points.iter().map(|q| q.0).collect(),
                    lo: c.points.iter().map(|q| q.2).collect(),
                    hi: c.points.iter().map(|q| q.3).collect(),
                    color,
                    label: None,
                });
                let pts = c.points.iter().map(|q| (q.0, q.1)).collect();
                panel
                    .lines
                    .push(Line::solid(pts, color).label(c.name.clone()));
                for q in &c.points {
                    panel.markers.push(((q.0, q.1), color));
                }
            }
            panel.hrules.push(Rule {
                value: 0.0,
                color: TAB_GRAY,
                dashed: true,
                label: None,
            });
            panel.hrules.push(Rule {
                value: self.decisive,
                color: TAB_RED,
                dashed: true,
                label: Some(format!("+{} points", self.decisive)),
            });
            draw_panel(area, &panel)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_margin_figure_is_written_even_with_bad_data() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("m");
        let panels = vec![
            MarginPanel {
                title: "scenario.gate.length".into(),
                curves: vec![MarginCurve {
                    name: "high-search − heuristic:tuned".into(),
                    points: vec![(1.0, 2.0, -8.0, 12.0), (2.0, f64::NAN, 0.0, 1.0)],
                }],
            },
            MarginPanel::default(),
            MarginPanel::default(),
        ];
        margin_curves(&stem, "t", 10.0, &panels).unwrap();
        assert!(dir.path().join("m.png").exists() && dir.path().join("m.svg").exists());
        margin_curves(&stem, "empty", 10.0, &[]).unwrap();
    }
}
