#!/usr/bin/env python3
"""Does the learned decision (high-mlp) beat the best tuned simple rule (heuristic:tuned)?

Prints the README's section "Is the learned decision worth it?" from
docs/results/tuned_rule.json, so that every number in it is the committed JSON's:

    python3 tools/tuned_rule.py [docs/results/tuned_rule.json]

Runs the evaluations and writes that JSON (python3 stdlib only; the binary does the work):

    nice -n 15 python3 tools/tuned_rule.py --run OUTDIR [--policy FILE] [--seed 26] \
        [--episodes 500] [--perturbed-episodes 100] [--jobs 2] [-o docs/results/tuned_rule.json]

``--run`` flies, with ``highmpc eval --json``, the same controllers from the same starts in the
nominal world and in four perturbed ones, keeps each run's output in OUTDIR/<world>.json (a run
already there with the same command line is not flown again) and writes the JSON: per world the
exact command line, its wall time and its full ``eval --json`` output; the seed, the policy
(file, SHA-256, provenance) and the highmpc version and commit.
"""

import argparse
import hashlib
import json
import math
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/tuned_rule.json"
CONTROLLERS = ["high-mlp", "standard", "countdown:1", "heuristic:3", "heuristic:4", "heuristic:tuned"]
# (name, --perturb arguments): the nominal world and four perturbed ones.
WORLDS = [
    ("nominal", []),
    ("delay", ["delay=0.08"]),
    ("thrust", ["thrust_scale=0.85"]),
    ("wind", ["wind=3"]),
    ("gate_length", ["gate_length_scale=1.2"]),
]
WORLD_LABEL = {
    "nominal": "nominal",
    "delay": "actuation delay 0.08 s",
    "thrust": "thrust scale 0.85",
    "wind": "wind 3 m/s² (random direction)",
    "gate_length": "gate cord 1.2× longer",
}
PROVENANCE = (
    "highmpc collect --samples 10000 --seed 0; highmpc train --epochs 1000 --seed 0 "
    "(a quick policy, not reproduce's 40 000-sample one)"
)
A, B = "high-mlp", "heuristic:tuned"
# eval reports heuristic:3 (its default speed) as "heuristic"
REPORT_NAME = {"heuristic:3": "heuristic"}


def report_name(n):
    return REPORT_NAME.get(n, n)


# ---------------------------------------------------------------------------------------------
# Running


def command(binary, policy, world, episodes, seed, jobs):
    cmd = [str(binary), "eval", "--policy", str(policy), "--episodes", str(episodes), "--seed", str(seed)]
    for c in CONTROLLERS:
        cmd += ["--controller", c]
    for p in world:
        cmd += ["--perturb", p]
    return cmd + ["--jobs", str(jobs), "--json", "--quiet"]


def run(a):
    out = Path(a.run)
    out.mkdir(parents=True, exist_ok=True)
    binary = Path(a.binary)
    version = subprocess.run([str(binary), "--version"], capture_output=True, text=True, check=True).stdout.strip()
    # the last commit that changed what the binary is built from (not the tool's own commits)
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "log", "-1", "--format=%H", "--", "src", "Cargo.toml", "Cargo.lock"],
        capture_output=True, text=True,
    ).stdout.strip()
    policy = Path(a.policy)
    runs = []
    worlds = [w for w in WORLDS if a.worlds is None or w[0] in a.worlds.split(",")]
    for name, perturb in worlds:
        episodes = a.episodes if name == "nominal" else a.perturbed_episodes
        cmd = command(binary, policy, perturb, episodes, a.seed, a.jobs)
        shown = shlex.join(["highmpc"] + cmd[1:])
        raw = out / f"{name}.json"
        if raw.is_file():
            kept = json.loads(raw.read_text())
            if kept.get("command") == shown:
                print(f"{name}: kept {raw}", file=sys.stderr)
                runs.append(kept)
                continue
        print(f"{name}: {shown}", file=sys.stderr)
        t0 = time.monotonic()
        res = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.monotonic() - t0
        if res.returncode != 0:
            raise SystemExit(f"{name}: exit {res.returncode}: {res.stderr.strip()}")
        r = {"world": name, "perturb": perturb, "command": shown, "wall_s": round(wall, 1), "eval": json.loads(res.stdout)}
        raw.write_text(json.dumps(r, indent=1) + "\n")
        print(f"{name}: {wall:.0f} s", file=sys.stderr)
        runs.append(r)
    d = {
        "made_by": "python3 tools/tuned_rule.py --run OUTDIR "
        + " ".join(
            f"--{k} {v}"
            for k, v in (
                ("policy", policy.name),
                ("seed", a.seed),
                ("episodes", a.episodes),
                ("perturbed-episodes", a.perturbed_episodes),
                ("jobs", a.jobs),
            )
        )
        + (f" --worlds {a.worlds}" if a.worlds else ""),
        "highmpc_version": version,
        "highmpc_commit": commit,
        "seed": a.seed,
        "policy": {
            "file": policy.name,
            "sha256": hashlib.sha256(policy.read_bytes()).hexdigest(),
            "provenance": a.provenance,
        },
        "controllers": CONTROLLERS,
        "runs": runs,
    }
    o = Path(a.out)
    o.parent.mkdir(parents=True, exist_ok=True)
    tmp = o.with_suffix(".tmp")
    tmp.write_text(json.dumps(d, indent=1) + "\n")
    tmp.replace(o)
    print(f"wrote {o}", file=sys.stderr)



