#!/usr/bin/env python3
"""Prints BENCHMARKS.md's solver tables from the committed JSONs, so that every number in the
section "Solver" is a file's: docs/results/bench.json (``highmpc bench --json``) and
docs/results/bench_vs_previous.json (this script's ``--compare``: two binaries' ``bench --json``
run alternately, pair by pair).

    python3 tools/bench_table.py [docs/results/bench.json]            # the solver table
    python3 tools/bench_table.py --ratios [docs/results/bench_vs_previous.json]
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

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/bench.json"
DEFAULT_RATIOS = ROOT / "docs/results/bench_vs_previous.json"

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
    ap.add_argument("json", nargs="?")
    ap.add_argument("--ratios", action="store_true", help="print the ratio table of a --compare file")
    ap.add_argument("--compare", nargs=2, metavar=("NEW_BIN", "BASE_BIN"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--names", nargs=2, metavar=("NEW", "BASE"), help="what the two binaries are (default: their file names)")
    ap.add_argument("-o", "--out", default=str(DEFAULT_RATIOS))
    a = ap.parse_args(argv)
    if a.compare:
        compare(a.compare[0], a.compare[1], a.runs, a.out, a.names)
    elif a.ratios:
        print(ratio_table(load(a.json or DEFAULT_RATIOS)))
    else:
        print(table(load(a.json or DEFAULT_JSON)))


if __name__ == "__main__":
    main(sys.argv[1:])
