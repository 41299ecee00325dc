//! The clock of [`Profile`]: reads the time only when profiling is on, so that the default
//! solve pays one predictable branch per timed part.

use crate::solver::Profile;
use std::time::{Duration, Instant};

/// A timed part of [`Profile`] (`other` is what remains of the total).
#[derive(Clone, Copy, Debug)]
pub(super) enum Part {
    Derivatives,
    Assembly,
    Factorization,
    Solve,
    LineSearch,
    Residuals,
}

/// A started clock: the instant, and the time a nested part had accumulated then (see
/// [`Profiler::start_excluding`]).
#[derive(Clone, Copy, Debug)]
pub(super) struct Mark {
    at: Instant,
    nested: Duration,
    nested_part: Part,
}

/// The per-part accumulators of one solve.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Profiler {
    pub on: bool,
    acc: Profile,
}

impl Profiler {
    fn slot(&mut self, part: Part) -> &mut Duration {
        let a = &mut self.acc;
        match part {
            Part::Derivatives => &mut a.derivatives,
            Part::Assembly => &mut a.assembly,
            Part::Factorization => &mut a.factorization,
            Part::Solve => &mut a.solve,
            Part::LineSearch => &mut a.line_search,
            Part::Residuals => &mut a.residuals,
        }
    }

    /// Clears the accumulators (a new solve).
    pub fn reset(&mut self) {
        self.acc = Profile::default();
    }

    /// The current instant when profiling is on.
    #[inline]
    pub fn start(&self) -> Option<Instant> {
        if self.on {
            Some(Instant::now())
        } else {
            None
        }
    }

    /// Adds the time since `since` to `part`.
    #[inline]
    pub fn add(&mut self, part: Part, since: Option<Instant>) {
        if let Some(t) = since {
            *self.slot(part) += t.elapsed();
        }
    }

    /// Adds the time since `since` to `part` and restarts the clock (one reading for both).
    #[inline]
    pub fn lap(&mut self, part: Part, since: Option<Instant>) -> Option<Instant> {
        let t = since?;
        let now = Instant::now();
        *self.slot(part) += now - t;
        Some(now)
    }

    /// Starts a clock for a part that contains timed `nested` parts, which
    /// [`Profiler::add_excluding`] subtracts again: the parts do not overlap.
    #[inline]
    pub fn start_excluding(&mut self, nested: Part) -> Option<Mark> {
        let at = self.start()?;
        Some(Mark {
            at,
            nested: *self.slot(nested),
            nested_part: nested,
        })
    }

    /// Adds the time since `mark` to `part`, less the nested part's time since then.
    #[inline]
    pub fn add_excluding(&mut self, part: Part, mark: Option<Mark>) {
        if let Some(m) = mark {
            let elapsed = m.at.elapsed();
            let nested = self.slot(m.nested_part).saturating_sub(m.nested);
            *self.slot(part) += elapsed.saturating_sub(nested);
        }
    }

    /// The profile of a solve of wall time `total` (`None` when off): `other` is what the
    /// timed parts leave of it.
    pub fn finish(&self, total: Duration) -> Option<Profile> {
        if !self.on {
            return None;
        }
        let mut p = self.acc;
        p.total = total;
        let timed: Duration = p.parts()[..6].iter().map(|(_, d)| *d).sum();
        p.other = total.saturating_sub(timed);
        Some(p)
    }
}