# ---------------------------------------------------------------------------------------------
# Loading (every field the tables use, checked)

REQUIRED = {
    "top": ["made_by", "highmpc_version", "highmpc_commit", "seed", "policy", "controllers", "runs"],
    "policy": ["file", "sha256", "provenance"],
    "run": ["world", "perturb", "command", "wall_s", "eval"],
    "eval": ["seed", "episodes", "perturbation", "controllers", "paired"],
    "controller": [
        "name", "episodes", "pass_rate", "pass_rate_ci95", "failed_episodes", "miss_m", "no_crossing",
        "final_goal_distance_m", "at_bounds_fraction", "crossing_time_s",
    ],
    "tuned": ["tuned_speed", "tuning"],
    "tuning": ["speed", "grid", "passes", "starts", "seed", "pass_rate"],
    "quantiles": ["median", "p95"],
    "paired": ["first", "second", "episodes", "only_first_passed", "only_second_passed", "p_value"],
}


def need(obj, kind, where, required=None):
    """``obj`` if it is an object with every field ``required[kind]`` names (this script's own
    table by default); otherwise exits naming the first problem at ``where``."""
    if not isinstance(obj, dict):
        raise SystemExit(f"{where}: expected an object, found {type(obj).__name__}")
    missing = [k for k in (required or REQUIRED)[kind] if k not in obj]
    if missing:
        raise SystemExit(f"{where}: missing field(s) {', '.join(missing)}")
    return obj


def wilson(k, n, z=1.959963984540054):
    """Wilson 95 % interval of k passes in n."""
    if n == 0:
        return [0.0, 1.0]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [max(0.0, mid - half), min(1.0, mid + half)]


def mcnemar(b, c):
    """Exact two-sided McNemar p: 2·P(X <= min(b, c)), X ~ Binomial(b + c, 1/2), at most 1."""
    n = b + c
    if 2 * min(b, c) >= n:
        return 1.0
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(min(b, c) + 1)) / 2.0**n)


def pair(ev, a, b, where):
    """high-mlp against heuristic:tuned start by start: the eval JSON's paired comparison,
    checked against the per-episode results (or computed from them if the pair is absent)."""
    by = {c["name"]: c for c in ev["controllers"]}
    fa, fb = set(by[a]["failed_episodes"]), set(by[b]["failed_episodes"])
    only_a, only_b = len(fb - fa), len(fa - fb)
    for i, p in enumerate(ev["paired"]):
        need(p, "paired", f"{where}.paired[{i}]")
        if (p["first"], p["second"]) in ((a, b), (b, a)):
            got = (p["only_first_passed"], p["only_second_passed"])
            if (p["first"], p["second"]) == (b, a):
                got = got[::-1]
            if got != (only_a, only_b):
                raise SystemExit(f"{where}.paired[{i}]: {got} disagrees with the failed episodes' {(only_a, only_b)}")
            return {"only_a": only_a, "only_b": only_b, "p": p["p_value"], "source": "eval"}
    return {"only_a": only_a, "only_b": only_b, "p": mcnemar(only_a, only_b), "source": "failed_episodes"}


def load(path):
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: {e}")
    w = path.name
    need(d, "top", w)
    need(d["policy"], "policy", f"{w}: policy")
    if not d["runs"]:
        raise SystemExit(f"{w}: runs: empty")
    for i, r in enumerate(d["runs"]):
        where = f"{w}: runs[{i}]"
        need(r, "run", where)
        ev = need(r["eval"], "eval", f"{where}.eval")
        if ev["seed"] != d["seed"]:
            raise SystemExit(f"{where}.eval: seed {ev['seed']}, the file's is {d['seed']}")
        names = []
        for j, c in enumerate(ev["controllers"]):
            cw = f"{where}.eval.controllers[{j}]"
            need(c, "controller", cw)
            for q in ("miss_m", "final_goal_distance_m", "crossing_time_s"):
                need(c[q], "quantiles", f"{cw}.{q}")
            if c["episodes"] != ev["episodes"]:
                raise SystemExit(f"{cw}: {c['episodes']} episodes, the run's are {ev['episodes']}")
            passed = c["episodes"] - len(c["failed_episodes"])
            if passed != round(c["pass_rate"] * c["episodes"]):
                raise SystemExit(f"{cw}: pass_rate {c['pass_rate']} disagrees with failed_episodes")
            if c["name"] == B:
                need(c, "tuned", cw)
                need(c["tuning"], "tuning", f"{cw}.tuning")
            names.append(c["name"])
        missing = [n for n in d["controllers"] if report_name(n) not in names]
        if missing:
            raise SystemExit(f"{where}.eval: no controller(s) {', '.join(missing)}")
        r["pair"] = pair(ev, A, B, f"{where}.eval")
    return d


