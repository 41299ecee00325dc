#!/usr/bin/env python3
"""Prints the README's difficulty table (section "Where does the decision matter?") from
docs/results/difficulty.json (``highmpc difficulty``'s difficulty.json), so that every number in
it is the committed JSON's.

    python3 tools/difficulty_table.py [docs/results/difficulty.json]

Checks the JSON as it reads it: every field it prints must be there, each pass rate must agree
with the starts missed, and each margin and paired comparison with the two controllers' results
(recomputed here); an error names the field and exits non-zero with nothing printed.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import tuned_rule  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/difficulty.json"

REQUIRED = {
    "map": ["episodes", "seed", "controllers", "tuning", "tuning_stream", "high_search",
            "decisive_points", "decisive_cells", "nominal", "axes", "wall_time_s"],
    "track_map": ["track", "search_every"],
    "tuning": ["grid", "starts", "seed"],
    "high_search": ["samples", "max_iterations", "warm"],
    "axis": ["key", "nominal_value", "points"],
    "point": ["value", "x", "nominal", "cell"],
    "cell": ["label", "controllers", "margins"],
    "controller": ["name", "episodes", "passes", "pass_rate", "pass_rate_ci95", "failed_episodes",
                   "final_goal_distance_m", "at_bounds_fraction", "miss_m"],
    "quantiles": ["median", "p95"],
    "margin": ["controller", "over", "points", "points_ci95", "disjoint", "decisive", "paired"],
    "paired": ["first", "second", "episodes", "only_first_passed", "only_second_passed", "p_value"],
}

RULE = "heuristic:tuned"
SEARCH = "high-search"


def need(obj, kind, where):
    return tuned_rule.need(obj, kind, where, REQUIRED)


mcnemar = tuned_rule.mcnemar


def check_cell(cell, names, where):
    need(cell, "cell", where)
    by = {}
    for i, c in enumerate(cell["controllers"]):
        w = f"{where}.controllers[{i}]"
        need(c, "controller", w)
        need(c["final_goal_distance_m"], "quantiles", f"{w}.final_goal_distance_m")
        need(c["miss_m"], "quantiles", f"{w}.miss_m")
        n, failed = c["episodes"], set(c["failed_episodes"])
        if c["passes"] != n - len(failed) or abs(c["pass_rate"] - c["passes"] / max(n, 1)) > 1e-12:
            raise SystemExit(f"{w}: pass_rate {c['pass_rate']} and passes {c['passes']} disagree "
                             f"with {len(failed)} failed of {n} episodes")
        if c["name"] == RULE and "tuned_speed" not in c:
            raise SystemExit(f"{w}: missing field(s) tuned_speed")
        by[c["name"]] = c
    absent = [n for n in names if n not in by]
    if absent:
        raise SystemExit(f"{where}: no controller(s) {', '.join(absent)}")
    margins = {}
    for i, m in enumerate(cell["margins"]):
        w = f"{where}.margins[{i}]"
        need(m, "margin", w)
        need(m["paired"], "paired", f"{w}.paired")
        a, r = by[m["controller"]], by[m["over"]]
        fa, fr = set(a["failed_episodes"]), set(r["failed_episodes"])
        only_a, only_r = len(fr - fa), len(fa - fr)
        p = m["paired"]
        if (p["only_first_passed"], p["only_second_passed"]) != (only_a, only_r) \
                or abs(p["p_value"] - mcnemar(only_a, only_r)) > 1e-9:
            raise SystemExit(f"{w}.paired: disagrees with the failed episodes "
                             f"({only_a} / {only_r}, p {mcnemar(only_a, only_r):.3g})")
        if abs(m["points"] - 100 * (a["pass_rate"] - r["pass_rate"])) > 1e-9:
            raise SystemExit(f"{w}: points {m['points']} disagree with the pass rates")
        disjoint = a["pass_rate_ci95"][0] > r["pass_rate_ci95"][1]
        if m["disjoint"] != disjoint or m["decisive"] != (disjoint and m["points"] >= 10):
            raise SystemExit(f"{w}: disjoint/decisive disagree with the intervals")
        margins[m["controller"]] = m
    return by, margins


def pct(x):
    return f"{100 * x:.0f}"


def rate(c):
    lo, hi = c["pass_rate_ci95"]
    v = f" (V = {c['tuned_speed']:g})" if c.get("tuned_speed") is not None else ""
    return f"{c['passes']}/{c['episodes']} = {pct(c['pass_rate'])} % [{pct(lo)}, {pct(hi)}]{v}"


def pval(p):
    return f"{p:.2f}" if p >= 1e-2 else f"{p:.1e}"


def cells(d):
    """(task label, cell) for the nominal cell, then every axis's other values."""
    out = [("nominal", d["nominal"], "nominal")]
    for i, a in enumerate(d["axes"]):
        need(a, "axis", f"axes[{i}]")
        for j, p in enumerate(a["points"]):
            need(p, "point", f"axes[{i}].points[{j}]")
            if not p["nominal"]:
                out.append((f"`{a['key']}` = {p['value']}", p["cell"], f"axes[{i}].points[{j}].cell"))
    return out


