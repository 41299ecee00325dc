//! The animated 3-D view of a flight (GIF).

use std::path::Path;

use plotters::coord::{CoordTranslate, Shift};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::figures::flight_title;
use super::output::{ensure_font, render_err, DrawResult, TempFile, FONT};
use super::panel::{ok, simplify, TAB_BLUE, TAB_GRAY, TAB_GREEN, TAB_ORANGE, TAB_RED};
use super::{Flight, PlotError};

/// Frame size in pixels.
const SIZE: (u32, u32) = (720, 540);
/// World axis ranges of the view \[m\].
const XR: (f64, f64) = (-3.5, 4.5);
const YR: (f64, f64) = (-2.5, 2.5);
const ZR: (f64, f64) = (0.0, 4.0);
/// Length of the drawn body axes \[m\].
const BODY_AXIS: f64 = 0.45;
/// How long the last frame is held (approximately) \[ms\].
const HOLD_MS: u32 = 800;

/// Writes an animated GIF of a flight to `path` (atomically).
///
/// Each frame is a fixed 3-D view (orthographic projection; x ∈ \[-3.5, 4.5\], y ∈ \[-2.5, 2.5\],
/// z ∈ \[0, 4\] m, z up) of
/// * the quadrotor as its body axes (x red, y green, z blue, from the columns of the rotation
///   matrix of `quad_quat`),
/// * the gate as a rectangle centred on `gate_pos`, `gate_width` across and `gate_height` along
///   its cord, in the y–z plane rotated by `gate_theta`, and the cord from `pivot` to the centre,
/// * the path flown so far (blue, with its shadow on the ground) and the plan computed at that
///   step (orange),
///
/// titled with the time, and with PASS/MISS on the final frames when `passed` is known.
/// One frame is drawn every `frame_stride` steps (0 is taken as 1) plus the last step, which is
/// held for a little under a second; the frame delay is the (median) step of `t` times
/// `frame_stride` (0.02 s × stride when `t` gives no step), so the GIF plays in real time.
pub fn flight_gif(path: &Path, flight: &Flight, frame_stride: usize) -> Result<(), PlotError> {
    ensure_font(path)?;
    let stride = frame_stride.max(1);
    let n = flight.t.len();

    let mut dts: Vec<f64> = flight
        .t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| ok(*d) && *d > 0.0)
        .collect();
    dts.sort_by(f64::total_cmp);
    let dt = dts.get(dts.len() / 2).copied().unwrap_or(0.02);
    let delay_ms = (dt * stride as f64 * 1000.0).round().clamp(20.0, 5000.0) as u32;

    let mut frames: Vec<Option<usize>> = (0..n).step_by(stride).map(Some).collect();
    if n > 0 && frames.last() != Some(&Some(n - 1)) {
        frames.push(Some(n - 1));
    }
    if frames.is_empty() {
        frames.push(None);
    }
    let hold = (HOLD_MS / delay_ms).min(20) as usize;

    let tmp = TempFile::new(path)?;
    {
        let backend =
            BitMapBackend::gif(tmp.path(), SIZE, delay_ms).map_err(|e| render_err(path, e))?;
        let root = backend.into_drawing_area();
        let last = frames.len() - 1;
        for (i, &k) in frames.iter().enumerate() {
            let repeats = if i == last { 1 + hold } else { 1 };
            for _ in 0..repeats {
                draw_frame(&root, flight, k, i == last).map_err(|e| render_err(path, e))?;
                root.present().map_err(|e| render_err(path, e))?;
            }
        }
    }
    // The encoder writes the GIF trailer when dropped and cannot report a failure then; check it.
    let bytes = std::fs::read(tmp.path()).map_err(|e| super::output::io_err(path, e))?;
    if bytes.last() != Some(&0x3B) {
        return Err(render_err(path, "the GIF encoder did not finish the file"));
    }
    tmp.persist()
}

/// One frame of [`flight_gif`]'s view (step `k` of `flight`; the final frame's title with
/// PASS/MISS when `last`) as RGB bytes: `(width, height, pixels)`, `width × height × 3` bytes,
/// row by row from the top. Errors name the pseudo-path `<frame>`.
pub fn flight_frame_rgb(
    flight: &Flight,
    k: usize,
    last: bool,
) -> Result<(u32, u32, Vec<u8>), PlotError> {
    let path = Path::new("<frame>");
    ensure_font(path)?;
    let mut buf = vec![0u8; SIZE.0 as usize * SIZE.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut buf, SIZE).into_drawing_area();
        let k = (k < flight.t.len()).then_some(k);
        draw_frame(&root, flight, k, last).map_err(|e| render_err(path, e))?;
        root.present().map_err(|e| render_err(path, e))?;
    }
    Ok((SIZE.0, SIZE.1, buf))
}

/// World (x, y, z) to plotters' 3-D coordinates (x, up, depth) = (x, z, −y), a rotation, so the
/// view is not mirrored.
fn w(p: [f64; 3]) -> (f64, f64, f64) {
    (p[0], p[2], -p[1])
}

