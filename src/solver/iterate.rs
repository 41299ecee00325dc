//! The primal-dual iterate: the solver's own state, and the snapshot that warm starts use.

use super::bounds::{self, Bounds};
use nalgebra::SVector;

/// A primal-dual iterate: what a warm start needs. The solver keeps its current iterate (and
/// its line-search trial point) in this type, so a snapshot is a plain copy.
#[derive(Clone, Debug, PartialEq)]
pub struct Iterate<const NX: usize, const NU: usize> {
    /// States `x_0 … x_H`.
    pub x: Vec<SVector<f64, NX>>,
    /// Inputs `u_0 … u_{H−1}`.
    pub u: Vec<SVector<f64, NU>>,
    /// Dynamics multipliers (index 0 unused).
    pub lam: Vec<SVector<f64, NX>>,
    /// Lower and upper input-bound multipliers per interval.
    pub z_input: Vec<[SVector<f64, NU>; 2]>,
    /// Lower and upper state-bound multipliers per node (index 0 unused).
    pub z_state: Vec<[SVector<f64, NX>; 2]>,
    /// First node a shift held past the horizon (`usize::MAX`: none): a warm start from this
    /// iterate re-simulates the states from there.
    pub held_from: usize,
}

impl<const NX: usize, const NU: usize> Iterate<NX, NU> {
    /// All zeros on a horizon of `h` intervals (the solver's buffers before a first start).
    pub(super) fn zeros(h: usize) -> Self {
        Self {
            x: vec![SVector::zeros(); h + 1],
            u: vec![SVector::zeros(); h],
            lam: vec![SVector::zeros(); h + 1],
            z_input: vec![bounds::zero(); h],
            z_state: vec![bounds::zero(); h + 1],
            held_from: usize::MAX,
        }
    }

    /// Whether the trajectories fit a horizon of `h` intervals.
    pub(super) fn fits(&self, h: usize) -> bool {
        self.x.len() == h + 1
            && self.u.len() == h
            && self.lam.len() == h + 1
            && self.z_input.len() == h
            && self.z_state.len() == h + 1
    }

    /// Copies `other` into this iterate's buffers (no allocation; the lengths must match, see
    /// [`Iterate::fits`]).
    pub(super) fn copy_from(&mut self, other: &Self) {
        self.x.copy_from_slice(&other.x);
        self.u.copy_from_slice(&other.u);
        self.lam.copy_from_slice(&other.lam);
        self.z_input.copy_from_slice(&other.z_input);
        self.z_state.copy_from_slice(&other.z_state);
        self.held_from = other.held_from;
    }

    /// Shifts every trajectory forward by `nodes` (fractions allowed), as [`Solver::shift`]:
    /// each is linearly interpolated at `k + nodes` and held at its last value past the
    /// horizon, multipliers included.
    ///
    /// [`Solver::shift`]: super::Solver::shift
    pub fn shift(&mut self, nodes: f64) {
        if !(nodes.is_finite() && nodes > 0.0) {
            return;
        }
        shift_in_place(&mut self.x, nodes);
        shift_in_place(&mut self.u, nodes);
        if self.lam.len() > 1 {
            shift_in_place(&mut self.lam[1..], nodes);
        }
        shift_pairs(&mut self.z_input, nodes);
        if self.z_state.len() > 1 {
            shift_pairs(&mut self.z_state[1..], nodes);
        }
        self.held_from = self.held_from.min(first_held_node(self.u.len(), nodes));
    }
}

/// First node that a shift by `nodes` holds on a horizon of `h` intervals: those with
/// `k + nodes > h` have nothing to interpolate.
fn first_held_node(h: usize, nodes: f64) -> usize {
    ((h as f64 - nodes).floor() + 1.0).max(1.0) as usize
}

/// `v\[k\] ← v(k + s)` by linear interpolation (`lerp(a, b, t)`), holding the last value; in
/// place (reads only indices ≥ k, so ascending order is safe).
fn shift_interpolated<T: Copy>(v: &mut [T], s: f64, lerp: impl Fn(&T, &T, f64) -> T) {
    let n = v.len();
    if n == 0 {
        return;
    }
    let whole = s.floor() as usize;
    let frac = s - s.floor();
    for k in 0..n {
        let i = k + whole;
        v[k] = if i + 1 < n {
            lerp(&v[i], &v[i + 1], frac)
        } else {
            v[n - 1]
        };
    }
}

fn shift_in_place<const N: usize>(v: &mut [SVector<f64, N>], s: f64) {
    shift_interpolated(v, s, |a, b, t| a * (1.0 - t) + b * t);
}

fn shift_pairs<const N: usize>(v: &mut [Bounds<N>], s: f64) {
    shift_interpolated(v, s, |a, b, t| {
        [a[0] * (1.0 - t) + b[0] * t, a[1] * (1.0 - t) + b[1] * t]
    });
}
