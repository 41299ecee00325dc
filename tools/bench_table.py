#!/usr/bin/env python3
"""Prints BENCHMARKS.md's tables from the committed JSONs, so that every number in them is a
file's: docs/results/bench.json (``highmpc bench --json``), docs/results/bench_vs_previous.json
(this script's ``--compare``: two binaries' ``bench --json`` run alternately, pair by pair),
docs/results/python_bench.json (``python/benchmarks/bench.py --json``) and the ``results.json``
of the two full reproductions, docs/results/reproduce.json (``highmpc reproduce``) and
docs/results/reproduce_gradient.json (``highmpc reproduce --teacher gradient``).

    python3 tools/bench_table.py [docs/results/bench.json]            # the solver table
    python3 tools/bench_table.py --ratios [docs/results/bench_vs_previous.json]
    python3 tools/bench_table.py --python [docs/results/python_bench.json]
    python3 tools/bench_table.py --algorithm2 [reproduce.json reproduce_gradient.json]
    python3 tools/bench_table.py --compare NEW_BIN BASE_BIN [--runs 5] [--names NEW BASE] [-o docs/results/bench_vs_previous.json]

``--compare`` runs ``BIN bench --json`` for the two binaries in turn (new, base, new, base, ...),
keeps every run's figures and writes, per benchmark, both medians and the median of the pair
ratios new/base (pairing keeps a ratio meaningful while the machine's speed drifts).
"""

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

from _results import Invalid, need

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/bench.json"
DEFAULT_RATIOS = ROOT / "docs/results/bench_vs_previous.json"
DEFAULT_PYTHON = ROOT / "docs/results/python_bench.json"
DEFAULT_REPRODUCTIONS = [ROOT / "docs/results/reproduce.json", ROOT / "docs/results/reproduce_gradient.json"]

# The rows of the ratio table, with the figure compared: (benchmark or profile name, field, label).
RATIO_ROWS = [
    ("cold solve, fixed start", "median_ms", "cold solve, fixed start (median ms)"),
    ("closed loop, warm (150 steps)", "median_ms", "closed loop, warm: median ms"),
    ("closed loop, warm (150 steps)", "p95_ms", "closed loop, warm: p95 ms"),
    ("RTI step (prepare + feedback)", "median_ms", "RTI step (median ms)"),
    ("track MG2: warm closed-loop solve, H = 75", "median_ms", "track MG2, H = 75, warm (median ms)"),
    ("cold, generic RK4, AD (num-dual)", "median_ms", "cold, generic RK4, AD (median ms)"),
    ("kernel: step + Jacobians + Hessian", "median_us", "kernel: step + Jacobians + Hessian (µs per interval)"),
    ("kernel: Riccati factorisation", "median_us", "kernel: Riccati factorisation (µs per interval)"),
    ("profile: cold solve, fixed start", "total_us_per_iteration", "cold solve: µs per iteration"),
    ("profile: cold solve, fixed start", "outside_kernels_us", "cold solve: µs per iteration outside derivatives and factorisation"),
    ("profile: closed loop, warm (150 steps)", "total_us_per_iteration", "warm loop: µs per iteration"),
    ("profile: closed loop, warm (150 steps)", "outside_kernels_us", "warm loop: µs per iteration outside derivatives and factorisation"),
]

# Profile parts in the table's order (the JSON keeps them in a map).
PARTS = ["derivatives", "assembly", "factorization", "solve", "line_search", "residuals", "other"]


def load(path):
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{path}: {e}")


def figures(d):
    """Every comparable figure of one ``bench --json``: {(name, field): value}."""
    out = {}
    for b in d["benchmarks"]:
        for f in ("median_ms", "p95_ms", "median_us", "p95_us"):
            if f in b:
                out[(b["name"], f)] = b[f]
    for p in d["profiles"]:
        parts = p["us_per_iteration"]
        out[(p["name"], "total_us_per_iteration")] = p["total_us_per_iteration"]
        out[(p["name"], "outside_kernels_us")] = p["total_us_per_iteration"] - parts["derivatives"] - parts["factorization"]
        for k, v in parts.items():
            out[(p["name"], k)] = v
    return out


def machine_line(m):
    mem = f", {m['memory_gib']} GiB" if m.get("memory_gib") is not None else ""
    return f"{m['cpu_model']}, {m['cores']} cores{mem}, {m['os']}; kernels: {m['kernels']}"


