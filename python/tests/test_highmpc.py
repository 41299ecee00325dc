"""Tests of the highmpc Python package: solver, batches, Algorithm 1, policy, closed loop,
Gymnasium environment."""

import json
import os
import struct
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import highmpc

QUAD, GATE = highmpc.fixed_start()


# --- The solver -------------------------------------------------------------------------------


def test_fixed_start_objective_is_the_regression_value():
    mpc = highmpc.Mpc(config={"solver": {"tolerance": 1e-10}})
    r = mpc.solve(QUAD, GATE, t_tra=1.25, mode="high")
    assert r.status == "converged" and r.success
    assert round(r.objective, 8) == 626.54420161
    default = highmpc.Mpc().solve(QUAD, GATE, t_tra=1.25)
    assert abs(default.objective - 626.5442029) < 1e-6


def test_solution_shapes_and_consistency():
    r = highmpc.Mpc().solve(QUAD, GATE, t_tra=1.25)
    assert r.u0.shape == (4,) and r.x.shape == (51, 10) and r.u.shape == (50, 4)
    assert r.gate.shape == (51, 2) and r.gate_position.shape == (51, 3)
    assert np.array_equal(r.u0, r.u[0])
    assert np.array_equal(r.x[0], QUAD)
    assert r.iterations > 0 and r.solve_ms > 0
    assert isinstance(r.status, str)


def test_inputs_accept_lists_and_standard_mode_needs_no_t_tra():
    mpc = highmpc.Mpc()
    a = mpc.solve(list(QUAD), list(GATE), mode="standard")
    b = mpc.solve(QUAD, GATE, t_tra=1.0, mode="standard")
    assert a.objective == b.objective


def test_quaternion_is_normalised_as_a_case_file():
    q = QUAD.copy()
    q[3] = 2.0
    assert highmpc.Mpc().solve(q, GATE, t_tra=1.25).objective == highmpc.Mpc().solve(QUAD, GATE, t_tra=1.25).objective


def test_warm_closed_loop_with_shift():
    mpc = highmpc.Mpc()
    cold = mpc.solve(QUAD, GATE, t_tra=1.25)
    assert mpc.has_iterate
    # One closed-loop step: the plan moved on by one control step, warm-started.
    mpc.shift(0.02)
    # The state the plan predicts after 0.02 s (half an interval), the gate 0.02 s on.
    x1 = 0.5 * (cold.x[0] + cold.x[1])
    g1 = 0.5 * (cold.gate[0] + cold.gate[1])
    warm = mpc.solve(x1, g1, t_tra=1.23, warm=True)
    assert warm.success
    fresh = highmpc.Mpc().solve(x1, g1, t_tra=1.23)
    assert warm.iterations < fresh.iterations
    mpc.reset()
    assert not mpc.has_iterate


def test_sensitivities_match_finite_differences_of_resolves():
    tight = {"solver": {"tolerance": 1e-10, "acceptable_tolerance": 1e-10, "max_iterations": 300}}
    mpc = highmpc.Mpc(tight)
    r = mpc.solve(QUAD, GATE, t_tra=1.25, sensitivities=["t_tra", "x0", "gate"])
    assert r.status == "converged" and set(r.sensitivity) == {"t_tra", "x0", "gate"}
    s = r.sensitivity
    assert isinstance(s["t_tra"]["objective"], float) and s["t_tra"]["u"].shape == (50, 4)
    assert s["x0"]["objective"].shape == (10,) and s["x0"]["x"].shape == (51, 10, 10)
    assert s["gate"]["u0"].shape == (4, 2)
    h = 1e-4
    plus = highmpc.Mpc(tight).solve(QUAD, GATE, t_tra=1.25 + h)
    minus = highmpc.Mpc(tight).solve(QUAD, GATE, t_tra=1.25 - h)
    fd = (plus.u - minus.u) / (2 * h)
    assert np.max(np.abs(fd - s["t_tra"]["u"])) < 1e-4 * np.max(np.abs(fd))
    assert abs((plus.objective - minus.objective) / (2 * h) - s["t_tra"]["objective"]) < 1e-4 * abs(s["t_tra"]["objective"])
    # A position component of x0 (the quaternion would be renormalised).
    q_plus, q_minus = QUAD.copy(), QUAD.copy()
    q_plus[2] += h
    q_minus[2] -= h
    plus = highmpc.Mpc(tight).solve(q_plus, GATE, t_tra=1.25)
    minus = highmpc.Mpc(tight).solve(q_minus, GATE, t_tra=1.25)
    fd = (plus.x - minus.x) / (2 * h)
    assert np.max(np.abs(fd - s["x0"]["x"][:, :, 2])) < 1e-4 * np.max(np.abs(fd))
    with pytest.raises(ValueError, match="sensitivities"):
        mpc.solve(QUAD, GATE, t_tra=1.25, sensitivities=["speed"])
    with pytest.raises(RuntimeError, match="converge"):
        highmpc.Mpc({"solver": {"max_iterations": 2}}).solve(QUAD, GATE, t_tra=1.25, sensitivities=["t_tra"])
    with pytest.raises(RuntimeError, match="High-MPC only"):
        mpc.solve(QUAD, GATE, mode="standard", sensitivities=["alpha"])
    assert mpc.solve(QUAD, GATE, t_tra=1.25).sensitivity is None


def test_batch_matches_single_solves_and_shapes():
    mpc = highmpc.Mpc()
    t = np.linspace(0.5, 2.0, 16)
    b = mpc.solve_batch(QUAD, GATE, t_tra=t, mode="high")
    assert len(b) == 16
    assert b.status.shape == (16,) and b.objective.shape == (16,) and b.u0.shape == (16, 4)
    assert b.x.shape == (16, 51, 10) and b.u.shape == (16, 50, 4) and b.iterations.shape == (16,)
    for i in (0, 7, 15):
        r = highmpc.Mpc().solve(QUAD, GATE, t_tra=t[i])
        assert r.objective == b.objective[i]
        assert np.array_equal(r.x, b.x[i])


def test_batch_does_not_depend_on_the_thread_count():
    mpc = highmpc.Mpc()
    t = np.linspace(0.5, 2.0, 64)
    one = mpc.solve_batch(QUAD, GATE, t, threads=1)
    two = mpc.solve_batch(QUAD, GATE, t, threads=2)
    default = mpc.solve_batch(QUAD, GATE, t)
    for other in (two, default):
        assert np.array_equal(one.objective, other.objective)
        assert np.array_equal(one.x, other.x) and np.array_equal(one.u, other.u)
        assert np.array_equal(one.iterations, other.iterations)
        assert list(one.status) == list(other.status)


