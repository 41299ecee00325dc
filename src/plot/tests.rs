//! Tests: every figure from synthetic data, file formats, atomicity and hostile data.
//!
//! Set `HIGHMPC_PLOT_OUT=/some/dir` to keep the rendered files there for inspection.

use std::f64::consts::PI;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::*;

/// A fresh directory for one test (kept when `HIGHMPC_PLOT_OUT` is set).
struct TestDir {
    path: PathBuf,
    keep: bool,
}

impl TestDir {
    fn new(name: &str) -> TestDir {
        let (base, keep) = match std::env::var_os("HIGHMPC_PLOT_OUT") {
            Some(dir) => (PathBuf::from(dir), true),
            None => (std::env::temp_dir(), false),
        };
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let path = if keep {
            base.join(name)
        } else {
            base.join(format!(
                "highmpc-plot-{}-{nanos}-{name}",
                std::process::id()
            ))
        };
        std::fs::create_dir_all(&path).unwrap();
        TestDir { path, keep }
    }

    fn join(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    /// Names of all files in the directory, sorted.
    fn listing(&self) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(&self.path)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let b = std::fs::read(path).unwrap();
    assert!(b.len() > 2000, "{} is suspiciously small", path.display());
    assert_eq!(
        &b[..8],
        b"\x89PNG\r\n\x1a\n",
        "not a PNG: {}",
        path.display()
    );
    assert_eq!(&b[12..16], b"IHDR");
    assert_eq!(
        &b[b.len() - 8..b.len() - 4],
        b"IEND",
        "truncated PNG: {}",
        path.display()
    );
    let be = |i: usize| u32::from_be_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]]);
    (be(16), be(20))
}

fn svg_text(path: &Path) -> String {
    let s = std::fs::read_to_string(path).unwrap();
    assert!(s.starts_with("<svg"), "not an SVG: {}", path.display());
    assert!(s.trim_end().ends_with("</svg>"));
    s
}

/// (frames, first frame delay \[cs\], width, height) of a GIF, by walking its blocks.
fn gif_info(bytes: &[u8]) -> (usize, u16, u16, u16) {
    assert_eq!(&bytes[..6], b"GIF89a");
    let le = |i: usize| u16::from_le_bytes([bytes[i], bytes[i + 1]]);
    let (w, h) = (le(6), le(8));
    let mut i = 13;
    if bytes[10] & 0x80 != 0 {
        i += 3 << ((bytes[10] & 7) + 1);
    }
    let skip_blocks = |mut i: usize| -> usize {
        while bytes[i] != 0 {
            i += bytes[i] as usize + 1;
        }
        i + 1
    };
    let (mut frames, mut delay) = (0, None);
    loop {
        match bytes[i] {
            0x21 => {
                if bytes[i + 1] == 0xF9 && delay.is_none() {
                    delay = Some(le(i + 4));
                }
                i = skip_blocks(i + 2);
            }
            0x2C => {
                frames += 1;
                let packed = bytes[i + 9];
                i += 10;
                if packed & 0x80 != 0 {
                    i += 3 << ((packed & 7) + 1);
                }
                i = skip_blocks(i + 1);
            }
            0x3B => break,
            b => panic!("unexpected GIF block {b:#x} at {i}"),
        }
    }
    (frames, delay.unwrap_or(0), w, h)
}

fn timed<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let start = Instant::now();
    let out = f();
    eprintln!(
        "[plot timing] {what}: {:.3} s",
        start.elapsed().as_secs_f64()
    );
    out
}

// ------------------------------------------------------------------------------------------
// Synthetic data
// ------------------------------------------------------------------------------------------

fn synthetic_curves() -> (Vec<LearningCurve>, PolicyTrace) {
    let curves = [0.5, 1.0, 2.0]
        .iter()
        .enumerate()
        .map(|(j, &beta)| {
            let n = 60;
            LearningCurve {
                label: format!("β0 = {beta}"),
                mean: (0..n)
                    .map(|i| -60.0 * (-(i as f64) / (6.0 + 4.0 * j as f64)).exp() - 2.0)
                    .collect(),
                std: (0..n)
                    .map(|i| 8.0 * (-(i as f64) / 15.0).exp() + 0.5)
                    .collect(),
            }
        })
        .collect();
    let n = 60;
    let mu: Vec<f64> = (0..n)
        .map(|i| 1.5 + 1.0 * (1.0 - (-(i as f64) / 10.0).exp()))
        .collect();
    let sigma: Vec<f64> = (0..n)
        .map(|i| 0.6 * (-(i as f64) / 12.0).exp() + 0.03)
        .collect();
    let samples = (0..n)
        .map(|i| {
            (0..20)
                .map(|s| mu[i] + sigma[i] * ((s as f64 * 1.7 + i as f64).sin() * 1.5))
                .collect()
        })
        .collect();
    (curves, PolicyTrace { mu, sigma, samples })
}

