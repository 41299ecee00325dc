"""highmpc's controllers flying the swinging gate in MuJoCo.

The plant is MuJoCo's, not highmpc's: ``mujoco_gate.xml`` (next to this file) holds a
Crazyflie-2.x-class quadrotor (mass, inertia, arm, rotor thrust and torque coefficients of
Förster 2015, cited there) with four rotor actuators and a first-order motor lag
(τ_m = 0.03 s, MuJoCo's ``filterexact`` actuator dynamics), and the gate of docs/problem.md §2
as a 2 kg body on a damped hinge (d = b L² = 0.4 N m s/rad) at the pivot (2, 0, 3). MuJoCo
integrates both (RK4, 1 ms). highmpc only sees measurements and returns commands.

The loops
---------
* **High level + MPC, 50 Hz** (every 0.02 s): ``act(t, quad[10], gates[K, 2]) -> (c, ω)``,
  the thrust per unit mass c [m/s²] and the body rates ω [rad/s] of docs/problem.md §1, from
  ``highmpc.Controller`` when the library has it, else from :class:`StandInController` here
  (``Mpc.solve`` warm, shifted by the real elapsed time, a cold retry and the last good plan on
  a failed solve; ``Policy.predict`` on the observation of docs/problem.md §4 for high-mlp).
  The quadrotor's state is read from the free joint: qpos = position, quaternion (w, x, y, z)
  body to world; qvel = the *world* linear velocity and the *body* angular velocity (MuJoCo's
  convention for free joints, checked in python/tests/test_mujoco.py), so ``[p q v]`` needs no
  conversion but the reordering; the gate's (θ, θ̇) is the hinge's qpos/qvel.
* **Body-rate loop, 500 Hz** (every 2 physics steps, :class:`RateController`), on the gyro:

      τ_cmd = J (K_p (ω_ref − ω) − K_d ω̇) + ω × J ω

  a P controller on the rate error with a derivative of the *measured* rate (the angular
  acceleration, a backward difference of the gyro; no kick on a step of ω_ref) and the gyroscopic
  feed-forward. With the motor lag 1/(τ_m s + 1) and J ω̇ = τ the loop is, per axis,

      ω / ω_ref = K_p / (τ_m s² + (1 + K_d) s + K_p)

  so K_p = ω_n² τ_m and K_d = 2 ζ ω_n τ_m − 1 place it at a natural frequency ω_n and damping
  ζ. Here ω_n = 50 rad/s (8 Hz), ζ = 0.8: **K_p = 75 s⁻¹, K_d = 1.4** on all three axes. The
  collective thrust T = c m and τ_cmd are mixed into four rotor forces (the inverse of the X
  configuration's 4 × 4 allocation matrix), desaturated (the yaw torque is cut first, then
  roll/pitch, then all four are shifted together into [0, F_max]: the torques keep priority over
  the collective, as PX4's mixer does) and clipped to [0, F_max] = [0, 0.149] N.

  Measured step response (``python mujoco_gate.py --step-response``; gravity off so that the
  quadrotor stays put, the rotors settled at the collective thrust c, a step of one body-rate
  reference, the loop as flown: motor lag, 500 Hz sampling, mixer; read on the gyro at 1 ms):

      1 rad/s, c = g, roll / pitch / yaw:  rise (10→90 %) 0.046 s, overshoot 1.5 %,
                                          settling (±2 %) 0.072 s, no rotor saturates
      6 rad/s (the model's bound), c = g:  roll the same; yaw the same (rise 0.047 s,
                                          settling 0.073 s), 6 of 150 rate steps saturate
      6 rad/s at c = 20 or c = 2:          rates the same (rise 0.046–0.047 s, overshoot
                                          1.5 %); 10–15 rate steps saturate and the mixer
                                          keeps the torques by giving up collective: at
                                          c = 20 the collective dips to 18.7 (roll step) and
                                          16.7 m/s² (yaw step), at c = 2 it rises to 3.3 and
                                          5.4 m/s² (no rotor can go below 0 N)

  The continuous second-order model above gives rise 0.049 s, overshoot 1.5 %, settling
  0.075 s: the discrete loop agrees (slightly faster: the motor filter is exact, the derivative
  a backward difference). The MPC's plan assumes the rates are reached at once: this loop is an
  effective delay of about 2ζ/ω_n = 32 ms (1.6 control steps) the paper's model does not have.

Pass test (docs/problem.md §4): the first physics step (1 ms) at which the quadrotor's x passes
the plane x = 2 from below; the position and the gate's state are interpolated within the step;
the quadrotor's offset from the gate centre in the gate's frame must lie within the 1 m × 0.5 m
opening (|across| ≤ 0.5 m, |along| ≤ 0.25 m). An episode lasts 3 s (150 control steps).

Random starts: episode ``i`` of ``--seed S`` starts at ``highmpc.ClosedLoop().random_start(S *
1_000_000 + i)``, docs/problem.md §4's distribution; the quadrotor's rotors start at hover
thrust, its body rates at zero (``random_start`` has no rates: the model has none).

Measured: ``docs/results/mujoco.json`` (seed 0, 200 starts, mujoco 4.2.0, ``highmpc.Controller``),
printed as the README's table by ``python tools/mujoco_table.py``; see README, "Fly it in your
simulator". Why MuJoCo differs from highmpc's model (measured with the stand-in controller,
which commands the same flight as ``highmpc.Controller`` to 1e-14, python/tests/test_mujoco.py):
on ordinary starts the quadrotor crosses the plane 0.06–0.08 s later than in highmpc's model
(episodes 0–2 of seed 0: 1.170 / 1.113 s, 1.726 / 1.654 s, 1.463 / 1.405 s): the motor lag and
the rate loop (together some 60 ms) delay every manoeuvre the plan assumes instantaneous. With
``--ideal-low-level`` (motors of 2 ms, a 400 rad/s rate loop, 3x the thrust) MuJoCo crosses
where highmpc's model does (0.02 s, 1 cm: python/tests/test_mujoco.py), so the conversions are
right and the gap is the low level's. Episodes stop at the first crossing (the pass test); a
recorded one (``--gif``) flies the full 3 s. Cost: about 0.5 s of wall time per MuJoCo episode
on an idle core (the MPC solve, about 1 ms, and the Python rate loop at 500 Hz).

The tuned rule and the estimators
--------------------------------
* ``--controller heuristic:tuned``: the rule t_tra = distance / V with V chosen in MuJoCo itself
  (the world it is then evaluated in): every V of ``--tuning-grid MIN:MAX:STEP`` (default
  2:6:0.5) flies the same ``--tuning-starts N`` (default 40) tuning starts, tuning start j of
  ``--seed S`` being ``ClosedLoop().random_start(2**63 + S * 1_000_000 + j)`` (seeds no
  evaluation start uses, so never one of them); the most passes wins, ties go to the smaller
  median miss over the crossings, then to the smaller V (highmpc's own rule,
  src/experiments/tuning.rs). The row is ``heuristic:tuned (V = …)``; the JSON's ``tuning``
  records the grid, each candidate's passes and median miss, the seed and the chosen V.
* ``--controller NAME+estimation`` (e.g. ``high-mlp+estimation``): the controller with
  ``highmpc.Controller``'s online estimators on, the parts of ``--estimate`` (default
  ``gate,disturbance``: the gate's angle, rate, cord length and damping from its measured angle;
  the thrust scale and a constant external acceleration from the measured state); with a
  further ``+delay:S`` (e.g. ``high-mlp+estimation+delay:0.06``) the plan starts after a known
  actuation delay of S seconds (``compensate_delay=S``: the state predicted with the inputs
  already sent). The rows are ``NAME + estimation`` and ``NAME + estimation + delay S s``; their
  ``final_estimates`` are the estimates at the end of the episodes.
  highmpc's simulator (``--native``) flies without estimators, so these rows have no native run.
* ``--jobs N`` flies the controllers (and the tuning candidates) in N processes; every
  episode is a function of its controller and its start, so the results do not depend on N
  (the timings do: the processes share the cores).

Usage::

    python examples/python/mujoco_gate.py --policy policy.safetensors --gif flight.gif
    python examples/python/mujoco_gate.py --policy policy.safetensors --episodes 200 --seed 0 --json
    python examples/python/mujoco_gate.py --controller standard --controller heuristic:3 \
        --episodes 50 --json --native        # also fly highmpc's own simulator from the same starts
    python examples/python/mujoco_gate.py --policy policy.safetensors --controller high-mlp \
        --episodes 200 --rotor-drag --json     # with rotor drag as well
    python examples/python/mujoco_gate.py --policy policy.safetensors --controller high-mlp \
        --episodes 100 --ideal-low-level --json  # motors of 2 ms, a 400 rad/s rate loop, 3x thrust
    python examples/python/mujoco_gate.py --policy policy.safetensors --controller high-mlp \
        --controller high-mlp+estimation --controller heuristic:tuned --episodes 200 --json --jobs 2
    python examples/python/mujoco_gate.py --merge a.json b.json   # runs of other controllers, one JSON
    python examples/python/mujoco_gate.py --step-response
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

# MuJoCo's offscreen renderer (only the GIF uses it) needs an OpenGL platform: EGL works
# headless where a GPU driver or Mesa's EGL is installed; without one the GIF is drawn from the
# recorded trajectory instead.
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import highmpc  # noqa: E402

SCENE = Path(__file__).resolve().with_name("mujoco_gate.xml")

G = 9.81
PIVOT = np.array([2.0, 0.0, 3.0])
CORD = 2.0
GATE_MASS = 2.0
GATE_DAMPING = 0.1  # b [kg/s] of docs/problem.md §2
HALF_WIDTH = 0.5
HALF_HEIGHT = 0.25

CONTROL_DT = 0.02  # the MPC's control period [s]
RATE_DT = 0.002  # the body-rate loop's period [s] (500 Hz)
EPISODE_S = 3.0

# Rotor drag (optional, ``MujocoPlant(rotor_drag=True)`` / ``--rotor-drag``): the force
# F_body = −diag(c_xy, c_xy, c_z) (Σ Ω_i) v_body, Ω_i the rotor speeds [rad/s] and v_body the
# velocity in the body frame, as gym-pybullet-drones applies it (BaseAviary._drag) with the
# coefficients of its assets/cf2x.urdf (drag_coeff_xy, drag_coeff_z, from Förster 2015). At hover
# (Σ Ω ≈ 6 050 rad/s) it decelerates by about 0.21 m/s² per m/s of horizontal speed.
DRAG_XY = 9.1785e-7  # [N s / m per rad/s]
DRAG_Z = 10.311e-7
KF_RPM = 3.16e-10  # N / rpm², the scene's rotor thrust coefficient
KF_RAD = KF_RPM / (2.0 * math.pi / 60.0) ** 2  # N / (rad/s)²

# The rate loop's design (see the module docstring).
RATE_NATURAL_FREQUENCY = 50.0  # ω_n [rad/s]
RATE_DAMPING = 0.8  # ζ


# --------------------------------------------------------------------------------------------
# The scene


class GateScene:
    """The MJCF scene: load, reset to a (quad, gate) state, read the states, step."""

    def __init__(self, path: os.PathLike = SCENE) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(path))
        self.data = mujoco.MjData(self.model)
        m = self.model
        hinge = m.joint("gate_hinge")
        free = m.joint("quad_free")
        self.gate_qpos = int(m.jnt_qposadr[hinge.id])
        self.gate_dof = int(m.jnt_dofadr[hinge.id])
        self.quad_qpos = int(m.jnt_qposadr[free.id])
        self.quad_dof = int(m.jnt_dofadr[free.id])
        body = m.body("quad")
        self.mass = float(m.body_mass[body.id])
        self.inertia = np.array(m.body_inertia[body.id], dtype=float)
        self.f_max = float(m.actuator_ctrlrange[0, 1])
        self.motor_tau = float(m.actuator_dynprm[0, 0])
        self.physics_dt = float(m.opt.timestep)
        self.gyro_adr = int(m.sensor_adr[m.sensor("gyro").id])
        # rotor positions (body frame) and yaw torque per newton, from the actuators' sites/gears
        self.rotor_xy = np.array([m.site_pos[m.actuator_trnid[i, 0]][:2] for i in range(m.nu)])
        self.rotor_yaw = np.array([m.actuator_gear[i, 5] for i in range(m.nu)])

    @property
    def hover_rotor_force(self) -> float:
        return self.mass * G / self.model.nu

    def reset(self, quad: Sequence[float], gate: Sequence[float]) -> None:
        """Sets the quadrotor to ``quad`` [p q v] (world velocity, zero body rates, rotors at
        hover thrust) and the gate to ``(θ, θ̇)``."""
        quad = np.asarray(quad, dtype=float)
        gate = np.asarray(gate, dtype=float)
        if quad.shape != (10,) or gate.shape != (2,):
            raise ValueError(f"quad must have shape (10,), gate (2,); got {quad.shape}, {gate.shape}")
        d = self.data
        mujoco.mj_resetData(self.model, d)
        q = quad[3:7] / np.linalg.norm(quad[3:7])
        d.qpos[self.quad_qpos : self.quad_qpos + 3] = quad[0:3]
        d.qpos[self.quad_qpos + 3 : self.quad_qpos + 7] = q
        d.qvel[self.quad_dof : self.quad_dof + 3] = quad[7:10]
        d.qvel[self.quad_dof + 3 : self.quad_dof + 6] = 0.0
        d.qpos[self.gate_qpos] = gate[0]
        d.qvel[self.gate_dof] = gate[1]
        d.act[:] = self.hover_rotor_force
        d.ctrl[:] = self.hover_rotor_force
        mujoco.mj_forward(self.model, d)

    @property
    def t(self) -> float:
        return float(self.data.time)

    def quad_state(self) -> np.ndarray:
        """[px py pz qw qx qy qz vx vy vz]: world position, body-to-world quaternion, world
        velocity (the free joint's qvel[0:3] is already in the world frame)."""
        d = self.data
        p = d.qpos[self.quad_qpos : self.quad_qpos + 7]
        v = d.qvel[self.quad_dof : self.quad_dof + 3]
        return np.concatenate([p, v]).astype(float)

    def body_rates(self) -> np.ndarray:
        """The gyro: the body-frame angular velocity (= the free joint's qvel[3:6])."""
        return np.array(self.data.sensordata[self.gyro_adr : self.gyro_adr + 3], dtype=float)

    def gate_state(self) -> np.ndarray:
        d = self.data
        return np.array([d.qpos[self.gate_qpos], d.qvel[self.gate_dof]], dtype=float)

    def rotor_forces(self) -> np.ndarray:
        """The rotors' current (lagged) thrusts [N]."""
        return np.array(self.data.act, dtype=float)

    def step(self, rotor_commands: np.ndarray, n: int = 1) -> None:
        self.data.ctrl[:] = rotor_commands
        mujoco.mj_step(self.model, self.data, nstep=n)


def gate_centre(gate: Sequence[float]) -> np.ndarray:
    th = gate[0]
    return PIVOT + CORD * np.array([0.0, math.sin(th), -math.cos(th)])


def gate_velocity(gate: Sequence[float]) -> np.ndarray:
    th, om = gate
    return CORD * om * np.array([0.0, math.cos(th), math.sin(th)])


def gate_offset(p: Sequence[float], gate: Sequence[float]) -> Tuple[float, float]:
    """The offset (across, along) of the point p from the gate centre in the gate's frame."""
    c = gate_centre(gate)
    s, co = math.sin(gate[0]), math.cos(gate[0])
    dy, dz = p[1] - c[1], p[2] - c[2]
    return co * dy + s * dz, -s * dy + co * dz


def pendulum_rk4(gate0: Sequence[float], duration: float, dt: float = 1e-3) -> np.ndarray:
    """docs/problem.md §2's pendulum θ̈ = −(g/L) sin θ − (b/m) θ̇ by RK4: (n+1, 2) states."""

    def f(x):
        return np.array([x[1], -(G / CORD) * math.sin(x[0]) - (GATE_DAMPING / GATE_MASS) * x[1]])

    n = int(round(duration / dt))
    out = np.empty((n + 1, 2))
    x = np.asarray(gate0, dtype=float)
    out[0] = x
    for k in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[k + 1] = x
    return out


# --------------------------------------------------------------------------------------------
# The body-rate loop


class RateController:
    """PD body-rate loop (P on the rate error, D on the measured angular acceleration,
    gyroscopic feed-forward) and the X mixer; see the module docstring for the design."""

    def __init__(
        self,
        scene: GateScene,
        natural_frequency: float = RATE_NATURAL_FREQUENCY,
        damping: float = RATE_DAMPING,
        dt: float = RATE_DT,
    ) -> None:
        if not (natural_frequency > 0 and damping > 0 and dt > 0):
            raise ValueError("natural_frequency, damping and dt must be > 0")
        tau = scene.motor_tau
        self.kp = natural_frequency**2 * tau
        self.kd = 2.0 * damping * natural_frequency * tau - 1.0
        if self.kd < 0:
            raise ValueError(
                f"ω_n = {natural_frequency} and ζ = {damping} need a negative K_d with τ_m = {tau}; "
                "raise ω_n or ζ"
            )
        self.dt = dt
        self.natural_frequency, self.damping = natural_frequency, damping
        self.J = scene.inertia.copy()
        self.mass = scene.mass
        self.f_max = scene.f_max
        x, y = scene.rotor_xy[:, 0], scene.rotor_xy[:, 1]
        # [T, τx, τy, τz] = A F: τx = Σ y F, τy = −Σ x F, τz = Σ k_i F
        self.A = np.vstack([np.ones(4), y, -x, scene.rotor_yaw])
        self.A_inv = np.linalg.inv(self.A)
        self.prev_rate: Optional[np.ndarray] = None

    def reset(self) -> None:
        self.prev_rate = None

    def torques(self, rate_ref: np.ndarray, rate: np.ndarray) -> np.ndarray:
        acc = np.zeros(3) if self.prev_rate is None else (rate - self.prev_rate) / self.dt
        self.prev_rate = rate.copy()
        h = self.J * rate
        gyroscopic = np.array(
            [rate[1] * h[2] - rate[2] * h[1], rate[2] * h[0] - rate[0] * h[2], rate[0] * h[1] - rate[1] * h[0]]
        )
        return self.J * (self.kp * (rate_ref - rate) - self.kd * acc) + gyroscopic

    def mix(self, thrust: float, torque: np.ndarray) -> np.ndarray:
        """Rotor forces [N] for the collective thrust [N] and the body torques [N m]: torques
        first (yaw cut before roll/pitch), then the collective shifted into [0, F_max]."""
        f_t = self.A_inv[:, 0] * thrust
        f_rp = self.A_inv[:, 1:3] @ torque[:2]
        f_y = self.A_inv[:, 3] * torque[2]
        span = lambda f: float(f.max() - f.min())  # noqa: E731
        if span(f_rp + f_y) > self.f_max:
            # cut the yaw part first, then roll/pitch, so the spread fits in [0, F_max]
            if span(f_rp) >= self.f_max:
                f_y = np.zeros(4)
                f_rp = f_rp * (self.f_max / span(f_rp))
            else:
                lo, hi = 0.0, 1.0
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (mid, hi) if span(f_rp + mid * f_y) <= self.f_max else (lo, mid)
                f_y = lo * f_y
        f = f_t + f_rp + f_y
        shift = 0.0
        if f.min() < 0.0:
            shift = -f.min()
        elif f.max() > self.f_max:
            shift = self.f_max - f.max()
        return np.clip(f + shift, 0.0, self.f_max)

    def __call__(self, thrust_per_mass: float, rate_ref: np.ndarray, rate: np.ndarray) -> np.ndarray:
        return self.mix(thrust_per_mass * self.mass, self.torques(np.asarray(rate_ref, float), rate))


# --------------------------------------------------------------------------------------------
# The plant: the scene with its rate loop, stepped one control period at a time


@dataclass
class Crossing:
    time: float
    across: float
    along: float
    passed: bool

    @property
    def miss(self) -> float:
        return math.hypot(self.across, self.along)


class MujocoPlant:
    """The scene plus its 500 Hz rate loop: ``apply(c, ω, duration)`` holds the command for
    ``duration`` seconds and watches for the first crossing of the gate plane."""

    def __init__(
        self,
        scene: Optional[GateScene] = None,
        rate_loop: Optional[RateController] = None,
        rotor_drag: bool = False,
    ):
        self.scene = scene or GateScene()
        self.rate = rate_loop or RateController(self.scene)
        self.rotor_drag = rotor_drag
        self.quad_body = self.scene.model.body("quad").id
        self.sub = int(round(self.rate.dt / self.scene.physics_dt))
        if self.sub < 1 or abs(self.sub * self.scene.physics_dt - self.rate.dt) > 1e-12:
            raise ValueError("the rate loop's period must be a multiple of the physics step")
        self.crossing: Optional[Crossing] = None

    def reset(self, quad, gate) -> None:
        self.scene.reset(quad, gate)
        self.rate.reset()
        self.crossing = None

    def drag_force(self) -> np.ndarray:
        """The rotor drag in the world frame [N] (held over one rate-loop period)."""
        sc = self.scene
        q = sc.quad_state()
        R = quat_to_matrix(q[3:7])
        omega_sum = float(np.sqrt(np.maximum(sc.rotor_forces(), 0.0) / KF_RAD).sum())
        v_body = R.T @ q[7:10]
        return R @ (-np.array([DRAG_XY, DRAG_XY, DRAG_Z]) * omega_sum * v_body)

    def measure(self) -> Tuple[np.ndarray, np.ndarray]:
        return self.scene.quad_state(), self.scene.gate_state()

    def apply(self, thrust_per_mass: float, body_rates: Sequence[float], duration: float) -> None:
        n = int(round(duration / self.rate.dt))
        w_ref = np.asarray(body_rates, dtype=float)
        sc = self.scene
        for _ in range(n):
            f = self.rate(thrust_per_mass, w_ref, sc.body_rates())
            if self.rotor_drag:
                sc.data.xfrc_applied[self.quad_body, 0:3] = self.drag_force()
            for _ in range(self.sub):
                x0, g0, t0 = sc.data.qpos[sc.quad_qpos], sc.gate_state(), sc.t
                p0 = sc.data.qpos[sc.quad_qpos : sc.quad_qpos + 3].copy()
                sc.step(f, 1)
                if self.crossing is None:
                    x1 = sc.data.qpos[sc.quad_qpos]
                    if x0 < PIVOT[0] <= x1:
                        s = (PIVOT[0] - x0) / (x1 - x0)
                        p1 = sc.data.qpos[sc.quad_qpos : sc.quad_qpos + 3]
                        p = p0 + s * (p1 - p0)
                        g = g0 + s * (sc.gate_state() - g0)
                        a, b = gate_offset(p, g)
                        self.crossing = Crossing(
                            t0 + s * sc.physics_dt, a, b, abs(a) <= HALF_WIDTH and abs(b) <= HALF_HEIGHT
                        )


# --------------------------------------------------------------------------------------------
# Controllers: act(t, quad, gates) -> (thrust per unit mass, body rates)


def euler_zyx(q: Sequence[float]) -> np.ndarray:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def observation(quad: Sequence[float], gate: Sequence[float]) -> np.ndarray:
    """docs/problem.md §4's 9-D observation (src/task/observation.rs): quadrotor minus gate in
    position, ZYX Euler angles (the gate's are (θ, 0, 0)) and velocity."""
    quad = np.asarray(quad, dtype=float)
    pg, vg = gate_centre(gate), gate_velocity(gate)
    e = euler_zyx(quad[3:7])
    return np.concatenate([quad[0:3] - pg, [e[0] - gate[0], e[1], e[2]], quad[7:10] - vg])


CONTROLLERS = (
    "high-mlp, standard, heuristic[:V] (t_tra = distance to the gate / V m/s, default 3), "
    "heuristic:tuned (V chosen by pass rate on tuning starts of its own, flown in MuJoCo: see "
    "--tuning-grid), countdown:T; any of them with the suffix +estimation (e.g. high-mlp+estimation) "
    "flies with highmpc.Controller's online estimators on (see --estimate), with +delay:S (e.g. "
    "high-mlp+estimation+delay:0.06) it plans over a known actuation delay of S s (compensate_delay=S, "
    "a whole number of 0.02 s periods)"
)
ESTIMATION_SUFFIX = "+estimation"


def split_suffixes(spec: str) -> Tuple[str, bool, Optional[float]]:
    """'high-mlp+estimation+delay:0.06' -> ('high-mlp', True, 0.06): the controller, whether
    its estimators (--estimate) are on, and the known delay [s] it compensates (or None)."""
    base, *rest = spec.split("+")
    est, delay = False, None
    for part in rest:
        if part == "estimation" and not est:
            est = True
        elif part.startswith("delay:") and delay is None:
            delay = _positive(part[len("delay:") :], spec, allow_zero=True)
        else:
            raise ValueError(f"controller {spec!r}: unknown suffix +{part} (expected +estimation and/or +delay:SECONDS, once each)")
    return base, est, delay


def split_estimation(spec: str) -> Tuple[str, bool]:
    """'high-mlp+estimation' -> ('high-mlp', True); 'high-mlp' -> ('high-mlp', False); any
    suffix (+estimation, +delay:S) counts."""
    base, est, delay = split_suffixes(spec)
    return base, est or delay is not None


def parse_controller(spec: str) -> Tuple[str, Optional[float]]:
    """'high-mlp' | 'standard' | 'heuristic[:V]' | 'heuristic:tuned' | 'countdown:T', each
    optionally + '+estimation' -> (kind, parameter); heuristic:tuned is ('heuristic', None)
    until tuned."""
    spec = split_suffixes(spec)[0]
    if spec in ("high-mlp", "standard"):
        return spec, None
    kind, _, val = spec.partition(":")
    if kind == "heuristic":
        if val == "tuned":
            return kind, None
        v = 3.0 if val == "" else _positive(val, spec)
        return kind, v
    if kind == "countdown" and val:
        return kind, _positive(val, spec, allow_zero=True)
    raise ValueError(f"unknown controller {spec!r}: one of {CONTROLLERS}")


def row_name(spec: str, tuned_speed: Optional[float] = None) -> str:
    """The controller's name in the results: 'high-mlp + estimation', 'high-mlp + estimation +
    delay 0.06 s', 'heuristic:tuned (V = 3.5)'."""
    base, est, delay = split_suffixes(spec)
    if base == "heuristic:tuned":
        base = f"heuristic:tuned (V = {tuned_speed:g})"
    return base + (" + estimation" if est else "") + (f" + delay {delay:g} s" if delay is not None else "")


def parse_estimate(text: str) -> List[str]:
    """'gate,disturbance' -> ['gate', 'disturbance'] (the parts highmpc.Controller accepts)."""
    parts = [p.strip() for p in text.split(",") if p.strip()]
    bad = [p for p in parts if p not in ("gate", "disturbance")]
    if bad or not parts:
        raise ValueError(f"--estimate {text!r}: expected a comma-separated list of gate, disturbance")
    return parts


def parse_grid(text: str) -> List[float]:
    """'MIN:MAX:STEP' -> [MIN, MIN + STEP, ..., MAX] (MAX included when on the grid)."""
    try:
        lo, hi, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise ValueError(f"--tuning-grid {text!r}: expected MIN:MAX:STEP, e.g. 2:6:0.5") from None
    if not (all(math.isfinite(x) for x in (lo, hi, step)) and 0 < lo <= hi and step > 0):
        raise ValueError(f"--tuning-grid {text!r}: expected 0 < MIN <= MAX and STEP > 0")
    n = int(math.floor((hi - lo) / step + 1e-9))
    return [round(lo + k * step, 10) for k in range(n + 1)]


def _positive(val: str, spec: str, allow_zero: bool = False) -> float:
    try:
        v = float(val)
    except ValueError:
        raise ValueError(f"controller {spec!r}: {val!r} is not a number") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"controller {spec!r}: the value must be finite and > 0")
    return v


