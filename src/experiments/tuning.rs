//! Tuning the distance/speed heuristic (`heuristic:tuned`): its average speed `V` chosen from
//! a grid by pass rate on *tuning* starts, drawn from their own ChaCha stream
//! ([`TUNING_STREAM`]) so that they never coincide with an evaluation's or a collection's, in
//! the same world (perturbation) the rule is then evaluated in.
//!
//! The choice: the most passes; ties broken by the smaller median miss distance over the
//! episodes that crossed (a rule that passes as often but closer to the centre has more
//! margin), then by the smaller `V` (the slower, gentler rule).

use super::collect::episode_seed;
use super::error::ExperimentError;
use super::flight::{distance_rule, draw_task_starts, fly_policy};
use super::stats::{median, sort};
use crate::config::Config;
use crate::task::perturbation::Perturbation;
use crate::task::track::Track;
use crate::task::{GateState, StartDistribution, State};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// The ChaCha stream of tuning starts: collection draws from stream 0, evaluation from
/// stream 1 ([`super::eval::EVALUATION_STREAM`]); a different stream of the same key is a
/// different key stream, so tuning never sees an evaluation's start whatever the two seeds.
pub const TUNING_STREAM: u64 = 2;

/// How `heuristic:tuned` is tuned.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TuningSettings {
    /// The candidate speeds `V` \[m/s\] (each finite and > 0), in the order reported.
    pub grid: Vec<f64>,
    /// Tuning starts per candidate (>= 1; the same starts for every candidate).
    pub starts: usize,
    /// Seed of the tuning starts (drawn from [`TUNING_STREAM`]) and of their perturbation draws.
    pub seed: u64,
}

impl Default for TuningSettings {
    /// 1–8 m/s in steps of 0.25 (29 candidates), 100 tuning starts, seed 0.
    fn default() -> Self {
        Self {
            grid: speed_grid(1.0, 8.0, 0.25),
            starts: 100,
            seed: 0,
        }
    }
}

impl TuningSettings {
    /// The cheaper tuning of a robustness sweep (tuned again at every perturbation and level):
    /// 1–8 m/s in steps of 0.5 (15 candidates), 20 tuning starts, seed 0.
    pub fn sweep() -> Self {
        Self {
            grid: speed_grid(1.0, 8.0, 0.5),
            starts: 20,
            seed: 0,
        }
    }

    /// Checks the grid and the number of starts; errors name the field.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        if self.grid.is_empty() {
            return Err(ExperimentError::setting(
                "tuning.grid",
                "[]",
                "at least one speed V in m/s > 0",
            ));
        }
        if let Some(v) = self.grid.iter().find(|v| !(v.is_finite() && **v > 0.0)) {
            return Err(ExperimentError::setting(
                "tuning.grid",
                v,
                "speeds V in m/s, finite and > 0",
            ));
        }
        if self.starts == 0 {
            return Err(ExperimentError::setting(
                "tuning.starts",
                0,
                "an integer >= 1",
            ));
        }
        Ok(())
    }

    /// Episodes one tuning flies: candidates × starts.
    pub fn episodes(&self) -> usize {
        self.grid.len() * self.starts
    }

    /// One line for a report: the grid, the starts and the seed.
    pub fn describe(&self) -> String {
        let grid = match (self.grid.first(), self.grid.last()) {
            (Some(a), Some(b)) if self.grid.len() > 2 => {
                format!(
                    "{a}–{b} m/s in steps of {} ({} values)",
                    self.grid[1] - self.grid[0],
                    self.grid.len()
                )
            }
            _ => format!("{:?} m/s", self.grid),
        };
        format!(
            "V from {grid}, {} tuning starts (seed {}, ChaCha stream {TUNING_STREAM})",
            self.starts, self.seed
        )
    }
}

/// The most candidates a speed grid may hold (each is flown on every tuning start).
pub const MAX_GRID_SPEEDS: usize = 1000;

/// `min, min + step, …` up to `max` (inclusive within 1e-9 of a step): built by index, so the
/// values are exact multiples and do not drift. Empty for a bad range or more than
/// [`MAX_GRID_SPEEDS`] candidates.
pub fn speed_grid(min: f64, max: f64, step: f64) -> Vec<f64> {
    if !(min.is_finite() && max.is_finite() && step.is_finite() && step > 0.0 && max >= min) {
        return Vec::new();
    }
    let n = ((max - min) / step + 1e-9).floor();
    if n >= MAX_GRID_SPEEDS as f64 {
        return Vec::new();
    }
    (0..=n as usize).map(|i| min + i as f64 * step).collect()
}

