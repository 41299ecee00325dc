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

fn collect(cfg: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_highmpc"))
        .arg("--config")
        .arg(cfg)
        .args([
            "collect",
            "--samples",
            "40",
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
    let base = dir("base");
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, CONFIG).unwrap();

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
    let base = dir("gradient");
    let cfg = base.join("cfg.toml");
    // One searched step in three checked, on short episodes; Algorithm 1 at its defaults.
    let text = "[simulation]\nsteps = 6\n\n[collect]\nepisodes_per_chunk = 2\ncheck_every = 3\n";
    std::fs::write(&cfg, text).unwrap();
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
    let base = dir("gradient-near-gate");
    let cfg = base.join("cfg.toml");
    std::fs::write(&cfg, "[collect]\ncheck_every = 0\n").unwrap();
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