def test_batch_under_rayon_num_threads_in_a_subprocess():
    code = (
        "import highmpc, numpy as np;"
        "q, g = highmpc.fixed_start();"
        "b = highmpc.Mpc().solve_batch(q, g, np.linspace(0.5, 2.0, 32));"
        "print(b.objective.tobytes().hex())"
    )
    out = {}
    for n in ("1", "2"):
        env = dict(os.environ, RAYON_NUM_THREADS=n)
        out[n] = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True).stdout
    assert out["1"] == out["2"] and len(out["1"]) > 100


def test_a_python_thread_runs_while_solve_batch_works():
    mpc = highmpc.Mpc()
    ticks = []
    done = threading.Event()

    def ticker():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=ticker)
    th.start()
    try:
        t0 = time.perf_counter()
        mpc.solve_batch(QUAD, GATE, np.linspace(0.5, 2.0, 256))
        t1 = time.perf_counter()
    finally:
        done.set()
        th.join()
    during = [t for t in ticks if t0 < t < t1]
    # A batch of 256 takes well over 50 ms; the ticker must have ticked all along.
    assert t1 - t0 > 0.05
    assert len(during) >= 10


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(quad=np.zeros(9)), "quad: has shape"),
        (dict(quad=np.zeros((10, 1))), "quad: has shape"),
        (dict(quad=np.r_[QUAD[:3], 0, 0, 0, 0, QUAD[7:]]), "quaternion"),
        (dict(quad=np.r_[np.nan, QUAD[1:]]), "quad: element 0 is NaN"),
        (dict(quad="abc"), "quad"),
        (dict(gate=[1.0]), "gate: has shape"),
        (dict(gate=[np.inf, 0]), "gate: element 0"),
        (dict(t_tra=-0.1), r"t_tra: is -0.1, expected seconds in \[0, 4\]"),
        (dict(t_tra=4.5), "t_tra"),
        (dict(t_tra=float("nan")), "t_tra"),
        (dict(t_tra=None), "t_tra: required"),
        (dict(mode="fast"), "mode"),
    ],
)
def test_bad_input_raises_value_error_naming_the_argument(kwargs, match):
    args = dict(quad=QUAD, gate=GATE, t_tra=1.25, mode="high")
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        highmpc.Mpc().solve(**args)


def test_bad_batch_and_config_raise_value_errors():
    mpc = highmpc.Mpc()
    with pytest.raises(ValueError, match=r"t_tra\[2\]"):
        mpc.solve_batch(QUAD, GATE, [0.5, 1.0, 9.0])
    with pytest.raises(ValueError, match="1-D"):
        mpc.solve_batch(QUAD, GATE, np.ones((2, 2)))
    with pytest.raises(ValueError, match="threads"):
        mpc.solve_batch(QUAD, GATE, [1.0], threads=0)
    with pytest.raises(ValueError, match="solver.tolerancee|tolerancee"):
        highmpc.Mpc(config={"solver": {"tolerancee": 1e-8}})
    with pytest.raises(ValueError, match="solver.tolerance"):
        highmpc.Mpc(config={"solver": {"tolerance": -1.0}})
    with pytest.raises(ValueError, match="scenari"):
        highmpc.Mpc(config={"scenari": {}})
    with pytest.raises(ValueError, match="config"):
        highmpc.Mpc(config={"solver": {"tolerance": object()}})
    with pytest.raises(OSError):
        highmpc.Mpc(config="/nonexistent/config.toml")
    with pytest.raises(ValueError, match="dt"):
        mpc.shift(-1.0)