class StandInController:
    """A stand-in for ``highmpc.Controller`` from the current API: the warm-started ``Mpc``
    shifted by the real elapsed time, the decision of the high-level policy, a cold retry and
    then the last good plan on a failed solve (hover when there is none)."""

    def __init__(self, controller: str = "standard", policy: Optional["highmpc.Policy"] = None, config=None):
        self.kind, self.param = parse_controller(controller)
        if self.kind == "high-mlp" and policy is None:
            raise ValueError("controller 'high-mlp' needs a policy (--policy FILE)")
        self.policy = policy
        self.mpc = highmpc.Mpc(config)
        self.t_max = self.mpc.max_traversal_time
        self.reset()

    def reset(self) -> None:
        self.mpc.reset()
        self.t_prev: Optional[float] = None
        self.plan_u: Optional[np.ndarray] = None
        self.plan_t = 0.0
        self.decision: Optional[float] = None
        self.status = ""
        self.solve_ms = 0.0
        self.failures = 0

    def decide(self, t: float, quad: np.ndarray, gate: np.ndarray) -> Optional[float]:
        if self.kind == "standard":
            return None
        if self.kind == "high-mlp":
            tt = float(self.policy.predict(observation(quad, gate)))
            return min(max(tt, 0.0), self.t_max) if math.isfinite(tt) else self.t_max
        if self.kind == "heuristic":
            d = float(np.linalg.norm(quad[0:3] - gate_centre(gate)))
            return min(max(d / self.param, 0.0), self.t_max)
        return min(max(self.param - t, 0.0), self.t_max)  # countdown

    def act(self, t: float, quad, gates) -> Tuple[float, np.ndarray]:
        quad = np.asarray(quad, dtype=float)
        gate = np.asarray(gates, dtype=float).reshape(-1, 2)[0]
        if self.t_prev is not None and self.mpc.has_iterate and t > self.t_prev:
            self.mpc.shift(t - self.t_prev)
        self.t_prev = t
        tt = self.decision = self.decide(t, quad, gate)
        kw = {"mode": "standard"} if tt is None else {"t_tra": tt}
        sol = self.mpc.solve(quad, gate, warm=True, **kw)
        self.solve_ms = sol.solve_ms
        if not sol.success:
            sol2 = self.mpc.solve(quad, gate, warm=False, **kw)
            self.solve_ms += sol2.solve_ms
            sol = sol2
        self.status = sol.status
        if sol.success:
            self.plan_u, self.plan_t = np.array(sol.u), t
            return float(sol.u0[0]), np.array(sol.u0[1:4])
        self.failures += 1
        self.mpc.reset()
        if self.plan_u is None:
            return G, np.zeros(3)
        k = min(int((t - self.plan_t) / self.mpc.dt), len(self.plan_u) - 1)
        return float(self.plan_u[k, 0]), np.array(self.plan_u[k, 1:4])