/// Parses `MIN:MAX:STEP` into the speed grid `MIN, MIN + STEP, …, MAX` of the tuned rule
/// (setting `tuning.grid` in errors).
pub fn parse_speed_grid(s: &str) -> Result<Vec<f64>, ExperimentError> {
    let nums: Result<Vec<f64>, _> = s.split(':').map(|p| p.trim().parse::<f64>()).collect();
    let grid = match nums.as_deref() {
        Ok(&[min, max, step]) if min > 0.0 && max >= min && step > 0.0 && max.is_finite() => {
            speed_grid(min, max, step)
        }
        _ => Vec::new(),
    };
    match grid.is_empty() {
        false => Ok(grid),
        true => Err(ExperimentError::setting(
            "tuning.grid",
            s,
            format!(
                "MIN:MAX:STEP in m/s with 0 < MIN <= MAX, STEP > 0 and at most \
                 {MAX_GRID_SPEEDS} speeds, e.g. 1:8:0.5"
            ),
        )),
    }
}

/// A speed grid from `MIN:MAX:STEP` (an option's text: `"1:8:0.5".parse()`).
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedGrid(pub Vec<f64>);

impl std::str::FromStr for SpeedGrid {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        parse_speed_grid(s)
            .map(SpeedGrid)
            .map_err(|e| e.to_string())
    }
}

/// The tuning of one world.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TuningResult {
    /// The candidates `V` \[m/s\].
    pub grid: Vec<f64>,
    /// Per candidate: tuning starts passed (on a track: every gate passed).
    pub passes: Vec<usize>,
    /// Per candidate: median miss distance over the crossings \[m\] (on a track: over every
    /// gate's crossings); NaN without a crossing. The first tie-break.
    pub median_miss_m: Vec<f64>,
    /// Tuning starts per candidate.
    pub starts: usize,
    /// Seed of the tuning starts.
    pub seed: u64,
    /// Their ChaCha stream ([`TUNING_STREAM`]).
    pub stream: u64,
    /// The world the candidates flew in.
    pub perturbation: Perturbation,
    /// The chosen `V` \[m/s\].
    pub speed: f64,
    /// Its pass rate on the tuning starts.
    pub pass_rate: f64,
}

impl TuningResult {
    /// The tuning as Markdown: a table of passes and median miss per `V`, the chosen one bold.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "Tuning of heuristic:tuned: {} tuning starts (seed {}, ChaCha stream {}), the most passes, ties by the smaller median miss, then the smaller V → **V = {} m/s** ({:.1} % on the tuning starts).\n\n| V [m/s] | passes | median miss [m] |\n|---|---|---|\n",
            self.starts,
            self.seed,
            self.stream,
            self.speed,
            100.0 * self.pass_rate
        );
        for ((v, p), m) in self.grid.iter().zip(&self.passes).zip(&self.median_miss_m) {
            let row = format!("{v} | {p}/{} | {m:.3}", self.starts);
            if *v == self.speed {
                s += &format!("| **{}** |\n", row.replace(" | ", "** | **"));
            } else {
                s += &format!("| {row} |\n");
            }
        }
        s
    }
}

/// The `n` tuning starts of `seed`: [`TUNING_STREAM`] of the seed's ChaCha key.
pub fn tuning_starts(dist: &StartDistribution, seed: u64, n: usize) -> Vec<(State, GateState)> {
    let mut rng = tuning_rng(seed);
    (0..n).map(|_| dist.sample(&mut rng)).collect()
}

fn tuning_rng(seed: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(TUNING_STREAM);
    rng
}

/// The seed of tuning start `i`'s perturbation draws: salted apart from
/// [`super::eval::perturbation_seed`], so tuning does not meet the evaluation's wind and noise.
pub fn tuning_perturbation_seed(seed: u64, i: usize) -> u64 {
    episode_seed(seed ^ 0x7E57_7E57_7E57, i)
}

