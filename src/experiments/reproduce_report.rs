//! The report of a reproduction, rendered from its typed results alone: `report.md` of
//! [`reproduce`](super::reproduce::reproduce), on the single gate or a track. Nothing here
//! computes a result.

use super::report::{markdown_table, ControllerReport};
use super::reproduce::{ReproductionResults, SingleGateResults};
use super::robustness::pass_cell;
use super::stats::{paired_markdown, PairedComparison};
use super::track_reproduce::{TrackResults, PLAIN_ITERATIONS};
use crate::policy::SearchMethod;
use crate::task::TraversalMetrics;

impl ReproductionResults {
    /// `report.md`: the header, one section per stage, the timings.
    pub fn report(&self) -> String {
        match self {
            Self::SingleGate(r) => r.report(),
            Self::Track(r) => r.report(),
        }
    }
}

impl SingleGateResults {
    fn report(&self) -> String {
        let mut text = String::new();
        let s = &mut text;
        let run = &self.run;
        let scale = &run.scale;
        header(
            s,
            "# highmpc reproduction report",
            self.highmpc_version,
            &run.invocation,
            self.seed,
            run.threads,
            run.reduced
                .then_some("**REDUCED SCALE: not the paper's full-size numbers**"),
        );
        push_line!(
            *s,
            "Scale: {} samples, {} epochs, {} evaluation episodes per controller ({} for high-search), {} seeds per learning curve.\n",
            scale.collection.count(),
            scale.epochs,
            scale.episodes,
            scale.search_episodes,
            scale.search.seeds()
        );
        self.algorithm1_section(s);
        self.collection_section(s);
        self.training_section(s);
        self.evaluation_section(s);
        self.robustness_section(s);
        self.flights_section(s);
        push_line!(
            *s,
            "\nThe effective configuration is in `config.toml` (`{}` repeats this run).\n\n## Timings\n",
            run.rerun
        );
        for (k, v) in &self.timings_s {
            push_line!(*s, "- {k}: {v:.1} s");
        }
        text
    }