class LibraryController:
    """``highmpc.Controller`` (the plant-free API: ``src/task/controller.rs``,
    ``python/src/controller.rs``) behind the example's ``act``: it takes the policy file's path
    itself, shifts the plan by the time that really passed (``period=CONTROL_DT``: MuJoCo's clock
    sums 1 ms steps, so 0.02 s apart is not exactly 0.02), retries cold and falls back on a
    failed solve. ``act_ms`` is the wall time of ``Controller.act`` seen from Python (the
    conversions, the policy, the shift and the solve), next to the native ``solve_ms`` and
    ``policy_ms`` the command reports."""

    def __init__(
        self,
        controller: str,
        policy_path: Optional[str],
        config=None,
        period: Optional[float] = CONTROL_DT,
        estimate: Optional[Sequence[str]] = None,
        compensate_delay: Optional[float] = None,
    ):
        kw = {"controller": controller, "track": "single", "period": period}
        if policy_path is not None and parse_controller(controller)[0] == "high-mlp":
            kw["policy"] = str(policy_path)
        if config is not None:
            kw["config"] = config
        if estimate:
            kw["estimate"] = list(estimate)
        if compensate_delay is not None:
            kw["compensate_delay"] = compensate_delay
        self.inner = highmpc.Controller(**kw)
        self.decision: Optional[float] = None
        self.status = ""
        self.solve_ms = 0.0
        self.policy_ms = 0.0
        self.act_ms = 0.0
        self.source = ""

    @property
    def failures(self) -> int:
        """Failed solves since the last reset (the controller's own count)."""
        return int(self.inner.stats()["failures"])

    def reset(self) -> None:
        self.inner.reset()

    def estimates(self) -> Dict:
        """The estimators' latest estimates (empty when they are off): the gate's cord length
        [m] and damping [kg/s], the thrust scale and the wind [m/s²]."""
        out: Dict = {}
        g = self.inner.gate_estimate(0) if self.inner.estimation["gate"] else None
        if g is not None:
            out.update(length=g["length"], damping=g["damping"])
        d = self.inner.disturbance_estimate()
        if d is not None:
            out.update(thrust_scale=d["thrust_scale"], wind=list(d["wind"]))
        return out

    def act(self, t, quad, gates):
        quad = np.ascontiguousarray(quad, dtype=float)
        gates = np.ascontiguousarray(gates, dtype=float).reshape(-1, 2)
        t0 = time.perf_counter()
        cmd = self.inner.act(float(t), quad, gates)
        self.act_ms = (time.perf_counter() - t0) * 1e3
        d = cmd.decision
        self.decision = float(d[0]) if d else None  # [] once the gate is behind
        self.status, self.solve_ms, self.policy_ms, self.source = cmd.status, cmd.solve_ms, cmd.policy_ms, cmd.source
        return float(cmd.thrust), np.asarray(cmd.body_rates, dtype=float)