const PIVOT: [f64; 3] = [2.0, 0.0, 4.0];
const CORD: f64 = 2.0;

fn gate_at(t: f64) -> ([f64; 3], f64) {
    let theta = 0.9 * (2.0 * PI * t / 3.2).sin();
    (
        [
            PIVOT[0],
            PIVOT[1] + CORD * theta.sin(),
            PIVOT[2] - CORD * theta.cos(),
        ],
        theta,
    )
}

fn synthetic_plans() -> (Vec<PlanSeries>, GateSeries) {
    let dt = 0.1;
    let n = 21;
    let t: Vec<f64> = (0..n).map(|k| k as f64 * dt).collect();
    let plans = ["High-MPC", "standard MPC"]
        .iter()
        .enumerate()
        .map(|(j, label)| {
            let ts = 1.2 + 0.3 * j as f64;
            let (g, _) = gate_at(ts);
            let pos = t
                .iter()
                .map(|&tk| {
                    let s = (tk / 2.0).min(1.0);
                    [
                        -1.5 + 5.0 * s,
                        g[1] * (tk / ts).min(1.2),
                        2.0 + (g[2] - 2.0) * s,
                    ]
                })
                .collect();
            let input = t
                .iter()
                .map(|&tk| {
                    [
                        (9.81 + 6.0 * (3.0 * tk + j as f64).sin()).min(18.0),
                        2.0 * (2.0 * tk).sin(),
                        -1.5 * (1.5 * tk).cos(),
                        0.3 * tk,
                    ]
                })
                .collect();
            PlanSeries {
                label: label.to_string(),
                t: t.clone(),
                pos,
                t_input: t.clone(),
                input,
            }
        })
        .collect();
    let gate = GateSeries {
        t: t.clone(),
        pos: t.iter().map(|&tk| gate_at(tk).0).collect(),
    };
    (plans, gate)
}

fn synthetic_flight(steps: usize) -> Flight {
    let dt = 0.02;
    let t: Vec<f64> = (0..steps).map(|k| k as f64 * dt).collect();
    let tc = 1.6;
    let (gc, _) = gate_at(tc);
    let quad_pos: Vec<[f64; 3]> = t
        .iter()
        .map(|&tk| {
            let s = tk / tc;
            [-2.0 + 4.0 * s, gc[1] * s * s, 1.5 + (gc[2] - 1.5) * s]
        })
        .collect();
    let quad_vel = quad_pos
        .windows(2)
        .map(|w| [0, 1, 2].map(|a| (w[1][a] - w[0][a]) / dt))
        .chain(std::iter::once([0.0; 3]))
        .collect();
    let quad_euler: Vec<[f64; 3]> = t
        .iter()
        .map(|&tk| [0.4 * (2.0 * tk).sin(), 0.2 * tk.cos(), 0.1 * tk])
        .collect();
    let quad_quat = quad_euler
        .iter()
        .map(|e| {
            let (r, p, y) = (e[0] / 2.0, e[1] / 2.0, e[2] / 2.0);
            let (sr, cr, sp, cp, sy, cy) = (r.sin(), r.cos(), p.sin(), p.cos(), y.sin(), y.cos());
            [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ]
        })
        .collect();
    let gates: Vec<([f64; 3], f64)> = t.iter().map(|&tk| gate_at(tk)).collect();
    let gate_vel = gates
        .windows(2)
        .map(|w| [0, 1, 2].map(|a| (w[1].0[a] - w[0].0[a]) / dt))
        .chain(std::iter::once([0.0; 3]))
        .collect();
    let plans = (0..steps)
        .map(|k| {
            (0..30)
                .filter_map(|j| quad_pos.get(k + 2 * j).copied())
                .map(|p| [p[0], p[1] + 0.05, p[2] + 0.05])
                .collect()
        })
        .collect();
    Flight {
        input: t
            .iter()
            .map(|&tk| {
                [
                    9.81 + 3.0 * (4.0 * tk).sin(),
                    (3.0 * tk).sin(),
                    (2.0 * tk).cos(),
                    0.1,
                ]
            })
            .collect(),
        gate_pos: gates.iter().map(|g| g.0).collect(),
        gate_theta: gates.iter().map(|g| g.1).collect(),
        gate_vel,
        t,
        quad_pos,
        quad_vel,
        quad_euler,
        plans,
        quad_quat,
        crossing_time: Some(tc),
        passed: Some(true),
        title: "High-MPC flight".to_string(),
        pivot: PIVOT,
        gate_width: 1.0,
        gate_height: 0.5,
    }
}

