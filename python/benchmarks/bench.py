"""Speed of the Python bindings against the native code, side by side in one run.

    cargo build --release
    python python/benchmarks/bench.py target/release/highmpc [policy.safetensors] [--json OUT]

1. mpc.solve, cold, fixed start, 200 calls: median wall per call, against the median of
   `highmpc solve --repeat 200` (the solver alone).
2. solve_batch of 256 traversal times: wall time, against the same batch through the Rust API
   (TrackMpc::solve_batch timed in Rust, no conversion), on 1 and 2 threads.
3. An environment step with the MLP (policy.predict + env.step) against the native closed-loop
   step (highmpc.fly with the same policy: wall per step). Only with a policy file.

Each measurement is taken in `ROUNDS` rounds; (1) and (2) keep the fastest round, (3) the
median round. The figures are printed as JSON; `--json OUT` also writes them, with every
round, the targets, the machine (the fields `highmpc bench --json` records) and the host's
load average before and after the run, to OUT
(docs/results/python_bench.json; BENCHMARKS.md's table is `tools/bench_table.py --python`).
"""

import argparse
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import highmpc
from highmpc import _highmpc

ROUNDS = 5

# What each ratio should stay within (the bindings' overhead), and the 2-thread batch's speed-up
# on two real cores.
TARGETS = {
    "solve_ratio_max": 1.10,
    "batch256_ratio_max": 1.05,
    "batch256_speedup_2t_vs_1t_min": 1.6,
    "env_step_ratio_max": 1.2,
}


def machine():
    """This machine, with the fields and the rules of `highmpc bench`'s `machine`."""

    def read(path):
        try:
            with open(path) as f:
                return f.read()
        except OSError:
            return ""

    def field(text, key):
        line = next((l for l in text.splitlines() if l.startswith(key)), None)
        return line.split(":", 1)[1].strip() if line and ":" in line else None

    cpuinfo, meminfo = read("/proc/cpuinfo"), read("/proc/meminfo")
    kib = field(meminfo, "MemTotal")
    memory = round(float(kib.removesuffix("kB").strip()) / (1024 * 1024), 1) if kib else None
    flags = set((field(cpuinfo, "flags") or "").split())
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cores": cores,
        "cpu_model": field(cpuinfo, "model name") or "unknown",
        "kernels": "avx2+fma" if {"avx2", "fma"} <= flags else "baseline",
        "memory_gib": memory,
        "os": f"{sys.platform} {platform.machine()}",
    }


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cli", nargs="?", default="target/release/highmpc", help="the highmpc binary")
    ap.add_argument("policy", nargs="?", help="a policy file (safetensors) for (3)")
    ap.add_argument("--json", metavar="OUT", help="also write the figures, rounds and machine to OUT")
    a = ap.parse_args(argv)

    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    quad, gate = highmpc.fixed_start()
    res = {"cpus": os.cpu_count()}
    rounds = {}

    # 1. Single cold solve.
    mpc = highmpc.Mpc()
    py_med, cli_med = [], []
    case = json.dumps({"quad": quad.tolist(), "gate": gate.tolist(), "t_tra": 1.25, "mode": "high"})
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        f.write(case)
    for _ in range(ROUNDS):
        times = []
        for _ in range(200):
            t0 = time.perf_counter()
            mpc.solve(quad, gate, t_tra=1.25)
            times.append((time.perf_counter() - t0) * 1e3)
        py_med.append(statistics.median(times))
        cmd = [a.cli, "solve", "--case", f.name, "--repeat", "200", "--json"]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
        cli_med.append(json.loads(out)["solve_ms"])
    os.unlink(f.name)
    res["solve_python_median_ms"] = min(py_med)
    res["solve_cli_median_ms"] = min(cli_med)
    res["solve_ratio"] = min(py_med) / min(cli_med)
    rounds["solve_python_median_ms"], rounds["solve_cli_median_ms"] = py_med, cli_med

    # 2. Batch of 256.
    t = np.linspace(0.5, 2.0, 256)
    for threads in (1, 2):
        pyb, rsb = [], []
        for _ in range(ROUNDS):
            t0 = time.perf_counter()
            mpc.solve_batch(quad, gate, t, threads=threads)
            pyb.append((time.perf_counter() - t0) * 1e3)
            rsb.append(_highmpc._native_batch_ms(quad, gate, t, threads=threads))
        res[f"batch256_python_ms_{threads}t"] = min(pyb)
        res[f"batch256_rust_ms_{threads}t"] = min(rsb)
        res[f"batch256_ratio_{threads}t"] = min(pyb) / min(rsb)
        rounds[f"batch256_python_ms_{threads}t"], rounds[f"batch256_rust_ms_{threads}t"] = pyb, rsb
    res["batch256_speedup_2t_vs_1t"] = res["batch256_python_ms_1t"] / res["batch256_python_ms_2t"]

    # 3. Environment step with the MLP against the native closed-loop step.
    if a.policy:
        policy = highmpc.Policy.load(a.policy)
        env = highmpc.SwingingGateEnv()
        env_step, native_step = [], []
        for seed in range(ROUNDS):
            env.reset(seed=seed)
            q0, g0 = env.unwrapped.loop.quad, env.unwrapped.loop.gate
            t0 = time.perf_counter()
            for _ in range(150):
                act = np.clip(policy.predict(env.loop.observation()), 0.0, env.t_max)
                env.step(np.array([act]))
            env_step.append((time.perf_counter() - t0) * 1e3 / 150)
            t0 = time.perf_counter()
            highmpc.fly(q0, g0, policy=policy)
            native_step.append((time.perf_counter() - t0) * 1e3 / 150)
        res["env_step_ms"] = statistics.median(env_step)
        res["native_step_ms"] = statistics.median(native_step)
        res["env_step_ratio"] = res["env_step_ms"] / res["native_step_ms"]
        rounds["env_step_ms"], rounds["native_step_ms"] = env_step, native_step

    print(json.dumps(res, indent=2))
    if a.json:
        doc = {
            "command": " ".join(
                ["python", "python/benchmarks/bench.py", a.cli]
                + ([os.path.basename(a.policy)] if a.policy else [])
                + ["--json", a.json]
            ),
            "rounds": ROUNDS,
            "figures": res,
            "round_figures": rounds,
            "targets": TARGETS,
            "machine": machine(),
            # The host's 1-minute load average before and after the run (other jobs on a shared
            # host slow the 2-thread batch first).
            "load_average": [load_before, os.getloadavg()[0] if hasattr(os, "getloadavg") else None],
            "versions": {
                "highmpc": getattr(highmpc, "__version__", None) or _version(),
                "python": platform.python_version(),
                "numpy": np.__version__,
            },
        }
        if a.policy:
            with open(a.policy, "rb") as p:
                doc["policy_sha256"] = hashlib.sha256(p.read()).hexdigest()
        with open(a.json, "w") as out:
            out.write(json.dumps(doc, indent=1) + "\n")


def _version():
    try:
        from importlib.metadata import version

        return version("highmpc")
    except Exception:
        return None


if __name__ == "__main__":
    main(sys.argv[1:])
