#!/usr/bin/env python3
"""Prints the README's MuJoCo results table (section "Fly it in your simulator") from
docs/results/mujoco.json, so that every number in it is the committed JSON's.

    python tools/mujoco_table.py [docs/results/mujoco.json]

The JSON is examples/python/mujoco_gate.py's (``--json --native``, merged with ``--merge``):
``controllers`` holds, per controller, its MuJoCo run and (name + " (highmpc sim)") the same
controller in highmpc's own simulator from the same starts; ``rotor_drag`` (optional) the MuJoCo
runs with rotor drag on the same starts.
"""

import json
import sys
from pathlib import Path

SIM = " (highmpc sim)"


def cell(c):
    lo, hi = c["pass_rate_ci95"]
    return f"{c['passed']}/{c['episodes']} = {100 * c['pass_rate']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"


def pair(paired, a, b):
    for p in paired:
        if (p["first"], p["second"]) == (a, b):
            return p
        if (p["first"], p["second"]) == (b, a):
            return dict(p, only_first_passed=p["only_second_passed"], only_second_passed=p["only_first_passed"])
    return None


def main(path="docs/results/mujoco.json"):
    d = json.loads(Path(path).read_text())
    by = {c["name"]: c for c in d["controllers"]}
    drag = d.get("rotor_drag")
    dby = {c["name"]: c for c in drag["controllers"]} if drag else {}
    names = [n for n in by if not n.endswith(SIM)]
    head = ["controller", "MuJoCo (Crazyflie, motor lag, rate loop)"]
    if drag:
        head.append("MuJoCo + rotor drag")
    head += ["highmpc's simulator", "only MuJoCo / only highmpc passed (p)", "act / solve [ms]"]
    rows = []
    for n in names:
        c, s = by[n], by.get(n + SIM)
        row = [f"`{n}`", cell(c)]
        if drag:
            row.append(cell(dby[n]) if n in dby else "–")
        row.append(cell(s) if s else "–")
        p = pair(d["paired"], n, n + SIM)
        row.append(f"{p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.3f})" if p else "–")
        t = c.get("timing", {})
        row.append(f"{t['act_ms_median']:.3f} / {t['solve_ms_median']:.3f}" if "act_ms_median" in t else "–")
        rows.append(row)
    print("| " + " | ".join(head) + " |")
    print("|" + "|".join("---" for _ in head) + "|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()
    print(
        f"Seed {d['seed']}, {d['episodes']} random starts (`ClosedLoop().random_start({d['seed']} * 1_000_000 + i)`), "
        f"mujoco {d['mujoco_version']}, `{d['controller_api']}`; passed/episodes = rate [Wilson 95 % CI]; "
        "p: exact McNemar on the same starts; act / solve: median `Controller.act` wall time from Python and "
        "the native warm solve time it reports, warm steps."
    )
    mj = [n for n in names]
    extra = []
    for i, a in enumerate(mj):
        for b in mj[i + 1 :]:
            p = pair(d["paired"], a, b)
            if p:
                extra.append(f"`{a}` vs `{b}` {p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.3f})")
    if extra:
        print()
        print("In MuJoCo, start by start (only the first / only the second passed): " + "; ".join(extra) + ".")
    if drag:
        extra = []
        for n in names:
            if n in dby:
                fa, fb = set(by[n]["failed_episodes"]), set(dby[n]["failed_episodes"])
                extra.append(f"`{n}` {len(fa - fb)} / {len(fb - fa)}")
        print()
        print("Rotor drag on against off, the starts only the run with drag / only the run without passed: " + "; ".join(extra) + ".")


if __name__ == "__main__":
    main(*sys.argv[1:])