// ------------------------------------------------------------------------------------------
// Figures
// ------------------------------------------------------------------------------------------

#[test]
fn learning_curves_png_and_svg() {
    let dir = TestDir::new("learning");
    let (curves, trace) = synthetic_curves();
    let stem = dir.join("fig3");
    timed("learning_curves (two panels)", || {
        learning_curves(&stem, &curves, Some(&trace)).unwrap()
    });
    assert_eq!(png_size(&dir.join("fig3.png")), (1400, 520));
    let svg = svg_text(&dir.join("fig3.svg"));
    assert!(svg.contains("β0 = 0.5") && svg.contains("Policy distribution"));

    let stem = dir.join("fig3_left.v1");
    learning_curves(&stem, &curves, None).unwrap();
    assert_eq!(png_size(&dir.join("fig3_left.v1.png")), (760, 520));
    assert!(svg_text(&dir.join("fig3_left.v1.svg")).contains("β0 = 2"));
    assert_eq!(
        dir.listing(),
        [
            "fig3.png",
            "fig3.svg",
            "fig3_left.v1.png",
            "fig3_left.v1.svg"
        ]
    );
}

#[test]
fn planned_trajectories_png_and_svg() {
    let dir = TestDir::new("plans");
    let (plans, gate) = synthetic_plans();
    let stem = dir.join("fig4");
    let bounds = ([2.0, -5.0, -5.0, -5.0], [20.0, 5.0, 5.0, 5.0]);
    timed("planned_trajectories", || {
        planned_trajectories(&stem, &plans, &gate, bounds, Some(1.2)).unwrap()
    });
    assert_eq!(png_size(&dir.join("fig4.png")), (1600, 860));
    let svg = svg_text(&dir.join("fig4.svg"));
    assert!(svg.contains("High-MPC") && svg.contains("standard MPC") && svg.contains("ωx"));
}

#[test]
fn loss_curve_png_and_svg() {
    let dir = TestDir::new("loss");
    let train: Vec<f64> = (0..80)
        .map(|e| 0.5 * (-(e as f64) / 12.0).exp() + 2e-3)
        .collect();
    let validation: Vec<f64> = (0..80)
        .map(|e| 0.6 * (-(e as f64) / 12.0).exp() + 4e-3 + 1e-5 * (e as f64 - 50.0).powi(2))
        .collect();
    let stem = dir.join("loss");
    timed("loss_curve", || {
        loss_curve(&stem, &train, &validation, Some(50)).unwrap()
    });
    assert_eq!(png_size(&dir.join("loss.png")), (820, 520));
    let svg = svg_text(&dir.join("loss.svg"));
    assert!(svg.contains("validation") && svg.contains("best (epoch 50)"));
}

#[test]
fn flight_panels_png_and_svg() {
    let dir = TestDir::new("panels");
    let flight = synthetic_flight(150);
    let stem = dir.join("flight");
    timed("flight_panels", || flight_panels(&stem, &flight).unwrap());
    assert_eq!(png_size(&dir.join("flight.png")), (1600, 900));
    let svg = svg_text(&dir.join("flight.svg"));
    assert!(svg.contains("High-MPC flight — PASS") && svg.contains("gate θ"));
}