def table(d):
    need(d, "map", "difficulty.json")
    t = need(d["tuning"], "tuning", "tuning")
    hs = need(d["high_search"], "high_search", "high_search")
    names = d["controllers"]
    rows = []
    for label, cell, where in cells(d):
        by, margins = check_cell(cell, names, where)
        rows.append((label, by, margins))
    grid = t["grid"]
    step = f" in steps of {grid[1] - grid[0]:g}" if len(grid) > 2 else ""
    shown = [n for n in names if n.startswith("high-")]
    if "track" in d:
        every = need(d, "track_map", "difficulty.json")["search_every"]
        task = f"Track `{d['track']}`, seed {d['seed']}"
        search = (f"the teacher online: the track's multi-start search first, then warm-started "
                  f"every {every} steps ({hs['samples']} samples, ≤ {hs['max_iterations']} iterations), "
                  "its last choice counted down in between; a start passes when it passes every gate")
    else:
        task = f"Seed {d['seed']}"
        search = (f"Algorithm 1 online at every step ({hs['samples']} samples, ≤ {hs['max_iterations']} "
                  f"iterations{', warm-started' if hs['warm'] else ''})"
                  f"{', deciding the weight spread α with t_tra' if hs.get('search_alpha') else ''}")
    out = [
        f"{task}: {d['episodes']} evaluation starts per cell, the same for every controller "
        f"in a cell; `heuristic:tuned` tuned again in every cell's task (V from {grid[0]:g}–{grid[-1]:g} "
        f"m/s{step}, {t['starts']} tuning starts of seed {t['seed']}, stream {d['tuning_stream']}, never "
        f"the evaluation's); `high-search`: {search}. Pass rate: "
        "passed/starts = % [Wilson 95 %]; margin over `heuristic:tuned` in points [Newcombe 95 %]; "
        "only A / only rule: starts one of the two passed alone, exact McNemar p.",
        "",
    ]
    head = ["task"] + [f"`{n}`" for n in names]
    for n in shown:
        head += [f"`{n}` − rule [points]", f"only `{n}` / only rule (p)"]
    out.append("| " + " | ".join(head) + " |")
    out.append("|" + "---|" * len(head))
    for label, by, margins in rows:
        r = [label] + [rate(by[n]) for n in names]
        for n in shown:
            m = margins.get(n)
            if m is None:
                r += ["", ""]
                continue
            lo, hi = m["points_ci95"]
            v = f"{m['points']:+.0f} [{lo:+.0f}, {hi:+.0f}]"
            r += [f"**{v}**" if m["decisive"] else v,
                  f"{m['paired']['only_first_passed']} / {m['paired']['only_second_passed']} "
                  f"({pval(m['paired']['p_value'])})"]
        out.append("| " + " | ".join(r) + " |")
    out += [
        "",
        "Flight quality, " + " / ".join(f"`{n}`" for n in names) + ":",
        "",
        "| task | final distance to the goal, median [m] | inputs at a bound | miss, median [m] |",
        "|---|---|---|---|",
    ]
    for label, by, _ in rows:
        goal = " / ".join(f"{by[n]['final_goal_distance_m']['median']:.2f}" for n in names)
        bound = " / ".join(f"{100 * by[n]['at_bounds_fraction']:.1f} %" for n in names)
        miss = " / ".join(f"{by[n]['miss_m']['median']:.3f}" for n in names)
        out.append(f"| {label} | {goal} | {bound} | {miss} |")
    decisive = d["decisive_cells"]
    found = [label for label, _, m in rows if SEARCH in m and m[SEARCH]["decisive"]]
    if len(found) != len(decisive):
        raise SystemExit(f"decisive_cells: {decisive} disagree with the margins ({found})")
    out.append("")
    if decisive:
        out.append(f"Cells where `high-search` beats the tuned rule by ≥ {d['decisive_points']:g} points "
                   f"with disjoint Wilson intervals: {', '.join(found)}.")
    else:
        out.append(f"No cell where `high-search` beats the tuned rule by ≥ {d['decisive_points']:g} "
                   "points with disjoint Wilson intervals.")
    out.append(f"Wall time of the map: {d['wall_time_s'] / 60:.0f} min.")
    return "\n".join(out)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("json", nargs="?", default=str(DEFAULT_JSON))
    a = ap.parse_args(argv)
    try:
        d = json.loads(Path(a.json).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{a.json}: {e}")
    try:
        text = table(d)
    except (KeyError, TypeError, IndexError) as e:
        raise SystemExit(f"{a.json}: malformed: {e!r}")
    print(text)


if __name__ == "__main__":
    main(sys.argv[1:])
