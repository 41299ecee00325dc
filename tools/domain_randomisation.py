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
import shlex
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuned_rule import mcnemar, wilson  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/domain_randomisation.json"

SAMPLES, COLLECT_SEED, TRAIN_SEED, EVAL_SEED = 30000, 1, 0, 2650
# The ranges, chosen a priori to cover the robustness sweep's default levels of these axes
# (delay 0–0.08 s, thrust_scale 0.8–1, wind 0–3 m/s²): nominal to its hardest level.
RANGES = ["delay=0:0.08", "thrust_scale=0.8:1", "wind=0:3"]
SWEEPS = ["delay", "thrust_scale", "wind"]
EPISODES, NOMINAL_EPISODES = 100, 500
# The randomised-data sweep's tuning options (it flies high-mlp alone: they tune nothing). The
# nominal sweep, which flies heuristic:tuned, tunes it with the sweep's default (15 speeds 1–8 m/s
# by 0.5, 20 tuning starts per speed, in every world): eval's finer tuning (29 speeds, 100
# starts) over the 13 levels did not fit the study's time.
TUNING = ["--tuning-starts", "100", "--tuning-grid", "1:8:0.25"]
RULE_TUNING = []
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
                  + ctrl + sweep + ["--episodes", str(EPISODES), "--seed", str(EVAL_SEED)]
                  + (RULE_TUNING if p == "nominal" else TUNING)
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
        if a.steps and name not in a.steps.split(","):
            print(f"{name}: not run (--steps)", file=sys.stderr)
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
    if len(records) < len(STEPS):
        print("not every step has run: no JSON written", file=sys.stderr)
        return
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
            t = json.loads((out / f"policy-{p}.json").read_text())["training"]
            # The settings and the record's figures (not the per-epoch loss curves).
            t["record"] = {k: v for k, v in t["record"].items() if not isinstance(v, (list, dict))}
            rec["training"] = t
        elif kind == "robustness":
            r = json.loads((out / f"robustness-{p}" / "robustness.json").read_text())
            rec["robustness"] = r
        else:
            rec["eval"] = json.loads(stdout.read_text())
        d["steps"][name] = rec
    Path(a.o).write_text(json.dumps(d, indent=1) + "\n")
    print(f"wrote {a.o}", file=sys.stderr)


REQUIRED = {
    "top": ["samples", "collect_seed", "train_seed", "eval_seed", "randomize", "sweeps",
            "episodes_per_level", "nominal_episodes", "tuning", "steps"],
    "step": ["command", "wall_s"],
    "report": ["name", "episodes", "pass_rate", "pass_rate_ci95", "failed_episodes"],
    "robustness": ["seed", "episodes_per_level", "controllers", "perturbations"],
    "eval": ["seed", "episodes", "controllers"],
    "manifest": ["samples_shard", "episodes_shard", "passes", "timing"],
    "training": ["settings", "record"],
}
STEPS = [f"{k}-{p}" for k in ("collect", "train", "robustness", "eval") for p in POLICIES]


def need(obj, kind, where):
    """``obj`` if it is an object with every field ``REQUIRED[kind]``; else exits naming it."""
    if not isinstance(obj, dict):
        raise SystemExit(f"{where}: expected an object, found {type(obj).__name__}")
    missing = [k for k in REQUIRED[kind] if k not in obj]
    if missing:
        raise SystemExit(f"{where}: missing field(s) {', '.join(missing)}")
    return obj


def report(c, where):
    """A controller's report checked: its pass rate and interval agree with the starts missed."""
    need(c, "report", where)
    n, failed = c["episodes"], set(c["failed_episodes"])
    k = n - len(failed)
    if abs(c["pass_rate"] - k / max(n, 1)) > 1e-12:
        raise SystemExit(f"{where}: pass_rate {c['pass_rate']} disagrees with {len(failed)} "
                         f"failed of {n} episodes")
    if any(abs(a - b) > 1e-9 for a, b in zip(c["pass_rate_ci95"], wilson(k, n))):
        raise SystemExit(f"{where}: pass_rate_ci95 {c['pass_rate_ci95']} is not the Wilson "
                         f"interval of {k}/{n}")
    return {"name": c["name"], "n": n, "k": k, "failed": failed, "v": c.get("tuned_speed")}


