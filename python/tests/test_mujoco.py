"""The MuJoCo scene of examples/python/mujoco_gate.py: it loads, its gate swings as
docs/problem.md §2's pendulum, its free joint has the conventions the example assumes, the body-
rate loop does not ring, a hover holds, and a short flight with highmpc's MPC stays near
highmpc's own closed loop. Skipped when mujoco is not installed (CI installs it)."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "python"
sys.path.insert(0, str(EXAMPLES))
import mujoco_gate as mg  # noqa: E402

import highmpc  # noqa: E402

HOVER = np.array([0.0, 0.0, 1.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
FIXED_QUAD = np.array([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
FIXED_GATE = np.array([math.pi / 2, 0.0])


@pytest.fixture(scope="module")
def scene():
    return mg.GateScene()


def test_scene_loads_with_the_documented_parameters(scene):
    m = scene.model
    assert (m.nq, m.nv, m.nu, m.na) == (8, 7, 4, 4)
    assert scene.mass == pytest.approx(0.027)
    np.testing.assert_allclose(scene.inertia, [1.395e-5, 1.436e-5, 2.173e-5])
    assert m.body_mass[m.body("gate").id] == pytest.approx(2.0)
    # the hinge damping of the pendulum model: d = b L^2
    assert m.dof_damping[scene.gate_dof] == pytest.approx(mg.GATE_DAMPING * mg.CORD**2)
    np.testing.assert_allclose(m.body_pos[m.body("gate").id], mg.PIVOT)
    # four rotors at the arm length, thrust-to-weight 2.25, a first-order lag of 0.03 s
    np.testing.assert_allclose(np.linalg.norm(scene.rotor_xy, axis=1), 0.046, rtol=1e-3)
    assert 4 * scene.f_max / (scene.mass * mg.G) == pytest.approx(2.25, rel=1e-4)
    assert scene.motor_tau == pytest.approx(0.03)
    assert sorted(np.sign(scene.rotor_yaw)) == [-1, -1, 1, 1]


@pytest.mark.parametrize("gate0", [(math.pi / 2, 0.0), (-1.0, 0.3), (0.8 * math.pi, -0.1 * math.pi)])
def test_gate_swings_as_the_pendulum_model_over_3_s(scene, gate0):
    scene.reset(HOVER, gate0)
    got = [scene.gate_state()]
    for _ in range(3000):  # 3 s of 1 ms steps; the quadrotor does not touch the gate
        scene.step(np.full(4, scene.hover_rotor_force))
        got.append(scene.gate_state())
    ref = mg.pendulum_rk4(gate0, 3.0, dt=scene.physics_dt)
    err = np.abs(np.array(got) - ref).max(axis=0)
    # measured: ≤ 5e-7 rad and ≤ 1.1e-6 rad/s (the gate's own 1e-6 kg m² inertia)
    assert err[0] < 1e-5 and err[1] < 1e-5, err
    # and it does swing (not a vacuous comparison)
    assert np.ptp(np.array(got)[:, 0]) > 0.5


def test_free_joint_velocities_are_world_linear_and_body_angular(scene):
    scene.reset(HOVER, (0.0, 0.0))
    scene.model.opt.gravity[:] = 0.0
    try:
        yaw = 0.8
        q0 = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
        d = scene.data
        d.qpos[scene.quad_qpos + 3 : scene.quad_qpos + 7] = q0
        d.qvel[scene.quad_dof : scene.quad_dof + 3] = [1.0, 0.0, 0.0]
        d.qvel[scene.quad_dof + 3 : scene.quad_dof + 6] = [0.5, 0.0, 0.0]
        d.ctrl[:] = 0.0
        d.act[:] = 0.0
        mujoco.mj_forward(scene.model, d)
        np.testing.assert_allclose(scene.body_rates(), [0.5, 0.0, 0.0], atol=1e-12)
        scene.step(np.zeros(4), 100)  # 0.1 s of a roll rate about the *body* x axis
        q = scene.quad_state()[3:7]
        e = mg.euler_zyx(q)
        # a body-frame rate keeps the yaw and rolls by 0.05 rad; a world-frame one would not
        np.testing.assert_allclose(e, [0.05, 0.0, yaw], atol=1e-6)
        # and the linear velocity is the world's: the yawed body moved along world x
        np.testing.assert_allclose(scene.quad_state()[0:3], HOVER[0:3] + [0.1, 0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(scene.quad_state()[7:10], [1.0, 0.0, 0.0], atol=1e-12)
    finally:
        scene.model.opt.gravity[:] = [0.0, 0.0, -mg.G]


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rate_loop_step_response_is_fast_and_does_not_ring(axis):
    r = mg.step_response(axis, 1.0)
    # measured: rise 0.046 s, overshoot 1.5 %, settling 0.072 s on every axis
    assert r["rise_s"] < 0.06
    assert r["overshoot"] < 0.05
    assert r["settling_s"] < 0.1
    assert abs(r["final"] - 1.0) < 0.01


def test_rate_loop_keeps_its_response_at_the_thrust_bounds():
    for c in (2.0, 20.0):
        r = mg.step_response(0, 6.0, thrust=c)
        assert r["overshoot"] < 0.05 and r["settling_s"] < 0.12, r


def test_mixer_reproduces_thrust_and_torques_and_clips():
    plant = mg.MujocoPlant()
    rate = plant.rate
    f = rate.mix(0.25, np.array([1e-4, -2e-4, 5e-5]))
    np.testing.assert_allclose(rate.A @ f, [0.25, 1e-4, -2e-4, 5e-5], atol=1e-12)
    f = rate.mix(10.0, np.array([1.0, 1.0, 1.0]))  # far beyond the rotors
    assert np.all(f >= 0.0) and np.all(f <= plant.scene.f_max)


def test_hover_holds_after_a_rate_disturbance():
    plant = mg.MujocoPlant()
    plant.reset(HOVER, (0.0, 0.0))
    sc = plant.scene
    sc.data.qvel[sc.quad_dof + 3 : sc.quad_dof + 6] = [1.0, -1.0, 0.5]  # a knock
    for _ in range(100):  # 2 s at 50 Hz
        q, _ = plant.measure()
        plant.apply(*mg.hover_command(q, HOVER[:3]), 0.02)
    q, _ = plant.measure()
    # measured: drift 4e-5 m, speed 0.002 m/s, tilt 0.001 rad
    assert np.linalg.norm(q[:3] - HOVER[:3]) < 0.02
    assert np.linalg.norm(q[7:]) < 0.02
    tilt = 2 * math.asin(min(1.0, float(np.linalg.norm(q[4:6]))))
    assert tilt < 0.01


def test_short_flight_stays_finite_and_near_highmpcs_closed_loop():
    # the fixed start of docs/problem.md §7 at t_tra = 1.25 s, counted down, for 0.6 s
    plant = mg.MujocoPlant()
    ctrl = mg.make_controller("countdown:1.25")
    plant.reset(FIXED_QUAD, FIXED_GATE)
    ctrl.reset()
    loop = highmpc.ClosedLoop(mode="high")
    loop.reset(FIXED_QUAD, FIXED_GATE)
    devs = []
    for _ in range(30):
        q, g = plant.measure()
        c, w = ctrl.act(plant.scene.t, q, g[None, :])
        assert 2.0 - 1e-9 <= c <= 20.0 + 1e-9 and np.all(np.abs(w) <= 6.0 + 1e-9)
        plant.apply(c, w, 0.02)
        loop.step(max(1.25 - loop.t, 0.0))
        q = plant.scene.quad_state()
        assert np.all(np.isfinite(q))
        devs.append(float(np.linalg.norm(q[:3] - loop.quad[:3])))
    # MuJoCo's gate is highmpc's (to 1e-6 rad), the quadrotor lags (motors, rate loop):
    # measured 0.053 m after 0.6 s
    np.testing.assert_allclose(plant.scene.gate_state(), loop.gate, atol=1e-4)
    assert max(devs) < 0.15, devs
    assert getattr(ctrl, "failures", 0) == 0


def test_statistics_match_eval():
    assert mg.wilson(0, 0) == [0.0, 1.0]
    lo, hi = mg.wilson(9, 10)
    assert lo == pytest.approx(0.5958, abs=1e-4) and hi == pytest.approx(0.9821, abs=1e-4)
    assert mg.mcnemar_exact(0, 0) == 1.0
    assert mg.mcnemar_exact(0, 5) == pytest.approx(2 / 32)
    assert mg.mcnemar_exact(1, 9) == pytest.approx(2 * 11 / 1024)


def test_bad_arguments_are_rejected():
    for bad in ("heuristic:-1", "heuristic:x", "high-search", "countdown"):
        with pytest.raises(ValueError):
            mg.parse_controller(bad)
    with pytest.raises(SystemExit):
        mg.main(["--episodes", "0"])
    with pytest.raises(SystemExit):
        mg.main(["--controller", "high-mlp"])  # needs --policy


def test_controller_names_tuning_grid_and_estimation_parts():
    assert mg.parse_controller("heuristic:tuned") == ("heuristic", None)
    assert mg.parse_controller("high-mlp+estimation") == ("high-mlp", None)
    assert mg.split_estimation("heuristic:tuned+estimation") == ("heuristic:tuned", True)
    assert mg.row_name("high-mlp+estimation") == "high-mlp + estimation"
    assert mg.row_name("heuristic:tuned", 3.5) == "heuristic:tuned (V = 3.5)"
    assert mg.parse_grid("2:6:0.5") == [2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 5.5, 6.0]
    assert mg.parse_grid("1:1.9:0.3") == [1.0, 1.3, 1.6, 1.9]
    for bad in ("2:6", "0:6:1", "6:2:1", "2:6:0", "a:b:c"):
        with pytest.raises(ValueError, match="tuning-grid"):
            mg.parse_grid(bad)
    assert mg.parse_estimate("gate, disturbance") == ["gate", "disturbance"]
    with pytest.raises(ValueError, match="estimate"):
        mg.parse_estimate("wind")
    with pytest.raises(ValueError, match="tuned first"):
        mg.make_controller("heuristic:tuned")
    assert mg.split_suffixes("high-mlp+estimation+delay:0.06") == ("high-mlp", True, 0.06)
    assert mg.split_suffixes("standard+delay:0.04") == ("standard", False, 0.04)
    assert mg.row_name("high-mlp+estimation+delay:0.06") == "high-mlp + estimation + delay 0.06 s"
    for bad in ("standard+wind", "standard+estimation+estimation", "standard+delay:x"):
        with pytest.raises(ValueError, match="controller"):
            mg.parse_controller(bad)
    with pytest.raises(SystemExit):
        mg.main(["--controller", "standard+delay:0.03"])  # not a whole number of periods
    with pytest.raises(SystemExit):
        mg.main(["--controller", "standard+estimation", "--stand-in"])


def test_tuned_rule_picks_the_most_passes_then_the_smaller_miss_then_the_smaller_v():
    grid = [2.0, 2.5, 3.0, 3.5]
    assert mg.choose_speed(grid, [30, 38, 38, 37], [0.2, 0.3, 0.2, 0.1]) == 2
    assert mg.choose_speed(grid, [30, 38, 38, 37], [0.2, 0.3, 0.3, 0.1]) == 1
    assert mg.choose_speed(grid, [0, 0, 0, 0], [float("nan")] * 4) == 0
    # the tuning starts are drawn from seeds no evaluation start uses, and differ from them
    seeds = {mg.tuning_start_seed(s, j) for s in range(3) for j in range(100)}
    assert all(x >= 2**63 for x in seeds) and len(seeds) == 300
    loop = highmpc.ClosedLoop()
    tq, _ = mg.tuning_start(0, 0, loop)
    eq, _ = mg.episode_start(0, 0, loop)
    assert not np.array_equal(tq, eq)


def test_a_tiny_tuning_flies_every_candidate_on_the_same_starts():
    base = mg.FlightJob(label="", controller="", starts=[])
    t = mg.tune_heuristic(0, [3.0, 4.0], 2, base)
    assert t["grid"] == [3.0, 4.0] and t["starts"] == 2 and len(t["passes"]) == 2
    assert t["speed"] == [3.0, 4.0][mg.choose_speed(t["grid"], t["passes"], [m if m is not None else float("nan") for m in t["median_miss_m"]])]


def test_paired_comparisons_count_the_starts_only_one_passed():
    res = {"a": [True, True, False, False], "b": [True, False, True, True], "a (highmpc sim)": [True] * 4}
    p = mg.paired(res)
    assert [(x["first"], x["second"]) for x in p] == [("a", "b"), ("a", "a (highmpc sim)")]
    assert p[0]["only_first_passed_episodes"] == [1] and p[0]["only_second_passed_episodes"] == [2, 3]
    assert p[0]["p_value"] == pytest.approx(mg.mcnemar_exact(1, 2))
    r = mg.report("a", res["a"])
    assert (r["passed"], r["episodes"], r["pass_rate"], r["failed_episodes"]) == (2, 4, 0.5, [2, 3])


def test_observation_is_closed_loops():
    loop = highmpc.ClosedLoop()
    for seed in range(5):
        q, g = loop.random_start(seed)
        loop.reset(q, g)
        np.testing.assert_allclose(mg.observation(loop.quad, loop.gate), loop.observation(), atol=1e-12)
        np.testing.assert_allclose(mg.gate_centre(loop.gate), loop.gate_position, atol=1e-12)


def test_with_an_ideal_low_level_mujoco_flies_as_highmpcs_model():
    # Motors of 2 ms, a 400 rad/s rate loop at 1 kHz and 3x the thrust: the plant is nearly the
    # paper's model, so the crossing must be highmpc's own (a check of every convention: the
    # state read from the free joint, the rates' frame, the mixer's signs, the gate's angle).
    plant = mg.ideal_low_level_plant()
    ctrl = mg.make_controller("countdown:1.25")
    got = mg.fly_episode(plant, ctrl, FIXED_QUAD, FIXED_GATE, duration=1.6, stop_after_crossing=True)["crossing"]
    want = highmpc.fly(FIXED_QUAD, FIXED_GATE, countdown=1.25)["crossing"]
    assert got is not None and got["passed"] and want["passed"]
    # measured: 1.2578 s against 1.2755 s; across −0.0076 / −0.0039 m, along 0.0000 / −0.0079 m
    assert abs(got["time"] - want["time"]) < 0.04
    assert abs(got["across"] - want["across"]) < 0.03 and abs(got["along"] - want["along"]) < 0.03


def test_rotor_drag_slows_a_horizontal_flight():
    quad = HOVER.copy()
    quad[7] = 2.0  # 2 m/s along x, level, rotors at hover
    speeds = []
    for drag in (False, True):
        plant = mg.MujocoPlant(rotor_drag=drag)
        plant.reset(quad, (0.0, 0.0))
        if drag:
            omega_sum = 4 * math.sqrt(plant.scene.hover_rotor_force / mg.KF_RAD)
            f = plant.drag_force()
            np.testing.assert_allclose(f, [-mg.DRAG_XY * omega_sum * 2.0, 0.0, 0.0], atol=1e-12)
            assert f[0] / plant.scene.mass == pytest.approx(-0.41, abs=0.01)  # 0.21 /s at 2 m/s
        plant.apply(mg.G, np.zeros(3), 0.5)
        speeds.append(plant.scene.quad_state()[7])
    assert speeds[0] == pytest.approx(2.0, abs=1e-6)
    # a ≈ −0.206 v: 2 exp(−0.206 · 0.5) = 1.80 m/s
    assert speeds[1] == pytest.approx(2.0 * math.exp(-0.206 * 0.5), abs=0.01)


@pytest.mark.skipif(not hasattr(highmpc, "Controller"), reason="highmpc.Controller not built")
def test_library_controller_flies_as_the_stand_in_and_reports_its_timing():
    # highmpc.Controller (shift by the elapsed time, the example's period 0.02 s) and the
    # example's stand-in (Mpc.solve warm + shift) command the same flight in MuJoCo: measured
    # crossings equal to 1e-14 s / m on the fixed start
    got = {}
    for stand_in in (False, True):
        ctrl = mg.make_controller("heuristic:3", stand_in=stand_in)
        assert isinstance(ctrl, mg.StandInController if stand_in else mg.LibraryController)
        ep = mg.fly_episode(mg.MujocoPlant(), ctrl, FIXED_QUAD, FIXED_GATE, stop_after_crossing=True)
        got[stand_in] = ep["crossing"]
        assert ep["failures"] == 0
        if not stand_in:
            act, solve = np.array(ep["act_ms"][1:]), np.array(ep["solve_ms"][1:])
            assert np.all(act > 0) and np.all(solve > 0) and np.median(act) >= np.median(solve)
            assert ctrl.decision is not None and ctrl.decision >= 0.0
    for k in ("time", "across", "along"):
        assert got[False][k] == pytest.approx(got[True][k], abs=1e-9)


def test_readme_mujoco_table_is_the_committed_jsons():
    # every number of README's "Fly it in your simulator" results comes from
    # docs/results/mujoco.json, printed by tools/mujoco_table.py
    import subprocess

    root = Path(__file__).resolve().parents[2]
    if not (root / "docs/results/mujoco.json").is_file():
        pytest.skip("no docs/results/mujoco.json")
    out = subprocess.run(
        [sys.executable, str(root / "tools/mujoco_table.py"), str(root / "docs/results/mujoco.json")],
        capture_output=True, text=True, check=True,
    ).stdout.strip()
    readme = (root / "README.md").read_text()
    assert out in readme


def test_merge_recomputes_the_paired_comparisons():
    base = {"seed": 0, "episodes": 4, "rotor_drag": False, "ideal_low_level": False, "mujoco_version": "x", "controller_api": "y"}
    a = dict(base, command="a", controllers=[mg.report("a", [True, True, False, False])], paired=[])
    b = dict(base, command="b", controllers=[mg.report("b", [True, False, True, True])], paired=[])
    m = mg.merge_runs([a, b], ["a.json", "b.json"])
    assert m["commands"] == ["a", "b"] and [c["name"] for c in m["controllers"]] == ["a", "b"]
    assert (m["paired"][0]["only_first_passed"], m["paired"][0]["only_second_passed"]) == (1, 2)
    with pytest.raises(SystemExit):
        mg.merge_runs([a, dict(b, seed=1)], ["a.json", "b.json"])