def make_controller(
    controller: str,
    policy_path: Optional[str] = None,
    config=None,
    stand_in: bool = False,
    estimate: Optional[Sequence[str]] = None,
    compensate_delay: Optional[float] = None,
):
    """``highmpc.Controller`` when the library has it (and ``stand_in`` is False), else the
    stand-in built from ``Mpc`` and ``Policy``. ``estimate`` (the estimators' parts) and
    ``compensate_delay`` [s] need ``highmpc.Controller``. ``controller`` is a resolved name
    (``heuristic:V``, not ``heuristic:tuned``; no ``+estimation`` suffix)."""
    kind, val = parse_controller(controller)
    if kind == "heuristic" and val is None:
        raise ValueError("heuristic:tuned must be tuned first (tune_heuristic) and flown as heuristic:V")
    if estimate or compensate_delay is not None:
        if stand_in or not hasattr(highmpc, "Controller"):
            raise ValueError("the estimators need highmpc.Controller (not the stand-in)")
    if not stand_in and hasattr(highmpc, "Controller"):
        return LibraryController(controller, policy_path, config, estimate=estimate, compensate_delay=compensate_delay)
    policy = highmpc.Policy.load(policy_path) if policy_path is not None else None
    return StandInController(controller, policy, config)


def hover_command(quad: np.ndarray, target: np.ndarray, kp: float = 4.0, kd: float = 3.0, k_att: float = 8.0):
    """A simple position-hold command (c, ω) for the rate loop: a PD on the position gives the
    wanted acceleration a; c = a · b3 (the body z axis); the rates turn b3 towards a/|a| with
    gain k_att [1/s] (yaw rate held at zero)."""
    p, q, v = quad[0:3], quad[3:7], quad[7:10]
    a = -kp * (p - target) - kd * v + np.array([0.0, 0.0, G])
    R = quat_to_matrix(q)
    b3 = R[:, 2]
    c = float(np.clip(a @ b3, 2.0, 20.0))
    want = a / np.linalg.norm(a)
    err_world = np.cross(b3, want)  # rotation axis × sin(angle) from b3 to want
    w = k_att * (R.T @ err_world)
    w[2] = 0.0
    return c, np.clip(w, -6.0, 6.0)


