//! `collect --randomize KEY=LO:HI` (domain randomisation of the collection's closed loop): the
//! drawn worlds are within their ranges, a function of the seed and the episode alone (not of
//! --jobs or --shard), the starts are the nominal collection's, and ranges that draw the nominal
//! world give the nominal collection's chunks byte for byte.

use highmpc::config::Config;
use highmpc::experiments::collect::{episode_world, CollectSettings};
use highmpc::learn::Dataset;
use highmpc::task::{PerturbationRange, Randomization};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Short episodes, a cheap teacher, chunks of two episodes.
const CONFIG: &str = "[simulation]\nsteps = 8\n\n[collect]\nepisodes_per_chunk = 2\ncheck_every = 0\n\n[collect.teacher]\nsamples = 6\nmax_iterations = 3\n";

const RANGES: [&str; 3] = ["delay=0:0.08", "thrust_scale=0.8:1", "wind=0:3"];

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "highmpc-randomise-test-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `collect --samples 56 --seed 7` (7 episodes of 8 steps) into `out`, `extra` appended.
fn collect(cfg: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let o = Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .arg("--config")
        .arg(cfg)
        .args([
            "collect",
            "--samples",
            "56",
            "--seed",
            "7",
            "--quiet",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .unwrap();
    o
}

fn randomize_args(ranges: &[&str]) -> Vec<String> {
    ranges
        .iter()
        .flat_map(|r| ["--randomize".to_string(), r.to_string()])
        .collect()
}

/// Every manifest's chunks in `dir`: episode → its drawn world.
fn worlds(dir: &Path) -> BTreeMap<u64, BTreeMap<String, f64>> {
    let mut out = BTreeMap::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if !name.starts_with("manifest-") {
            continue;
        }
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        for chunk in m["chunks"].as_array().unwrap() {
            let episodes = chunk["episodes"].as_array().unwrap();
            let worlds = chunk["worlds"].as_array().expect("chunks[].worlds");
            assert_eq!(episodes.len(), worlds.len(), "one world per episode");
            for (e, w) in episodes.iter().zip(worlds) {
                let w: BTreeMap<String, f64> = serde_json::from_value(w.clone()).unwrap();
                out.insert(e.as_u64().unwrap(), w);
            }
        }
    }
    out
}

type Row = (i64, i64, Vec<f32>, Vec<f32>);

/// The dataset's rows by episode and step.
fn rows(d: &Dataset) -> Vec<Row> {
    let step = &d.origin.as_ref().unwrap().step;
    let mut v: Vec<Row> = (0..d.len())
        .map(|i| {
            let (obs, t) = (d.obs_row(i).to_vec(), d.t_tra_row(i).to_vec());
            (d.episode[i], step[i], obs, t)
        })
        .collect();
    v.sort_by_key(|a| (a.0, a.1));
    v
}

fn chunk_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "npz"))
        .collect();
    v.sort();
    v
}

