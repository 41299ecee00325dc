//! The quadrotor of docs/problem.md §1: state `\[p q v\]` (10), input `\[c ω\]` (4).

use super::{ContinuousModel, ModelError, QuadrotorRk4};
use nalgebra::{SMatrix, SVector};

/// Quadrotor state dimension.
pub const NX: usize = 10;
/// Quadrotor input dimension.
pub const NU: usize = 4;

crate::schema! {
/// Point-mass quadrotor with quaternion attitude, driven by mass-normalised thrust and body rates.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Quadrotor {
    /// Gravity `g` acting on the quadrotor (hover thrust) \[m/s²\]; finite, > 0.
    pub gravity: f64,
    /// The collective thrust produced is `thrust_scale` times the commanded one:
    /// `v̇ = k R(q) (0, 0, c) − g e_z + d` (1: nominal); finite, > 0.
    pub thrust_scale: f64,
    /// A constant external acceleration `d` on the quadrotor (force per unit mass, e.g. wind)
    /// \[m/s²\]; finite.
    pub acceleration: [f64; 3],
}
}

impl Default for Quadrotor {
    fn default() -> Self {
        Self {
            gravity: 9.81,
            thrust_scale: 1.0,
            acceleration: [0.0; 3],
        }
    }
}

impl Quadrotor {
    /// Checks the parameters' ranges (as documented on the fields).
    pub fn validate(&self) -> Result<(), ModelError> {
        use crate::param::{each, finite, positive};
        positive("gravity", self.gravity)?;
        positive("thrust_scale", self.thrust_scale)?;
        each("acceleration", &self.acceleration, finite)?;
        Ok(())
    }

    /// The MPC's discrete model: RK4 over `dt` with `substeps` sub-steps.
    pub fn discretize(self, dt: f64, substeps: usize) -> Result<QuadrotorRk4, ModelError> {
        QuadrotorRk4::new(self, dt, substeps)
    }

    /// The hover input `\[(g − d_z)/k, 0, 0, 0\]`: level, the thrust that holds the height
    /// against gravity and the vertical external acceleration (`\[g, 0, 0, 0\]` by default).
    pub fn hover_input(&self) -> SVector<f64, NU> {
        let c = (self.gravity - self.acceleration[2]) / self.thrust_scale;
        SVector::<f64, NU>::new(c, 0.0, 0.0, 0.0)
    }
}

impl ContinuousModel<NX, NU> for Quadrotor {
    #[inline]
    fn f(&self, x: &SVector<f64, NX>, u: &SVector<f64, NU>) -> SVector<f64, NX> {
        let (qw, qx, qy, qz) = (x[3], x[4], x[5], x[6]);
        let (wx, wy, wz) = (u[1], u[2], u[3]);
        // k·c is exact for k = 1 (the default results stay bit-identical).
        let c = self.thrust_scale * u[0];
        let d = &self.acceleration;
        SVector::<f64, NX>::from([
            x[7],
            x[8],
            x[9],
            0.5 * (-wx * qx - wy * qy - wz * qz),
            0.5 * (wx * qw + wz * qy - wy * qz),
            0.5 * (wy * qw - wz * qx + wx * qz),
            0.5 * (wz * qw + wy * qx - wx * qy),
            2.0 * (qw * qy + qx * qz) * c + d[0],
            2.0 * (qy * qz - qw * qx) * c + d[1],
            (qw * qw - qx * qx - qy * qy + qz * qz) * c - self.gravity + d[2],
        ])
    }

    fn jacobians(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        fx: &mut SMatrix<f64, NX, NX>,
        fu: &mut SMatrix<f64, NX, NU>,
    ) {
        let (qw, qx, qy, qz) = (x[3], x[4], x[5], x[6]);
        let (wx, wy, wz) = (u[1], u[2], u[3]);
        let (k, c) = (self.thrust_scale, self.thrust_scale * u[0]);
        *fx = SMatrix::zeros();
        *fu = SMatrix::zeros();
        for i in 0..3 {
            fx[(i, 7 + i)] = 1.0;
        }
        // q̇ = ½ Ω(ω) q
        let omega = [
            [0.0, -wx, -wy, -wz],
            [wx, 0.0, wz, -wy],
            [wy, -wz, 0.0, wx],
            [wz, wy, -wx, 0.0],
        ];
        let xi = [[-qx, -qy, -qz], [qw, -qz, qy], [qz, qw, -qx], [-qy, qx, qw]];
        for r in 0..4 {
            for j in 0..4 {
                fx[(3 + r, 3 + j)] = 0.5 * omega[r][j];
            }
            for j in 0..3 {
                fu[(3 + r, 1 + j)] = 0.5 * xi[r][j];
            }
        }
        // v̇ = k c g(q) − g e₃ + d
        let grad = gravity_direction_gradient(qw, qx, qy, qz);
        let dir = gravity_direction(qw, qx, qy, qz);
        for r in 0..3 {
            for j in 0..4 {
                fx[(7 + r, 3 + j)] = c * grad[r][j];
            }
            fu[(7 + r, 0)] = k * dir[r];
        }
    }