def quat_to_matrix(q: Sequence[float]) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


# --------------------------------------------------------------------------------------------
# Episodes


def fly_episode(
    plant: MujocoPlant,
    controller,
    quad0,
    gate0,
    duration: float = EPISODE_S,
    control_dt: float = CONTROL_DT,
    record: bool = False,
    stop_after_crossing: bool = False,
) -> Dict:
    """One episode in MuJoCo: every ``control_dt`` the controller acts on the measured states
    and the rate loop flies its command until the next control step."""
    plant.reset(quad0, gate0)
    controller.reset()
    steps = int(round(duration / control_dt))
    rec: Dict[str, list] = {"t": [], "quad": [], "gate": [], "command": [], "decision": [], "rotors": []}
    solve_ms, act_ms, policy_ms = [], [], []
    for _ in range(steps):
        quad, gate = plant.measure()
        t = plant.scene.t
        c, w = controller.act(t, quad, gate[None, :])
        solve_ms.append(getattr(controller, "solve_ms", 0.0))
        act_ms.append(getattr(controller, "act_ms", float("nan")))
        policy_ms.append(getattr(controller, "policy_ms", float("nan")))
        if record:
            rec["t"].append(t)
            rec["quad"].append(quad)
            rec["gate"].append(gate)
            rec["command"].append([c, *w])
            rec["decision"].append(getattr(controller, "decision", None))
            rec["rotors"].append(plant.scene.rotor_forces())
        plant.apply(c, w, control_dt)
        if not np.all(np.isfinite(plant.scene.quad_state())):
            break
        if stop_after_crossing and plant.crossing is not None:
            break
    cr = plant.crossing
    out = {
        "passed": bool(cr is not None and cr.passed),
        "crossing": None
        if cr is None
        else {"time": float(cr.time), "across": float(cr.across), "along": float(cr.along), "miss": float(cr.miss), "passed": bool(cr.passed)},
        "final_quad": plant.scene.quad_state(),
        "solve_ms_median": float(np.median(solve_ms)) if solve_ms else 0.0,
        "solve_ms": solve_ms,
        "act_ms": act_ms,
        "policy_ms": policy_ms,
        "failures": int(getattr(controller, "failures", 0)),
        "estimates": controller.estimates() if hasattr(controller, "estimates") else {},
    }
    if record:
        quad, gate = plant.measure()
        rec["t"].append(plant.scene.t)
        rec["quad"].append(quad)
        rec["gate"].append(gate)
        out["record"] = {k: (np.array(v) if k != "decision" else v) for k, v in rec.items()}
    return out


def ideal_low_level_plant(rotor_drag: bool = False) -> MujocoPlant:
    """The scene with motors of 2 ms, a 400 rad/s (ζ 0.8) rate loop at 1 kHz and 3x the rotor
    thrust: what is left is MuJoCo's rigid body and gate, nearly the paper's model."""
    sc = GateScene()
    sc.model.actuator_dynprm[:, 0] = 0.002
    sc.motor_tau = 0.002
    sc.model.actuator_ctrlrange[:, 1] *= 3
    sc.f_max *= 3
    return MujocoPlant(sc, RateController(sc, natural_frequency=400.0, damping=0.8, dt=0.001), rotor_drag=rotor_drag)


def fly_native(spec: str, quad0, gate0, policy=None) -> bool:
    """The same controller in highmpc's own simulator (the paper's model, RK4) from the same
    start: ``highmpc.fly`` for high-mlp, standard and countdown, ``ClosedLoop.step`` with the
    heuristic's decision for heuristic:V."""
    kind, val = parse_controller(spec)
    if kind == "standard":
        return bool(highmpc.fly(quad0, gate0, mode="standard")["passed"])
    if kind == "high-mlp":
        return bool(highmpc.fly(quad0, gate0, policy=policy)["passed"])
    if kind == "countdown":
        return bool(highmpc.fly(quad0, gate0, countdown=val)["passed"])
    loop = highmpc.ClosedLoop()
    loop.reset(quad0, gate0)
    t_max = loop.max_traversal_time
    for _ in range(loop.max_steps):
        d = float(np.linalg.norm(loop.quad[0:3] - loop.gate_position))
        loop.step(min(max(d / val, 0.0), t_max))
    c = loop.crossing
    return bool(c is not None and c["passed"])


def episode_start(seed: int, index: int, loop: Optional["highmpc.ClosedLoop"] = None):
    loop = loop or highmpc.ClosedLoop()
    return loop.random_start(seed * 1_000_000 + index)


# The tuning starts' own seeds: tuning start j of --seed S is random_start(TUNING_OFFSET +
# S * 1_000_000 + j). Every evaluation start is random_start(S' * 1_000_000 + i) < 2**63 (any
# S' < 9.2e12, i < 10**6), so the tuning starts never coincide with an evaluation's: a
# different ChaCha key, whatever the two seeds.
TUNING_OFFSET = 2**63


def tuning_start_seed(seed: int, index: int) -> int:
    return TUNING_OFFSET + seed * 1_000_000 + index


def tuning_start(seed: int, index: int, loop: Optional["highmpc.ClosedLoop"] = None):
    loop = loop or highmpc.ClosedLoop()
    return loop.random_start(tuning_start_seed(seed, index))


