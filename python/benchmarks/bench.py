"""Speed of the Python bindings against the native code, side by side in one run.

    cargo build --release
    python python/benchmarks/bench.py target/release/highmpc [policy.safetensors]

1. mpc.solve, cold, fixed start, 200 calls: median wall per call, against the median of
   `highmpc solve --repeat 200` (the solver alone) and against the same 200 solves timed in Rust.
2. solve_batch of 256 traversal times: wall time, against the same batch through the Rust API
   (TrackMpc::solve_batch timed in Rust, no conversion), on 1 and 2 threads.
3. An environment step with the MLP (policy.predict + env.step) against the native closed-loop
   step (highmpc.fly with the same policy: wall per step).
"""

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import highmpc
from highmpc import _highmpc

cli = sys.argv[1] if len(sys.argv) > 1 else "target/release/highmpc"
policy_path = sys.argv[2] if len(sys.argv) > 2 else None
quad, gate = highmpc.fixed_start()
rounds = 5
res = {"cpus": os.cpu_count()}

# 1. Single cold solve.
mpc = highmpc.Mpc()
py_med, cli_med = [], []
case = json.dumps({"quad": quad.tolist(), "gate": gate.tolist(), "t_tra": 1.25, "mode": "high"})
with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
    f.write(case)
for _ in range(rounds):
    times = []
    for _ in range(200):
        t0 = time.perf_counter()
        mpc.solve(quad, gate, t_tra=1.25)
        times.append((time.perf_counter() - t0) * 1e3)
    py_med.append(statistics.median(times))
    out = subprocess.run([cli, "solve", "--case", f.name, "--repeat", "200", "--json"], check=True, capture_output=True, text=True).stdout
    cli_med.append(json.loads(out)["solve_ms"])
res["solve_python_median_ms"] = min(py_med)
res["solve_cli_median_ms"] = min(cli_med)
res["solve_ratio"] = min(py_med) / min(cli_med)

# 2. Batch of 256.
t = np.linspace(0.5, 2.0, 256)
for threads in (1, 2):
    pyb, rsb = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        mpc.solve_batch(quad, gate, t, threads=threads)
        pyb.append((time.perf_counter() - t0) * 1e3)
        rsb.append(_highmpc._native_batch_ms(quad, gate, t, threads=threads))
    res[f"batch256_python_ms_{threads}t"] = min(pyb)
    res[f"batch256_rust_ms_{threads}t"] = min(rsb)
    res[f"batch256_ratio_{threads}t"] = min(pyb) / min(rsb)
res["batch256_speedup_2t_vs_1t"] = res["batch256_python_ms_1t"] / res["batch256_python_ms_2t"]

# 3. Environment step with the MLP against the native closed-loop step.
if policy_path:
    policy = highmpc.Policy.load(policy_path)
    env = highmpc.SwingingGateEnv()
    env_step, native_step = [], []
    for seed in range(rounds):
        env.reset(seed=seed)
        q0, g0 = env.unwrapped.loop.quad, env.unwrapped.loop.gate
        t0 = time.perf_counter()
        for _ in range(150):
            a = np.clip(policy.predict(env.loop.observation()), 0.0, env.t_max)
            env.step(np.array([a]))
        env_step.append((time.perf_counter() - t0) * 1e3 / 150)
        t0 = time.perf_counter()
        highmpc.fly(q0, g0, policy=policy)
        native_step.append((time.perf_counter() - t0) * 1e3 / 150)
    res["env_step_ms"] = statistics.median(env_step)
    res["native_step_ms"] = statistics.median(native_step)
    res["env_step_ratio"] = res["env_step_ms"] / res["native_step_ms"]

print(json.dumps(res, indent=2))