def load(path):
    """The study's JSON, checked: every step there, both sweeps and both evaluations from the
    same seed, levels and starts; returns {"nominal": {column: report}, "levels": [(key, level,
    {column: report})], "d": d}."""
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"{path}: {e}")
    need(d, "top", "top")
    st = d["steps"]
    for name in STEPS:
        if name not in st:
            raise SystemExit(f"steps: missing step {name}")
        need(st[name], "step", f"steps.{name}")
    for p in POLICIES:
        need(st[f"collect-{p}"].get("manifest"), "manifest", f"steps.collect-{p}.manifest")
        need(st[f"train-{p}"].get("training"), "training", f"steps.train-{p}.training")
    rn = need(st["robustness-nominal"].get("robustness"), "robustness", "steps.robustness-nominal.robustness")
    rr = need(st["robustness-randomised"].get("robustness"), "robustness", "steps.robustness-randomised.robustness")
    for r, w in [(rn, "robustness-nominal"), (rr, "robustness-randomised")]:
        if (r["seed"], r["episodes_per_level"]) != (d["eval_seed"], d["episodes_per_level"]):
            raise SystemExit(f"steps.{w}.robustness: seed {r['seed']} / episodes {r['episodes_per_level']} "
                             f"are not the study's {d['eval_seed']} / {d['episodes_per_level']}")
    if [p["key"] for p in rn["perturbations"]] != d["sweeps"] or \
            [p["key"] for p in rr["perturbations"]] != d["sweeps"]:
        raise SystemExit("robustness: the sweeps' perturbations are not the study's sweeps")
    levels = []
    for i, (pn, pr) in enumerate(zip(rn["perturbations"], rr["perturbations"])):
        if [l["level"] for l in pn["levels"]] != [l["level"] for l in pr["levels"]]:
            raise SystemExit(f"robustness: perturbations[{i}] ({pn['key']}): the two sweeps' levels differ")
        for j, (ln, lr) in enumerate(zip(pn["levels"], pr["levels"])):
            w = f"perturbations[{i}].levels[{j}]"
            cn = {c["name"]: report(c, f"steps.robustness-nominal.robustness.{w}.controllers[{m}]")
                  for m, c in enumerate(ln["controllers"])}
            cr = {c["name"]: report(c, f"steps.robustness-randomised.robustness.{w}.controllers[{m}]")
                  for m, c in enumerate(lr["controllers"])}
            for names, got, run in [(["high-mlp", RULE, STD], cn, "nominal"), (["high-mlp"], cr, "randomised")]:
                absent = [n for n in names if n not in got]
                if absent:
                    raise SystemExit(f"steps.robustness-{run}.robustness.{w}: no controller(s) {', '.join(absent)}")
            row = {A: cn["high-mlp"], B: cr["high-mlp"], RULE: cn[RULE], STD: cn[STD]}
            if len({r["n"] for r in row.values()}) != 1:
                raise SystemExit(f"robustness: {w}: the controllers flew different numbers of starts")
            levels.append((pn["key"], ln["level"], row))
    en = need(st["eval-nominal"].get("eval"), "eval", "steps.eval-nominal.eval")
    er = need(st["eval-randomised"].get("eval"), "eval", "steps.eval-randomised.eval")
    for e, w in [(en, "eval-nominal"), (er, "eval-randomised")]:
        if (e["seed"], e["episodes"]) != (d["eval_seed"], d["nominal_episodes"]):
            raise SystemExit(f"steps.{w}.eval: seed {e['seed']} / episodes {e['episodes']} are not "
                             f"the study's {d['eval_seed']} / {d['nominal_episodes']}")
    gn = {c["name"]: report(c, f"steps.eval-nominal.eval.controllers[{m}]") for m, c in enumerate(en["controllers"])}
    gr = {c["name"]: report(c, f"steps.eval-randomised.eval.controllers[{m}]") for m, c in enumerate(er["controllers"])}
    for names, got, w in [(["high-mlp", RULE, STD], gn, "eval-nominal"), (["high-mlp"], gr, "eval-randomised")]:
        absent = [n for n in names if n not in got]
        if absent:
            raise SystemExit(f"steps.{w}.eval: no controller(s) {', '.join(absent)}")
    nominal = {A: gn["high-mlp"], B: gr["high-mlp"], RULE: gn[RULE], STD: gn[STD]}
    return {"nominal": nominal, "levels": levels, "d": d}


def pct(r):
    lo, hi = wilson(r["k"], r["n"])
    return f"{100 * r['k'] / r['n']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}]"


def pval(p):
    return f"{p:.3f}" if p >= 1e-3 else f"{p:.1e}"


def paired(x, y):
    """`only x / only y, p` of two reports on the same starts."""
    bx, by = len(y["failed"] - x["failed"]), len(x["failed"] - y["failed"])
    return f"{bx} / {by}, p = {pval(mcnemar(bx, by))}"