def choose_speed(grid: Sequence[float], passes: Sequence[int], median_miss: Sequence[float]) -> int:
    """The index of the tuned V: the most passes, then the smaller median miss over the
    crossings (NaN last), then the smaller V (highmpc's rule, src/experiments/tuning.rs)."""

    def key(k):
        m = median_miss[k]
        return (-passes[k], math.inf if not math.isfinite(m) else m, grid[k])

    return min(range(len(grid)), key=key)


# --------------------------------------------------------------------------------------------
# Flying one controller from a list of starts (one worker's job with --jobs)


@dataclass
class FlightJob:
    """One controller (a resolved name: ``heuristic:V``, no suffix) from ``starts``."""

    label: str
    controller: str
    starts: List[Tuple[List[float], List[float]]]
    policy: Optional[str] = None
    estimate: Optional[List[str]] = None
    compensate_delay: Optional[float] = None
    rotor_drag: bool = False
    ideal_low_level: bool = False
    stand_in: bool = False
    gif: Optional[str] = None
    quiet: bool = True
    print_single: bool = False


def run_job(job: FlightJob) -> Dict:
    """Flies ``job``: per start whether it passed and the crossing's miss [m] (None without a
    crossing), the wall time, the failed solves and the timing summary."""
    plant = ideal_low_level_plant(job.rotor_drag) if job.ideal_low_level else MujocoPlant(rotor_drag=job.rotor_drag)
    ctrl = make_controller(
        job.controller, job.policy, stand_in=job.stand_in, estimate=job.estimate, compensate_delay=job.compensate_delay
    )
    passed, misses, fails = [], [], 0
    estimates: Dict[str, List] = {}
    timing: Dict[str, List[float]] = {"act_ms": [], "solve_ms": [], "policy_ms": []}
    t0 = time.perf_counter()
    for i, (q0, g0) in enumerate(job.starts):
        rec = bool(job.gif) and i == 0
        # the pass test is the first crossing, so an episode can stop there (not when recorded)
        ep = fly_episode(plant, ctrl, np.asarray(q0), np.asarray(g0), record=rec, stop_after_crossing=not rec)
        passed.append(ep["passed"])
        misses.append(None if ep["crossing"] is None else ep["crossing"]["miss"])
        for k in timing:  # warm steps only: the first step of an episode is a cold solve
            timing[k] += ep[k][1:]
        fails += ep["failures"]
        for k, v in ep["estimates"].items():
            estimates.setdefault(k, []).append(v)
        if rec:
            method = write_gif(job.gif, ep["record"], plant.scene)
            print(f"wrote {job.gif} ({method}); passed={ep['passed']} crossing={ep['crossing']}", file=sys.stderr)
        if not job.quiet and len(job.starts) > 1 and (i + 1) % 10 == 0:
            print(f"{job.label}: {i + 1}/{len(job.starts)} episodes, {sum(passed)} passed", file=sys.stderr)
        if job.print_single:
            print(f"{job.label}: passed={ep['passed']} crossing={ep['crossing']}")
    misc = {"wall_s": time.perf_counter() - t0, "failed_solves": fails, "timing": timing_summary(timing)}
    if estimates:
        misc["final_estimates"] = estimate_summary(estimates)
    return {"passed": passed, "misses": misses, "misc": misc}


def estimate_summary(estimates: Dict[str, List]) -> Dict:
    """The estimators' last estimates of the episodes (at the crossing or at 3 s): per
    quantity the median and the 10th and 90th percentiles over the episodes."""
    out = {}
    for k, v in estimates.items():
        a = np.asarray(v, dtype=float)
        q = np.percentile(a, [10, 50, 90], axis=0)
        out[k] = {"p10": q[0].tolist(), "median": q[1].tolist(), "p90": q[2].tolist()}
    return out


def run_jobs(jobs: List[FlightJob], workers: int) -> List[Dict]:
    """``run_job`` over ``jobs``, in ``workers`` processes when more than 1 (the results do not
    depend on it: every episode is a function of its controller and its start)."""
    if workers <= 1 or len(jobs) <= 1:
        return [run_job(j) for j in jobs]
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        return pool.map(run_job, jobs, chunksize=1)


def tune_heuristic(
    seed: int, grid: Sequence[float], n_starts: int, base: FlightJob, workers: int = 1
) -> Dict:
    """heuristic:tuned's V: each candidate heuristic:V flown in MuJoCo (the plant ``base``
    describes) from the ``n_starts`` tuning starts of ``seed`` (never an evaluation start),
    chosen by :func:`choose_speed`."""
    loop = highmpc.ClosedLoop()
    starts = [tuple(np.asarray(x).tolist() for x in tuning_start(seed, j, loop)) for j in range(n_starts)]
    jobs = [
        FlightJob(**dict(base.__dict__, label=f"tuning heuristic:{v:g}", controller=f"heuristic:{v:g}", starts=starts, gif=None, print_single=False))
        for v in grid
    ]
    runs = run_jobs(jobs, workers)
    passes = [int(sum(r["passed"])) for r in runs]
    medians = []
    for r in runs:
        m = [x for x in r["misses"] if x is not None]
        medians.append(float(np.median(m)) if m else float("nan"))
    best = choose_speed(grid, passes, medians)
    return {
        "speed": float(grid[best]),
        "grid": [float(v) for v in grid],
        "passes": passes,
        "median_miss_m": [None if not math.isfinite(m) else m for m in medians],
        "starts": n_starts,
        "pass_rate": passes[best] / n_starts,
        "seed": seed,
        "start_seeds": f"ClosedLoop().random_start(2**63 + {seed} * 1_000_000 + j), j < {n_starts}",
        "rule": "the most passes, then the smaller median miss over the crossings, then the smaller V",
        "wall_s": float(sum(r["misc"]["wall_s"] for r in runs)),
    }


# --------------------------------------------------------------------------------------------
# Statistics (the same as `highmpc eval --json`)


def wilson(k: int, n: int, z: float = 1.959963984540054) -> List[float]:
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def mcnemar_exact(b: int, c: int) -> float:
    """Two-sided exact McNemar p: the binomial test of min(b, c) of b + c at 1/2."""
    n = b + c
    if n == 0:
        return 1.0
    k = min(b, c)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2.0**n
    return min(1.0, 2.0 * tail)


def report(name: str, passed: List[bool]) -> Dict:
    n, k = len(passed), int(sum(passed))
    return {
        "name": name,
        "passed": k,
        "episodes": n,
        "pass_rate": k / n if n else 0.0,
        "pass_rate_ci95": wilson(k, n),
        "failed_episodes": [i for i, p in enumerate(passed) if not p],
    }


def paired(results: Dict[str, List[bool]]) -> List[Dict]:
    """Start by start: every pair of MuJoCo controllers, and each controller against itself in
    highmpc's simulator (names ending in " (highmpc sim)")."""
    sim = " (highmpc sim)"
    names = [n for n in results if not n.endswith(sim)]
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    pairs += [(a, a + sim) for a in names if a + sim in results]
    out = []
    for a, b in pairs:
        only_a = [k for k, (x, y) in enumerate(zip(results[a], results[b])) if x and not y]
        only_b = [k for k, (x, y) in enumerate(zip(results[a], results[b])) if y and not x]
        out.append(
            {
                "first": a,
                "second": b,
                "episodes": len(results[a]),
                "only_first_passed": len(only_a),
                "only_second_passed": len(only_b),
                "p_value": mcnemar_exact(len(only_a), len(only_b)),
                "only_first_passed_episodes": only_a,
                "only_second_passed_episodes": only_b,
            }
        )
    return out


def timing_summary(timing: Dict[str, List[float]]) -> Dict:
    """Medians over the warm control steps: ``Controller.act`` timed from Python against the
    native solve (and policy) time the command reports; the ratio is the overhead of the call."""
    act = np.array(timing["act_ms"], float)
    solve = np.array(timing["solve_ms"], float)
    pol = np.array(timing["policy_ms"], float)
    out = {"steps": int(len(solve)), "solve_ms_median": float(np.median(solve)) if len(solve) else float("nan")}
    if len(act) and np.all(np.isfinite(act)):
        out.update(
            act_ms_median=float(np.median(act)),
            policy_ms_median=float(np.median(pol)),
            act_over_solve=float(np.median(act) / np.median(solve)),
            act_over_solve_plus_policy=float(np.median(act) / np.median(solve + pol)),
        )
    return out