fn valid3(p: &[f64; 3]) -> bool {
    p.iter().all(|&v| ok(v))
}

/// Runs of consecutive valid points, in plotters' coordinates.
fn runs3<'a>(pts: impl IntoIterator<Item = &'a [f64; 3]>) -> Vec<Vec<(f64, f64, f64)>> {
    let mut out = Vec::new();
    let mut cur = Vec::new();
    for p in pts {
        if valid3(p) {
            cur.push(w(*p));
        } else if !cur.is_empty() {
            out.push(std::mem::take(&mut cur));
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

/// Rotation matrix (row-major) of a unit quaternion (qw, qx, qy, qz); `None` when degenerate.
fn rotation(q: [f64; 4]) -> Option<[[f64; 3]; 3]> {
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(ok(norm) && norm > 1e-9) {
        return None;
    }
    let [w, x, y, z] = q.map(|v| v / norm);
    Some([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ])
}

/// Corners of the gate (closed: the first corner is repeated at the end).
fn gate_corners(c: [f64; 3], theta: f64, width: f64, height: f64) -> Vec<[f64; 3]> {
    let (s, co) = theta.sin_cos();
    let across = [0.0, co, s];
    let along = [0.0, -s, co];
    let (hw, hh) = (0.5 * width, 0.5 * height);
    let corner = |a: f64, b: f64| -> [f64; 3] {
        [
            c[0] + a * across[0] + b * along[0],
            c[1] + a * across[1] + b * along[1],
            c[2] + a * across[2] + b * along[2],
        ]
    };
    vec![
        corner(-hw, -hh),
        corner(hw, -hh),
        corner(hw, hh),
        corner(-hw, hh),
        corner(-hw, -hh),
    ]
}

pub(super) fn draw_frame<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    f: &Flight,
    k: Option<usize>,
    last: bool,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let time = k.and_then(|k| f.t.get(k)).copied().filter(|t| ok(*t));
    let mut title = if last {
        flight_title(f)
    } else {
        f.title.clone()
    };
    if let Some(t) = time {
        if !title.is_empty() {
            title.push_str("   ");
        }
        title.push_str(&format!("t = {t:.2} s"));
    }

    let mut chart = ChartBuilder::on(root)
        .caption(&title, (FONT, 20))
        .margin(6)
        .build_cartesian_3d(XR.0..XR.1, ZR.0..ZR.1, -YR.1..-YR.0)?;
    // Equal scale on the three axes: pixels per metre.
    let ppm = 62.0;
    chart.set_3d_pixel_range((
        ((XR.1 - XR.0) * ppm) as i32,
        ((ZR.1 - ZR.0) * ppm) as i32,
        ((YR.1 - YR.0) * ppm) as i32,
    ));
    chart.with_projection(|mut pb| {
        pb.yaw = -0.8;
        pb.pitch = 0.3;
        pb.scale = 1.0;
        pb.into_matrix()
    });
    let neg = |v: &f64| format!("{:.0}", -v + 0.0);
    let int = |v: &f64| format!("{v:.0}");
    chart
        .configure_axes()
        .label_style((FONT, 12))
        .x_labels(9)
        .y_labels(5)
        .z_labels(6)
        .max_light_lines(1)
        .x_formatter(&int)
        .y_formatter(&int)
        .z_formatter(&neg)
        .draw()?;
    // Axis names, beside the middle of each axis' tick labels (which, for this view, are on
    // the edges y = y_min, x = x_min and the vertical edge at (x_min, y_max)).
    let name_style = TextStyle::from((FONT, 15).into_font())
        .color(&BLACK)
        .pos(Pos::new(HPos::Center, VPos::Center));
    for (text, p) in [
        ("x [m]", [0.5 * (XR.0 + XR.1), YR.0 - 1.1, ZR.0]),
        ("y [m]", [XR.0 - 1.1, 0.5 * (YR.0 + YR.1), ZR.0]),
        ("z [m]", [XR.0, YR.1 + 0.9, 0.5 * (ZR.0 + ZR.1)]),
    ] {
        chart.draw_series(std::iter::once(Text::new(text, w(p), name_style.clone())))?;
    }

    let Some(k) = k else {
        return Ok(());
    };

    // Polylines are simplified in pixel space (see `panel::simplify`).
    let spec = chart.as_coord_spec().clone();
    let lines = |pts: &[[f64; 3]]| -> Vec<Vec<(f64, f64, f64)>> {
        runs3(pts)
            .into_iter()
            .map(|run| {
                let px: Vec<(i32, i32)> = run.iter().map(|p| spec.translate(p)).collect();
                simplify(&px, 0.8).into_iter().map(|i| run[i]).collect()
            })
            .collect()
    };
    let legend_line = |style: ShapeStyle| {
        move |(x, y): (i32, i32)| PathElement::new(vec![(x, y), (x + 22, y)], style)
    };

    // Shadows on the ground: the path flown so far, the quadrotor and the gate.
    let shadow_style = BLACK.mix(0.16).stroke_width(2);
    let flown = &f.quad_pos[..f.quad_pos.len().min(k + 1)];
    let ground = |p: &[f64; 3]| [p[0], p[1], ZR.0];
    let shadow: Vec<[f64; 3]> = flown.iter().map(ground).collect();
    for run in lines(&shadow) {
        chart.draw_series(std::iter::once(PathElement::new(run, shadow_style)))?;
    }
    if let Some(p) = flown.last().filter(|p| valid3(p)) {
        chart.draw_series(std::iter::once(Circle::new(
            w(ground(p)),
            3,
            BLACK.mix(0.3).filled(),
        )))?;
    }
    let gate_now = match (f.gate_pos.get(k), f.gate_theta.get(k)) {
        (Some(c), Some(&theta))
            if valid3(c) && ok(theta) && ok(f.gate_width) && ok(f.gate_height) =>
        {
            Some(gate_corners(*c, theta, f.gate_width, f.gate_height))
        }
        _ => None,
    };
    if let Some(corners) = &gate_now {
        let shadow: Vec<[f64; 3]> = corners.iter().map(ground).collect();
        for run in lines(&shadow) {
            chart.draw_series(std::iter::once(PathElement::new(run, shadow_style)))?;
        }
    }

    // Path flown so far.
    let style = TAB_BLUE.stroke_width(2);
    for (i, run) in lines(flown).into_iter().enumerate() {
        let anno = chart.draw_series(std::iter::once(PathElement::new(run, style)))?;
        if i == 0 {
            anno.label("flown").legend(legend_line(style));
        }
    }

    // Current plan.
    if let Some(plan) = f.plans.get(k) {
        let style = TAB_ORANGE.stroke_width(2);
        for (i, run) in lines(plan).into_iter().enumerate() {
            let anno = chart.draw_series(std::iter::once(PathElement::new(run, style)))?;
            if i == 0 {
                anno.label("plan").legend(legend_line(style));
            }
        }
    }

    // The gate and its cord.
    if let (Some(corners), Some(c)) = (&gate_now, f.gate_pos.get(k)) {
        if valid3(&f.pivot) {
            chart.draw_series(std::iter::once(PathElement::new(
                vec![w(f.pivot), w(*c)],
                TAB_GRAY.stroke_width(1),
            )))?;
            chart.draw_series(std::iter::once(Circle::new(
                w(f.pivot),
                3,
                TAB_GRAY.filled(),
            )))?;
        }
        let corners: Vec<(f64, f64, f64)> = corners.iter().copied().map(w).collect();
        chart.draw_series(std::iter::once(Polygon::new(
            corners.clone(),
            RGBColor(60, 60, 60).mix(0.12).filled(),
        )))?;
        let style = RGBColor(40, 40, 40).stroke_width(3);
        chart
            .draw_series(std::iter::once(PathElement::new(corners, style)))?
            .label("gate")
            .legend(legend_line(style));
    }

    // The quadrotor's body axes.
    if let (Some(p), Some(q)) = (f.quad_pos.get(k), f.quad_quat.get(k)) {
        if valid3(p) {
            if let Some(r) = rotation(*q) {
                for (j, color) in [TAB_RED, TAB_GREEN, TAB_BLUE].into_iter().enumerate() {
                    let tip = [
                        p[0] + BODY_AXIS * r[0][j],
                        p[1] + BODY_AXIS * r[1][j],
                        p[2] + BODY_AXIS * r[2][j],
                    ];
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![w(*p), w(tip)],
                        color.stroke_width(3),
                    )))?;
                }
            }
            chart.draw_series(std::iter::once(Circle::new(w(*p), 4, BLACK.filled())))?;
        }
    }

    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .margin(6)
        .legend_area_size(26)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.3))
        .label_font((FONT, 13))
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod unit {
    use super::*;

    #[test]
    fn rotation_columns_are_body_axes() {
        // 90° about z: body x points along world y.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let r = rotation([h, 0.0, 0.0, h]).unwrap();
        assert!((r[1][0] - 1.0).abs() < 1e-12 && r[0][0].abs() < 1e-12);
        assert!(rotation([0.0; 4]).is_none());
        assert!(rotation([f64::NAN, 0.0, 0.0, 1.0]).is_none());
    }

    #[test]
    fn gate_corners_follow_the_cord() {
        let c = gate_corners([2.0, 0.0, 2.0], 0.0, 1.0, 0.5);
        assert_eq!(c[0], [2.0, -0.5, 1.75]);
        assert_eq!(c[2], [2.0, 0.5, 2.25]);
        // Swung by 90°: "across" is vertical, "along" is −y.
        let c = gate_corners([0.0; 3], std::f64::consts::FRAC_PI_2, 1.0, 0.5);
        assert!((c[1][2] - 0.5).abs() < 1e-12 && (c[1][1] - 0.25).abs() < 1e-12);
    }
}