#[test]
fn flight_gif_is_animated_in_real_time() {
    let dir = TestDir::new("gif");
    let flight = synthetic_flight(150);
    let path = dir.join("flight.gif");
    timed("flight_gif (150 steps, stride 2)", || {
        flight_gif(&path, &flight, 2).unwrap()
    });
    let bytes = std::fs::read(&path).unwrap();
    let (frames, delay, w, h) = gif_info(&bytes);
    // 75 strided frames, the last step (149), and the held final frame.
    let hold = (800 / 40) as usize;
    assert_eq!(frames, 76 + hold);
    assert_eq!(delay, 4, "0.02 s × 2 = 4 cs");
    assert_eq!((w, h), (720, 540));
    assert_eq!(dir.listing(), ["flight.gif"]);

    // Stride 0 is taken as 1; a tiny flight still animates.
    let short = synthetic_flight(3);
    let path = dir.join("short.gif");
    flight_gif(&path, &short, 0).unwrap();
    let (frames, delay, _, _) = gif_info(&std::fs::read(&path).unwrap());
    assert_eq!((frames, delay), (3 + 20, 2));
}

#[test]
fn gif_frames_render_as_png() {
    // Single frames of the animation through the PNG backend, for inspection.
    let dir = TestDir::new("gif_frames");
    let flight = synthetic_flight(150);
    super::output::ensure_font(&dir.path).unwrap();
    for (k, last) in [(0, false), (80, false), (149, true)] {
        let path = dir.join(&format!("frame{k:03}.png"));
        {
            use plotters::prelude::{BitMapBackend, IntoDrawingArea};
            let root = BitMapBackend::new(&path, (720, 540)).into_drawing_area();
            super::anim::draw_frame(&root, &flight, Some(k), last).unwrap();
            root.present().unwrap();
        }
        assert_eq!(png_size(&path), (720, 540));
    }
}

#[test]
fn frame_rgb_is_the_gif_frame_in_memory() {
    let flight = synthetic_flight(150);
    let (w, h, rgb) = flight_frame_rgb(&flight, 80, false).unwrap();
    assert_eq!((w, h, rgb.len()), (720, 540, 720 * 540 * 3));
    // White background, with drawn (non-white) pixels.
    assert!(rgb.iter().filter(|&&v| v < 200).count() > 1000);
    // Past the end: no time in the title, still a frame.
    assert_eq!(
        flight_frame_rgb(&flight, 999, true).unwrap().2.len(),
        rgb.len()
    );
}

// ------------------------------------------------------------------------------------------
// Failures and hostile data
// ------------------------------------------------------------------------------------------

#[test]
fn failed_writes_return_err_and_leave_no_file() {
    let dir = TestDir::new("fail");
    let missing = dir.join("no/such/dir");
    let (curves, trace) = synthetic_curves();
    let (plans, gate) = synthetic_plans();
    let flight = synthetic_flight(20);
    let bounds = ([0.0; 4], [1.0; 4]);
    let stem = missing.join("fig");
    let results = [
        learning_curves(&stem, &curves, Some(&trace)),
        planned_trajectories(&stem, &plans, &gate, bounds, None),
        loss_curve(&stem, &[1.0, 0.5], &[1.0, 0.6], None),
        flight_panels(&stem, &flight),
        flight_gif(&missing.join("fig.gif"), &flight, 1),
    ];
    for r in results {
        let e = r.expect_err("writing into a missing directory must fail");
        let msg = e.to_string();
        assert!(
            msg.contains("no/such/dir/fig."),
            "error does not name the file: {msg}"
        );
    }
    assert!(!missing.exists());
    assert!(dir.listing().is_empty());

    // A destination that cannot be replaced (a directory): the error names it and no
    // temporary file is left behind.
    std::fs::create_dir(dir.join("busy.svg")).unwrap();
    std::fs::write(dir.join("busy.png"), b"good").unwrap();
    std::fs::create_dir(dir.join("busy.gif")).unwrap();
    let e = loss_curve(&dir.join("busy"), &[1.0], &[1.0], None).unwrap_err();
    assert!(e.to_string().contains("busy."), "{e}");
    let e = flight_gif(&dir.join("busy.gif"), &flight, 4).unwrap_err();
    assert!(e.to_string().contains("busy.gif"), "{e}");
    assert_eq!(dir.listing(), ["busy.gif", "busy.png", "busy.svg"]);
}