    fn contracted_hessian(
        &self,
        x: &SVector<f64, NX>,
        u: &SVector<f64, NU>,
        y: &SVector<f64, NX>,
        hxx: &mut SMatrix<f64, NX, NX>,
        hxu: &mut SMatrix<f64, NX, NU>,
        huu: &mut SMatrix<f64, NU, NU>,
    ) {
        let (qw, qx, qy, qz) = (x[3], x[4], x[5], x[6]);
        let (k, c) = (self.thrust_scale, self.thrust_scale * u[0]);
        *hxx = SMatrix::zeros();
        *hxu = SMatrix::zeros();
        *huu = SMatrix::zeros();
        let (a, b, cc, d) = (y[3], y[4], y[5], y[6]);
        // ∂²(y_qᵀ q̇)/∂q∂ω: columns ωx, ωy, ωz.
        let qw_block = [[b, cc, d], [-a, d, -cc], [-d, -a, b], [cc, -b, -a]];
        for r in 0..4 {
            for j in 0..3 {
                hxu[(3 + r, 1 + j)] = 0.5 * qw_block[r][j];
            }
        }
        // y_vᵀ v̇ = k c · y_vᵀ g(q): ∂²/∂q² and ∂²/∂q∂c (d is constant: no second derivative).
        let (yx, yy, yz) = (y[7], y[8], y[9]);
        let grad = gravity_direction_gradient(qw, qx, qy, qz);
        for j in 0..4 {
            hxu[(3 + j, 0)] = k * (yx * grad[0][j] + yy * grad[1][j] + yz * grad[2][j]);
        }
        // Constant Hessians of g: gx = 2(qw qy + qx qz), gy = 2(qy qz − qw qx), gz = qw²−qx²−qy²+qz².
        let s = 2.0 * c;
        let m = [
            [yz, -yy, yx, 0.0],
            [-yy, -yz, 0.0, yx],
            [yx, 0.0, -yz, yy],
            [0.0, yx, yy, yz],
        ];
        for r in 0..4 {
            for j in 0..4 {
                hxx[(3 + r, 3 + j)] = s * m[r][j];
            }
        }
    }
}

/// `g(q)`: the body z axis in the world frame (the thrust direction).
#[inline]
pub(crate) fn gravity_direction(qw: f64, qx: f64, qy: f64, qz: f64) -> [f64; 3] {
    [
        2.0 * (qw * qy + qx * qz),
        2.0 * (qy * qz - qw * qx),
        qw * qw - qx * qx - qy * qy + qz * qz,
    ]
}

