//! A gradient-based alternative to Algorithm 1: when the reward's gradient is available (for
//! the gate task, through the MPC's sensitivities), a multi-start projected gradient ascent
//! finds the maximiser with a few dozen evaluations at most instead of hundreds.
//!
//! 1. Evaluate `starts` points spread evenly over the first coordinate's bounds (the other
//!    coordinates at [`GradientSettings::initial`]), in one batch: the reward has several local
//!    maxima, and the spread start finds the basin of the best.
//! 2. From the best start, projected gradient ascent in coordinates scaled by the bounds' width:
//!    the step length of each iteration is the Barzilai–Borwein (secant) estimate of the
//!    inverse curvature where the reward is concave along the step, backtracked until the
//!    Armijo condition holds; it stops when a step moves less than
//!    [`GradientSettings::tolerance`], the projected gradient vanishes, or the evaluation budget
//!    is spent.
//!
//! Like [`search`](super::search), it knows nothing of MPC: only a [`GradientOracle`].

/// Scores a batch of decision vectors with their gradients.
pub trait GradientOracle: Sync {
    /// Dimension `d` of the decision vector.
    fn dim(&self) -> usize;

    /// Box bounds `(lower, upper)`, each of length `d`, finite for the first coordinate.
    fn bounds(&self) -> (Vec<f64>, Vec<f64>);

    /// One result per point, in order: `Some((reward, ∇reward))`, or `None` if that evaluation
    /// failed. The result must depend only on the points (not on the thread count).
    fn evaluate(&self, points: &[Vec<f64>]) -> Vec<Option<(f64, Vec<f64>)>>;
}

/// Settings of [`gradient_search`].
#[derive(Clone, Debug, PartialEq)]
pub struct GradientSettings {
    /// Starts spread over the first coordinate's bounds (the cell centres of an even grid);
    /// at least 1. Default 6.
    pub starts: usize,
    /// Evaluations in all (starts included); at least `starts`. Default 20.
    pub max_evaluations: usize,
    /// Stop when a step moves the first coordinate less than this (and every other less than
    /// this relative to its bounds' width). Default `1e-3`.
    pub tolerance: f64,
    /// Start values of the coordinates after the first (clipped into the bounds); empty for a
    /// 1-D decision.
    pub initial: Vec<f64>,
    /// Start from this one point instead of the grid of `starts` (a warm start near a known
    /// maximiser, e.g. the previous control step's decision); `None` (the default): the grid.
    pub from: Option<Vec<f64>>,
    /// The first step's largest move of the first coordinate; `None` (the default): half the
    /// spacing of the starts.
    pub first_step: Option<f64>,
}

impl Default for GradientSettings {
    fn default() -> Self {
        Self {
            starts: 6,
            max_evaluations: 20,
            tolerance: 1e-3,
            initial: Vec::new(),
            from: None,
            first_step: None,
        }
    }
}

/// One evaluation of the search.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct GradientRecord {
    /// The point.
    pub z: Vec<f64>,
    /// Its reward and gradient (`None`: the evaluation failed).
    pub reward: Option<f64>,
    /// Its gradient (empty when the evaluation failed).
    pub gradient: Vec<f64>,
    /// Whether the ascent accepted it (the starts count as accepted).
    pub accepted: bool,
}

/// Why [`gradient_search`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GradientStop {
    /// A step moved less than the tolerance.
    Converged,
    /// The projected gradient vanished (an interior maximum or a maximum on a bound).
    Stationary,
    /// The evaluation budget was spent.
    Budget,
}

/// The result of [`gradient_search`].
#[derive(Clone, Debug, PartialEq)]
pub struct GradientResult {
    /// The best point found.
    pub z: Vec<f64>,
    /// Its reward.
    pub reward: f64,
    /// Every evaluation, in order.
    pub records: Vec<GradientRecord>,
    /// Why the search stopped.
    pub stop: GradientStop,
}

/// Why [`gradient_search`] could not run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum GradientError {
    /// A setting or the oracle's bounds are unusable.
    #[error("{0}")]
    Settings(String),
    /// Every start failed.
    #[error("every start of the gradient search failed")]
    AllFailed,
}