def table(d):
    if "machine" not in d:
        raise SystemExit("bench.json: no machine description (run a highmpc bench that records it)")
    out = [f"Machine: {machine_line(d['machine'])}.", ""]
    out.append("| benchmark | median | p95 | note |")
    out.append("|---|---|---|---|")
    for b in d["benchmarks"]:
        if "median_us" in b:
            continue
        out.append(f"| {b['name']} | {b['median_ms']:.3f} ms | {b['p95_ms']:.3f} ms | {b['note']} |")
    out.append("")
    out.append("Per Newton iteration (µs; profiling on, each solve's run of median time):")
    out.append("")
    out.append("| profile | " + " | ".join(p.replace("_", " ") for p in PARTS) + " | total | outside the two kernels | iterations |")
    out.append("|---|" + "---|" * (len(PARTS) + 3))
    for p in d["profiles"]:
        parts = p["us_per_iteration"]
        missing = [k for k in PARTS if k not in parts]
        if missing:
            raise SystemExit(f"bench.json: profile {p['name']!r}: no {missing}")
        outside = p["total_us_per_iteration"] - parts["derivatives"] - parts["factorization"]
        cells = " | ".join(f"{parts[k]:.1f}" for k in PARTS)
        out.append(
            f"| {p['name'].removeprefix('profile: ')} | {cells} | {p['total_us_per_iteration']:.1f} | {outside:.1f} "
            f"| {p['iterations']} in {p['solves']} solves |"
        )
    out.append("")
    out.append("| kernel | µs per interval (median) | p95 |")
    out.append("|---|---|---|")
    for b in d["benchmarks"]:
        if "median_us" in b:
            out.append(
                f"| {b['name'].removeprefix('kernel: ')} | {b['median_us']:.3f} | {b['p95_us']:.3f} |"
            )
    return "\n".join(out)


def ratio_table(r):
    out = [
        f"`{r['new']}` against `{r['base']}`, {r['runs']} runs of `bench --json` each, alternated "
        f"(new, base, new, …) on {machine_line(r['machine'])}; medians over the runs, and the median of the "
        "pair-by-pair ratios new/base (below 1: the new binary is faster).",
        "",
        "| figure | previous | new | new / previous |",
        "|---|---|---|---|",
    ]
    for name, field, label in RATIO_ROWS:
        row = next((x for x in r["rows"] if x["name"] == name and x["field"] == field), None)
        if row is None:
            raise SystemExit(f"bench_vs_previous.json: no row {name!r} {field!r}")
        out.append(f"| {label} | {row['base']:.3f} | {row['new']:.3f} | {row['ratio']:.2f} |")
    return "\n".join(out)


def thousands(n):
    return f"{n:,}".replace(",", " ")


# The rows of the Python table: (label, Python figure, native figure, ratio, target key).
PYTHON_ROWS = [
    ("(1) `mpc.solve`, cold, fixed start: median of 200 calls", "solve_python_median_ms", "solve_cli_median_ms",
     "solve_ratio", "solve_ratio_max"),
    ("(2) `solve_batch` of 256, 1 thread", "batch256_python_ms_1t", "batch256_rust_ms_1t",
     "batch256_ratio_1t", "batch256_ratio_max"),
    ("(2) `solve_batch` of 256, 2 threads", "batch256_python_ms_2t", "batch256_rust_ms_2t",
     "batch256_ratio_2t", "batch256_ratio_max"),
    ("(3) environment step with the MLP (predict + step), per step", "env_step_ms", "native_step_ms",
     "env_step_ratio", "env_step_ratio_max"),
]


def ms(x):
    return f"{x:.3f} ms" if x < 10 else f"{x:.1f} ms"


def check_python(d):
    need(d, "python_bench", "command", "rounds", "figures", "round_figures", "targets", "machine")
    need(d["figures"], "python_bench.figures", "solve_python_median_ms", "solve_cli_median_ms", "solve_ratio",
         "batch256_python_ms_1t", "batch256_python_ms_2t", "batch256_speedup_2t_vs_1t")
    f, r = d["figures"], d["round_figures"]
    for key in r:
        if len(r[key]) != d["rounds"]:
            raise Invalid(f"python_bench.round_figures.{key}: {len(r[key])} rounds, not {d['rounds']}")
    # (1) and (2) are the fastest round, (3) the median round (bench.py).
    for key, value in f.items():
        if key not in r:
            continue
        want = statistics.median(r[key]) if key in ("env_step_ms", "native_step_ms") else min(r[key])
        if abs(value - want) > 1e-9 * max(abs(want), 1.0):
            raise Invalid(f"python_bench.figures.{key}: {value} is not its rounds' {want}")
    for _, py, native, ratio, _ in PYTHON_ROWS:
        if py in f and abs(f[ratio] - f[py] / f[native]) > 1e-9:
            raise Invalid(f"python_bench.figures.{ratio} is not {py} / {native}")
    if abs(f["batch256_speedup_2t_vs_1t"] - f["batch256_python_ms_1t"] / f["batch256_python_ms_2t"]) > 1e-9:
        raise Invalid("python_bench.figures.batch256_speedup_2t_vs_1t is not the 1-thread batch / the 2-thread one")