def merge_runs(runs: List[Dict], files: Sequence[str]) -> Dict:
    """One JSON from runs of the same starts (seed, episodes, plant options) with different
    controllers: the controllers concatenated, the paired comparisons recomputed from the
    failed episodes."""
    first = runs[0]
    for r in runs[1:]:
        for k in ("seed", "episodes", "rotor_drag", "ideal_low_level", "mujoco_version", "controller_api"):
            if r.get(k) != first.get(k):
                raise SystemExit(f"--merge: the runs differ in {k}: {first.get(k)!r} and {r.get(k)!r}")
    controllers = [c for r in runs for c in r["controllers"]]
    names = [c["name"] for c in controllers]
    if len(set(names)) != len(names):
        raise SystemExit(f"--merge: a controller appears twice: {names}")
    results = {c["name"]: [i not in set(c["failed_episodes"]) for i in range(c["episodes"])] for c in controllers}
    out = {k: v for k, v in first.items() if k not in ("command", "controllers", "paired", "policy")}
    out["commands"] = [r["command"] for r in runs]
    out["merged_from"] = [Path(f).name for f in files]
    out["policy"] = next((r["policy"] for r in runs if r.get("policy")), None)
    out["controllers"] = controllers
    out["paired"] = paired(results)
    return out


# --------------------------------------------------------------------------------------------
# The rate loop's step response


def step_response(axis: int = 0, amplitude: float = 1.0, duration: float = 0.3, thrust: float = G) -> Dict:
    """At a collective thrust ``thrust`` per unit mass (default c = g, hover), a step of the body-rate reference on ``axis``: rise time (10→90 %),
    overshoot, 2 % settling time, measured on the gyro at every physics step."""
    plant = MujocoPlant()
    scene = plant.scene
    scene.model.opt.gravity[:] = 0.0  # no fall while the step runs; the rotors still start at hover
    plant.reset(np.array([0, 0, 2, 1, 0, 0, 0, 0, 0, 0.0]), np.zeros(2))
    scene.data.act[:] = thrust * scene.mass / 4  # the rotors settled at that thrust
    ref = np.zeros(3)
    ref[axis] = amplitude
    t, y = [], []
    n = int(round(duration / plant.rate.dt))
    saturated = 0
    for _ in range(n):
        f = plant.rate(thrust, ref, scene.body_rates())
        saturated += int(np.any(f <= 0.0) or np.any(f >= scene.f_max))
        for _ in range(plant.sub):
            scene.step(f, 1)
            t.append(scene.t)
            y.append(scene.body_rates()[axis])
    t, y = np.array(t), np.array(y) / amplitude
    rise = float(t[np.argmax(y >= 0.9)] - t[np.argmax(y >= 0.1)])
    outside = np.nonzero(np.abs(y - 1.0) > 0.02)[0]
    settle = float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else float("nan")
    return {
        "axis": "xyz"[axis],
        "amplitude": amplitude,
        "thrust": thrust,
        "rise_s": rise,
        "overshoot": float(max(0.0, y.max() - 1.0)),
        "settling_s": settle,
        "final": float(y[-1]),
        "saturated_rate_steps": saturated,
        "kp": plant.rate.kp,
        "kd": plant.rate.kd,
    }


# --------------------------------------------------------------------------------------------
# GIF


def write_gif(path: str, rec: Dict, scene: GateScene, fps: int = 25) -> str:
    """One episode's GIF: MuJoCo's offscreen renderer when an OpenGL platform is there, else a
    top/side view drawn from the recorded trajectory with PIL. Returns the method used."""
    from PIL import Image, ImageDraw

    ts, quads, gates = rec["t"], rec["quad"], rec["gate"]
    every = max(1, int(round(1.0 / (fps * CONTROL_DT))))
    frames = []
    method = "mujoco"
    try:
        renderer = mujoco.Renderer(scene.model, 360, 480)
        cam = mujoco.MjvCamera()
        cam.lookat[:] = [1.0, 0.0, 1.6]
        cam.distance, cam.azimuth, cam.elevation = 5.5, -150.0, -12.0
        data = mujoco.MjData(scene.model)
        for k in range(0, len(ts), every):
            data.qpos[scene.quad_qpos : scene.quad_qpos + 7] = quads[k][0:7]
            data.qpos[scene.gate_qpos] = gates[k][0]
            mujoco.mj_forward(scene.model, data)
            renderer.update_scene(data, camera=cam)
            im = Image.fromarray(renderer.render())
            ImageDraw.Draw(im).text((8, 6), f"t = {ts[k]:.2f} s", fill="white")
            frames.append(im)
    except Exception:  # no OpenGL platform: draw it
        method = "pil"
        frames = []
        W, H = 640, 320

        def to_px(u, v, ox):  # u ∈ [-3.5, 4.5] m, v ∈ [-0.5, 4] m (or y ∈ [-3, 3])
            return ox + (u + 3.5) / 8.0 * 300, H - 20 - (v + 0.5) / 4.5 * 280

        for k in range(0, len(ts), every):
            im = Image.new("RGB", (W, H), "white")
            dr = ImageDraw.Draw(im)
            dr.text((10, 5), f"side (x-z)   t = {ts[k]:.2f} s", fill="black")
            dr.text((330, 5), "y-z (y to the right), seen from -x", fill="black")
            g = gates[k]
            c = gate_centre(g)
            s, co = math.sin(g[0]), math.cos(g[0])
            corners = [c + a * np.array([0, co, s]) + b * np.array([0, -s, co]) for a, b in ((-0.5, -0.25), (0.5, -0.25), (0.5, 0.25), (-0.5, 0.25))]
            yz = [((p[1] + 3.0) / 6.0 * 300 + 330, H - 20 - (p[2] + 0.5) / 4.5 * 280) for p in corners]
            dr.polygon(yz, outline=(200, 80, 20))
            piv = ((PIVOT[1] + 3) / 6 * 300 + 330, H - 20 - (PIVOT[2] + 0.5) / 4.5 * 280)
            dr.line([piv, ((c[1] + 3) / 6 * 300 + 330, H - 20 - (c[2] + 0.5) / 4.5 * 280)], fill="gray")
            zs = [p[2] for p in corners]
            dr.line([to_px(2.0, min(zs), 10), to_px(2.0, max(zs), 10)], fill=(200, 80, 20), width=3)
            path_xz = [to_px(q[0], q[2], 10) for q in quads[: k + 1]]
            path_yz = [((q[1] + 3) / 6 * 300 + 330, H - 20 - (q[2] + 0.5) / 4.5 * 280) for q in quads[: k + 1]]
            if len(path_xz) > 1:
                dr.line(path_xz, fill="blue")
                dr.line(path_yz, fill="blue")
            for (px, py) in (path_xz[-1], path_yz[-1]):
                dr.ellipse([px - 4, py - 4, px + 4, py + 4], fill="black")
            frames.append(im)
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / fps), loop=0)
    return method