# ---------------------------------------------------------------------------------------------
# The tables


def pct(x):
    return f"{100 * x:.1f}"


def cell(c):
    lo, hi = c["pass_rate_ci95"]
    k = c["episodes"] - len(c["failed_episodes"])
    return f"{k}/{c['episodes']} = {pct(c['pass_rate'])} % [{pct(lo)}, {pct(hi)}]"


def pval(p):
    return f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}"


def row(cells):
    return "| " + " | ".join(cells) + " |"


def tables(d):
    runs = d["runs"]
    ctl = lambda r, n: next(c for c in r["eval"]["controllers"] if c["name"] == n)  # noqa: E731
    out = []
    head = ["controller"] + [f"{WORLD_LABEL.get(r['world'], r['world'])} ({r['eval']['episodes']} starts)" for r in runs]
    out += [row(head), "|" + "|".join("---" for _ in head) + "|"]
    for n in d["controllers"]:
        label = f"`{n}`"
        cells = []
        for r in runs:
            c = ctl(r, report_name(n))
            cells.append(cell(c) + (f" (V = {c['tuned_speed']:g})" if n == B else ""))
        out.append(row([f"**{label}**" if n in (A, B) else label] + cells))
    cells = []
    for r in runs:
        p = r["pair"]
        cells.append(f"{p['only_a']} / {p['only_b']} (p {pval(p['p'])})")
    out.append(row([f"only `{A}` / only `{B}` passed"] + cells))
    out.append("")
    out.append(
        "Per controller and world: passed/starts = pass rate [Wilson 95 % CI] (`eval --json`'s "
        "`pass_rate`, `pass_rate_ci95`); V: the speed heuristic:tuned chose; last row: the starts only "
        f"one of `{A}` and `{B}` passed, exact two-sided McNemar p."
    )
    out.append("")
    head = ["world", "controller", "miss median / p95 [m]", "final goal distance median / p95 [m]", "inputs at a bound", "crossing time median [s]", "no crossing"]
    out += [row(head), "|" + "|".join("---" for _ in head) + "|"]
    for r in runs:
        for n in (A, B):
            c = ctl(r, n)
            out.append(
                row(
                    [
                        WORLD_LABEL.get(r["world"], r["world"]),
                        f"`{n}`" + (f" (V = {c['tuned_speed']:g})" if n == B else ""),
                        f"{c['miss_m']['median']:.3f} / {c['miss_m']['p95']:.3f}",
                        f"{c['final_goal_distance_m']['median']:.2f} / {c['final_goal_distance_m']['p95']:.2f}",
                        f"{pct(c['at_bounds_fraction'])} %",
                        f"{c['crossing_time_s']['median']:.2f}",
                        str(c["no_crossing"]),
                    ]
                )
            )
    out.append("")
    tunings = []
    for r in runs:
        t = ctl(r, B)["tuning"]
        tunings.append(
            f"{WORLD_LABEL.get(r['world'], r['world'])}: V = {t['speed']:g} m/s "
            f"({round(t['pass_rate'] * t['starts'])}/{t['starts']} tuning starts)"
        )
    t0 = ctl(runs[0], B)["tuning"]
    grid = t0["grid"]
    out.append(
        f"Flight quality of the two (`miss_m`, `final_goal_distance_m`, `at_bounds_fraction`, "
        f"`crossing_time_s`, `no_crossing`). heuristic:tuned chose V from {grid[0]:g}–{grid[-1]:g} m/s "
        f"({len(grid)} values) by passes on {t0['starts']} tuning starts of its own (seed {t0['seed']}, "
        "not the evaluation's starts) in each world: " + "; ".join(tunings) + ". "
        f"Seed {d['seed']}; policy `{d['policy']['file']}` (sha256 {d['policy']['sha256'][:12]}…: "
        f"{d['policy']['provenance']}); {d['highmpc_version']} at {d['highmpc_commit'][:7]}; "
        f"wall time {sum(r['wall_s'] for r in runs) / 60:.0f} min on two shared cores."
    )
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# Command line


def main(argv):
    if argv and argv[0] == "--run":
        ap = argparse.ArgumentParser(prog="tuned_rule.py --run")
        ap.add_argument("--run", required=True, metavar="OUTDIR")
        ap.add_argument("--binary", default=str(ROOT / "target/release/highmpc"))
        ap.add_argument("--policy", default="/tmp/mj-policy.safetensors")
        ap.add_argument("--provenance", default=PROVENANCE)
        ap.add_argument("--seed", type=int, default=26)
        ap.add_argument("--episodes", type=int, default=500)
        ap.add_argument("--perturbed-episodes", type=int, default=100)
        ap.add_argument("--jobs", type=int, default=2)
        ap.add_argument("--worlds", help="comma-separated subset of " + ",".join(w for w, _ in WORLDS))
        ap.add_argument("-o", "--out", default=str(DEFAULT_JSON))
        run(ap.parse_args(argv))
    else:
        print(tables(load(argv[0] if argv else DEFAULT_JSON)))


if __name__ == "__main__":
    main(sys.argv[1:])
