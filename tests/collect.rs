//! Data collection through the command line: determinism across --jobs, shards whose union is
//! the single-machine run, and resumption after an interruption.

use highmpc::learn::Dataset;
use std::path::{Path, PathBuf};
use std::process::Command;

const CONFIG: &str = "[simulation]\nsteps = 8\n\n[collect]\nepisodes_per_chunk = 2\ncheck_every = 0\n\n[collect.teacher]\nsamples = 6\nmax_iterations = 3\n";

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "highmpc-collect-test-{}-{name}",
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A fresh folder of test `name` holding `cfg.toml` with `text`: (the folder, the file).
fn dir_with_config(name: &str, text: &str) -> (PathBuf, PathBuf) {
    let base = dir(name);
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, text).unwrap();
    (base, cfg)
}

fn collect(cfg: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    collect_samples(cfg, out, "40", extra)
}

/// `collect --samples SAMPLES --seed 7 --quiet --out OUT` with `cfg`, `extra` appended.
fn collect_samples(cfg: &Path, out: &Path, samples: &str, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .arg("--config")
        .arg(cfg)
        .args([
            "collect",
            "--samples",
            samples,
            "--seed",
            "7",
            "--quiet",
            "--out",
        ])
        .arg(out)
        .args(extra)
        .output()
        .unwrap()
}

type Row = (i64, i64, Vec<f32>, Vec<f32>);

/// The rows of a single gate's dataset (one gate ahead, every row a gate's, with its origin),
/// by episode and step.
fn sorted(d: Dataset) -> Vec<Row> {
    assert_eq!(d.outputs, 1);
    assert!(d.gates.iter().all(|&g| g == 1));
    let step = &d
        .origin
        .as_ref()
        .expect("a collection records its rows' origin")
        .step;
    let mut v: Vec<Row> = (0..d.len())
        .map(|i| {
            let (obs, t_tra) = (d.obs_row(i).to_vec(), d.t_tra_row(i).to_vec());
            (d.episode[i], step[i], obs, t_tra)
        })
        .collect();
    v.sort_by_key(|a| (a.0, a.1));
    v
}