/// Multi-start projected gradient ascent of `oracle` (see the module documentation).
pub fn gradient_search(
    oracle: &dyn GradientOracle,
    settings: &GradientSettings,
) -> Result<GradientResult, GradientError> {
    let d = oracle.dim();
    let (lo, hi) = oracle.bounds();
    let bad = |m: String| Err(GradientError::Settings(m));
    if d == 0 || lo.len() != d || hi.len() != d || settings.initial.len() + 1 != d {
        return bad(format!(
            "dimension {d}, bounds of lengths {} and {}, {} initial values: expected d >= 1 \
             bounds and d - 1 initial values",
            lo.len(),
            hi.len(),
            settings.initial.len()
        ));
    }
    if !(lo[0].is_finite() && hi[0].is_finite() && lo[0] < hi[0]) {
        return bad(format!(
            "bounds of the first coordinate [{}, {}]: expected finite and ordered",
            lo[0], hi[0]
        ));
    }
    // A warm start (`from`) is one point: the grid's size does not matter then.
    let needed = if settings.from.is_some() {
        1
    } else {
        settings.starts
    };
    if settings.starts == 0 || settings.max_evaluations < needed {
        return bad(format!(
            "starts = {}, max_evaluations = {}: expected 1 <= starts <= max_evaluations",
            settings.starts, settings.max_evaluations
        ));
    }
    if let Some(step) = settings.first_step.filter(|s| !(s.is_finite() && *s > 0.0)) {
        return bad(format!("first_step = {step}: expected a finite number > 0"));
    }
    if !(settings.tolerance.is_finite() && settings.tolerance > 0.0) {
        return bad(format!(
            "tolerance = {}: expected a finite number > 0",
            settings.tolerance
        ));
    }
    // Coordinates scaled by their bounds' width (1 where a bound is infinite).
    let width: Vec<f64> = (0..d)
        .map(|i| match hi[i] - lo[i] {
            w if w.is_finite() && w > 0.0 => w,
            _ => 1.0,
        })
        .collect();
    let clip = |z: &mut Vec<f64>| {
        for i in 0..d {
            z[i] = z[i].clamp(lo[i], hi[i]);
        }
    };
    let n = settings.starts;
    let starts: Vec<Vec<f64>> = match &settings.from {
        Some(z) if z.len() == d && z.iter().all(|v| v.is_finite()) => {
            let mut z = z.clone();
            clip(&mut z);
            vec![z]
        }
        Some(z) => return bad(format!("from = {z:?}: expected {d} finite coordinates")),
        None => (0..n)
            .map(|j| {
                let mut z = Vec::with_capacity(d);
                z.push(lo[0] + (j as f64 + 0.5) / n as f64 * width[0]);
                z.extend_from_slice(&settings.initial);
                clip(&mut z);
                z
            })
            .collect(),
    };
    let mut records = Vec::with_capacity(settings.max_evaluations);
    let mut best: Option<(Vec<f64>, f64, Vec<f64>)> = None;
    for (z, r) in starts.iter().zip(oracle.evaluate(&starts)) {
        let r = r.filter(|(v, g)| v.is_finite() && g.len() == d && g.iter().all(|x| x.is_finite()));
        if let Some((v, g)) = &r {
            if best.as_ref().is_none_or(|b| *v > b.1) {
                best = Some((z.clone(), *v, g.clone()));
            }
        }
        records.push(record(z, r.as_ref(), true));
    }
    let (mut z, mut f, mut g) = best.ok_or(GradientError::AllFailed)?;
    // Scaled gradient and the first step: at most half the spacing of the starts.
    let scaled = |g: &[f64]| -> Vec<f64> { (0..d).map(|i| g[i] * width[i]).collect() };
    let mut gs = scaled(&g);
    let amax = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let first = settings.first_step.unwrap_or(0.5 * width[0] / n as f64);
    let mut step = first / width[0] / amax(&gs).max(1e-300);
    let mut stop = GradientStop::Budget;
    while records.len() < settings.max_evaluations {
        // The projected ascent step from z.
        let mut trial: Vec<f64> = (0..d).map(|i| z[i] + step * gs[i] * width[i]).collect();
        clip(&mut trial);
        let moved = (0..d).map(|i| (trial[i] - z[i]).abs() / if i == 0 { 1.0 } else { width[i] });
        if moved.fold(0.0f64, f64::max) < settings.tolerance {
            // Stationary on the projection: the gradient points out of the box (or is ~0).
            stop = if amax(&gs) * step < settings.tolerance {
                GradientStop::Stationary
            } else {
                GradientStop::Converged
            };
            break;
        }
        let r = oracle
            .evaluate(std::slice::from_ref(&trial))
            .pop()
            .flatten();
        let r =
            r.filter(|(v, gr)| v.is_finite() && gr.len() == d && gr.iter().all(|x| x.is_finite()));
        let ascent: f64 = (0..d).map(|i| g[i] * (trial[i] - z[i])).sum();
        match r {
            Some((v, gt)) if v >= f + 1e-4 * ascent => {
                records.push(record(&trial, Some(&(v, gt.clone())), true));
                // Barzilai–Borwein: s·s / (−s·y) in scaled coordinates where concave.
                let gts = scaled(&gt);
                let (mut ss, mut sy) = (0.0, 0.0);
                for i in 0..d {
                    let s = (trial[i] - z[i]) / width[i];
                    ss += s * s;
                    sy += s * (gts[i] - gs[i]);
                }
                let moved_first = (trial[0] - z[0]).abs();
                step = if sy < 0.0 { ss / -sy } else { 2.0 * step };
                (z, f, g, gs) = (trial, v, gt, gts);
                if moved_first < settings.tolerance && d == 1 {
                    stop = GradientStop::Converged;
                    break;
                }
            }
            other => {
                records.push(record(&trial, other.as_ref(), false));
                step *= 0.3;
            }
        }
    }
    Ok(GradientResult {
        z,
        reward: f,
        records,
        stop,
    })
}