def test_config_from_a_file_and_a_dict_agree(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[solver]\ntolerance = 1e-10\n[scenario]\nalpha = 12.0\n")
    a = highmpc.Mpc(config=str(p)).solve(QUAD, GATE, t_tra=1.2)
    b = highmpc.Mpc(config={"solver": {"tolerance": 1e-10}, "scenario": {"alpha": np.float64(12)}}).solve(QUAD, GATE, t_tra=1.2)
    assert a.objective == b.objective
    assert highmpc.Mpc(config=p).horizon == 50


# --- Algorithm 1 ------------------------------------------------------------------------------


def test_gate_search_at_the_fixed_start():
    s = highmpc.search(QUAD, GATE, seed=0, samples=30, iterations=15, beta0=3.0)
    assert abs(s.t_tra - 1.22) < 0.03
    assert s.mean_reward.shape == (15,) and s.mu.shape == (15,) and s.var.shape == (15,)
    assert s.samples.shape == (15, 30) and s.solves == 450
    assert s.traversal["high"]["yz_error_m"] < s.traversal["standard"]["yz_error_m"]
    assert s.wall_s > 0 and s.stop == "iteration_limit"


def test_gate_search_is_the_cli_search():
    # `highmpc search --json --seed 3` gives t_tra 1.227069749825161 (the CLI's regression output).
    s = highmpc.search(QUAD, GATE, seed=3)
    assert s.t_tra == 1.227069749825161
    one = highmpc.search(QUAD, GATE, seed=3, threads=1)
    assert one.t_tra == s.t_tra and np.array_equal(one.rewards, s.rewards)


def test_search_errors():
    with pytest.raises(ValueError, match="samples"):
        highmpc.search(QUAD, GATE, samples=1)
    with pytest.raises(ValueError, match="reward"):
        highmpc.search(QUAD, GATE, reward="best")
    with pytest.raises(ValueError, match="mu0"):
        highmpc.search(QUAD, GATE, mu0=-1.0)


def test_policy_search_finds_the_maximum_of_a_quadratic():
    target = np.array([1.3, -0.7])
    calls = []

    def reward(z):
        calls.append(z.shape)
        return -((z - target) ** 2).sum(axis=1)

    r = highmpc.policy_search(reward, mean0=[0.0, 0.0], cov0=np.eye(2), lower=[-5, -5], upper=[5, 5], samples=30, iterations=20, seed=1)
    assert r.mean.shape == (2,) and r.cov.shape == (2, 2)
    assert np.allclose(r.mean, target, atol=0.05)
    assert r.mean_reward.shape == (20,) and r.means.shape == (20, 2) and r.covs.shape == (20, 2, 2)
    assert r.samples.shape == (20, 30, 2) and r.rewards.shape == (20, 30)
    assert calls == [(30, 2)] * 20 and r.evaluations == 600
    # Same seed, same result; the mean reward improves.
    again = highmpc.policy_search(reward, [0.0, 0.0], np.eye(2), [-5, -5], [5, 5], samples=30, iterations=20, seed=1)
    assert np.array_equal(again.mean, r.mean)
    assert r.mean_reward[-1] > r.mean_reward[0]


def test_policy_search_clips_into_the_bounds_and_reraises_reward_errors():
    r = highmpc.policy_search(lambda z: z[:, 0], [0.0], [[1.0]], [0.0], [2.0], iterations=5)
    assert r.samples.min() >= 0.0 and r.samples.max() <= 2.0
    assert r.mean[0] > 1.5

    class Boom(Exception):
        pass

    def bad(z):
        raise Boom("from the reward")

    with pytest.raises(Boom):
        highmpc.policy_search(bad, [0.0], [[1.0]])
    with pytest.raises(ValueError, match="reward_fn"):
        highmpc.policy_search(lambda z: np.zeros(3), [0.0], [[1.0]], samples=5)
    with pytest.raises(ValueError, match="cov0"):
        highmpc.policy_search(lambda z: z[:, 0], [0.0, 0.0], [[1.0]])
    with pytest.raises(ValueError, match="cov0"):
        highmpc.policy_search(lambda z: z[:, 0], [0.0, 0.0], [[1.0, 2.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="reward_fn"):
        highmpc.policy_search(42, [0.0], [[1.0]])


# --- The policy -------------------------------------------------------------------------------


def _random_weights(seed=0):
    rng = np.random.default_rng(seed)
    w = {
        "0.weight": rng.normal(size=(32, 9)) / 3,
        "0.bias": rng.normal(size=32) / 3,
        "2.weight": rng.normal(size=(32, 32)) / 6,
        "2.bias": rng.normal(size=32) / 3,
        "4.weight": rng.normal(size=(1, 32)) / 6,
        "4.bias": rng.normal(size=1),
    }
    norm = dict(input_mean=rng.normal(size=9), input_std=rng.uniform(0.5, 2, size=9), output_mean=1.1, output_std=0.4)
    return w, norm


def _read_safetensors(path):
    data = open(path, "rb").read()
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8 : 8 + n])
    out = {}
    for name, h in header.items():
        if name == "__metadata__":
            continue
        a, b = h["data_offsets"]
        out[name] = np.frombuffer(data[8 + n + a : 8 + n + b], dtype="<f4").reshape(h["shape"])
    return out


def _numpy_forward(t, obs):
    x = ((obs.astype(np.float32) - t["input_mean"]) / t["input_std"]).astype(np.float32)
    h = np.maximum(x @ t["0.weight"].T + t["0.bias"], 0)
    h = np.maximum(h @ t["2.weight"].T + t["2.bias"], 0)
    y = h @ t["4.weight"].T + t["4.bias"]
    return (t["output_mean"] + t["output_std"] * y)[..., 0]


def test_policy_load_predict_matches_a_numpy_forward_pass(tmp_path):
    w, norm = _random_weights()
    path = tmp_path / "policy.safetensors"
    highmpc.save_policy(path, w, **norm)
    p = highmpc.Policy.load(path)
    t = _read_safetensors(path)
    obs = np.random.default_rng(1).normal(size=(100, 9))
    got = p.predict(obs)
    assert got.shape == (100,)
    np.testing.assert_allclose(got, _numpy_forward(t, obs), rtol=1e-5, atol=1e-5)
    assert p.predict(obs[3]) == got[3]
    assert isinstance(p.predict(obs[3]), float)
    np.testing.assert_array_equal(p.input_mean, t["input_mean"].astype(np.float64))
    assert np.isnan(p.predict(np.full(9, np.nan)))


def test_policy_errors(tmp_path):
    with pytest.raises(OSError):
        highmpc.Policy.load(tmp_path / "missing.safetensors")
    (tmp_path / "bad.safetensors").write_bytes(b"not a file")
    with pytest.raises(ValueError, match="safetensors"):
        highmpc.Policy.load(tmp_path / "bad.safetensors")
    w, norm = _random_weights()
    highmpc.save_policy(tmp_path / "p.safetensors", w, **norm)
    p = highmpc.Policy.load(tmp_path / "p.safetensors")
    with pytest.raises(ValueError, match="obs"):
        p.predict(np.zeros(8))
    with pytest.raises(ValueError, match="0.weight"):
        highmpc.save_policy(tmp_path / "q.safetensors", dict(w, **{"0.weight": np.zeros((9, 32))}), **norm)
    # The network is 32 wide, as every reader expects: another width is refused when written.
    w64 = dict(w, **{"0.weight": np.zeros((64, 9)), "0.bias": np.zeros(64), "2.weight": np.zeros((32, 64))})
    with pytest.raises(ValueError, match="0.weight: has 64 rows"):
        highmpc.save_policy(tmp_path / "w64.safetensors", w64, **norm)
    assert not (tmp_path / "w64.safetensors").exists()


# --- The closed loop and the environment ------------------------------------------------------


def test_closed_loop_steps_are_the_native_loop():
    # The Python-stepped loop with a countdown t_tra = max(1.2 - t, 0) is the native episode.
    native = highmpc.fly(QUAD, GATE, countdown=1.2, record_plans=True)
    loop = highmpc.ClosedLoop()
    loop.reset(QUAD, GATE)
    for k in range(loop.max_steps):
        assert np.array_equal(loop.quad, native["quad"][k])
        out = loop.step(max(1.2 - k * loop.step_size, 0.0))
        assert np.array_equal(out["input"], native["input"][k])
        assert np.array_equal(out["plan"], native["plan"][k])
        assert out["status"] == native["status"][k]
    assert np.array_equal(loop.quad, native["final_quad"])
    assert loop.crossing == native["crossing"] and native["passed"]


def test_env_with_an_mlp_policy_is_the_native_mlp_loop(tmp_path):
    w, norm = _random_weights(3)
    highmpc.save_policy(tmp_path / "p.safetensors", w, **norm)
    policy = highmpc.Policy.load(tmp_path / "p.safetensors")
    native = highmpc.fly(QUAD, GATE, policy=policy)
    env = highmpc.SwingingGateEnv()
    env.reset(options={"quad": QUAD, "gate": GATE})
    loop = env.unwrapped.loop
    for k in range(20):
        t = float(np.clip(policy.predict(loop.observation()), 0, env.t_max))
        assert t == native["t_tra"][k]
        _, _, _, _, info = env.step(np.array([t]))
        assert np.array_equal(info["input"], native["input"][k])
    # From a random start, a whole episode.
    env.reset(seed=11)
    start = (loop.quad, loop.gate)
    native = highmpc.fly(*start, policy=policy)
    inputs = []
    for k in range(loop.max_steps):
        t = float(np.clip(policy.predict(loop.observation()), 0, env.t_max))
        inputs.append(env.step(np.array([t]))[4]["input"])
    assert np.array_equal(np.array(inputs), native["input"])
    assert np.array_equal(loop.quad, native["final_quad"])


def test_gymnasium_check_env_passes():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make("highmpc/SwingingGate-v0")
    assert isinstance(env.unwrapped, highmpc.SwingingGateEnv)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(gym.make("highmpc/SwingingGate-v0", mode="standard", render_mode="rgb_array").unwrapped)


def test_env_episode_crossing_reward_and_truncation():
    env = highmpc.SwingingGateEnv(timing=True, render_mode="rgb_array")
    obs, info = env.reset(options={"quad": QUAD, "gate": GATE})
    assert obs.dtype == np.float32 and obs.shape == (9,)
    total, crossing, steps = 0.0, None, 0
    truncated = False
    while not truncated:
        obs, r, terminated, truncated, info = env.step([max(1.2 - steps * 0.02, 0.0)])
        assert not terminated and info["solve_ms"] > 0
        total += r
        steps += 1
        if info["crossing"] is not None:
            crossing = info["crossing"]
            assert r == pytest.approx(10.0 - 2.0 * crossing["miss"])
    assert steps == 150
    assert crossing is not None and crossing["passed"]
    frame = env.render()
    assert frame.shape == (540, 720, 3) and frame.dtype == np.uint8 and frame.std() > 0
    # Seeded random starts repeat.
    a, _ = env.reset(seed=7)
    b, _ = env.reset(seed=7)
    assert np.array_equal(a, b)
    with pytest.raises(ValueError):
        env.step([np.nan])


# --- Tracks of gates --------------------------------------------------------------------------


def _fixture():
    import _closed_loop_fixture as fx

    return fx, json.loads(fx.PATH.read_text())


def test_closed_loop_on_single_flies_as_the_former_single_gate_class():
    """One class for every track: on `single` it flies exactly as the former single-gate
    ClosedLoop did (state, gate, reward, crossing, observation, plan, every step of episodes
    recorded from the two-class build), whichever way the gate and the times are given."""
    fx, data = _fixture()
    assert len(data["single"]) == 5
    for ep in data["single"]:
        kw, seed, times, pseed = ep["kwargs"], ep["seed"], ep["countdown"], ep["perturbation_seed"]
        times = None if times is None else [times]
        recorded = {"sha256": ep["sha256"], "rows": ep["rows"]}
        # The former call, unchanged.
        assert fx.fly_single(highmpc.ClosedLoop(**kw), seed, times, pseed) == recorded, ep["name"]
        # Named as the one-gate track, the time as a sequence of one per gate ahead.
        lp = highmpc.ClosedLoop(track="single", **kw)
        assert lp.name == "single" and lp.n_gates == 1 and lp.gates_ahead == 1
        by_times = fx.fly_single(
            lp, seed, times, pseed,
            step=lambda lp, t: lp.step(traversal_times=None if t is None else [t]),
        )
        assert by_times == recorded, ep["name"]
        if kw.get("mode") != "standard":
            # TrackLoop on "single" is the same loop (its None would be standard MPC).
            old = dict(kw)
            alias = highmpc.TrackLoop("single", config=old.get("config"), estimate=old.get("estimate"))
            assert fx.fly_single(alias, seed, times, pseed, step=lambda lp, t: lp.step(np.array([t]))) == recorded
    # The recorded figures themselves: four passes, each rewarded 10 - 2 miss.
    crossings = [r for ep in data["single"] for r in ep["rows"] if r["crossing"]]
    assert [c["crossing"]["passed"] for c in crossings] == [True] * 4
    for c in crossings:
        assert c["reward"] == pytest.approx(10.0 - 2.0 * c["crossing"]["miss"])


def test_closed_loop_reset_takes_gate_or_gates():
    # On the one-gate track, gate (2,), gate (1, 2) and gates (1, 2) start the same episode.
    runs = []
    for how in ({"gate": GATE}, {"gate": GATE.reshape(1, 2)}, {"gates": GATE.reshape(1, 2)}):
        lp = highmpc.ClosedLoop()
        lp.reset(QUAD, **how)
        runs.append([lp.step(1.2 - 0.02 * k) for k in range(5)])
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            assert np.array_equal(a["quad"], b["quad"]) and a["reward"] == b["reward"]
    out = runs[0][-1]
    # Every key of both former classes' step dicts.
    for key in ("t", "input", "status", "success", "iterations", "solve_ms", "plan", "gate_plan",
                "crossing", "quad", "gate", "gate_position", "gates", "gate_positions",
                "next_gate", "distance", "observation", "reward", "failures"):
        assert key in out, key
    assert np.array_equal(out["gates"][0], out["gate"]) and out["observation"].shape == (9,)


def test_track_loop_is_closed_loop_on_mg2_step_for_step():
    """TrackLoop is the former name of the one class: on mg2 it and ClosedLoop(track="mg2")
    agree step for step, and both fly the episodes recorded from the former TrackLoop."""
    fx, data = _fixture()
    assert issubclass(highmpc.TrackLoop, highmpc.ClosedLoop)
    for ep in data["mg2"]:
        recorded = {"sha256": ep["sha256"], "rows": ep["rows"]}
        seed, times = ep["seed"], ep["countdowns"]
        assert fx.fly_track(highmpc.TrackLoop("mg2"), seed, times) == recorded, ep["name"]
        mode = "high" if times is not None else "standard"
        one = highmpc.ClosedLoop(track="mg2", mode=mode)
        step = lambda lp, t: lp.step(traversal_times=t)
        assert fx.fly_track(one, seed, times, step=step) == recorded, ep["name"]
    # Side by side, every value of every step.
    a, b = highmpc.TrackLoop(), highmpc.ClosedLoop(track="mg2")
    quad, gates = a.random_start(12)
    a.reset(quad, gates)
    b.reset(quad, gates=gates)
    for k in range(60):
        times = [max(1.0 - 0.02 * k, 0.0), max(1.7 - 0.02 * k, 0.0)]
        x, y = a.step(np.array(times)), b.step(traversal_times=times)
        assert x.keys() == y.keys()
        for key in x:
            if key != "solve_ms":
                assert np.array_equal(x[key], y[key]) if isinstance(x[key], np.ndarray) else x[key] == y[key], key
    assert a.crossings == b.crossings and a.next_gate == b.next_gate


def test_closed_loop_argument_errors(tmp_path):
    single, mg2 = highmpc.ClosedLoop(), highmpc.ClosedLoop(track="mg2")
    with pytest.raises(RuntimeError, match="step: called before reset"):
        mg2.step(traversal_times=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"track: unknown track `no-such-track`: expected a built-in track \(single, mg2\)"):
        highmpc.ClosedLoop(track="no-such-track")
    # The configuration stays the first positional argument (as before tracks); the track is
    # by name only.
    cfg = tmp_path / "config.toml"
    cfg.write_text("[solver]\ntolerance = 1e-8\n")
    assert highmpc.ClosedLoop(str(cfg)).name == "single"
    assert highmpc.ClosedLoop(config=str(cfg)).name == "single"
    with pytest.raises(TypeError):
        highmpc.ClosedLoop(str(cfg), "high", None, None, "mg2")
    quad, gates = mg2.random_start(3)
    assert gates.shape == (2, 2) and single.random_start(3)[1].shape == (2,)
    with pytest.raises(ValueError, match=r"gate, gates: both given, expected one"):
        mg2.reset(quad, gates, gates=gates)
    with pytest.raises(ValueError, match=r"gate, gates: neither given"):
        mg2.reset(quad)
    with pytest.raises(ValueError, match=r"gates: has shape \[2\], expected \(2, 2\)"):
        mg2.reset(quad, gates=gates[0])
    with pytest.raises(ValueError, match=r"gate: has shape \[3\], expected \(2,\)"):
        single.reset(QUAD, np.zeros(3))
    with pytest.raises(ValueError, match=r"gate: element 1 is NaN, expected a finite number"):
        single.reset(QUAD, [0.1, np.nan])
    mg2.reset(quad, gates=gates)
    single.reset(QUAD, GATE)
    with pytest.raises(ValueError, match=r"t_tra: is 1, one traversal time; track mg2 has 2 gates ahead, expected traversal_times=\(2,\)"):
        mg2.step(1.0)
    with pytest.raises(ValueError, match=r"t_tra, traversal_times: both given"):
        single.step(1.0, traversal_times=[1.0])
    with pytest.raises(ValueError, match=r"t_tra, traversal_times: neither given, expected t_tra"):
        single.step()
    with pytest.raises(ValueError, match=r"neither given, expected traversal_times \(2 seconds"):
        mg2.step()
    with pytest.raises(ValueError, match=r"traversal_times: has shape \[1\], expected \(2,\)"):
        mg2.step(traversal_times=[1.0])
    with pytest.raises(ValueError, match=r"traversal_times: contains 99"):
        mg2.step(np.array([1.0, 99.0]))
    with pytest.raises(ValueError, match=r"t_tra: is 9, expected seconds in \[0, "):
        single.step(9.0)
    with pytest.raises(ValueError, match=r"t_tra: is NaN"):
        single.step(float("nan"))
    with pytest.raises(ValueError, match='mode: is "fast", expected "high" or "standard"'):
        highmpc.ClosedLoop(mode="fast")
    with pytest.raises(ValueError, match=r"render_rgb: track mg2 has 2 gates, expected a track of one pendulum gate"):
        mg2.render_rgb()
    with pytest.raises(ValueError, match=r"render_mode: gate_geometry: track mg2 has 2 gates"):
        highmpc.GateTrackEnv(render_mode="rgb_array")
    # Nothing was stepped by the refused calls.
    assert single.steps_taken == 0 and mg2.steps_taken == 0
    # A mode="standard" loop ignores the times; TrackLoop's None is standard MPC.
    std = highmpc.ClosedLoop(mode="standard")
    std.reset(QUAD, GATE)
    assert std.mode == "standard" and std.step(99.0)["status"] and std.steps_taken == 1
    alias = highmpc.TrackLoop()
    assert alias.mode is None and alias.name == "mg2"
    alias.reset(quad, gates)
    assert alias.step()["next_gate"] == 0


def test_gate_track_env_episode_rewards_gate_by_gate():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make("highmpc/GateTrack-v0")
    assert isinstance(env.unwrapped, highmpc.GateTrackEnv)
    assert env.action_space.shape == (2,) and env.observation_space.shape == (18,)
    check_env(env.unwrapped, skip_render_check=True)
    env = highmpc.GateTrackEnv(mode="standard")
    obs, info = env.reset(seed=5)
    assert obs.shape == (18,) and obs.dtype == np.float32
    assert info["gates"].shape == (2, 2) and info["next_gate"] == 0
    rewards, crossings, truncated = [], [], False
    while not truncated:
        before = info["next_gate"] if "next_gate" in info else 0
        obs, r, terminated, truncated, info = env.step(np.zeros(2))
        assert not terminated
        rewards.append(r)
        c = info["crossing"]
        if c is not None:
            crossings.append(c)
            assert c["gate"] == before and info["next_gate"] == before + 1
            assert r == pytest.approx((10.0 if c["passed"] else 0.0) - 2.0 * min(c["miss"], 5.0))
        elif info["next_gate"] < 2:
            assert r == pytest.approx(-env.unwrapped.loop.step_size * info["distance"])
    assert len(rewards) == env.unwrapped.loop.max_steps and len(crossings) >= 1
    assert [c["gate"] for c in crossings] == list(range(len(crossings)))
    assert info["crossings"][: len(crossings)] == crossings
    # A seeded episode repeats; a bad action is a ValueError.
    env = highmpc.GateTrackEnv()
    runs = []
    for _ in range(2):
        obs, _ = env.reset(seed=9)
        trace = [obs]
        for _ in range(10):
            trace.append(env.step(np.array([0.8, 1.6], dtype=np.float32))[0])
        runs.append(np.array(trace))
    assert np.array_equal(runs[0], runs[1])
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([1.0]))
    with pytest.raises(ValueError, match="action"):
        env.step(np.array([np.nan, 1.0]))
    with pytest.raises(ValueError, match="render_mode"):
        highmpc.SwingingGateEnv(track="mg2", render_mode="rgb_array")
    # The swinging gate named as the one-gate track renders as the default does.
    env = highmpc.SwingingGateEnv(track="single", render_mode="rgb_array")
    env.reset(seed=1)
    env.step([1.0])
    assert env.render().shape == (540, 720, 3)


