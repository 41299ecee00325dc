#!/usr/bin/env python3
"""Prints the README's results of the default reproduction (section "Results (from `highmpc
reproduce`)") from the `results.json` of a full `highmpc reproduce` committed in docs/results,
so that every number of ours in it is the committed JSON's (the paper's column is the paper's):

    python3 tools/reproduce_table.py [docs/results/reproduce.json] [--part algorithm1|algorithm2]
    python3 tools/reproduce_table.py docs/results/reproduce_gradient.json --part gradient-teacher

The JSON is the run's `results.json`, copied as it was written. The part `gradient-teacher`
reads a `reproduce --teacher gradient` run and compares it with the default run beside it
(docs/results/reproduce.json). Standard library only.
"""

import json
from pathlib import Path

from _results import Invalid, need, main

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "docs/results/reproduce.json"

# The paper's figures at its fixed start (Song & Scaramuzza 2020, Sec. V-A).
PAPER = {"t_tra": "1.25", "yz_high": "0.24", "yz_standard": "0.30"}

LABELS = {
    "high-mlp": "`high-mlp` (MLP → t_tra → MPC)",
    "standard": "`standard` (w_k = 1)",
    "countdown:1": "`countdown:1` (t_tra = 1 − t)",
}


def check(d):
    need(d, "results", "quick", "seed", "algorithm1", "collection", "training", "evaluation", "timings_s")
    a = d["algorithm1"]
    need(a, "algorithm1", "t_tra", "solves", "distinct_solves", "wall_ms", "traversal", "learning_curves")
    need(a["traversal"], "algorithm1.traversal", "high", "standard")
    for k in ("high", "standard"):
        need(a["traversal"][k], f"algorithm1.traversal.{k}", "yz_error_m", "at_bounds_fraction")
    need(d["training"], "training", "samples", "epochs", "validation_rmse_s", "test_rmse_s", "test_rmse_before_gate_s")
    need(d["collection"], "collection", "episodes_shard", "samples_shard", "solver")
    need(d["evaluation"], "evaluation", "seed", "controllers", "paired")
    need(d["timings_s"], "timings_s", "total_s")
    need(d["collection"]["solver"], "collection.solver", "search_solves", "search_failures",
         "search_recovered_by_cold_restart")
    for i, p in enumerate(d["evaluation"]["paired"]):
        need(p, f"evaluation.paired[{i}]", "first", "second", "only_first_passed", "only_second_passed", "p_value")
    for i, c in enumerate(d["evaluation"]["controllers"]):
        where = f"evaluation.controllers[{i}]"
        need(c, where, "name", "episodes", "pass_rate", "pass_rate_ci95", "miss_m", "final_goal_distance_m",
             "at_bounds_fraction", "failures", "recovered_by_cold_restart", "solve_ms", "failed_episodes")
        passed = c["episodes"] - len(c["failed_episodes"])
        if c["episodes"] < 1 or abs(c["pass_rate"] - passed / c["episodes"]) > 1e-12:
            raise Invalid(f"{where}: pass_rate {c['pass_rate']} is not the share of episodes not in failed_episodes")


def thousands(n):
    return f"{n:,}".replace(",", " ")


