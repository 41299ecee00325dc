#!/usr/bin/env python3
"""Prints one `highmpc eval --json` run as a README table (pass rate with its Wilson interval,
miss, final distance to the goal, inputs at a bound; then every pair of controllers, start
by start), so that every number in it is the committed JSON's:

    python3 tools/eval_table.py docs/results/close_gate_eval.json

The JSON is `{"command": "...", "eval": <the eval --json output>}`. Standard library only.
"""

from pathlib import Path

from _results import need, main, Invalid

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "docs/results/close_gate_eval.json"


def check(d):
    need(d, "results", "command", "eval")
    e = d["eval"]
    need(e, "eval", "seed", "episodes", "controllers", "paired")
    for i, c in enumerate(e["controllers"]):
        where = f"eval.controllers[{i}]"
        need(c, where, "name", "episodes", "pass_rate", "pass_rate_ci95", "miss_m", "final_goal_distance_m",
             "at_bounds_fraction", "failed_episodes")
        passed = c["episodes"] - len(c["failed_episodes"])
        if c["episodes"] < 1 or abs(c["pass_rate"] - passed / c["episodes"]) > 1e-12:
            raise Invalid(f"{where}: pass_rate {c['pass_rate']} is not the share of episodes not in failed_episodes")
    for i, p in enumerate(e["paired"]):
        need(p, f"eval.paired[{i}]", "first", "second", "only_first_passed", "only_second_passed", "p_value")


def render(d, name):
    e = d["eval"]
    lines = [f"`{d['command']}` (`docs/results/{name}`): {e['episodes']} starts of evaluation seed {e['seed']}, "
             "the same for every controller.", "",
             "| controller | passed | pass rate [Wilson 95 %] | miss median [m] | final distance to goal [m] | inputs at a bound |",
             "|---|---|---|---|---|---|"]
    for c in e["controllers"]:
        lo, hi = c["pass_rate_ci95"]
        name_v = c["name"] + (f" (V = {c['tuned_speed']:g})" if c.get("tuned_speed") is not None else "")
        passed = c["episodes"] - len(c["failed_episodes"])
        lines.append(f"| `{name_v}` | {passed}/{c['episodes']} | {100 * c['pass_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}] | "
                     f"{c['miss_m']['median']:.3f} | {c['final_goal_distance_m']['median']:.2f} | "
                     f"{100 * c['at_bounds_fraction']:.1f} % |")
    if e["paired"]:
        parts = [f"{p['first']} / {p['second']}: {p['only_first_passed']} / {p['only_second_passed']} "
                 f"(p {p['p_value']:.2g})" for p in e["paired"]]
        lines += ["", "Start by start, every pair (starts only the first passed / only the second passed, exact "
                  "McNemar p): " + "; ".join(parts) + "."]
    return "\n".join(lines)


if __name__ == "__main__":
    main(__doc__, DEFAULT, check, render)