# ---------------------------------------------------------------------------------------------
# Controller: the plant-free controller.
# ---------------------------------------------------------------------------------------------


def test_controller_fed_the_loops_states_commands_what_the_loop_applies():
    """The loop is a plant plus this controller: fed the plant's states at the loop's times,
    a Controller commands the very inputs the loop applied, bit for bit."""
    lp = highmpc.TrackLoop(track="single")
    quad, gates = lp.random_start(3)
    lp.reset(quad, gates)
    ctrl = highmpc.Controller(controller="standard", track="single", period=lp.step_size)
    q, g = np.array(quad), np.array(gates)
    for _ in range(40):
        cmd = ctrl.act(lp.t, q, g)
        step = lp.step(None)
        np.testing.assert_array_equal(cmd.input, step["input"])
        assert cmd.status == step["status"]
        q, g = step["quad"], step["gates"]
    assert cmd.collective_thrust(0.027) == pytest.approx(cmd.thrust * 0.027)
    np.testing.assert_array_equal(cmd.body_rates, cmd.input[1:])
    assert cmd.decision is None and cmd.source == "solution"
    assert ctrl.stats()["steps"] == 40


def test_controller_flies_a_countdown_and_rejects_bad_input():
    quad, gate = highmpc.fixed_start()
    ctrl = highmpc.Controller(controller="countdown:1.25")
    cmd = ctrl.act(0.0, quad, gate)
    assert cmd.success and cmd.decision == [1.25]
    cmd = ctrl.act(0.25, quad, gate)
    assert cmd.decision == pytest.approx([1.0])
    with pytest.raises(ValueError, match="gates"):
        ctrl.act(0.3, quad, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="before the previous"):
        ctrl.act(0.1, quad, gate)
    with pytest.raises(ValueError, match="controller"):
        highmpc.Controller(controller="sideways")
    with pytest.raises(ValueError, match="policy"):
        highmpc.Controller(controller="high-mlp")
    with pytest.raises(ValueError, match="countdown"):
        highmpc.Controller(controller="countdown:1", track="mg2")
    ctrl.reset()
    assert ctrl.act(0.0, quad, gate).decision == [1.25]


