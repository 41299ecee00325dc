//! The damped pendulum that carries the gate (docs/problem.md §2).

use super::{rk4_step, ModelError};
use nalgebra::{Matrix2, SVector, Vector2, Vector3};

crate::schema! {
/// A damped pendulum `θ̈ = −(g/L) sin θ − (b/m) θ̇`, pivot `P`, swinging in the y–z plane.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Pendulum {
    /// Pivot position `P = [x y z]` \[m\]; finite. The gate plane is `x = pivot[0]`.
    pub pivot: [f64; 3],
    /// Cord length `L` \[m\]; finite, > 0.
    pub length: f64,
    /// Bob mass `m` \[kg\]; finite, > 0.
    pub mass: f64,
    /// Damping `b` \[kg/s\]; finite, >= 0.
    pub damping: f64,
    /// Gravity acting on the gate \[m/s²\]; finite, > 0.
    pub gravity: f64,
}
}

impl Default for Pendulum {
    fn default() -> Self {
        Self {
            pivot: [2.0, 0.0, 3.0],
            length: 2.0,
            mass: 2.0,
            damping: 0.1,
            gravity: 9.81,
        }
    }
}

impl Pendulum {
    /// Checks that the parameters describe a physical pendulum (the ranges on the fields).
    pub fn validate(&self) -> Result<(), ModelError> {
        use crate::param::{each, finite, non_negative, positive};
        each("pivot", &self.pivot, finite)?;
        positive("length", self.length)?;
        positive("mass", self.mass)?;
        non_negative("damping", self.damping)?;
        positive("gravity", self.gravity)?;
        Ok(())
    }

    /// `d/dt (θ, θ̇)`.
    pub fn f(&self, s: &Vector2<f64>) -> Vector2<f64> {
        Vector2::new(
            s[1],
            -(self.gravity / self.length) * s[0].sin() - (self.damping / self.mass) * s[1],
        )
    }

    /// One RK4 step of `dt` with `substeps` sub-steps.
    pub fn step(&self, s: &Vector2<f64>, dt: f64, substeps: usize) -> Vector2<f64> {
        rk4_step(|s: &SVector<f64, 2>| self.f(s), s, dt, substeps)
    }

    /// The Jacobian `∂ step(s) / ∂s` of [`Pendulum::step`] (the same RK4 sub-steps,
    /// differentiated stage by stage).
    pub fn step_jacobian(&self, s: &Vector2<f64>, dt: f64, substeps: usize) -> Matrix2<f64> {
        let h = dt / substeps as f64;
        let df = |s: &Vector2<f64>| {
            let a = -(self.gravity / self.length) * s[0].cos();
            Matrix2::new(0.0, 1.0, a, -self.damping / self.mass)
        };
        let (mut s, mut jac) = (*s, Matrix2::identity());
        for _ in 0..substeps {
            let k1 = self.f(&s);
            let j1 = df(&s);
            let s2 = s + k1 * (0.5 * h);
            let j2 = df(&s2) * (Matrix2::identity() + j1 * (0.5 * h));
            let k2 = self.f(&s2);
            let s3 = s + k2 * (0.5 * h);
            let j3 = df(&s3) * (Matrix2::identity() + j2 * (0.5 * h));
            let k3 = self.f(&s3);
            let s4 = s + k3 * h;
            let j4 = df(&s4) * (Matrix2::identity() + j3 * h);
            let k4 = self.f(&s4);
            jac = (Matrix2::identity() + (j1 + j2 * 2.0 + j3 * 2.0 + j4) * (h / 6.0)) * jac;
            s += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        }
        jac
    }

    /// Position of the bob (the gate centre).
    pub fn position(&self, s: &Vector2<f64>) -> Vector3<f64> {
        let (sin, cos) = s[0].sin_cos();
        Vector3::new(
            self.pivot[0],
            self.pivot[1] + self.length * sin,
            self.pivot[2] - self.length * cos,
        )
    }

    /// Velocity of the bob.
    pub fn velocity(&self, s: &Vector2<f64>) -> Vector3<f64> {
        let (sin, cos) = s[0].sin_cos();
        Vector3::new(0.0, self.length * s[1] * cos, self.length * s[1] * sin)
    }

    /// Attitude quaternion `(cos θ/2, sin θ/2, 0, 0)`: a roll by θ.
    pub fn quaternion(&self, s: &Vector2<f64>) -> [f64; 4] {
        let (sin, cos) = (0.5 * s[0]).sin_cos();
        [cos, sin, 0.0, 0.0]
    }

    /// Mechanical energy per unit mass, `½ L² θ̇² − g L cos θ` (conserved when `b = 0`).
    pub fn energy(&self, s: &Vector2<f64>) -> f64 {
        0.5 * self.length * self.length * s[1] * s[1] - self.gravity * self.length * s[0].cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undamped_energy_is_conserved_and_damping_dissipates() {
        let mut p = Pendulum {
            damping: 0.0,
            ..Default::default()
        };
        let mut s = Vector2::new(std::f64::consts::FRAC_PI_2, 0.3);
        let e0 = p.energy(&s);
        for _ in 0..1000 {
            s = p.step(&s, 0.02, 4);
        }
        assert!((p.energy(&s) - e0).abs() < 1e-8 * e0.abs().max(1.0));
        p.damping = 0.1;
        let mut s = Vector2::new(std::f64::consts::FRAC_PI_2, 0.3);
        let mut last = p.energy(&s);
        for _ in 0..200 {
            s = p.step(&s, 0.02, 4);
            let e = p.energy(&s);
            assert!(e <= last + 1e-12);
            last = e;
        }
        assert!(last < e0 - 1e-3);
    }

    #[test]
    fn step_jacobian_matches_central_differences() {
        let p = Pendulum::default();
        let s = Vector2::new(1.2, -0.7);
        let jac = p.step_jacobian(&s, 0.04, 4);
        for j in 0..2 {
            let mut e = Vector2::zeros();
            e[j] = 1e-6;
            let fd = (p.step(&(s + e), 0.04, 4) - p.step(&(s - e), 0.04, 4)) / 2e-6;
            assert!((fd - jac.column(j)).amax() < 1e-8, "{fd} vs {jac}");
        }
    }

    #[test]
    fn velocity_is_the_derivative_of_position() {
        let p = Pendulum::default();
        let s = Vector2::new(0.7, -1.1);
        let h = 1e-6;
        let sp = Vector2::new(s[0] + h * s[1], s[1]);
        let sm = Vector2::new(s[0] - h * s[1], s[1]);
        let fd = (p.position(&sp) - p.position(&sm)) / (2.0 * h);
        assert!((fd - p.velocity(&s)).amax() < 1e-8);
        assert!(p.validate().is_ok());
        assert!(Pendulum { length: 0.0, ..p }.validate().is_err());
    }
}