#[test]
fn drawn_worlds_are_in_range_deterministic_and_independent_of_jobs_and_shards() {
    let base = dir("worlds");
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let args = randomize_args(&RANGES);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();

    let two = base.join("two");
    let o = collect(&cfg, &two, &[&args[..], &["--jobs", "2"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let w2 = worlds(&two);
    assert_eq!(w2.len(), 7, "{w2:?}");
    // Within the ranges; the delay a whole number of 0.02 s steps; every key drawn.
    for w in w2.values() {
        assert_eq!(
            w.keys().collect::<Vec<_>>(),
            ["delay", "thrust_scale", "wind"]
        );
        let d = w["delay"];
        assert!((0.0..=0.08 + 1e-12).contains(&d), "{w:?}");
        assert!((d / 0.02 - (d / 0.02).round()).abs() < 1e-9, "{w:?}");
        assert!((0.8..=1.0).contains(&w["thrust_scale"]), "{w:?}");
        assert!((0.0..=3.0).contains(&w["wind"]), "{w:?}");
    }
    // The episodes meet different worlds (not one draw for all).
    let thrusts: Vec<u64> = w2.values().map(|w| w["thrust_scale"].to_bits()).collect();
    assert!(thrusts.windows(2).all(|p| p[0] != p[1]), "{w2:?}");

    // One thread: the same worlds and the same data.
    let one = base.join("one");
    let o = collect(&cfg, &one, &[&args[..], &["--jobs", "1"]].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(worlds(&one), w2);
    let data = Dataset::read_dir(&two).unwrap();
    assert_eq!(rows(&Dataset::read_dir(&one).unwrap()), rows(&data));

    // Two shards: their union is the single run, worlds and data.
    let shards = base.join("shards");
    for s in ["0/2", "1/2"] {
        let o = collect(&cfg, &shards, &[&args[..], &["--shard", s]].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(worlds(&shards), w2);
    assert_eq!(rows(&Dataset::read_dir(&shards).unwrap()), rows(&data));

    // The library's draw is the manifest's: a function of (seed, episode) alone.
    let config = Config::from_toml_str(CONFIG).unwrap();
    let mut settings = CollectSettings::from_config(&config, Some(56), 7, (0, 1));
    settings.randomize = Randomization {
        ranges: RANGES.iter().map(|r| r.parse().unwrap()).collect(),
    };
    for (&e, w) in &w2 {
        let (p, _) = episode_world(&settings, e as usize).unwrap().unwrap();
        assert_eq!(
            (p.delay, p.thrust_scale, p.wind),
            (w["delay"], w["thrust_scale"], w["wind"])
        );
        // The entries not listed stay nominal.
        assert_eq!((p.drag, p.gate_length_scale), (0.0, 1.0));
    }
    // Another seed, other worlds.
    let other = CollectSettings {
        seed: 8,
        ..settings.clone()
    };
    let (a, _) = episode_world(&settings, 0).unwrap().unwrap();
    let (b, _) = episode_world(&other, 0).unwrap().unwrap();
    assert_ne!(a.thrust_scale, b.thrust_scale);

    // The worlds change the flight, not the starts: every episode's first row is the nominal
    // collection's, and some later rows differ.
    let nominal = base.join("nominal");
    assert!(collect(&cfg, &nominal, &[]).status.success());
    let (n, r) = (rows(&Dataset::read_dir(&nominal).unwrap()), rows(&data));
    assert_eq!(n.len(), r.len());
    for (a, b) in n.iter().zip(&r) {
        assert_eq!((a.0, a.1), (b.0, b.1));
        if a.1 == 0 {
            assert_eq!(a.2, b.2, "episode {}: the start moved", a.0);
        }
    }
    assert!(n.iter().zip(&r).any(|(a, b)| a.2 != b.2));
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn without_randomize_the_chunks_are_the_nominal_ones_and_other_ranges_are_refused() {
    let base = dir("nominal");
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let plain = base.join("plain");
    assert!(collect(&cfg, &plain, &[]).status.success());
    // Ranges that can only draw the nominal world: the randomisation's machinery (its own
    // streams, the perturbed loop) leaves the chunks as the nominal collection's, byte for byte.
    let degenerate = randomize_args(&["delay=0:0", "thrust_scale=1:1", "wind=0:0"]);
    let degenerate: Vec<&str> = degenerate.iter().map(String::as_str).collect();
    let same = base.join("same");
    let o = collect(&cfg, &same, &degenerate);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (a, b) = (chunk_files(&plain), chunk_files(&same));
    assert_eq!(a.len(), 4);
    assert_eq!(
        a.iter().map(|p| p.file_name().unwrap()).collect::<Vec<_>>(),
        b.iter().map(|p| p.file_name().unwrap()).collect::<Vec<_>>()
    );
    for (x, y) in a.iter().zip(&b) {
        assert!(
            std::fs::read(x).unwrap() == std::fs::read(y).unwrap(),
            "{} differs",
            y.display()
        );
    }
    // Without the option the manifest has no randomisation (as before it existed).
    let m: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(plain.join("manifest-seed7-shard000of001.json")).unwrap(),
    )
    .unwrap();
    assert!(m["data_settings"].get("randomize").is_none());
    assert!(m.get("randomize").is_none());
    assert!(m["chunks"][0].get("worlds").is_none());

    // Resuming with other ranges, or none, or adding some to a nominal run: refused, naming
    // the setting.
    for (dir, args) in [
        (&same, randomize_args(&["delay=0:0.04"])),
        (&same, vec![]),
        (&plain, randomize_args(&["wind=0:1"])),
    ] {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = collect(&cfg, dir, &args);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("data_settings.randomize"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn bad_ranges_are_errors_naming_the_key_the_range_and_what_is_expected() {
    let base = dir("bad");
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    for (range, says) in [
        ("gust=0:1", "gust"),
        ("gust=0:1", "thrust_scale, drag, delay"),
        ("wind=3:1", "LO <= HI"),
        ("thrust_scale=0:1", "thrust_scale=0.0:1.0"),
        ("thrust_scale=0:1", "> 0"),
        ("delay=0.01:0.015", "whole number of simulation steps"),
        ("delay=-0.02:0", "delays >= 0"),
        ("wind=1", "KEY=LO:HI"),
        ("wind=a:2", "`a` is not a finite number"),
        ("wind", "KEY=LO:HI"),
    ] {
        let out = base.join("out");
        let o = collect(&cfg, &out, &["--randomize", range]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{range}: {err}");
        assert!(err.contains("--randomize"), "{range}: {err}");
        assert!(err.contains(says), "{range}: {err}");
        assert!(!err.contains("panicked"), "{range}: {err}");
        assert!(
            !out.exists(),
            "{range}: a refused run leaves nothing behind"
        );
    }
    let twice = randomize_args(&["wind=0:1", "wind=0:2"]);
    let twice: Vec<&str> = twice.iter().map(String::as_str).collect();
    let o = collect(&cfg, &base.join("out"), &twice);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("each key once"));
    // The parser alone.
    let r: PerturbationRange = " delay = 0 : 0.08 ".parse().unwrap();
    assert_eq!((r.key.as_str(), r.lo, r.hi), ("delay", 0.0, 0.08));
    assert!("delay=0:inf".parse::<PerturbationRange>().is_err());
    let _ = std::fs::remove_dir_all(&base);
}