def test_controller_act_with_alpha_weighs_with_that_alpha():
    """A step's own α reaches the MPC: the command equals that of a controller whose
    configuration has that α, and differs from the configured α's."""
    quad, gate = highmpc.fixed_start()
    cfg40 = {"scenario": {"alpha": 40.0}}
    decided = highmpc.Controller(controller="standard").act_with(0.0, quad, gate, [1.1], alpha=40.0)
    same = highmpc.Controller(controller="standard", config=cfg40).act_with(0.0, quad, gate, [1.1])
    own = highmpc.Controller(controller="standard").act_with(0.0, quad, gate, [1.1])
    np.testing.assert_array_equal(decided.input, same.input)
    assert np.abs(decided.input - own.input).max() > 1e-6
    assert decided.alpha == 40.0 and own.alpha is None and same.alpha is None
    ctrl = highmpc.Controller(controller="standard")
    with pytest.raises(ValueError, match="alpha"):
        ctrl.act_with(0.0, quad, gate, [1.1], alpha=0.0)
    with pytest.raises(ValueError, match="alpha"):
        ctrl.act_with(0.0, quad, gate, None, alpha=40.0)


# --- Controller: the online estimators ------------------------------------------------------


def test_controller_with_estimation_off_commands_the_default_controllers_inputs():
    """Estimation switched off explicitly (no part named, the table all false) is the default
    controller, bit for bit."""
    lp = highmpc.TrackLoop(track="single")
    quad, gates = lp.random_start(5)
    lp.reset(quad, gates)
    off = {"estimation": {"gate": False, "disturbance": False, "compensate_delay": False}}
    default = highmpc.Controller(controller="heuristic:3", period=lp.step_size)
    explicit = [
        highmpc.Controller(controller="heuristic:3", period=lp.step_size, estimate=[]),
        highmpc.Controller(controller="heuristic:3", period=lp.step_size, config=off, estimate=()),
    ]
    q, g = np.array(quad), np.array(gates)
    for _ in range(30):
        t = lp.t
        ref = default.act(t, q, g)
        for c in explicit:
            np.testing.assert_array_equal(c.act(t, q, g).input, ref.input)
        step = lp.step(ref.decision)
        q, g = step["quad"], step["gates"]
    for c in explicit + [default]:
        assert c.estimation == {"gate": False, "disturbance": False, "compensate_delay": False, "delay": None}
        assert c.gate_estimate(0) is None and c.disturbance_estimate() is None