def algorithm1(d, name):
    a = d["algorithm1"]
    hi, st = a["traversal"]["high"], a["traversal"]["standard"]
    beta0 = 3.0
    seeds = next((c.get("final_t_tra") for c in a["learning_curves"] if c["beta0"] == beta0), None)
    over = ""
    if seeds:
        over = (f" (seeds 0–{len(seeds) - 1}: mean {sum(seeds) / len(seeds):.3f}, "
                f"range {min(seeds):.3f}–{max(seeds):.3f})")

    def at_crossing(m):
        e = m.get("yz_error_at_crossing_m")
        return "no crossing" if e is None else f"{e:.3f}"

    rows = [
        ("t_tra* [s]", f"{a['t_tra']:.3f}{over}", PAPER["t_tra"]),
        ("y–z error at the traversal, High-MPC [m]", f"{hi['yz_error_m']:.3f}", PAPER["yz_high"]),
        ("y–z error at the traversal, standard MPC, read at High-MPC's `t_tra*` node [m]",
         f"{st['yz_error_m']:.3f}", PAPER["yz_standard"]),
        ("y–z error where the plan crosses the gate plane, High-MPC / standard [m]",
         f"{at_crossing(hi)} / {at_crossing(st)}", "—"),
        ("inputs at a bound, High-MPC / standard",
         f"{100 * hi['at_bounds_fraction']:.1f} % / {100 * st['at_bounds_fraction']:.1f} %", "less for High-MPC"),
        (f"wall time of the search ({a['solves']} samples, {a['distinct_solves']} distinct solves)",
         f"{a['wall_ms'] / 1e3:.2f} s", "—"),
    ]
    lines = [f"From `docs/results/{name}`:", "",
             "| quantity | highmpc (seed 0) | paper |", "|---|---|---|"]
    lines += [f"| {q} | {v} | {p} |" for q, v, p in rows]
    return "\n".join(lines)


def label(c):
    name = c["name"]
    if name == "high-search":
        return f"`high-search` (Algorithm 1 online, {c['episodes']} episodes)"
    if c.get("tuned_speed") is not None:
        return f"`heuristic:tuned` (t_tra = distance / V, V = {c['tuned_speed']:g} tuned on starts of its own)"
    return LABELS.get(name, f"`{name}`")


def algorithm2(d):
    t, c, ev = d["training"], d["collection"], d["evaluation"]
    controllers = ev["controllers"]
    main = [x for x in controllers if x["name"] != "high-search"]
    n = main[0]["episodes"] if main else 0
    scale = "reduced scale (`--quick`)" if d["quick"] else "full scale"
    lines = [
        f"Algorithm 2, `highmpc reproduce` at {scale} (seed {d['seed']}): {thousands(c['samples_shard'])} samples "
        f"from {c['episodes_shard']} random episodes; MLP trained {t['epochs']} epochs with whole episodes held "
        f"out: validation RMSE {t['validation_rmse_s']:.3f} s, test RMSE {t['test_rmse_s']:.3f} s, "
        f"{t['test_rmse_before_gate_s']:.3f} s before the gate"
        + (f" where the labels' spread is {t['test_label_std_before_gate_s']:.2f} s"
           if t.get("test_label_std_before_gate_s") is not None else "")
        + f". Closed loop over {n} random starts (docs/problem.md §4, evaluation seed {ev['seed']}) drawn "
        f"apart from the collection's, the same starts for every controller; {d['timings_s']['total_s']:.0f} s "
        "end to end:",
        "",
        "| controller | pass rate [Wilson 95 % interval] | miss median / p95 [m] | final distance to goal [m] "
        "| inputs at a bound | solver failures (steps) / rescued by a cold restart | solve ms median |",
        "|---|---|---|---|---|---|---|",
    ]
    for x in controllers:
        lo, hi = x["pass_rate_ci95"]
        rate = f"{100 * x['pass_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
        if x is controllers[0]:
            rate = f"**{100 * x['pass_rate']:.1f} %** [{100 * lo:.1f}, {100 * hi:.1f}]"
        lines.append(
            f"| {label(x)} | {rate} | {x['miss_m']['median']:.3f} / {x['miss_m']['p95']:.3f} | "
            f"{x['final_goal_distance_m']['median']:.2f} | {100 * x['at_bounds_fraction']:.1f} % | "
            f"{x['failures']} / {x['recovered_by_cold_restart']} | {x['solve_ms']['median']:.2f} |")
    first = controllers[0]["name"]
    pairs = [p for p in ev["paired"] if p["first"] == first]
    if pairs:
        parts = [f"{p['second']} {p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.2g})"
                 for p in pairs]
        lines += ["", f"Start by start against {first} (starts only it passed / only the other passed, exact "
                  "McNemar p): " + "; ".join(parts) + "."]
    s = c["solver"]
    failed = sum(s.get("search_failures_by_status", {}).values())
    lines += ["", f"The collection's searches: {thousands(s['search_solves'])} MPC solves, of which "
              f"{thousands(s['search_recovered_by_cold_restart'])} failed and were rescued by a cold restart "
              f"with the default settings and {thousands(failed)} failed also then (the "
              f"{thousands(s['search_failures'])} samples they scored took their batch's worst reward)."]
    return "\n".join(lines)