def load_line(d):
    before, after = d.get("load_average") or (None, None)
    if before is None or after is None:
        return ""
    return f" The host's 1-minute load average was {before:.1f} before the run and {after:.1f} after it."


def python_table(d):
    check_python(d)
    f, t = d["figures"], d["targets"]
    out = [
        f"Machine: {machine_line(d['machine'])}. `{d['command']}`: {d['rounds']} rounds of each measurement, "
        "Python and native alternated in each round; (1) and (2) show the fastest round, (3) the median round."
        + load_line(d),
        "",
        "| | Python | native | Python / native | target |",
        "|---|---|---|---|---|",
    ]
    for label, py, native, ratio, target in PYTHON_ROWS:
        if py not in f:
            continue
        out.append(f"| {label} | {ms(f[py])} | {ms(f[native])} | {f[ratio]:.2f} | ≤ {t[target]:.2f} |")
        if py == "batch256_python_ms_2t":
            out.append(
                f"| (2) 2 threads against 1, Python | {f['batch256_speedup_2t_vs_1t']:.2f}× | | | "
                f"≥ {t['batch256_speedup_2t_vs_1t_min']:.1f}× on two real cores |"
            )
    if "env_step_ms" not in f:
        out += ["", "(3) was not measured: the run had no policy file."]
    return "\n".join(out)


def check_reproduction(d, name):
    need(d, name, "quick", "seed", "collection", "training", "evaluation", "timings_s")
    need(d["timings_s"], f"{name}: timings_s", "algorithm1_s", "collect_s", "train_s", "eval_s", "robustness_s",
         "flights_s", "total_s")
    need(d["collection"], f"{name}: collection", "samples_shard", "episodes_shard", "timing", "solver")
    need(d["collection"]["timing"], f"{name}: collection.timing", "samples_per_s")
    need(d["collection"]["solver"], f"{name}: collection.solver", "search_solves")
    need(d["training"], f"{name}: training", "samples", "epochs")
    for i, c in enumerate(d["evaluation"]["controllers"]):
        need(c, f"{name}: evaluation.controllers[{i}]", "name", "episodes", "pass_rate", "failed_episodes",
             "step_ms", "policy_ms")
        passed = c["episodes"] - len(c["failed_episodes"])
        if c["episodes"] < 1 or abs(c["pass_rate"] - passed / c["episodes"]) > 1e-12:
            raise Invalid(f"{name}: evaluation.controllers[{i}]: pass_rate is not the share of episodes not in "
                          "failed_episodes")


def duration(ms):
    """A time given in ms, in µs below a tenth of a millisecond."""
    return f"{1e3 * ms:.2f} µs" if ms < 0.1 else f"{ms:.2f} ms"


def teacher(d):
    return d["collection"].get("settings", {}).get("teacher", {}).get("method", "wml")


TEACHERS = {"wml": "Algorithm 1 teacher", "gradient": "gradient teacher"}
COMMANDS = {"wml": "highmpc reproduce", "gradient": "highmpc reproduce --teacher gradient"}