def _rk4(f, x, dt, substeps):
    """Classic RK4 of ẋ = f(x) over dt in `substeps` steps."""
    h = dt / substeps
    for _ in range(substeps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def _pendulum_rk4(x, dt, length, gravity=9.81, damping=0.1, mass=2.0, substeps=10):
    """θ̈ = −(g/L) sin θ − (b/m) θ̇ over dt."""

    def f(s):
        return np.array([s[1], -(gravity / length) * np.sin(s[0]) - (damping / mass) * s[1]])

    return _rk4(f, x, dt, substeps)


def test_gate_estimation_finds_a_cord_longer_than_the_nominal():
    """The single track's gate hangs from a 2 m cord; the plant's is 2.5 m. Fed the swinging
    angle (its rate withheld: the filter's own), the estimate's cord converges to the plant's,
    and the MPC plans with it (the controller's commands change)."""
    true_length, dt = 2.5, 0.02
    ctrl = highmpc.Controller(controller="standard", period=dt, estimate=["gate"])
    nominal = highmpc.Controller(controller="standard", period=dt)
    assert ctrl.estimation["gate"] and not ctrl.estimation["disturbance"]
    assert ctrl.gate_estimate(0) is None  # before the first step
    quad = np.array(QUAD)
    x = np.array([0.8, 0.0])
    differs = False
    for k in range(200):  # 4 s, more than one swing (period 3.2 s)
        t = k * dt
        a = ctrl.act(t, quad, np.array([[x[0], x[1]]]))
        b = nominal.act(t, quad, np.array([[x[0], x[1]]]))
        differs |= not np.array_equal(a.input, b.input)
        x = _pendulum_rk4(x, dt, true_length)
    est = ctrl.gate_estimate(0)
    assert est["kind"] == "pendulum" and est["time"] == pytest.approx(199 * dt)
    assert set(est) >= {"state", "state_std", "length", "damping", "length_std", "damping_std"}
    # 2 % of the cord, and well inside the prior's 0.5 m offset
    assert abs(est["length"] - true_length) < 0.05, est
    assert 0 < est["length_std"] < 0.05, est
    assert est["state"][0] == pytest.approx(x[0], abs=0.05)
    assert differs
    with pytest.raises(ValueError, match="i: is 1"):
        ctrl.gate_estimate(1)
    ctrl.reset()
    assert ctrl.gate_estimate(0) is None


def _quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def _quad_rk4(s, u, dt, thrust_scale, substeps=4):
    """The paper's quadrotor ṗ = v, q̇ = ½ q ⊗ (0, ω), v̇ = R(q) (0, 0, k c) − g e_z."""

    def f(s):
        q = s[3:7]
        qdot = 0.5 * _quat_mul(q, np.array([0.0, *u[1:4]]))
        w, x, y, z = q
        b3 = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
        acc = thrust_scale * u[0] * b3 - np.array([0.0, 0.0, 9.81])
        return np.concatenate([s[7:10], qdot, acc])

    return _rk4(f, s, dt, substeps)


def test_disturbance_estimation_finds_the_plants_thrust_scale():
    """A plant whose rotors give 85 % of the commanded thrust: after 1 s of flight the
    estimated thrust scale is 0.85 within 0.02 (the nominal 1 is 0.15 off), and the estimated
    wind (none) stays small."""
    dt = 0.02
    ctrl = highmpc.Controller(controller="heuristic:3", period=dt, estimate="disturbance")
    assert ctrl.estimation["disturbance"] and not ctrl.estimation["gate"]
    s = np.array(QUAD, dtype=float)
    gate = np.array(GATE, dtype=float)
    for k in range(50):
        cmd = ctrl.act(k * dt, s, gate[None, :])
        s = _quad_rk4(s, np.asarray(cmd.input), dt, 0.85)
        gate = _pendulum_rk4(gate, dt, 2.0)
    est = ctrl.disturbance_estimate()
    assert set(est) == {"time", "thrust_scale", "wind", "std", "covariance"}
    assert abs(est["thrust_scale"] - 0.85) < 0.02, est
    assert np.all(np.abs(est["wind"]) < 0.3), est
    assert len(est["std"]) == 4 and 0 < est["std"][0] < 0.05


def test_controller_estimation_arguments_are_checked():
    with pytest.raises(ValueError, match=r"estimate: \"wind\" is not an estimator.*\"gate\" or \"disturbance\""):
        highmpc.Controller(estimate=["gate", "wind"])
    with pytest.raises(ValueError, match="estimate: 3 is not a string"):
        highmpc.Controller(estimate=[3])
    with pytest.raises(ValueError, match="estimate: 1.5 is not a list"):
        highmpc.Controller(estimate=1.5)
    with pytest.raises(ValueError, match="compensate_delay: is -0.02"):
        highmpc.Controller(period=0.02, compensate_delay=-0.02)
    with pytest.raises(ValueError, match="compensate_delay: `delay` = 0.03: expected a whole number"):
        highmpc.Controller(period=0.02, compensate_delay=0.03)
    with pytest.raises(ValueError, match="period: is None"):
        highmpc.Controller(compensate_delay=0.04)
    bad = {"estimation": {"gate": True, "gate_estimator": {"angle_noise": 0.0}}}
    with pytest.raises(ValueError, match="angle_noise"):
        highmpc.Controller(config=bad)
    ctrl = highmpc.Controller(period=0.02, estimate="gate, disturbance", compensate_delay=0.04)
    assert ctrl.estimation == {"gate": True, "disturbance": True, "compensate_delay": True, "delay": 0.04}
    # the configuration's table applies when the arguments are unset
    cfg = {"estimation": {"gate": True, "compensate_delay": True, "delay": 0.02}}
    ctrl = highmpc.Controller(period=0.02, config=cfg)
    assert ctrl.estimation == {"gate": True, "disturbance": False, "compensate_delay": True, "delay": 0.02}
    cmd = ctrl.act(0.0, QUAD, GATE)
    assert cmd.success and ctrl.gate_estimate(0)["length"] == pytest.approx(2.0)
    # an unset delay is the configuration's world's (its perturbation.delay), as in eval
    world = {"perturbation": {"delay": 0.04}, "estimation": {"compensate_delay": True}}
    assert highmpc.Controller(period=0.02, config=world).estimation["delay"] == pytest.approx(0.04)
    # with a period it does not divide, the error names the configuration's key
    with pytest.raises(ValueError, match="config: estimation.delay"):
        highmpc.Controller(period=0.03, config=world)


def test_the_standalone_estimators_are_the_controllers():
    """GateEstimator and DisturbanceEstimator, fed what the controller was fed, give its
    estimates to the last digit; the gate's converges to a 2.5 m cord, with a symmetric
    positive covariance whose diagonal is the reported variances."""
    dt = 0.02
    ctrl = highmpc.Controller(controller="heuristic:3", period=dt, estimate=["gate", "disturbance"])
    gate_est, dist_est = highmpc.GateEstimator(), highmpc.DisturbanceEstimator()
    assert gate_est.estimate is None and dist_est.estimate is None
    s = np.array(QUAD, dtype=float)
    x = np.array([0.8, 0.0])
    applied = None
    for k in range(200):
        t = k * dt
        cmd = ctrl.act(t, s, np.array([[x[0], x[1]]]))
        g = gate_est.update(t, float(x[0]))
        d = dist_est.update(t, s, applied if applied is not None else np.asarray(cmd.input))
        applied = np.asarray(cmd.input)
        s = _quad_rk4(s, applied, dt, 0.9)
        x = _pendulum_rk4(x, dt, 2.5)
    mine, theirs = ctrl.gate_estimate(0), gate_est.estimate
    assert mine["length"] == theirs["length"] and mine["state"] == theirs["state"]
    assert abs(theirs["length"] - 2.5) < 0.05
    assert ctrl.disturbance_estimate()["thrust_scale"] == dist_est.estimate["thrust_scale"]
    assert abs(d["thrust_scale"] - 0.9) < 0.02
    for est, std in ((g, g["state_std"] + [g["length_std"], g["damping_std"]]), (d, d["std"])):
        c = np.array(est["covariance"])
        assert c.shape == (4, 4) and np.allclose(c, c.T)
        assert np.all(np.linalg.eigvalsh(c) > 0)
        assert np.allclose(np.sqrt(np.diag(c)), std)
    with pytest.raises(ValueError, match="t"):
        gate_est.update(0.0, 0.1)  # time going backwards
    with pytest.raises(ValueError, match="quad: has 3 entries, expected 10"):
        dist_est.update(10.0, [0.0, 0.0, 0.0], [9.81, 0, 0, 0])
    with pytest.raises(ValueError, match="gate: is 3"):
        highmpc.GateEstimator(track="mg2", gate=3)
    gate_est.reset()
    assert gate_est.estimate is None


def test_the_closed_loop_flies_a_perturbed_world_with_the_estimators():
    """ClosedLoop in the configuration's [perturbation] world (the cord 1.3 × predicted): with
    gate estimation the loop's controller estimates the real cord; without, it has no estimate
    and the inputs differ."""
    cfg = {"perturbation": {"gate_length_scale": 1.3}}
    on = highmpc.ClosedLoop(config=cfg, estimate=["gate"])
    off = highmpc.ClosedLoop(config=cfg)
    assert on.estimation["gate"] and not off.estimation["gate"]
    quad, gate = highmpc.fixed_start()
    for lp in (on, off):
        lp.reset(quad, gate)
    differs = False
    for k in range(150):
        t_tra = max(1.3 - 0.02 * k, 0.0)
        a, b = on.step(t_tra), off.step(t_tra)
        differs |= not np.array_equal(a["input"], b["input"])
    assert differs
    assert off.gate_estimate() is None
    est = on.gate_estimate()
    assert abs(est["length"] - 2.6) < 0.1, est


def test_the_tuned_rule_from_python():
    """tune_heuristic picks the candidate with the most tuning passes (ties: the smaller median
    miss, then the smaller V), the same for any thread count; a bad grid is refused by name;
    the Controller points to it."""
    a = highmpc.tune_heuristic(grid=[1.5, 4.0], starts=6, seed=3, jobs=1)
    b = highmpc.tune_heuristic(grid=[1.5, 4.0], starts=6, seed=3, jobs=2)
    assert a == b
    assert a["grid"] == [1.5, 4.0] and a["starts"] == 6 and a["seed"] == 3
    best = max(a["passes"])
    assert all(0 <= p <= 6 for p in a["passes"])
    i = a["grid"].index(a["speed"])
    assert a["passes"][i] == best and a["pass_rate"] == pytest.approx(best / 6)
    # 1.5 m/s reaches the gate late (60 % at 2 m/s on 500 starts): 4 m/s passes more.
    assert a["passes"][1] > a["passes"][0] and a["speed"] == 4.0
    with pytest.raises(ValueError, match="grid"):
        highmpc.tune_heuristic(grid=[-1.0], starts=2)
    with pytest.raises(ValueError, match="tune_heuristic"):
        highmpc.Controller(controller="heuristic:tuned")


def test_the_tuned_rule_on_a_track():
    # One V for the whole track, the same for any thread count; 1 m/s is far too slow for
    # mg2's gates.
    a = highmpc.tune_heuristic(grid=[1.0, 3.0], starts=3, seed=2, jobs=2, track="mg2")
    assert a == highmpc.tune_heuristic(grid=[1.0, 3.0], starts=3, seed=2, jobs=1, track="mg2")
    assert a["speed"] == 3.0 and a["passes"][1] > a["passes"][0]
    with pytest.raises(ValueError, match="track"):
        highmpc.tune_heuristic(starts=1, track="no-such-track")
    # "single" is the single gate itself, flown by its own rules, as `--track single` is.
    single = highmpc.tune_heuristic(grid=[1.5, 4.0], starts=4, seed=5, jobs=2, track="single")
    assert single == highmpc.tune_heuristic(grid=[1.5, 4.0], starts=4, seed=5, jobs=2)


def test_the_difficulty_map_on_the_single_gate_and_on_a_track():
    # The map's cells from Python: the axis's value and the nominal one, every controller on
    # the same starts; the tuned rule's margin in each cell.
    cfg = {"simulation": {"steps": 60}}
    kw = dict(controllers=["standard", "heuristic:tuned"], episodes=2, seed=3, tuning_grid="2:4:2",
              tuning_starts=2, config=cfg)
    r = highmpc.difficulty(axes=["scenario.gate.length=1.5"], **kw)
    assert "track" not in r and r["controllers"] == ["standard", "heuristic:tuned"]
    (axis,) = r["axes"]
    assert axis["key"] == "scenario.gate.length" and [p["x"] for p in axis["points"]] == [1.5, 2.0]
    cell = axis["points"][0]["cell"]
    assert [c["episodes"] for c in cell["controllers"]] == [2, 2]
    assert cell["margins"][0]["controller"] == "standard"
    assert r == highmpc.difficulty(axes=["scenario.gate.length=1.5"], jobs=1, **kw) | {
        "wall_time_s": r["wall_time_s"]}
    # On a track the axes may move its gates; a track key is refused on the single gate.
    t = highmpc.difficulty(axes=["track.gate[*].length=1.5"], track="mg2", **kw)
    assert t["track"] == "mg2" and t["search_every"] == 5
    assert t["axes"][0]["points"][0]["cell"]["controllers"][0]["name"] == "standard"
    with pytest.raises(ValueError, match=r"track\.gate\[\*\]\.length.*under scenario\. .*perturbation\."):
        highmpc.difficulty(axes=["track.gate[*].length=1.5"], **kw)
    with pytest.raises(OSError):
        highmpc.difficulty(axes=["scenario.gate.length=1.5"], policy="/nonexistent/p.safetensors", **kw)


def test_one_policy_file_for_any_number_of_gates_ahead(tmp_path):
    # A track policy (m = 2 gates ahead: 18 inputs, 2 outputs) is the same file format as the
    # single gate's, written by the same native writer; the controller checks the track.
    rng = np.random.default_rng(4)
    w = {
        "0.weight": rng.normal(size=(32, 18)) / 4,
        "0.bias": rng.normal(size=32) / 3,
        "2.weight": rng.normal(size=(32, 32)) / 6,
        "2.bias": rng.normal(size=32) / 3,
        "4.weight": rng.normal(size=(2, 32)) / 6,
        "4.bias": rng.normal(size=2),
    }
    norm = dict(input_mean=np.zeros(18), input_std=np.ones(18), output_mean=[1.0, 2.0], output_std=[0.3, 0.3])
    path = tmp_path / "mg2.safetensors"
    highmpc.save_policy(path, w, track="mg2", **norm)
    ctrl = highmpc.Controller(controller="high-mlp", track="mg2", policy=path)
    assert ctrl is not None
    with pytest.raises(ValueError, match="trained for track mg2"):
        highmpc.Controller(controller="high-mlp", track="single", policy=path)
    with pytest.raises(ValueError, match="9 per gate ahead"):
        w27 = dict(w, **{"0.weight": np.zeros((32, 27))})
        highmpc.save_policy(tmp_path / "bad.safetensors", w27, **dict(norm, input_mean=np.zeros(27), input_std=np.ones(27)))
    # The single gate's file still flies the single gate.
    w1, norm1 = _random_weights(2)
    highmpc.save_policy(tmp_path / "one.safetensors", w1, **norm1)
    highmpc.Controller(controller="high-mlp", policy=tmp_path / "one.safetensors")
