//! The observation of docs/problem.md §4: `o = s_quad − s_gate`, each `s = \[p, (roll, pitch, yaw), v\]`.

use super::mpc::{GateState, State};
use crate::model::Pendulum;

/// Observation dimension.
pub const OBS_DIM: usize = 9;

/// ZYX Euler angles `(roll, pitch, yaw)` of a unit quaternion `(qw, qx, qy, qz)`.
pub fn euler_zyx(q: [f64; 4]) -> [f64; 3] {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll, pitch, yaw]
}

/// The observation: quadrotor minus gate, in position, Euler angles and velocity.
pub fn observation(pendulum: &Pendulum, quad: &State, gate: &GateState) -> [f64; OBS_DIM] {
    let pg = pendulum.position(gate);
    let vg = pendulum.velocity(gate);
    let e = euler_zyx([quad[3], quad[4], quad[5], quad[6]]);
    [
        quad[0] - pg[0],
        quad[1] - pg[1],
        quad[2] - pg[2],
        e[0] - gate[0],
        e[1],
        e[2],
        quad[7] - vg[0],
        quad[8] - vg[1],
        quad[9] - vg[2],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_angles_invert_the_zyx_quaternion() {
        for &(r, p, y) in &[(0.3, -0.2, 1.1), (-1.0, 0.5, -2.5), (0.0, 0.0, 0.0)] {
            let (cr, sr) = ((r / 2.0f64).cos(), (r / 2.0f64).sin());
            let (cp, sp) = ((p / 2.0f64).cos(), (p / 2.0f64).sin());
            let (cy, sy) = ((y / 2.0f64).cos(), (y / 2.0f64).sin());
            let q = [
                cr * cp * cy + sr * sp * sy,
                sr * cp * cy - cr * sp * sy,
                cr * sp * cy + sr * cp * sy,
                cr * cp * sy - sr * sp * cy,
            ];
            let e = euler_zyx(q);
            assert!(
                (e[0] - r).abs() < 1e-12 && (e[1] - p).abs() < 1e-12 && (e[2] - y).abs() < 1e-12
            );
        }
    }

    #[test]
    fn observation_is_zero_when_the_quadrotor_sits_on_the_gate() {
        let pend = Pendulum::default();
        let gate = GateState::new(0.4, -0.3);
        let p = pend.position(&gate);
        let v = pend.velocity(&gate);
        let q = pend.quaternion(&gate);
        let quad = State::from([p[0], p[1], p[2], q[0], q[1], q[2], q[3], v[0], v[1], v[2]]);
        let o = observation(&pend, &quad, &gate);
        assert!(o.iter().all(|v| v.abs() < 1e-12), "{o:?}");
    }
}