def algorithm2_table(runs):
    """The stages of full reproductions side by side: `runs` is [(file name, results.json)]."""
    for name, d in runs:
        check_reproduction(d, name)
    heads = [f"{TEACHERS.get(teacher(d), teacher(d))} (`{name}`)" for name, d in runs]
    scale = lambda d: "reduced scale (`--quick`)" if d["quick"] else "full scale"
    made = "; ".join(f"`{name}` by `{COMMANDS.get(teacher(d), 'highmpc reproduce')}` at {scale(d)}, seed {d['seed']}"
                     for name, d in runs)
    out = [
        f"Each column is the `results.json` of one run, committed as it was written ({made}). "
        "The files do not record the machine or the threads.",
        "",
        "| stage | " + " | ".join(heads) + " |",
        "|---|" + "---|" * len(runs),
    ]

    def row(label, cell):
        out.append(f"| {label} | " + " | ".join(cell(d) for _, d in runs) + " |")

    def collection(d):
        c = d["collection"]
        per = c["solver"]["search_solves"] / max(c["samples_shard"], 1)
        return (f"{thousands(c['samples_shard'])} samples from {c['episodes_shard']} episodes in "
                f"{d['timings_s']['collect_s']:.0f} s ({c['timing']['samples_per_s']:.0f} samples/s; "
                f"{thousands(c['solver']['search_solves'])} search solves, {per:.1f} per sample)")

    def evaluation(d):
        cs = d["evaluation"]["controllers"]
        main = [c for c in cs if c["name"] != "high-search"]
        search = [c for c in cs if c["name"] == "high-search"]
        n = main[0]["episodes"] if main else 0
        more = f" + {search[0]['episodes']} of `high-search`" if search else ""
        return f"{n} episodes × {len(main)} controllers{more}: {d['timings_s']['eval_s']:.0f} s"

    row("Algorithm 1 at the fixed start", lambda d: f"{d['timings_s']['algorithm1_s']:.1f} s")
    row("data collection", collection)
    row("training", lambda d: f"{thousands(d['training']['samples'])} samples × {thousands(d['training']['epochs'])} "
        f"epochs: {d['timings_s']['train_s']:.0f} s")
    row("evaluation", evaluation)
    row("the short robustness sweep", lambda d: f"{d['timings_s']['robustness_s']:.0f} s")
    row("example flights", lambda d: f"{d['timings_s']['flights_s']:.0f} s")
    row("end to end", lambda d: f"**{d['timings_s']['total_s']:.0f} s**")

    names = []
    for _, d in runs:
        for c in d["evaluation"]["controllers"]:
            if c["name"] not in names:
                names.append(c["name"])
    out += [
        "",
        "The closed loop of each run's evaluation (the same starts for every controller of a run): the share of "
        "episodes passed, the whole step's latency (decision + MPC) in ms and the decision's alone (the MLP, the "
        "rule or `high-search`'s search), median / p95:",
        "",
        "| controller | " + " | ".join(f"{TEACHERS.get(teacher(d), teacher(d))}: {w}" for _, d in runs
                                      for w in ("passed", "step", "decision")) + " |",
        "|---|" + "---|" * (3 * len(runs)),
    ]
    for n in names:
        cells = []
        for _, d in runs:
            c = next((c for c in d["evaluation"]["controllers"] if c["name"] == n), None)
            if c is None:
                cells += ["—"] * 3
                continue
            s, p = c["step_ms"], c["policy_ms"]
            cells += [f"{100 * c['pass_rate']:.1f} % of {c['episodes']}", f"{s['median']:.3f} / {s['p95']:.2f}",
                      f"{duration(p['median'])} / {duration(p['p95'])}"]
        out.append(f"| `{n}` | " + " | ".join(cells) + " |")
    return "\n".join(out)


def compare(new, base, runs, out, names=None):
    per = {"new": [], "base": []}
    machine = None
    for i in range(runs):
        for key, binary in (("new", new), ("base", base)):
            p = subprocess.run([binary, "bench", "--json"], capture_output=True, text=True, check=True)
            d = json.loads(p.stdout)
            machine = d.get("machine", machine)
            per[key].append(figures(d))
            print(f"run {i + 1}/{runs} {key} done", file=sys.stderr)
    rows = []
    for name, field, _ in RATIO_ROWS:
        key = (name, field)
        a = [f[key] for f in per["new"]]
        b = [f[key] for f in per["base"]]
        rows.append(
            {
                "name": name,
                "field": field,
                "new": statistics.median(a),
                "base": statistics.median(b),
                "ratio": statistics.median(x / y for x, y in zip(a, b)),
                "new_runs": a,
                "base_runs": b,
            }
        )
    new_name, base_name = names or (Path(new).name, Path(base).name)
    doc = {"new": new_name, "base": base_name, "runs": runs, "machine": machine, "rows": rows}
    Path(out).write_text(json.dumps(doc, indent=1) + "\n")


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("json", nargs="*", help="the file(s) to read (default: the committed one(s))")
    part = ap.add_mutually_exclusive_group()
    part.add_argument("--ratios", action="store_true", help="print the ratio table of a --compare file")
    part.add_argument("--python", action="store_true", help="print the Python bindings' table of a bench.py --json file")
    part.add_argument("--algorithm2", action="store_true", help="print the stages of full reproductions side by side")
    part.add_argument("--compare", nargs=2, metavar=("NEW_BIN", "BASE_BIN"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--names", nargs=2, metavar=("NEW", "BASE"), help="what the two binaries are (default: their file names)")
    ap.add_argument("-o", "--out", default=str(DEFAULT_RATIOS))
    a = ap.parse_args(argv)
    if len(a.json) > 1 and not a.algorithm2:
        ap.error("one JSON file, except with --algorithm2")
    one = a.json[0] if a.json else None
    try:
        if a.compare:
            compare(a.compare[0], a.compare[1], a.runs, a.out, a.names)
        elif a.ratios:
            print(ratio_table(load(one or DEFAULT_RATIOS)))
        elif a.python:
            print(python_table(load(one or DEFAULT_PYTHON)))
        elif a.algorithm2:
            paths = [Path(p) for p in a.json] or DEFAULT_REPRODUCTIONS
            print(algorithm2_table([(p.name, load(p)) for p in paths]))
        else:
            print(table(load(one or DEFAULT_JSON)))
    except Invalid as e:
        raise SystemExit(f"bench_table.py: {e}")


if __name__ == "__main__":
    main(sys.argv[1:])