def teacher_method(d):
    return d["collection"].get("settings", {}).get("teacher", {}).get("method", "wml")


def rate(c):
    lo, hi = c["pass_rate_ci95"]
    return f"{100 * c['pass_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def gradient_teacher(d, name):
    """The gradient teacher's run against the default (Algorithm 1's) run beside it."""
    if teacher_method(d) != "gradient":
        raise Invalid(f"collection.settings.teacher.method is {teacher_method(d)!r}, expected 'gradient'")
    w = json.loads(DEFAULT.read_text())
    check(w)
    if teacher_method(w) != "wml":
        raise Invalid(f"{DEFAULT.name}: collection.settings.teacher.method is not 'wml'")
    need(d["collection"], "collection", "teacher_comparison", "timing")
    tc = d["collection"]["teacher_comparison"]
    need(tc, "collection.teacher_comparison", "count", "median_abs_diff_s", "p95_abs_diff_s")

    def by_name(r, n):
        found = [c for c in r["evaluation"]["controllers"] if c["name"] == n]
        if not found:
            raise Invalid(f"evaluation: no controller {n}")
        return found[0]

    def per_sample(r):
        c = r["collection"]
        return c["solver"]["search_solves"] / max(c["samples_shard"], 1)

    g_mlp, w_mlp = by_name(d, "high-mlp"), by_name(w, "high-mlp")
    (g_lo, g_hi), (w_lo, w_hi) = g_mlp["pass_rate_ci95"], w_mlp["pass_rate_ci95"]
    if g_lo > w_hi or g_hi < w_lo:
        verdict = "better than Algorithm 1's" if g_lo > w_hi else "worse than Algorithm 1's"
        verdict += ", the intervals disjoint"
    else:
        verdict = "level with Algorithm 1's within the noise (the intervals overlap)"
    return (
        f"In `highmpc reproduce --teacher gradient` (full scale, seed {d['seed']}; `docs/results/{name}`, "
        f"{d['timings_s']['total_s']:.0f} s end to end on two shared cores) the teacher took "
        f"**{per_sample(d):.1f} search solves per sample** against Algorithm 1's {per_sample(w):.1f} in the "
        f"default run (`docs/results/{DEFAULT.name}`); its collection of {thousands(d['collection']['samples_shard'])} "
        f"samples took {d['timings_s']['collect_s']:.0f} s ({d['collection']['timing']['samples_per_s']:.0f} "
        f"samples/s), Algorithm 1's {w['timings_s']['collect_s']:.0f} s "
        f"({w['collection']['timing']['samples_per_s']:.0f} samples/s; two runs, not side by side). Its labels "
        f"differ from a cold Algorithm 1 search at the same state by a median of {tc['median_abs_diff_s']:.3f} s "
        f"(p95 {tc['p95_abs_diff_s']:.3f} s over {tc['count']} checked steps; the manifest's "
        f"`teacher_comparison`), and the MLP trained on them is {verdict}: it passes {rate(g_mlp)} of the {g_mlp['episodes']} evaluation starts (seed "
        f"{d['evaluation']['seed']}), against {rate(w_mlp)} for Algorithm 1's (standard MPC "
        f"{100 * by_name(d, 'standard')['pass_rate']:.1f} % on the same starts), with a test RMSE of "
        f"{d['training']['test_rmse_s']:.3f} s against {w['training']['test_rmse_s']:.3f} s."
    )


def render(d, name, part):
    if part == "gradient-teacher":
        return gradient_teacher(d, name)
    return algorithm1(d, name) if part == "algorithm1" else algorithm2(d)


if __name__ == "__main__":
    main(__doc__, DEFAULT, check, render, parts=["algorithm1", "algorithm2", "gradient-teacher"])