def render(t):
    d, nominal, levels = t["d"], t["nominal"], t["levels"]
    st = d["steps"]
    out = []
    cols = [A, B, RULE, STD]
    out.append(f"Nominal world, {d['nominal_episodes']} starts (`eval --seed {d['eval_seed']}`); "
               "passed/starts, pass rate [Wilson 95 %]:\n")
    out.append("| controller | passed | pass rate [Wilson 95 %] |")
    out.append("|---|---|---|")
    for c in cols:
        r = nominal[c]
        v = f" (V = {r['v']} m/s)" if r["v"] is not None else ""
        out.append(f"| {c}{v} | {r['k']}/{r['n']} | {pct(r)} |")
    out.append("")
    out.append(f"- randomised against nominal data, start by start: {paired(nominal[B], nominal[A])} "
               "(passed by the randomised-data policy only / by the nominal-data policy only; exact McNemar)")
    out.append(f"- randomised data against {RULE}: {paired(nominal[B], nominal[RULE])}")
    out.append(f"- nominal data against {RULE}: {paired(nominal[A], nominal[RULE])}")
    out.append("")
    out.append(f"Robustness sweep, {d['episodes_per_level']} starts per level (`robustness --seed "
               f"{d['eval_seed']}`: the same starts and draws for every column; {RULE} tuned again in "
               "every world). Pass rate [Wilson 95 %]; the last two columns: starts passed by the "
               "randomised-data policy only / by the other only, exact McNemar p.\n")
    out.append("| perturbation | level | " + " | ".join(cols) + " | randomised vs nominal data | randomised data vs rule |")
    out.append("|---|---|" + "---|" * (len(cols) + 2))
    pooled = {c: [0, 0] for c in cols}
    disc = {"nom": [0, 0], "rule": [0, 0]}
    for key, level, row in levels:
        cells = []
        for c in cols:
            r = row[c]
            v = f" (V = {r['v']})" if c == RULE and r["v"] is not None else ""
            cells.append(pct(r) + v)
        nominal_level = level == {"thrust_scale": 1.0}.get(key, 0.0)
        if not nominal_level:
            for c in cols:
                pooled[c][0] += row[c]["k"]
                pooled[c][1] += row[c]["n"]
            for tag, other in [("nom", A), ("rule", RULE)]:
                disc[tag][0] += len(row[other]["failed"] - row[B]["failed"])
                disc[tag][1] += len(row[B]["failed"] - row[other]["failed"])
        out.append(f"| {key} | {level:g} | " + " | ".join(cells) + f" | {paired(row[B], row[A])} | "
                   f"{paired(row[B], row[RULE])} |")
    out.append("")
    pooled_cells = []
    for c in cols:
        k, n = pooled[c]
        pooled_cells.append(f"{c} {k}/{n} = {pct({'k': k, 'n': n})}")
    out.append("Pooled over the perturbed levels (the same starts in every world, so the pooled "
               "counts are not independent draws; descriptive only): " + "; ".join(pooled_cells)
               + f". Discordant start-world pairs: randomised data only {disc['nom'][0]} vs nominal "
               f"data only {disc['nom'][1]}; randomised data only {disc['rule'][0]} vs {RULE} only "
               f"{disc['rule'][1]}.")
    out.append("")
    out.append("| step | wall [s] | what |")
    out.append("|---|---|---|")
    for p in POLICIES:
        m = st[f"collect-{p}"]["manifest"]
        out.append(f"| collect-{p} | {st[f'collect-{p}']['wall_s']} | {m['samples_shard']} samples, "
                   f"{m['episodes_shard']} episodes, the teacher passed {m['passes']} |")
    for p in POLICIES:
        tr = st[f"train-{p}"]["training"]
        r = tr["record"]
        out.append(f"| train-{p} | {st[f'train-{p}']['wall_s']} | {tr['settings']['epochs']} epochs, "
                   f"seed {tr['settings']['seed']}; test RMSE {r['test_rmse']:.4f} s |")
    for k in ("robustness", "eval"):
        for p in POLICIES:
            out.append(f"| {k}-{p} | {st[f'{k}-{p}']['wall_s']} | |")
    return "<!-- domain_randomisation.py: begin -->\n" + "\n".join(out) + "\n<!-- domain_randomisation.py: end -->"


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("json", nargs="?", default=str(DEFAULT_JSON))
    ap.add_argument("--run", metavar="OUTDIR")
    ap.add_argument("--binary", default=str(ROOT / "target/release/highmpc"))
    ap.add_argument("-o", default=str(DEFAULT_JSON))
    ap.add_argument("--steps", metavar="NAME,...", help="with --run: run only these steps "
                    "(e.g. to run independent ones side by side); the JSON is written once all have run")
    a = ap.parse_args(argv)
    if a.run:
        return run(a)
    print(render(load(Path(a.json))))


if __name__ == "__main__":
    main(sys.argv[1:])
