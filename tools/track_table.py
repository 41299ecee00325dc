#!/usr/bin/env python3
"""Prints the README's track results (section "Tracks of gates") from the results.json of a
`highmpc reproduce --track` run committed in docs/results, so that every number in it is the
committed JSON's:

    python3 tools/track_table.py [docs/results/reproduce_mg2_gradient.json]

The JSON is the run's `results.json`, copied as it was written (`reproduce --track mg2
--teacher gradient`, full scale). Standard library only.
"""

from pathlib import Path

from _results import Invalid, need, main

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "docs/results/reproduce_mg2_gradient.json"


def check(d):
    need(d, "results", "track", "seed", "teacher", "threads", "quick", "timings_s", "collection", "evaluation", "paired", "high_search_every")
    need(d["timings_s"], "timings_s", "total_s", "collect_s", "evaluation_s")
    need(d["collection"], "collection", "episodes", "samples")
    for i, p in enumerate(d["paired"]):
        need(p, f"paired[{i}]", "first", "second", "only_first_passed", "only_second_passed", "p_value")
    if not d["evaluation"]:
        raise Invalid("evaluation: no controllers")
    for i, c in enumerate(d["evaluation"]):
        where = f"evaluation[{i}]"
        need(c, where, "name", "episodes", "all_gates_passed", "pass_rate", "pass_rate_ci95", "gates", "failures")
        if c["episodes"] < 1 or abs(c["pass_rate"] - c["all_gates_passed"] / c["episodes"]) > 1e-12:
            raise Invalid(f"{where}: pass_rate {c['pass_rate']} is not all_gates_passed / episodes")
        for g in c["gates"]:
            need(g, f"{where}.gates[{g.get('gate', '?')}]", "gate", "pass_rate")
            if g["pass_rate"] + 1e-12 < c["pass_rate"]:
                raise Invalid(f"{where}: gate {g['gate']} passed less often than all gates")


def pct(x):
    return f"{100 * x:.1f} %"


def label(c, d):
    name = c["name"]
    if name == "high-search":
        return f"high-search (the teacher online every {d['high_search_every']} steps, the first {c['episodes']} starts)"
    if name == "heuristic":
        return "heuristic (t_i = path length to gate i / 3 m/s)"
    if name.startswith("heuristic:tuned") and c.get("tuned_speed") is not None:
        return f"heuristic:tuned (V = {c['tuned_speed']:g}, tuned on starts of its own)"
    return name


def pvalue(p):
    return f"{p:.2g}"


def render(d, name):
    t = d["timings_s"]
    first = d["evaluation"][0]
    scale = "quick" if d["quick"] else "full scale"
    lines = [
        f"`highmpc reproduce --track {d['track']} --teacher {d['teacher']}` ({scale}, seed {d['seed']}, "
        f"{d['threads']} threads; `docs/results/{name}`): {t['total_s']:.0f} s end to end, of which "
        f"the collection {t['collect_s']:.0f} s ({d['collection']['episodes']} episodes, "
        f"{d['collection']['samples']} samples) and the evaluation {t['evaluation_s']:.0f} s. From "
        f"{first['episodes']} random starts (evaluation seed {d['seed']}), the same for every controller, "
        "all gates passed:",
        "",
    ]
    gates = len(first["gates"])
    head = "| controller | all gates [Wilson 95 %] | " + " | ".join(f"gate {g}" for g in range(gates)) + " | failed steps |"
    lines += [head, "|---|---|" + "---|" * gates + "---|"]
    for c in d["evaluation"]:
        lo, hi = c["pass_rate_ci95"]
        cells = [label(c, d), f"{pct(c['pass_rate'])} [{100 * lo:.1f}, {100 * hi:.1f}]"]
        cells += [pct(g["pass_rate"]) for g in c["gates"]]
        cells.append(str(c["failures"]))
        lines.append("| " + " | ".join(cells) + " |")
    pairs = [p for p in d["paired"] if p["first"] == first["name"]]
    if pairs:
        parts = [
            f"{p['second']} {p['only_first_passed']} / {p['only_second_passed']} (p {pvalue(p['p_value'])})"
            for p in pairs
        ]
        lines += [
            "",
            f"Start by start against {first['name']} (starts only it passed / only the other passed, "
            "exact McNemar p): " + "; ".join(parts) + ".",
        ]
    return "\n".join(lines)


if __name__ == "__main__":
    main(__doc__, DEFAULT, check, render)