#[test]
fn collection_is_deterministic_sharded_and_resumable() {
    let (base, cfg) = dir_with_config("base", CONFIG);

    // Single machine, two threads: 40 samples = 5 episodes of 8 steps, chunks of 2 episodes.
    let single = base.join("single");
    let o = collect(&cfg, &single, &["--jobs", "2"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let all = Dataset::read_dir(&single).unwrap();
    assert_eq!(all.len(), 40);
    assert!(all.obs.iter().all(|v| v.is_finite()));
    assert!(all.t_tra.iter().all(|t| (0.0..=4.0).contains(t)));

    // One thread gives the same data.
    let one = base.join("one");
    assert!(collect(&cfg, &one, &["--jobs", "1"]).status.success());
    assert_eq!(
        sorted(Dataset::read_dir(&one).unwrap()),
        sorted(all.clone())
    );

    // Two shards: disjoint, and their union is the single run.
    let shards = base.join("shards");
    assert!(collect(&cfg, &shards, &["--shard", "0/2"]).status.success());
    assert!(collect(&cfg, &shards, &["--shard", "1/2"]).status.success());
    let union = Dataset::read_dir(&shards).unwrap();
    assert_eq!(sorted(union.clone()), sorted(all.clone()));
    // Read as `train --data` reads a folder, the shards' chunks are the run's rows in its order.
    assert_eq!(union, all);

    // Resume: delete one chunk and corrupt another; a re-run restores exactly the same data and
    // reuses the intact chunk.
    let mut chunks: Vec<_> = std::fs::read_dir(&single)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "npz"))
        .collect();
    chunks.sort();
    assert_eq!(chunks.len(), 3);
    std::fs::remove_file(&chunks[0]).unwrap();
    std::fs::write(&chunks[1], b"truncated").unwrap();
    let o = collect(&cfg, &single, &[]);
    assert!(o.status.success());
    assert_eq!(sorted(Dataset::read_dir(&single).unwrap()), sorted(all));
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(single.join("manifest-seed7-shard000of001.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["chunks_reused"], 1);
    assert_eq!(manifest["samples_shard"], 40);
    assert_eq!(manifest["complete"], true);

    // Resuming with settings the chunks were not made with is refused, naming the setting,
    // and loses nothing: another teacher, another MPC weight.
    let before: Vec<Vec<u8>> = chunks.iter().map(|c| std::fs::read(c).unwrap()).collect();
    let o = collect(&cfg, &single, &["--teacher", "gradient"]);
    assert_eq!(o.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(
        msg.contains("`data_settings.teacher.method` = \"wml\", not \"gradient\""),
        "{msg}"
    );
    let other = base.join("alpha.toml");
    std::fs::write(&other, format!("{CONFIG}\n[scenario]\nalpha = 20\n")).unwrap();
    let o = collect(&other, &single, &[]);
    assert_eq!(o.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&o.stderr);
    assert!(
        msg.contains("`data_settings.scenario.alpha` = 10.0, not 20.0"),
        "{msg}"
    );
    let after: Vec<Vec<u8>> = chunks.iter().map(|c| std::fs::read(c).unwrap()).collect();
    assert_eq!(before, after);
    // The settings that made them resume as before.
    assert!(collect(&cfg, &single, &[]).status.success());

    // Bad input: exit code 2.
    let o = collect(&cfg, &base.join("bad"), &["--shard", "2/2"]);
    assert_eq!(o.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn gradient_teacher_collects_deterministically_and_is_compared_with_algorithm_1() {
    // One searched step in three checked, on short episodes; Algorithm 1 at its defaults.
    let text = "[simulation]\nsteps = 6\n\n[collect]\nepisodes_per_chunk = 2\ncheck_every = 3\n";
    let (base, cfg) = dir_with_config("gradient", text);
    let (a, b) = (base.join("a"), base.join("b"));
    for (out, jobs) in [(&a, "1"), (&b, "2")] {
        let o = collect(&cfg, out, &["--teacher", "gradient", "--jobs", jobs]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let data = Dataset::read_dir(&a).unwrap();
    assert_eq!(data.len(), 40);
    assert!(data.t_tra.iter().all(|t| (0.0..=4.0).contains(t)));
    assert_eq!(sorted(Dataset::read_dir(&b).unwrap()), sorted(data));
    let manifest: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(a.join("manifest-seed7-shard000of001.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(manifest["settings"]["teacher"]["method"], "gradient");
    let cmp = &manifest["teacher_comparison"];
    assert_eq!(cmp["count"], manifest["label_check"]["count"]);
    assert!(cmp["count"].as_u64().unwrap() >= 6, "{cmp}");
    assert!(cmp["median_abs_diff_s"].as_f64().unwrap() < 0.1, "{cmp}");
    // A few solves per sample (Algorithm 1 here: 6 samples × up to 3 iterations).
    let per = manifest["solver"]["search_solves_per_sample"]
        .as_f64()
        .unwrap();
    assert!(per > 0.0 && per < 8.0, "{per}");
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn checked_steps_are_spread_over_the_episode() {
    use highmpc::experiments::collect::{is_checked, CollectSettings};
    let s = CollectSettings {
        check_every: 10,
        ..CollectSettings::default()
    };
    let checked: Vec<(usize, usize)> = (0..200)
        .flat_map(|e| (0..150).map(move |i| (e, i)))
        .filter(|&(e, i)| is_checked(&s, e, i))
        .collect();
    // About one in ten, and most of them after the first step.
    assert!((2500..3500).contains(&checked.len()), "{}", checked.len());
    assert!(checked.iter().filter(|c| c.1 > 0).count() > checked.len() * 9 / 10);
    // A function of (seed, episode, step) only.
    let other = CollectSettings {
        shard: (1, 3),
        ..s.clone()
    };
    assert!(checked.iter().all(|&(e, i)| is_checked(&other, e, i)));
}

#[test]
fn gradient_labels_near_the_gate_stay_on_the_search_not_on_the_passing_node() {
    // A warm gradient search that starts on the bound t_tra = 0 with its gradient pointing out
    // stops after one evaluation; its label is that bound. It used to be taken for a flat
    // reward and replaced by the passing-node label (0.04–0.16 s: a jump at every gate).
    let (base, cfg) = dir_with_config("gradient-near-gate", "[collect]\ncheck_every = 0\n");
    let out = base.join("data");
    let o = Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .arg("--config")
        .arg(&cfg)
        .args(["collect", "--samples", "600", "--seed", "3", "--quiet"])
        .args(["--teacher", "gradient", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let data = Dataset::read_dir(&out).unwrap();
    let before: Vec<f64> = data
        .t_tra
        .iter()
        .map(|&t| f64::from(t))
        .filter(|&t| t < 4.0 - 1e-6)
        .collect();
    let at_zero = before.iter().filter(|&&t| t == 0.0).count();
    let on_node = before
        .iter()
        .filter(|&&t| t > 0.0 && ((t / 0.04) - (t / 0.04).round()).abs() < 1e-4)
        .count();
    assert!(
        before.len() > 100 && at_zero > 0,
        "{} {at_zero}",
        before.len()
    );
    assert!(
        on_node * 100 <= before.len(),
        "{on_node} of {}",
        before.len()
    );
    let _ = std::fs::remove_dir_all(&base);
}

/// `collect --randomize KEY=LO:HI` (domain randomisation of the collection's closed loop): the
/// drawn worlds are within their ranges, a function of the seed and the episode alone (not of
/// --jobs or --shard), the starts are the nominal collection's, and ranges that draw the nominal
/// world give the nominal collection's chunks byte for byte.
mod randomize {
    use super::CONFIG;
    use highmpc::config::Config;
    use highmpc::experiments::collect::{episode_world, CollectSettings};
    use highmpc::learn::Dataset;
    use highmpc::task::{PerturbationRange, Randomization};
    use std::collections::BTreeMap;
    use std::path::{Path, PathBuf};

    const RANGES: [&str; 3] = ["delay=0:0.08", "thrust_scale=0.8:1", "wind=0:3"];

    /// `collect --samples 56 --seed 7` (7 episodes of 8 steps) into `out`, `extra` appended.
    fn collect(cfg: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
        super::collect_samples(cfg, out, "56", extra)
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
        let (base, cfg) = super::dir_with_config("randomize-worlds", CONFIG);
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
    fn the_configurations_randomize_draws_the_same_worlds_and_the_option_replaces_it() {
        let list = RANGES.map(|r| format!("\"{r}\"")).join(", ");
        let text = CONFIG.replace("[collect]\n", &format!("[collect]\nrandomize = [{list}]\n"));
        let (base, cfg) = super::dir_with_config("randomize-config", &text);
        // Two episodes of 8 steps, in the worlds the option's ranges draw.
        let from_config = base.join("from-config");
        let o = super::collect_samples(&cfg, &from_config, "16", &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let w = worlds(&from_config);
        assert_eq!(w.len(), 2, "{w:?}");
        let config = Config::from_toml_str(&text).unwrap();
        let settings = CollectSettings::from_config(&config, Some(16), 7, (0, 1));
        let ranges: Vec<PerturbationRange> = RANGES.iter().map(|r| r.parse().unwrap()).collect();
        assert_eq!(settings.randomize.ranges, ranges);
        for (&e, w) in &w {
            let (p, _) = episode_world(&settings, e as usize).unwrap().unwrap();
            assert_eq!(
                (p.delay, p.thrust_scale, p.wind),
                (w["delay"], w["thrust_scale"], w["wind"])
            );
        }
        // `--randomize` replaces the list.
        let replaced = base.join("replaced");
        let o = super::collect_samples(&cfg, &replaced, "16", &["--randomize", "wind=0:1"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        for w in worlds(&replaced).values() {
            assert_eq!(w.keys().collect::<Vec<_>>(), ["wind"], "{w:?}");
        }
        // A bad entry: the configuration is refused, naming the key and the value.
        for (bad, named) in [
            ("delay0.08", "collect.randomize"),
            ("gravity=0:1", "gravity"),
            ("thrust_scale=1:0.5", "thrust_scale"),
        ] {
            let text = CONFIG.replace(
                "[collect]\n",
                &format!("[collect]\nrandomize = [\"{bad}\"]\n"),
            );
            assert!(Config::from_toml_str(&text).is_err(), "{bad}");
            std::fs::write(&cfg, &text).unwrap();
            let out = base.join("bad");
            let o = super::collect_samples(&cfg, &out, "16", &[]);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{bad}: {err}");
            assert!(
                err.contains(named) && err.contains("collect"),
                "{bad}: {err}"
            );
            assert!(!out.join("manifest-0-of-1.json").exists());
        }
        let _ = std::fs::remove_dir_all(&base);
    }

    #[test]
    fn without_randomize_the_chunks_are_the_nominal_ones_and_other_ranges_are_refused() {
        let (base, cfg) = super::dir_with_config("randomize-nominal", CONFIG);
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
        let (base, cfg) = super::dir_with_config("randomize-bad", CONFIG);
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
}