# --------------------------------------------------------------------------------------------
# Command line


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", help="MLP policy file (highmpc train's safetensors) for high-mlp")
    ap.add_argument(
        "--controller",
        action="append",
        help=f"controller (repeatable): {CONTROLLERS}; default high-mlp (with --policy), heuristic:3, standard",
    )
    ap.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    ap.add_argument("--episodes", type=int, default=1, help="random starts to fly (default 1)")
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--gif", metavar="PATH", help="write a GIF of the first episode of the first controller")
    ap.add_argument("--fixed-start", action="store_true", help="fly docs/problem.md §7's fixed start instead of random ones")
    ap.add_argument("--native", action="store_true", help="also fly highmpc's own simulator (highmpc.fly) from the same starts")
    ap.add_argument("--stand-in", action="store_true", help="use the example's stand-in even if highmpc.Controller exists")
    ap.add_argument("--rotor-drag", action="store_true", help="add rotor drag (cf2x.urdf's coefficients) to the plant")
    ap.add_argument(
        "--ideal-low-level",
        action="store_true",
        help="motors of 2 ms, a 400 rad/s rate loop at 1 kHz and 3x the rotor thrust: the low level nearly the paper's model (isolates what the motor lag and the rate loop cost)",
    )
    ap.add_argument(
        "--estimate",
        default="gate,disturbance",
        metavar="PARTS",
        help="the estimators a controller NAME+estimation runs (highmpc.Controller's estimate=): a comma-separated list of "
        "gate (the gate's angle, rate, cord length and damping from its measured angle) and disturbance (the thrust scale "
        "and a constant external acceleration from the measured state); default gate,disturbance",
    )
    ap.add_argument(
        "--tuning-grid",
        default="2:6:0.5",
        metavar="MIN:MAX:STEP",
        help="heuristic:tuned's candidate speeds V [m/s] (default 2:6:0.5)",
    )
    ap.add_argument(
        "--tuning-starts",
        type=int,
        default=40,
        metavar="N",
        help="heuristic:tuned's tuning starts per candidate (default 40): ClosedLoop().random_start(2**63 + SEED * 1_000_000 + j), "
        "seeds no evaluation start uses; flown in MuJoCo with the plant options given",
    )
    ap.add_argument("--jobs", type=int, default=1, metavar="N", help="fly the controllers (and the tuning candidates) in N processes (default 1); the results do not depend on it")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    ap.add_argument("--policy-provenance", metavar="TEXT", help="how the --policy file was made (copied into the JSON)")
    ap.add_argument(
        "--merge",
        nargs="+",
        metavar="JSON",
        help="merge the JSON of runs with the same seed and episodes (other controllers) into one, paired comparisons recomputed, and exit",
    )
    ap.add_argument("--step-response", action="store_true", help="measure the rate loop's step response and exit")
    args = ap.parse_args(argv)

    if args.merge:
        print(json.dumps(merge_runs([json.loads(Path(f).read_text()) for f in args.merge], args.merge), indent=2))
        return 0
    if args.step_response:
        rows = [step_response(a, 1.0) for a in range(3)] + [step_response(a, 6.0, thrust=c) for a in (0, 2) for c in (G, 20.0, 2.0)]
        print(json.dumps(rows, indent=2) if args.json else "\n".join(
            f"{r['axis']} step {r['amplitude']:g} rad/s at c = {r['thrust']:g}: rise {r['rise_s']:.3f} s, overshoot {100 * r['overshoot']:.1f} %, "
            f"settling {r['settling_s']:.3f} s, saturated rate steps {r['saturated_rate_steps']} (Kp {r['kp']:.1f}, Kd {r['kd']:.2f})"
            for r in rows))
        return 0
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.seed < 0:
        ap.error("--seed must be >= 0")
    if args.policy is not None and not Path(args.policy).is_file():
        ap.error(f"--policy {args.policy}: no such file")
    specs = args.controller or ((["high-mlp"] if args.policy else []) + ["heuristic:3", "standard"])
    try:
        estimate = parse_estimate(args.estimate)
        grid = parse_grid(args.tuning_grid)
    except ValueError as e:
        ap.error(str(e))
    if args.tuning_starts < 1:
        ap.error("--tuning-starts must be >= 1")
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")
    for s in specs:
        try:
            parse_controller(s)
        except ValueError as e:
            ap.error(str(e))
        base, est, delay = split_suffixes(s)
        if base == "high-mlp" and args.policy is None:
            ap.error("controller high-mlp needs --policy FILE")
        if (est or delay is not None) and args.stand_in:
            ap.error(f"controller {s}: the estimators need highmpc.Controller, not --stand-in")
        if delay is not None and abs(delay / CONTROL_DT - round(delay / CONTROL_DT)) > 1e-9:
            ap.error(f"controller {s}: the delay must be a whole number of {CONTROL_DT} s control periods")
    if len(set(specs)) != len(specs):
        ap.error(f"a controller is given twice: {specs}")
    if args.gif:
        try:
            import PIL  # noqa: F401
        except ImportError:
            ap.error("--gif needs Pillow (pip install pillow)")

    loop = highmpc.ClosedLoop()
    if args.fixed_start:
        starts = [(np.array([-1.0, 0, 2, 1, 0, 0, 0, 0, 0, 0]), np.array([math.pi / 2, 0.0]))] * args.episodes
    else:
        starts = [episode_start(args.seed, i, loop) for i in range(args.episodes)]
    plant = ideal_low_level_plant(args.rotor_drag) if args.ideal_low_level else MujocoPlant(rotor_drag=args.rotor_drag)
    policy = highmpc.Policy.load(args.policy) if args.policy else None
    base_job = FlightJob(
        label="",
        controller="",
        starts=[(np.asarray(q).tolist(), np.asarray(g).tolist()) for q, g in starts],
        policy=args.policy,
        rotor_drag=args.rotor_drag,
        ideal_low_level=args.ideal_low_level,
        stand_in=args.stand_in,
        quiet=args.quiet,
    )
    tuning = None
    if any(split_estimation(s)[0] == "heuristic:tuned" for s in specs):
        tuning = tune_heuristic(args.seed, grid, args.tuning_starts, base_job, args.jobs)
        if not args.quiet:
            print(f"heuristic:tuned: V = {tuning['speed']:g} m/s ({tuning['passes']} passes of {args.tuning_starts} on {tuning['grid']})", file=sys.stderr)
    jobs, names = [], []
    for k, spec in enumerate(specs):
        base, est, delay = split_suffixes(spec)
        resolved = f"heuristic:{tuning['speed']:g}" if base == "heuristic:tuned" else base
        name = row_name(spec, tuning["speed"] if tuning else None)
        names.append(name)
        jobs.append(
            FlightJob(
                **dict(
                    base_job.__dict__,
                    label=name,
                    controller=resolved,
                    estimate=estimate if est else None,
                    compensate_delay=delay,
                    gif=args.gif if k == 0 else None,
                    print_single=not args.json and args.episodes == 1,
                )
            )
        )
    runs = run_jobs(jobs, 1 if args.gif else args.jobs)
    results: Dict[str, List[bool]] = {}
    misc: Dict[str, Dict] = {}
    for spec, name, job, r in zip(specs, names, jobs, runs):
        results[name] = r["passed"]
        misc[name] = dict(r["misc"], controller=spec, flown_as=job.controller)
        if job.estimate or job.compensate_delay is not None:
            misc[name]["estimation"] = {"estimate": job.estimate or [], "compensate_delay": job.compensate_delay}
        if split_estimation(spec)[0] == "heuristic:tuned":
            misc[name]["tuning"] = tuning
        if args.native and not job.estimate and job.compensate_delay is None:  # highmpc's simulator flies without the estimators
            results[f"{name} (highmpc sim)"] = [fly_native(job.controller, q0, g0, policy) for q0, g0 in starts]
    out = {
        "command": shlex.join(["python", Path(sys.argv[0]).as_posix()] + list(sys.argv[1:] if argv is None else argv)),
        "plant": "mujoco " + mujoco.__version__,
        "mujoco_version": mujoco.__version__,
        "highmpc_version": getattr(highmpc, "__version__", "unknown"),
        "policy": None if args.policy is None else {"file": Path(args.policy).name, "provenance": args.policy_provenance},
        "stop_after_crossing": True,
        "scene": SCENE.name,
        "rotor_drag": args.rotor_drag,
        "ideal_low_level": args.ideal_low_level,
        "seed": args.seed,
        "episodes": args.episodes,
        "controller_api": "highmpc.Controller" if hasattr(highmpc, "Controller") and not args.stand_in else "stand-in",
        "rate_loop": {"natural_frequency": plant.rate.natural_frequency, "damping": plant.rate.damping, "kp": plant.rate.kp, "kd": plant.rate.kd, "dt": plant.rate.dt},
        "motors": {"tau_s": plant.scene.motor_tau, "f_max_n": plant.scene.f_max},
        "controllers": [dict(report(k, v), **misc.get(k, {})) for k, v in results.items()],
        "paired": paired(results),
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for r in out["controllers"]:
            lo, hi = r["pass_rate_ci95"]
            print(f"{r['name']:28s} {r['passed']:4d}/{r['episodes']:<4d} {100 * r['pass_rate']:5.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]")
        for p in out["paired"]:
            print(f"{p['first']} vs {p['second']}: only the first passed {p['only_first_passed']}, only the second {p['only_second_passed']}, exact McNemar p {p['p_value']:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
