#!/usr/bin/env python3
"""Does collecting the learned policy's data in perturbed worlds (domain randomisation) let it
beat the rule tuned to the same worlds? Prints docs/domain_randomisation.md's table from
docs/results/domain_randomisation.json, so that every number in it is the committed JSON's:

    python3 tools/domain_randomisation.py [docs/results/domain_randomisation.json]

Runs the study and writes that JSON (python3 stdlib only; the binary does the work):

    nice -n 10 python3 tools/domain_randomisation.py --run OUTDIR [--binary target/release/highmpc] \
        [-o docs/results/domain_randomisation.json]

``--run`` collects a nominal and a randomised dataset (the same seed, the gradient teacher),
trains a policy on each (the same settings and seed), sweeps delay, thrust_scale and wind with
``robustness`` (the nominal policy's run also flies heuristic:tuned, tuned again in every world,
and standard; the randomised policy's run flies high-mlp alone, from the same starts: the same
seed) and evaluates both policies on 500 nominal starts. Each step's command line, wall time
and output are kept in OUTDIR (a step already there with the same command line is not run
again); the JSON holds them all: per step the command, its wall time and its output (the
collections' manifests without their per-chunk lists, the training records, the sweeps'
robustness.json, the evaluations' ``eval --json``).
"""

import argparse
import json
import math
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/domain_randomisation.json"

SAMPLES, COLLECT_SEED, TRAIN_SEED, EVAL_SEED = 30000, 1, 0, 2650
# The ranges, chosen a priori to cover the robustness sweep's default levels of these axes
# (delay 0–0.08 s, thrust_scale 0.8–1, wind 0–3 m/s²): nominal to its hardest level.
RANGES = ["delay=0:0.08", "thrust_scale=0.8:1", "wind=0:3"]
SWEEPS = ["delay", "thrust_scale", "wind"]
EPISODES, NOMINAL_EPISODES = 100, 500
# heuristic:tuned tuned in every world as eval tunes it (not the sweep's coarser default).
TUNING = ["--tuning-starts", "100", "--tuning-grid", "1:8:0.25"]
POLICIES = ["nominal", "randomised"]
A, B, RULE, STD = "high-mlp (nominal data)", "high-mlp (randomised data)", "heuristic:tuned", "standard"


def steps(binary, out):
    """The study's steps in order: (name, argv, file the output goes to or None)."""
    b = [binary]
    s = []
    for p in POLICIES:
        extra = [x for r in RANGES for x in ("--randomize", r)] if p == "randomised" else []
        s.append((f"collect-{p}", b + ["collect", "--samples", str(SAMPLES), "--seed", str(COLLECT_SEED),
                                       "--teacher", "gradient", "--jobs", "2", "--quiet",
                                       "--out", str(out / f"data-{p}")] + extra, None))
    for p in POLICIES:
        s.append((f"train-{p}", b + ["train", "--data", str(out / f"data-{p}"), "--out",
                                     str(out / f"policy-{p}.safetensors"), "--seed", str(TRAIN_SEED),
                                     "--quiet"], None))
    for p in POLICIES:
        ctrl = ["--controller", "high-mlp"]
        if p == "nominal":
            ctrl += ["--controller", RULE, "--controller", STD]
        sweep = [x for k in SWEEPS for x in ("--sweep", k)]
        s.append((f"robustness-{p}", b + ["robustness", "--policy", str(out / f"policy-{p}.safetensors")]
                  + ctrl + sweep + ["--episodes", str(EPISODES), "--seed", str(EVAL_SEED)] + TUNING
                  + ["--jobs", "2", "--quiet", "--out", str(out / f"robustness-{p}")], None))
    for p in POLICIES:
        ctrl = ["--controller", "high-mlp"]
        if p == "nominal":
            ctrl += ["--controller", RULE, "--controller", STD]
        s.append((f"eval-{p}", b + ["eval", "--policy", str(out / f"policy-{p}.safetensors")] + ctrl
                  + ["--episodes", str(NOMINAL_EPISODES), "--seed", str(EVAL_SEED), "--jobs", "2",
                     "--json", "--quiet"], out / f"eval-{p}.json"))
    return s


def run(a):
    out = Path(a.run).resolve()
    out.mkdir(parents=True, exist_ok=True)
    binary = str(Path(a.binary).resolve())
    records = {}
    for name, argv, stdout in steps(binary, out):
        rec_path = out / f"{name}.record.json"
        cmd = shlex.join(["highmpc"] + argv[1:]).replace(str(out) + "/", "OUTDIR/")
        if rec_path.exists() and json.loads(rec_path.read_text())["command"] == cmd:
            records[name] = json.loads(rec_path.read_text())
            print(f"{name}: kept ({records[name]['wall_s']} s)", file=sys.stderr)
            continue
        print(f"{name}: {cmd}", file=sys.stderr)
        t = time.time()
        p = subprocess.run(argv, capture_output=True, text=True)
        wall = round(time.time() - t, 1)
        if p.returncode != 0:
            raise SystemExit(f"{name} failed ({p.returncode}): {p.stderr}")
        if stdout is not None:
            stdout.write_text(p.stdout)
        rec = {"command": cmd, "wall_s": wall, "stdout": p.stdout if stdout is None else ""}
        rec_path.write_text(json.dumps(rec, indent=1))
        records[name] = rec
        print(f"{name}: {wall} s", file=sys.stderr)
    version = subprocess.run([binary, "--version"], capture_output=True, text=True).stdout.strip()
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                            text=True).stdout.strip()
    d = {
        "made_by": "python3 tools/domain_randomisation.py --run OUTDIR",
        "highmpc_version": version,
        "highmpc_commit": commit,
        "samples": SAMPLES, "collect_seed": COLLECT_SEED, "train_seed": TRAIN_SEED,
        "eval_seed": EVAL_SEED, "randomize": RANGES, "sweeps": SWEEPS,
        "episodes_per_level": EPISODES, "nominal_episodes": NOMINAL_EPISODES,
        "tuning": TUNING, "steps": {},
    }
    for name, _, stdout in steps(binary, out):
        rec = dict(records[name])
        kind, p = name.split("-", 1)
        if kind == "collect":
            m = json.loads((out / f"data-{p}" / f"manifest-seed{COLLECT_SEED}-shard000of001.json").read_text())
            m.pop("config", None)
            worlds = [w for c in m.get("chunks", []) for w in c.get("worlds", [])]
            m["chunks"] = len(m.get("chunks", []))
            if worlds:
                m["worlds"] = worlds
            rec["manifest"] = m
        elif kind == "train":
            rec["training"] = json.loads((out / f"policy-{p}.json").read_text())
        elif kind == "robustness":
            r = json.loads((out / f"robustness-{p}" / "robustness.json").read_text())
            rec["robustness"] = r
        else:
            rec["eval"] = json.loads(stdout.read_text())
        d["steps"][name] = rec
    Path(a.o).write_text(json.dumps(d, indent=1) + "\n")
    print(f"wrote {a.o}", file=sys.stderr)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("json", nargs="?", default=str(DEFAULT_JSON))
    ap.add_argument("--run", metavar="OUTDIR")
    ap.add_argument("--binary", default=str(ROOT / "target/release/highmpc"))
    ap.add_argument("-o", default=str(DEFAULT_JSON))
    a = ap.parse_args(argv)
    if a.run:
        return run(a)
    print(render(load(Path(a.json))))


if __name__ == "__main__":
    main(sys.argv[1:])