/// `∂g/∂q`, rows gx, gy, gz; columns qw, qx, qy, qz.
#[inline]
fn gravity_direction_gradient(qw: f64, qx: f64, qy: f64, qz: f64) -> [[f64; 4]; 3] {
    [
        [2.0 * qy, 2.0 * qz, 2.0 * qw, 2.0 * qx],
        [-2.0 * qx, -2.0 * qw, 2.0 * qz, 2.0 * qy],
        [2.0 * qw, -2.0 * qx, -2.0 * qy, 2.0 * qz],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::tests::{fd_hessian, fd_jacobians};
    use crate::model::{DiscreteModel, StepDerivatives};

    fn sample_point(seed: u64) -> (SVector<f64, NX>, SVector<f64, NU>, SVector<f64, NX>) {
        // Small deterministic LCG: no RNG crate needed in a unit test.
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
        };
        let mut x = SVector::<f64, NX>::from_fn(|_, _| next());
        let n = x.fixed_rows::<4>(3).norm();
        let q = x.fixed_rows::<4>(3) / n;
        x.fixed_rows_mut::<4>(3).copy_from(&q);
        let u =
            SVector::<f64, NU>::new(9.0 + 5.0 * next(), 4.0 * next(), 4.0 * next(), 4.0 * next());
        let lambda = SVector::<f64, NX>::from_fn(|_, _| 50.0 * next());
        (x, u, lambda)
    }

    /// A model away from the defaults: thrust loss and a wind in every direction.
    fn perturbed() -> Quadrotor {
        Quadrotor {
            thrust_scale: 0.85,
            acceleration: [2.0, -1.5, 0.7],
            ..Default::default()
        }
    }

    #[test]
    fn continuous_jacobians_match_finite_differences() {
        for m in [Quadrotor::default(), perturbed()] {
            check_continuous(&m);
        }
    }

    fn check_continuous(m: &Quadrotor) {
        for seed in 0..5 {
            let (x, u, y) = sample_point(seed);
            let mut fx = SMatrix::zeros();
            let mut fu = SMatrix::zeros();
            m.jacobians(&x, &u, &mut fx, &mut fu);
            let eps = 1e-6;
            for j in 0..NX {
                let mut xp = x;
                let mut xm = x;
                xp[j] += eps;
                xm[j] -= eps;
                let col = (m.f(&xp, &u) - m.f(&xm, &u)) / (2.0 * eps);
                assert!((fx.column(j) - col).amax() < 1e-8, "fx column {j}");
            }
            for j in 0..NU {
                let mut up = u;
                let mut um = u;
                up[j] += eps;
                um[j] -= eps;
                let col = (m.f(&x, &up) - m.f(&x, &um)) / (2.0 * eps);
                assert!((fu.column(j) - col).amax() < 1e-8, "fu column {j}");
            }
            // Contracted Hessian against differences of yᵀ∂f.
            let (mut hxx, mut hxu, mut huu) =
                (SMatrix::zeros(), SMatrix::zeros(), SMatrix::zeros());
            m.contracted_hessian(&x, &u, &y, &mut hxx, &mut hxu, &mut huu);
            let grad = |x: &SVector<f64, NX>, u: &SVector<f64, NU>| {
                let mut fx = SMatrix::<f64, NX, NX>::zeros();
                let mut fu = SMatrix::<f64, NX, NU>::zeros();
                m.jacobians(x, u, &mut fx, &mut fu);
                (fx.transpose() * y, fu.transpose() * y)
            };
            for j in 0..NX {
                let mut xp = x;
                let mut xm = x;
                xp[j] += eps;
                xm[j] -= eps;
                let (gxp, gup) = grad(&xp, &u);
                let (gxm, gum) = grad(&xm, &u);
                assert!((hxx.column(j) - (gxp - gxm) / (2.0 * eps)).amax() < 1e-6);
                assert!((hxu.row(j).transpose() - (gup - gum) / (2.0 * eps)).amax() < 1e-6);
            }
            for j in 0..NU {
                let mut up = u;
                let mut um = u;
                up[j] += eps;
                um[j] -= eps;
                let (_, gup) = grad(&x, &up);
                let (_, gum) = grad(&x, &um);
                assert!((huu.column(j) - (gup - gum) / (2.0 * eps)).amax() < 1e-6);
            }
        }
    }

    #[test]
    fn discrete_derivatives_match_finite_differences() {
        for quad in [Quadrotor::default(), perturbed()] {
            let fast = quad.discretize(0.04, 4).unwrap();
            let generic = crate::model::Rk4::new(quad, 0.04, 4).unwrap();
            check_discrete(&fast);
            check_discrete(&generic);
        }
    }

    /// The thrust scale and the external acceleration: the public derivative check passes, the
    /// dynamics are what the fields say (against the nominal model with the thrust scaled by
    /// hand and the acceleration added), and a wrong derivative in k would be caught (the check
    /// sees the Jacobian of the nominal model as wrong for this one).
    #[test]
    fn thrust_scale_and_acceleration_enter_as_documented() {
        let quad = perturbed();
        let nominal = Quadrotor::default();
        for seed in 0..5 {
            let (x, u, lambda) = sample_point(seed);
            let c = crate::model::check_continuous_derivatives(&quad, &x, &u, &lambda);
            assert!(c.jacobian_rel < 1e-8 && c.hessian_rel < 1e-6, "{c}");
            for c in [
                crate::model::check_derivatives(
                    &quad.discretize(0.04, 4).unwrap(),
                    &x,
                    &u,
                    &lambda,
                ),
                crate::model::check_derivatives(
                    &crate::model::Rk4::new(quad, 0.04, 4).unwrap(),
                    &x,
                    &u,
                    &lambda,
                ),
            ] {
                assert!(c.jacobian_rel < 1e-7 && c.hessian_rel < 1e-6, "{c}");
                assert!(c.hessian_asymmetry < 1e-12, "{c}");
            }
            let mut scaled = u;
            scaled[0] *= 0.85;
            let mut expected = nominal.f(&x, &scaled);
            for i in 0..3 {
                expected[7 + i] += quad.acceleration[i];
            }
            assert!((quad.f(&x, &u) - expected).amax() < 1e-14);
            // The nominal model's input Jacobian (k = 1) is wrong for this model by (1 − k)·g(q).
            let (mut fx, mut fu) = (SMatrix::zeros(), SMatrix::zeros());
            nominal.jacobians(&x, &u, &mut fx, &mut fu);
            let (_, fd) = crate::model::central_jacobians(|x, u| quad.f(x, u), &x, &u, 1e-6);
            assert!((fu - fd).amax() > 0.1 * (1.0 - 0.85));
        }
        // Hover: level, with the thrust that holds the height against g − d_z.
        let hover = SVector::<f64, NX>::from([0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let dv = quad.f(&hover, &quad.hover_input());
        assert!(dv[9].abs() < 1e-14 && (dv[7] - 2.0).abs() < 1e-14);
        assert_eq!(nominal.hover_input()[0], nominal.gravity);
    }

    #[test]
    fn invalid_parameters_are_rejected_naming_the_field() {
        let path = |q: Quadrotor| match q.validate() {
            Err(ModelError::InvalidParameter(e)) => e.path,
            Ok(()) => String::new(),
        };
        assert_eq!(path(Quadrotor::default()), "");
        let bad = [
            (
                Quadrotor {
                    thrust_scale: 0.0,
                    ..Default::default()
                },
                "thrust_scale",
            ),
            (
                Quadrotor {
                    thrust_scale: f64::NAN,
                    ..Default::default()
                },
                "thrust_scale",
            ),
            (
                Quadrotor {
                    acceleration: [0.0, f64::INFINITY, 0.0],
                    ..Default::default()
                },
                "acceleration",
            ),
        ];
        for (q, field) in bad {
            assert!(path(q).starts_with(field), "{} for {field}", path(q));
            assert!(q.discretize(0.04, 4).is_err());
        }
        let mut m = Quadrotor::default().discretize(0.04, 4).unwrap();
        assert!(m
            .set_quadrotor(Quadrotor {
                thrust_scale: -1.0,
                ..Default::default()
            })
            .is_err());
        assert_eq!(*m.quadrotor(), Quadrotor::default());
        m.set_quadrotor(perturbed()).unwrap();
        assert_eq!(m, perturbed().discretize(0.04, 4).unwrap());
    }

    fn check_discrete(m: &impl DiscreteModel<NX, NU>) {
        for seed in 0..5 {
            let (x, u, lambda) = sample_point(seed);
            let mut d = StepDerivatives::default();
            let f1 = m.linearize(&x, &u, &mut d);
            let (a, b) = (d.a, d.b);
            let f2 = m.linearize_second_order(&x, &u, &lambda, &mut d);
            assert!((f1 - m.step(&x, &u)).amax() < 1e-14);
            assert!((f2 - f1).amax() < 1e-14);
            assert!((d.a - a).amax() < 1e-14 && (d.b - b).amax() < 1e-14);
            let (fa, fb) = fd_jacobians(m, &x, &u, 1e-6);
            assert!((d.a - fa).amax() < 1e-8, "A: {}", (d.a - fa).amax());
            assert!((d.b - fb).amax() < 1e-8, "B: {}", (d.b - fb).amax());
            let fh = fd_hessian(m, &x, &u, &lambda, 1e-5);
            let scale = lambda.amax();
            assert!(
                (d.hxx - fh.hxx).amax() < 1e-7 * scale,
                "Hxx {}",
                (d.hxx - fh.hxx).amax()
            );
            assert!(
                (d.hxu - fh.hxu).amax() < 1e-7 * scale,
                "Hxu {}",
                (d.hxu - fh.hxu).amax()
            );
            assert!(
                (d.huu - fh.huu).amax() < 1e-7 * scale,
                "Huu {}",
                (d.huu - fh.huu).amax()
            );
            assert!((d.hxx - d.hxx.transpose()).amax() < 1e-12);
            assert!((d.huu - d.huu.transpose()).amax() < 1e-12);
        }
    }

    #[test]
    fn quaternion_norm_is_preserved_by_the_flow() {
        // q̇ = ½Ω(ω)q with Ω skew-symmetric preserves |q| in the exact flow; RK4 keeps it to
        // integration error, so a long simulation at high rates must stay close to 1.
        let m = Quadrotor::default().discretize(0.04, 4).unwrap();
        let (mut x, _, _) = sample_point(7);
        let u = SVector::<f64, NU>::new(10.0, 3.0, -2.0, 1.5);
        for _ in 0..75 {
            x = m.step(&x, &u);
        }
        let n = x.fixed_rows::<4>(3).norm();
        assert!((n - 1.0).abs() < 1e-6, "norm {n}");
        // A wrong sign in Ω (not skew) would blow this up.
    }
}