    fn algorithm1_section(&self, s: &mut String) {
        let a = &self.algorithm1;
        let (high, standard) = (&a.traversal.high, &a.traversal.standard);
        push_line!(
            *s,
            "## 1. Algorithm 1 at the fixed start (paper Fig. 3, Fig. 4)\n"
        );
        push_line!(
            *s,
            "N = {}, β0 = {}, μ0 = 0.5, Σ0 = 100, {} iterations, {} samples scored by {} distinct MPC solves in {:.0} ms.\n",
            a.samples, a.beta0, a.max_iterations, a.solves, a.distinct_solves, a.wall_ms
        );
        // t_tra* over the learning curves' seeds at the report's β0, besides seed 0's search.
        let seeds_t = (a.learning_curves.iter())
            .find(|c| c.beta0 == a.beta0)
            .map_or(&[][..], |c| c.final_t_tra.as_slice());
        let over_seeds = if seeds_t.is_empty() {
            String::new()
        } else {
            let mean = seeds_t.iter().sum::<f64>() / seeds_t.len() as f64;
            let (lo, hi) = (seeds_t.iter())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &t| {
                    (l.min(t), h.max(t))
                });
            format!(
                " (seeds 0–{}: mean {mean:.3}, range {lo:.3}–{hi:.3})",
                seeds_t.len() - 1
            )
        };
        push_line!(*s, "| quantity | highmpc (seed 0) | paper |\n|---|---|---|");
        push_line!(*s, "| t_tra* [s] | {:.3}{over_seeds} | 1.25 |", a.t_tra);
        push_line!(
            *s,
            "| y–z error at traversal, High-MPC [m] | {:.3} | 0.24 |",
            high.yz_error_m
        );
        push_line!(
            *s,
            "| y–z error at traversal, standard MPC (read at High-MPC's t_tra* node) [m] | {:.3} | 0.30 |",
            standard.yz_error_m
        );
        let at_crossing = |m: &TraversalMetrics| {
            m.yz_error_at_crossing_m
                .map_or("no crossing".to_string(), |e| format!("{e:.3}"))
        };
        push_line!(
            *s,
            "| y–z error where the plan crosses the gate plane, High-MPC / standard [m] | {} / {} | — |",
            at_crossing(high),
            at_crossing(standard)
        );
        push_line!(
            *s,
            "| inputs at a bound, High-MPC / standard | {:.1} % / {:.1} % | less for High-MPC |\n",
            100.0 * high.at_bounds_fraction,
            100.0 * standard.at_bounds_fraction
        );
        push_line!(
            *s,
            "![learning curves](learning_curves.png)\n\nMean reward per iteration, mean ± std over {} seeds per β0, and the policy's distribution (seed 0, β0 = 3).\n\n![planned trajectories](planned_trajectories.png)\n\nPlanned trajectories at t_tra* (High-MPC) and standard MPC against the gate.\n",
            self.run.scale.search.seeds()
        );
    }

    fn collection_section(&self, s: &mut String) {
        let m = &self.collection.summary;
        let collect_s = self.timings_s.get("collect_s").copied().unwrap_or(f64::NAN);
        push_line!(*s, "## 2. Data collection (Algorithm 2)\n");
        push_line!(
            *s,
            "{} samples from {} random episodes ({} passed the gate under the teacher) in {:.0} s ({:.0} samples/s). Searches: {} MPC solves; {} samples failed (scored with the batch's worst reward) from {} distinct failed solves ({}), after {} failed solves were rescued by a cold restart with the default settings. Warm-started labels vs a full cold restart on {} sampled steps: median |Δ| = {:.4} s, p95 = {:.4} s.\n",
            m.samples,
            m.episodes,
            m.passes,
            collect_s,
            m.samples_per_s,
            m.search_solves,
            m.search_failures,
            m.search_failures_by_status.values().sum::<usize>(),
            if m.search_failures_by_status.is_empty() {
                "none".to_string()
            } else {
                (m.search_failures_by_status.iter())
                    .map(|(k, v)| format!("{v} {k}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            },
            m.search_recovered,
            m.label_checks,
            m.label_median_s,
            m.label_p95_s,
        );
        if let Some((count, median, p95)) = m.wml_comparison {
            push_line!(
                *s,
                "Teacher: gradient ascent of the smooth reward through the MPC's sensitivities ({:.1} search solves per sample). Its labels against a full cold Algorithm 1 search on the same {count} checked steps: median |Δt_tra| = {median:.4} s, p95 = {p95:.4} s.\n",
                m.search_solves as f64 / m.samples.max(1) as f64,
            );
        }
    }

    fn training_section(&self, s: &mut String) {
        let t = &self.training;
        push_line!(*s, "## 3. Training the MLP (9 → 32 → 32 → 1, ReLU, Adam)\n");
        push_line!(
            *s,
            "{} samples, {} epochs, batch {}, learning rate {}; whole episodes held out for validation ({} samples, choosing the epoch) and test ({} samples): best epoch {}, validation RMSE {:.4} s (labels' std {:.3} s), **test RMSE {:.4} s, before the gate {:.4} s** (the labels there: std {:.3} s; after the gate every label is the constant 2T), {:.0} s. Weights: `{}` (PyTorch layout), record: `{}`.\n\n![loss curve](loss_curve.png)\n",
            t.samples,
            t.epochs,
            t.batch_size,
            t.learning_rate,
            t.validation_samples,
            t.test_samples,
            t.best_epoch,
            t.validation_rmse_s,
            t.validation_label_std_s,
            t.test_rmse_s,
            t.test_rmse_before_gate_s,
            t.test_label_std_before_gate_s,
            t.seconds,
            t.policy_file,
            t.record_file,
        );
    }

    fn evaluation_section(&self, s: &mut String) {
        let e = &self.evaluation;
        push_line!(
            *s,
            "## 4. Closed loop from random starts (docs/problem.md §4)\n"
        );
        push_line!(
            *s,
            "{} episodes per controller from the same starts (seed {}); `high-search` (Algorithm 1 online, the teacher) on the first {} of them. `heuristic:tuned` is the distance/speed rule with its V tuned on starts of its own ({}), never these.\n",
            e.episodes, e.seed, e.search_episodes, e.tuning
        );
        let rate = |name: &str| {
            (e.controllers.iter())
                .find(|r| r.name == name)
                .map_or(f64::NAN, |r| 100.0 * r.pass_rate)
        };
        let sentence = format!(
            "High-MPC with the MLP passes in {:.1} % of episodes vs {:.1} % for standard MPC.",
            rate("high-mlp"),
            rate("standard")
        );
        evaluation_tables(s, &e.controllers, Some(sentence), &e.paired);
    }

    fn robustness_section(&self, s: &mut String) {
        let r = &self.robustness;
        push_line!(
            *s,
            "### Under model mismatch, delay and noise (a short sweep)\n\n{} episodes per controller and level, the same starts and draws for every controller; pass rate [Wilson 95 % interval] at the middle and the hardest level of each perturbation (nominal: the first line). Figures and the tables: [robustness/robustness.md](robustness/robustness.md); the full sweep is `highmpc robustness`. heuristic:tuned is tuned again in each world: {}.\n",
            r.episodes,
            r.tuning
        );
        push_line!(
            *s,
            "| perturbation | level | {} |",
            r.controllers.join(" | ")
        );
        push_line!(*s, "|---|---|{}", "---|".repeat(r.controllers.len()));
        let cells = |reports: &[ControllerReport]| {
            reports
                .iter()
                .map(pass_cell)
                .collect::<Vec<_>>()
                .join(" | ")
        };
        if let Some(first) = r.perturbations.first() {
            push_line!(*s, "| nominal | — | {} |", cells(&first.reports[0]));
        }
        let mut worse = 0;
        for p in &r.perturbations {
            for (l, reports) in p.levels.iter().zip(&p.reports).skip(1) {
                push_line!(*s, "| {} | {l} | {} |", p.key, cells(reports));
                worse += (reports.iter().skip(1))
                    .filter(|o| o.pass_rate > reports[0].pass_rate)
                    .count();
            }
        }
        push_line!(
            *s,
            "\nAt {worse} of these (perturbation, level, controller) points another controller passes more often than high-mlp; robustness/robustness.md lists them and whether the intervals overlap.\n"
        );
    }

    fn flights_section(&self, s: &mut String) {
        push_line!(
            *s,
            "## 5. Example flights: gate released from θ = ±1.57 (paper Fig. 6)\n"
        );
        for f in &self.flights {
            push_line!(
                *s,
                "- {} from θ = {:.2}: **{}** — ![{stem}]({stem}.gif) [panels]({stem}_panels.png)",
                f.controller,
                f.gate_theta0,
                if f.passed { "PASS" } else { "MISS" },
                stem = f.stem,
            );
        }
    }
}

impl TrackResults {
    fn report(&self) -> String {
        let mut text = String::new();
        let s = &mut text;
        let (run, scale) = (&self.run, &self.run.scale);
        header(
            s,
            &format!("# highmpc track reproduction: `{}`", self.track),
            run.highmpc_version,
            &run.invocation,
            self.seed,
            self.threads,
            self.quick.then_some("**REDUCED SCALE**"),
        );
        push_line!(
            *s,
            "{} gates (planes at x = {}), goal ({:.1}, {:.1}, {:.1}), horizon H = {} nodes, α = {}; the track is \
             in `track.toml` (and in `config.toml`'s `[track]`). Scale: {} collection episodes, {} epochs, {} evaluation episodes ({} for \
             high-search), {} search seeds, a {g} × {g} landscape.\n",
            run.gate_planes.len(),
            join(&run.gate_planes, 1),
            run.goal[0],
            run.goal[1],
            run.goal[2],
            run.horizon,
            run.alpha,
            scale.collection.count(),
            scale.epochs,
            scale.episodes,
            scale.search_episodes,
            scale.search.seeds(),
            g = scale.search.grid().unwrap_or(0),
        );
        self.search_section(s);
        self.landscape_section(s);
        self.collection_section(s);
        self.evaluation_section(s);
        push_line!(
            *s,
            "\n## 5. Flights\n\n![flights](track_flights.png)\n\n![flights from the mirrored start](track_flights_mirrored.png)\n\nSide and top views; the gates' centres over the flight dashed, each crossing a dot.\n"
        );
        push_line!(*s, "## Timings [s]\n");
        for k in [
            "search_s",
            "landscape_s",
            "collect_s",
            "train_s",
            "evaluation_s",
            "total_s",
        ] {
            let v = self.timings_s.get(k).copied().unwrap_or(f64::NAN);
            push_line!(*s, "- {}: {v:.1}", k.trim_end_matches("_s"));
        }
        text
    }

    fn search_section(&self, s: &mut String) {
        let (c, settings) = (&self.search.comparison, &self.search.settings);
        push_line!(
            *s,
            "## 1. Algorithm 1 over (t_1, t_2) at the mirrored start\n"
        );
        push_line!(
            *s,
            "The mirrored start (hovering at (−1, 0, 2), the gates released from θ = π/2 and −π/2) is \
             the hard case: without a weight on the gate planes (`plane_weight = 0`, the \
             paper's weights) the reward has two maxima on one curved ridge; with it, see the \
             landscape below. Plain 2-D Algorithm 1 (N \
             {}, β0 {}, {PLAIN_ITERATIONS} iterations, from the heuristic's times {}) against the \
             multi-start search ({} starts at {:?} × the heuristic, {} iterations each, the best of \
             the final means and best samples rescored cold), seeds 0–{}. Rewards scored by a cold \
             solve.\n",
            settings.samples,
            settings.beta0,
            fmt_times(&c.heuristic_times),
            settings.start_scales.len(),
            settings.start_scales,
            settings.iterations,
            self.run.scale.search.seeds().saturating_sub(1),
        );
        push_line!(
            *s,
            "| search | seed | traversal times [s] | reward | MPC solves | wall [ms] |\n|---|---|---|---|---|---|"
        );
        for (name, runs) in [("one start", &c.plain), ("multi-start", &c.multi_start)] {
            for r in runs {
                push_line!(
                    *s,
                    "| {name} | {} | {} | {} | {} | {:.0} |",
                    r.seed,
                    fmt_times(&r.traversal_times),
                    r.reward.map_or("failed".into(), |v| format!("{v:.3}")),
                    r.solves,
                    r.wall_ms
                );
            }
        }
        push_line!(
            *s,
            "\n![learning curves](track_learning_curves.png)\n\nThe batch mean reward per iteration (mean ± std over seeds), per start.\n"
        );
    }

    fn landscape_section(&self, s: &mut String) {
        let l = &self.landscape;
        let (xs, ys) = (&l.t_1, &l.t_2);
        let grid_best = (l.reward.iter().enumerate())
            .flat_map(|(j, row)| row.iter().enumerate().map(move |(i, v)| (i, j, *v)))
            .filter(|c| c.2.is_finite())
            .max_by(|a, b| a.2.total_cmp(&b.2));
        push_line!(*s, "## 2. The reward landscape\n");
        if let (Some((i, j, v)), Some(x_last), Some(y_last)) = (grid_best, xs.last(), ys.last()) {
            let c = &self.search.comparison;
            let best_reward = (c.multi_start.iter())
                .chain(&c.plain)
                .filter_map(|r| r.reward)
                .fold(f64::NEG_INFINITY, f64::max);
            push_line!(
                *s,
                "{n} × {n} cold solves over t_1 ∈ [{:.2}, {x_last:.2}] s, t_2 ∈ [{:.2}, {y_last:.2}] s: the grid's \
                 best cell is ({:.3}, {:.3}) with reward {v:.3}; the best search found {} ({best_reward:.3}).\n",
                xs[0],
                ys[0],
                xs[i],
                ys[j],
                fmt_times(&self.search.best),
                n = xs.len(),
            );
        }
        push_line!(*s, "![reward landscape](track_landscape.png)\n");
    }

    fn collection_section(&self, s: &mut String) {
        let c = &self.collection;
        push_line!(*s, "## 3. Algorithm 2 on the track\n");
        push_line!(
            *s,
            "The teacher ({}: the multi-start search at the first step, then a warm 2-D search from \
             its last decision at every step) flew {} random episodes: {} samples (observation \
             relative to each of the 2 gates ahead, 18 inputs; labels t_1, t_2) in {:.0} s, in \
             resumable chunks in `data/` with the manifest `data/{}`.\n",
            match self.teacher {
                SearchMethod::Wml => "Algorithm 1",
                SearchMethod::Gradient =>
                    "gradient ascent of the smooth reward through the sensitivities",
            },
            c.episodes,
            c.samples,
            c.seconds,
            c.manifest_file,
        );
        if let Some(r) = &self.training {
            push_line!(
                *s,
                "MLP 18 → 32 → 32 → 2, {} epochs, {} training / {} validation / {} test samples (split \
                 by episode), best epoch {}: test RMSE per gate [{}] s (the labels' std [{}] s), \
                 {:.0} s. {}`track_policy.safetensors`.\n\n![loss curve](track_loss_curve.png)\n",
                self.run.scale.epochs,
                r.n_train,
                r.n_validation,
                r.n_test,
                r.best_epoch,
                join(&r.test_rmse, 3),
                join(&r.test_label_std, 3),
                r.seconds,
                if r.mirror_images > 0 {
                    format!(
                        "The track is its own mirror image in the plane y = 0, so each of the {} \
                         flown samples' mirror images (Δy, roll, yaw and Δv_y negated, the same \
                         traversal times) joined the data in its sample's episode (the counts \
                         include them). ",
                        r.mirror_images
                    )
                } else {
                    String::new()
                }
            );
        }
    }

    fn evaluation_section(&self, s: &mut String) {
        push_line!(*s, "## 4. Closed-loop evaluation\n");
        push_line!(
            *s,
            "From the same random starts (evaluation seed {}; high-search flies the first {}): \
             the all-gates pass rate with its Wilson 95 % interval, per gate the pass rate and the \
             median miss where its plane was crossed. `heuristic`: t_i = path length to gate i / \
             {} m/s; `heuristic:tuned`: the same rule with the V that passes most \
             often on 100 tuning starts of its own (1–8 m/s in steps of 0.25); `high-search`: the \
             teacher online, searching every \
             {} steps (its last decision counted down in between).\n",
            self.seed,
            self.run.scale.search_episodes,
            self.heuristic_speed,
            self.high_search_every,
        );
        evaluation_tables(
            s,
            &self.evaluation,
            ordering_sentence(&self.evaluation),
            &self.paired,
        );
    }
}

/// A report's title and its line of provenance: version, invocation, seed, threads and, for a
/// reduced run, `reduced`.
fn header(
    s: &mut String,
    title: &str,
    version: &str,
    invocation: &str,
    seed: u64,
    threads: usize,
    reduced: Option<&str>,
) {
    push_line!(*s, "{title}\n");
    push_line!(
        *s,
        "highmpc {version} — `{invocation}` — seed {seed} — {threads} threads{}\n",
        reduced.map_or(String::new(), |r| format!(" — {r}"))
    );
}

/// The controllers' table, a sentence about it (if any), and their comparisons start by
/// start.
fn evaluation_tables(
    s: &mut String,
    reports: &[ControllerReport],
    sentence: Option<String>,
    paired: &[PairedComparison],
) {
    push_line!(*s, "{}", markdown_table(reports));
    if let Some(line) = sentence {
        push_line!(*s, "{line}\n");
    }
    push_line!(*s, "{}", paired_markdown(paired));
}

fn fmt_times(z: &[f64]) -> String {
    format!("({})", join(z, 3))
}

fn join(v: &[f64], digits: usize) -> String {
    v.iter()
        .map(|t| format!("{t:.digits$}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// How `high-mlp`'s all-gates pass rate compares with every other controller flown from as
/// many starts: above, below, or level (the Wilson intervals overlap).
fn ordering_sentence(reports: &[ControllerReport]) -> Option<String> {
    let mlp = reports.iter().find(|r| r.name == "high-mlp")?;
    let parts: Vec<String> = reports
        .iter()
        .filter(|r| r.name != mlp.name && r.episodes == mlp.episodes)
        .map(|r| {
            let (a, b) = (mlp.pass_rate_ci95, r.pass_rate_ci95);
            let verdict = if a[0] > b[1] {
                "above, the intervals disjoint"
            } else if a[1] < b[0] {
                "below, the intervals disjoint"
            } else {
                "level (the intervals overlap)"
            };
            format!("`{}`: {verdict}", r.name)
        })
        .collect();
    (!parts.is_empty()).then(|| format!("high-mlp against {}.", parts.join("; ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(name: &str, episodes: usize, ci: [f64; 2]) -> ControllerReport {
        let none: &[crate::task::track::sim::TrackEpisode] = &[];
        let mut r = super::super::report::summarize(
            name.into(),
            &crate::task::MpcConfig::default(),
            &[0.0; 3],
            none,
        );
        r.episodes = episodes;
        r.pass_rate = 0.5 * (ci[0] + ci[1]);
        r.pass_rate_ci95 = ci;
        r
    }

    #[test]
    fn the_ordering_sentence_compares_intervals_from_as_many_starts() {
        let reports = [
            report("high-mlp", 500, [0.82, 0.88]),
            report("standard", 500, [0.49, 0.58]),
            report("heuristic", 500, [0.97, 0.99]),
            report("high-search", 20, [0.76, 0.99]),
        ];
        assert_eq!(
            ordering_sentence(&reports).unwrap(),
            "high-mlp against `standard`: above, the intervals disjoint; `heuristic`: below, \
             the intervals disjoint."
        );
        let level = [
            report("high-mlp", 500, [0.82, 0.88]),
            report("heuristic", 500, [0.87, 0.9]),
        ];
        assert!(ordering_sentence(&level).unwrap().contains("level"));
        assert_eq!(ordering_sentence(&reports[1..]), None);
    }

    fn track_results() -> TrackResults {
        use super::super::reproduce::Scale;
        use super::super::track_reproduce::*;
        use crate::task::track::TrackSearchSettings;
        let run = |seed, t: [f64; 2], reward| TrackSearchRun {
            seed,
            traversal_times: t.to_vec(),
            reward,
            solves: 7,
            wall_ms: 1.0,
            curves: vec![vec![-1.0]],
        };
        TrackResults {
            track: "t2".into(),
            seed: 4,
            teacher: SearchMethod::Gradient,
            threads: 2,
            quick: true,
            run: TrackRunRecord {
                highmpc_version: "0.0.0",
                invocation: "highmpc reproduce --track t2".into(),
                scale: Scale::TRACK_QUICK,
                gate_planes: vec![1.0, 3.0],
                goal: [5.0, 0.0, 2.0],
                horizon: 75,
                alpha: 10.0,
            },
            search: TrackSearchStage {
                comparison: TrackSearchComparison {
                    heuristic_times: vec![0.8, 1.9],
                    plain: vec![run(0, [0.9, 2.0], Some(-3.0))],
                    multi_start: vec![run(0, [1.1, 2.2], Some(-2.0)), run(1, [1.0, 2.1], None)],
                },
                settings: TrackSearchSettings::default(),
                best: vec![1.1, 2.2],
            },
            // The grid's best finite cell is (t_1, t_2) = (0.6, 1.5): reward -1.5.
            landscape: LandscapeStage {
                t_1: vec![0.5, 0.6],
                t_2: vec![1.5, 1.8],
                reward: vec![vec![-4.0, -1.5], vec![f64::NAN, -2.5]],
            },
            collection: TrackCollectionStage {
                episodes: 3,
                samples: 420,
                seconds: 12.0,
                manifest_file: "manifest-seed4-shard000of001.json".into(),
                manifest: serde_json::Value::Null,
            },
            training: None,
            evaluation: vec![
                report("high-mlp", 10, [0.5, 0.9]),
                report("standard", 10, [0.1, 0.4]),
            ],
            paired: Vec::new(),
            high_search_every: 5,
            heuristic_speed: 3.25,
            flights: Vec::new(),
            timings_s: [("search_s".to_string(), 1.25), ("total_s".to_string(), 9.5)].into(),
        }
    }

    #[test]
    fn the_track_report_is_rendered_from_its_results_alone() {
        let text = ReproductionResults::Track(Box::new(track_results())).report();
        for expected in [
            "# highmpc track reproduction: `t2`",
            "highmpc 0.0.0 — `highmpc reproduce --track t2` — seed 4 — 2 threads — **REDUCED SCALE**",
            "2 gates (planes at x = 1.0, 3.0), goal (5.0, 0.0, 2.0), horizon H = 75 nodes",
            "from the heuristic's times (0.800, 1.900)",
            "| multi-start | 1 | (1.000, 2.100) | failed | 7 | 1 |",
            // The landscape's best cell skips the failed (NaN) one; the best search's reward is
            // the best of every search that has one.
            "the grid's best cell is (0.600, 1.500) with reward -1.500; the best search found \
             (1.100, 2.200) (-2.000)",
            "The teacher (gradient ascent of the smooth reward through the sensitivities",
            "flew 3 random episodes: 420 samples",
            "`data/manifest-seed4-shard000of001.json`",
            "/ 3.25 m/s;",
            "searching every 5 steps",
            "high-mlp against `standard`: above, the intervals disjoint.",
            "- search: 1.2\n",
            "- landscape: NaN\n",
            "- total: 9.5\n",
        ] {
            assert!(text.contains(expected), "missing {expected:?} in\n{text}");
        }
        // No training record: no training paragraph.
        assert!(!text.contains("MLP 18 → 32"));
        // Serialised as results.json: a failed cell is null, the typed stages are there.
        let json = serde_json::to_value(track_results()).unwrap();
        assert!(json["landscape"]["reward"][1][0].is_null());
        assert_eq!(json["search"]["heuristic_times"][1], 1.9);
        assert_eq!(json["teacher"], "gradient");
    }
}