/// The index of the chosen candidate: the most passes, then the smaller median miss (NaN
/// last), then the smaller `V`. `None` for an empty grid.
pub fn choose(grid: &[f64], passes: &[usize], median_miss: &[f64]) -> Option<usize> {
    (0..grid.len().min(passes.len()).min(median_miss.len())).min_by(|&a, &b| {
        passes[b]
            .cmp(&passes[a])
            .then(median_miss[a].total_cmp(&median_miss[b]))
            .then(grid[a].total_cmp(&grid[b]))
    })
}

/// Turns per-(candidate, start) outcomes (candidate-major) into the result.
fn result_of(
    tuning: &TuningSettings,
    perturbation: Perturbation,
    outcomes: &[(bool, Vec<f64>)],
) -> Result<TuningResult, ExperimentError> {
    let n = tuning.starts;
    let mut passes = Vec::with_capacity(tuning.grid.len());
    let mut misses = Vec::with_capacity(tuning.grid.len());
    for chunk in outcomes.chunks(n) {
        passes.push(chunk.iter().filter(|(p, _)| *p).count());
        let mut m: Vec<f64> = chunk.iter().flat_map(|(_, m)| m.iter().copied()).collect();
        sort(&mut m);
        // NaN sorts last under total_cmp, which the tie-break relies on; median() of an empty
        // sample is NaN already.
        misses.push(median(&m));
    }
    let best = choose(&tuning.grid, &passes, &misses).ok_or_else(|| {
        ExperimentError::setting("tuning.grid", "[]", "at least one speed V in m/s > 0")
    })?;
    Ok(TuningResult {
        grid: tuning.grid.clone(),
        speed: tuning.grid[best],
        pass_rate: passes[best] as f64 / n as f64,
        passes,
        median_miss_m: misses,
        starts: n,
        seed: tuning.seed,
        stream: TUNING_STREAM,
        perturbation,
    })
}

/// Tunes the distance/speed rule ([`distance_rule`]: one `V` for the task; on a track `t_tra`
/// of each gate ahead = the path length through the gates up to it over `V`) by the pass rate
/// (on a track: every gate passed) on the task's tuning starts ([`task_tuning_starts`]) in
/// `cfg`'s world, with the tuning starts' own draws and `cfg`'s estimators (the rule is tuned
/// as it then flies); ties by the smaller median miss over every crossing, then the smaller
/// `V`. The single gate when `track` is `None`. Episodes in parallel on the current rayon
/// pool; the result does not depend on the number of threads (every episode is a function of
/// its candidate and its start, and they are counted in order). `on_episode` is called after
/// each episode.
pub fn tune_heuristic(
    cfg: &Config,
    track: Option<&Track>,
    tuning: &TuningSettings,
    on_episode: &(dyn Fn() + Sync),
) -> Result<TuningResult, ExperimentError> {
    tuning.validate()?;
    let starts = task_tuning_starts(cfg, track, tuning.seed, tuning.starts);
    fly_grid(tuning, cfg.perturbation, |v, i| {
        let mut rule = distance_rule(cfg, track, v);
        let seed = tuning_perturbation_seed(tuning.seed, i);
        let ep = fly_policy(cfg, track, rule.as_mut(), starts[i].clone(), seed);
        on_episode();
        let ep = ep?;
        let misses = ep.crossings.iter().flatten().map(|c| c.miss).collect();
        Ok((ep.all_passed(), misses))
    })
}

/// Flies every candidate of `tuning`'s grid from each of its starts (`fly(V, start index)`:
/// passed, and the misses of its crossings), in parallel on the current rayon pool, and
/// chooses. Each outcome is a function of its candidate and start and they are counted in
/// order, so the result does not depend on the number of threads.
fn fly_grid(
    tuning: &TuningSettings,
    perturbation: Perturbation,
    fly: impl Fn(f64, usize) -> Result<(bool, Vec<f64>), ExperimentError> + Sync,
) -> Result<TuningResult, ExperimentError> {
    let jobs: Vec<(f64, usize)> = tuning
        .grid
        .iter()
        .flat_map(|&v| (0..tuning.starts).map(move |i| (v, i)))
        .collect();
    let outcomes: Vec<(bool, Vec<f64>)> = jobs
        .par_iter()
        .map(|&(v, i)| fly(v, i))
        .collect::<Result<_, _>>()?;
    result_of(tuning, perturbation, &outcomes)
}