#[test]
fn existing_file_is_replaced_whole() {
    let dir = TestDir::new("replace");
    std::fs::write(dir.join("loss.png"), b"old").unwrap();
    loss_curve(
        &dir.join("loss"),
        &[1.0, 0.1, 0.01],
        &[1.0, 0.2, 0.05],
        Some(2),
    )
    .unwrap();
    png_size(&dir.join("loss.png"));
    assert_eq!(dir.listing(), ["loss.png", "loss.svg"]);
}

#[test]
fn empty_and_nan_data_do_not_panic() {
    let dir = TestDir::new("hostile");
    let nan = f64::NAN;
    let inf = f64::INFINITY;

    // Empty everything.
    learning_curves(&dir.join("lc_empty"), &[], Some(&PolicyTrace::default())).unwrap();
    learning_curves(
        &dir.join("lc_empty_curve"),
        &[LearningCurve::default()],
        None,
    )
    .unwrap();
    planned_trajectories(
        &dir.join("plans_empty"),
        &[PlanSeries::default()],
        &GateSeries::default(),
        ([nan; 4], [inf; 4]),
        Some(nan),
    )
    .unwrap();
    loss_curve(&dir.join("loss_empty"), &[], &[], Some(3)).unwrap();
    flight_panels(&dir.join("flight_empty"), &Flight::default()).unwrap();
    flight_gif(&dir.join("flight_empty.gif"), &Flight::default(), 3).unwrap();
    let (frames, _, _, _) = gif_info(&std::fs::read(dir.join("flight_empty.gif")).unwrap());
    assert!(frames >= 1);

    // NaN, infinities, huge values, mismatched lengths, constants, non-positive losses.
    let curve = LearningCurve {
        label: "nan".into(),
        mean: vec![1.0, nan, 3.0, inf, 5.0, 1e300, 7.0],
        std: vec![nan, 1.0, -1.0],
    };
    let trace = PolicyTrace {
        mu: vec![nan, 1.0, 1.0, 1.0],
        sigma: vec![0.1, inf],
        samples: vec![vec![nan, inf], vec![], vec![1.0; 3]],
    };
    learning_curves(&dir.join("lc_nan"), &[curve], Some(&trace)).unwrap();
    let (mut plans, mut gate) = synthetic_plans();
    plans[0].pos[3] = [nan, inf, -inf];
    plans[0].input[5] = [nan; 4];
    plans[1].t_input.truncate(4);
    plans[1].t[2] = nan;
    gate.pos.truncate(5);
    planned_trajectories(
        &dir.join("plans_nan"),
        &plans,
        &gate,
        ([2.0, nan, -5.0, -5.0], [20.0, 5.0, inf, 5.0]),
        Some(inf),
    )
    .unwrap();
    loss_curve(
        &dir.join("loss_nan"),
        &[1.0, 0.0, -1.0, nan, 0.1],
        &[nan, nan],
        Some(1000),
    )
    .unwrap();
    loss_curve(&dir.join("loss_const"), &[0.5; 4], &[0.5; 4], Some(0)).unwrap();
    loss_curve(
        &dir.join("loss_wide"),
        &[1e-300, 1e-150, 1e14],
        &[f64::MIN_POSITIVE],
        None,
    )
    .unwrap();

    let mut f = synthetic_flight(40);
    f.quad_pos[5] = [nan; 3];
    f.quad_pos[6] = [1e300, 0.0, 0.0];
    f.quad_quat[7] = [0.0; 4];
    f.quad_quat[8] = [nan; 4];
    f.gate_theta[9] = nan;
    f.plans[10] = vec![[nan; 3], [inf; 3]];
    f.plans.truncate(20);
    f.quad_vel.truncate(3);
    f.input.clear();
    f.t[30] = nan;
    f.crossing_time = Some(nan);
    f.gate_width = nan;
    flight_panels(&dir.join("flight_nan"), &f).unwrap();
    flight_gif(&dir.join("flight_nan.gif"), &f, 1).unwrap();

    let mut f = synthetic_flight(10);
    f.t = vec![0.0; 10];
    f.passed = Some(false);
    flight_panels(&dir.join("flight_const"), &f).unwrap();
    flight_gif(&dir.join("flight_const.gif"), &f, 2).unwrap();
    assert!(svg_text(&dir.join("flight_const.svg")).contains("MISS"));

    for name in dir.listing() {
        assert!(!name.starts_with('.'), "temporary file left behind: {name}");
        let path = dir.join(&name);
        if name.ends_with(".png") {
            png_size(&path);
        }
    }
}