fn record(z: &[f64], r: Option<&(f64, Vec<f64>)>, accepted: bool) -> GradientRecord {
    GradientRecord {
        z: z.to_vec(),
        reward: r.map(|r| r.0),
        gradient: r.map(|r| r.1.clone()).unwrap_or_default(),
        accepted: accepted && r.is_some(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Fn1<F>(Vec<f64>, Vec<f64>, F);

    impl<F: Fn(&[f64]) -> (f64, Vec<f64>) + Sync> GradientOracle for Fn1<F> {
        fn dim(&self) -> usize {
            self.0.len()
        }
        fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
            (self.0.clone(), self.1.clone())
        }
        fn evaluate(&self, points: &[Vec<f64>]) -> Vec<Option<(f64, Vec<f64>)>> {
            points.iter().map(|z| Some((self.2)(z))).collect()
        }
    }

    #[test]
    fn finds_the_global_maximum_of_a_multimodal_function_in_few_evaluations() {
        // Local maxima near 0.5, 1.3 (the global one) and 2.9 on [0, 4].
        let f = |z: &[f64]| {
            let t = z[0];
            let v = -(t - 1.3).powi(2) + 0.6 * (4.0 * (t - 1.3)).cos();
            (v, vec![-2.0 * (t - 1.3) - 2.4 * (4.0 * (t - 1.3)).sin()])
        };
        let r =
            gradient_search(&Fn1(vec![0.0], vec![4.0], f), &GradientSettings::default()).unwrap();
        assert!((r.z[0] - 1.3).abs() < 2e-3, "{r:?}");
        assert!(r.records.len() <= 20);
        assert_ne!(r.stop, GradientStop::Budget);
    }

    #[test]
    fn a_maximum_on_a_bound_and_two_dimensions() {
        // Increasing in t: the maximum is the upper bound; a quadratic in the second coordinate.
        let f = |z: &[f64]| {
            (
                z[0] - (z[1] - 20.0).powi(2) / 100.0,
                vec![1.0, -(z[1] - 20.0) / 50.0],
            )
        };
        let s = GradientSettings {
            initial: vec![10.0],
            max_evaluations: 40,
            ..Default::default()
        };
        let r = gradient_search(&Fn1(vec![0.0, 1.0], vec![4.0, 50.0], f), &s).unwrap();
        assert!((r.z[0] - 4.0).abs() < 1e-9, "{r:?}");
        assert!((r.z[1] - 20.0).abs() < 0.5, "{r:?}");
    }

    #[test]
    fn bad_settings_and_failures_are_errors() {
        let f = |_: &[f64]| (0.0, vec![0.0]);
        let o = Fn1(vec![0.0], vec![4.0], f);
        let s = GradientSettings {
            starts: 0,
            ..Default::default()
        };
        assert!(matches!(
            gradient_search(&o, &s),
            Err(GradientError::Settings(_))
        ));
        let s = GradientSettings {
            initial: vec![1.0],
            ..Default::default()
        };
        assert!(matches!(
            gradient_search(&o, &s),
            Err(GradientError::Settings(_))
        ));
        struct Failing;
        impl GradientOracle for Failing {
            fn dim(&self) -> usize {
                1
            }
            fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
                (vec![0.0], vec![1.0])
            }
            fn evaluate(&self, p: &[Vec<f64>]) -> Vec<Option<(f64, Vec<f64>)>> {
                vec![None; p.len()]
            }
        }
        assert_eq!(
            gradient_search(&Failing, &GradientSettings::default()),
            Err(GradientError::AllFailed)
        );
    }
}