/// Tunes the distance/speed rule in `cfg`'s world (its `[perturbation]` and estimators) on
/// the single gate (`track` `None`) or on `track` ([`tune_heuristic`]), on a pool of `jobs`
/// threads (`None`: all cores); the result does not depend on it.
pub fn tune(
    cfg: &Config,
    track: Option<&Track>,
    tuning: &TuningSettings,
    jobs: Option<usize>,
) -> Result<TuningResult, ExperimentError> {
    if jobs == Some(0) {
        return Err(ExperimentError::setting("jobs", 0, "an integer >= 1"));
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs.unwrap_or(0))
        .build()?;
    pool.install(|| tune_heuristic(cfg, track, tuning, &|| {}))
}

/// The `n` tuning starts of a track (the track's own sampling of `cfg`'s start distribution,
/// [`TUNING_STREAM`] of `seed`).
pub fn track_tuning_starts(
    cfg: &Config,
    track: &Track,
    seed: u64,
    n: usize,
) -> Vec<(State, Vec<GateState>)> {
    draw_task_starts(cfg, Some(track), &mut tuning_rng(seed), n)
}

/// The `n` tuning starts of the single gate ([`tuning_starts`] of `cfg`'s start distribution,
/// one gate state each; `track` `None`) or of `track` ([`track_tuning_starts`]).
pub fn task_tuning_starts(
    cfg: &Config,
    track: Option<&Track>,
    seed: u64,
    n: usize,
) -> Vec<(State, Vec<GateState>)> {
    draw_task_starts(cfg, track, &mut tuning_rng(seed), n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_exact_and_inclusive() {
        let g = speed_grid(1.0, 8.0, 0.25);
        assert_eq!(g.len(), 29);
        assert_eq!((g[0], g[4], g[28]), (1.0, 2.0, 8.0));
        assert_eq!(speed_grid(1.0, 1.0, 0.5), vec![1.0]);
        assert!(speed_grid(2.0, 1.0, 0.5).is_empty());
        assert!(speed_grid(1.0, 2.0, 0.0).is_empty());
        assert_eq!(TuningSettings::sweep().grid.len(), 15);
        // A step so fine that the grid would not fit is refused, not allocated.
        assert!(speed_grid(1.0, 8.0, 1e-300).is_empty());
        assert_eq!(speed_grid(1.0, 1000.0, 1.0).len(), MAX_GRID_SPEEDS);
        assert!(parse_speed_grid("1:8:1e-9").is_err());
    }

    #[test]
    fn the_choice_is_most_passes_then_smaller_miss_then_smaller_speed() {
        let grid = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(choose(&grid, &[1, 5, 3, 5], &[0.1, 0.3, 0.0, 0.2]), Some(3));
        assert_eq!(choose(&grid, &[5, 5, 5, 5], &[0.2, 0.1, 0.1, 0.3]), Some(1));
        // No crossing at all (NaN) loses the tie.
        assert_eq!(
            choose(&grid, &[0, 0, 0, 0], &[f64::NAN, 0.5, f64::NAN, 0.4]),
            Some(3)
        );
        assert_eq!(choose(&[], &[], &[]), None);
    }

    #[test]
    fn settings_errors_name_the_field() {
        let field = |t: TuningSettings| match t.validate() {
            Err(ExperimentError::Setting { field, .. }) => field,
            other => panic!("unexpected {other:?}"),
        };
        let mut t = TuningSettings::default();
        t.grid.clear();
        assert_eq!(field(t), "tuning.grid");
        let t = TuningSettings {
            grid: vec![1.0, -2.0],
            ..TuningSettings::default()
        };
        assert_eq!(field(t), "tuning.grid");
        let t = TuningSettings {
            starts: 0,
            ..TuningSettings::default()
        };
        assert_eq!(field(t), "tuning.starts");
        assert!(TuningSettings::default().validate().is_ok());
    }

    #[test]
    fn the_table_marks_the_choice() {
        let r = TuningResult {
            grid: vec![2.0, 3.0],
            passes: vec![1, 2],
            median_miss_m: vec![0.1, 0.05],
            starts: 2,
            seed: 4,
            stream: TUNING_STREAM,
            perturbation: Perturbation::default(),
            speed: 3.0,
            pass_rate: 1.0,
        };
        let md = r.markdown();
        assert!(md.contains("| 2 | 1/2 | 0.100 |"), "{md}");
        assert!(md.contains("| **3** | **2/2** | **0.050** |"), "{md}");
        assert!(md.contains("V = 3 m/s"), "{md}");
    }
}
