//! Bodies of the fuzz targets in `fuzz_targets/`: each takes arbitrary bytes, feeds them to one
//! of highmpc's readers, and panics only if the reader panics or accepts something that breaks
//! the reader's documented guarantees.
//!
//! The main crate's `tests/robustness.rs` includes this file (`#[path]`) and runs every body on
//! a few inputs, so the bodies are compiled and exercised by `cargo test` on stable even where
//! the fuzzer itself (nightly + cargo-fuzz) is not available.

use highmpc::config::Config;
use highmpc::learn::{Dataset, MlpPolicy, OBS_DIM};
use highmpc::task::{Case, TrackMpc};
use std::path::PathBuf;

/// `Case::parse` on the bytes (when they are UTF-8), with and without the decision required.
/// An accepted case must be finite, have a unit quaternion and `t_tra ∈ [0, 4]`, and must read
/// back from its own JSON.
pub fn case(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    for require_decision in [true, false] {
        let Ok(c) = Case::parse(text, require_decision) else {
            continue;
        };
        assert!(c.quad.iter().all(|v| v.is_finite()), "non-finite state");
        assert!(c.gate.iter().all(|v| v.is_finite()), "non-finite gate");
        let qn = c.quad.fixed_rows::<4>(3).norm();
        assert!(
            (qn - 1.0).abs() <= 1e-9,
            "quaternion norm {qn} after reading"
        );
        assert!(
            (0.0..=highmpc::task::MpcConfig::default().max_traversal_time()).contains(&c.t_tra),
            "t_tra {}",
            c.t_tra
        );
        // Reads back from its own JSON, to within a few ulps: serde_json without its
        // `float_roundtrip` feature parses some decimals 1 ulp off (found by this target:
        // `"gate":[1.66666666665707963,0]` reads back 2.2e-16 away), and the quaternion is
        // normalised again.
        let again = Case::parse(&c.to_json().to_string(), true).expect("to_json reads back");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-15 * a.abs().max(b.abs()).max(1.0);
        assert!((again.quad - c.quad).amax() <= 1e-12 * c.quad.amax().max(1.0));
        assert!(close(again.gate[0], c.gate[0]) && close(again.gate[1], c.gate[1]));
        assert!(close(again.t_tra, c.t_tra));
        assert_eq!(again.mode, c.mode);
    }
}

/// `Dataset::read_npz` on the bytes. An accepted dataset has columns of one length and finite
/// floating-point values.
pub fn dataset(data: &[u8]) {
    let path = scratch_file("dataset", "npz");
    std::fs::write(&path, data).expect("write the temporary file");
    let result = Dataset::read_npz(&path);
    let _ = std::fs::remove_file(&path);
    if let Ok(d) = result {
        let (n, m) = (d.len(), d.outputs);
        assert!((1..=4).contains(&m), "{m} gates ahead");
        let mut lengths = vec![
            (d.obs.len(), 9 * m * n),
            (d.t_tra.len(), m * n),
            (d.gates.len(), n),
        ];
        if let Some(o) = &d.origin {
            lengths.extend([
                (o.step.len(), n),
                (o.quad.len(), 10 * n),
                (o.gate.len(), 2 * m * n),
            ]);
        }
        assert!(
            lengths.iter().all(|(len, want)| len == want),
            "columns of different lengths"
        );
        assert!(d.gates.iter().all(|&g| (1..=m as i64).contains(&g)));
        assert!(d.obs.iter().all(|v| v.is_finite()));
        assert!(d.t_tra.iter().all(|v| v.is_finite()));
        if let Some(o) = &d.origin {
            assert!(o.quad.iter().chain(&o.gate).all(|v| v.is_finite()));
        }
    }
}

/// `MlpPolicy::load` on the bytes. An accepted policy has finite, positive input standard
/// deviations and a finite output scale.
pub fn policy(data: &[u8]) {
    let path = scratch_file("policy", "safetensors");
    std::fs::write(&path, data).expect("write the temporary file");
    let result = MlpPolicy::load(&path);
    let _ = std::fs::remove_file(&path);
    if let Ok(p) = result {
        assert!(p.input_std().iter().all(|s| s.is_finite() && *s > 0.0));
        assert!(p.input_mean().iter().all(|m| m.is_finite()));
        assert_eq!(p.inputs(), OBS_DIM * p.outputs());
        let (mean, std) = (p.output_mean(), p.output_std());
        assert!(mean.iter().all(|m| m.is_finite()));
        assert!(std.iter().all(|s| s.is_finite() && *s > 0.0));
        // The forward pass must not panic (its value may overflow for absurd weights).
        let _ = p.predict(&vec![0.0; p.inputs()]);
    }
}

/// `Config::from_toml_str` on the bytes (when they are UTF-8). An accepted configuration has
/// passed `Config::validate`, so its solver settings validate and its MPC builds; and its
/// effective TOML (`to_toml`) reads back to the same configuration.
pub fn config(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(c) = Config::from_toml_str(text) else {
        return;
    };
    assert!(
        c.solver.validate().is_ok(),
        "invalid solver settings accepted"
    );
    assert!(
        TrackMpc::single_gate(&c.scenario.mpc).is_ok(),
        "an MPC that does not build accepted"
    );
    let toml = c.to_toml();
    let again = Config::from_toml_str(&toml).expect("to_toml reads back");
    // Compared as TOML text: a NaN in an unchecked field is not equal to itself.
    assert_eq!(again.to_toml(), toml);
}

/// A temporary file name unique to this process and thread (the readers take paths).
fn scratch_file(tag: &str, ext: &str) -> PathBuf {
    let thread = format!("{:?}", std::thread::current().id());
    let thread: String = thread.chars().filter(char::is_ascii_digit).collect();
    std::env::temp_dir().join(format!(
        "highmpc-fuzz-{tag}-{}-{thread}.{ext}",
        std::process::id()
    ))
}
