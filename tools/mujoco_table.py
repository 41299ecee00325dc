#!/usr/bin/env python3
"""Prints the README's MuJoCo results table (section "Fly it in your simulator") from
docs/results/mujoco.json, so that every number in it is the committed JSON's.

    python tools/mujoco_table.py [docs/results/mujoco.json]
    python tools/mujoco_table.py --build MAIN.json [--rotor-drag DRAG.json] [--ideal IDEAL.json] \
        [--note TEXT] -o docs/results/mujoco.json

``--build`` writes docs/results/mujoco.json from the example's outputs: MAIN (``--json
--native``, the plant as documented), DRAG (``--rotor-drag``, the same starts) and IDEAL
(``--ideal-low-level``, the same starts or their first N).

The JSON is examples/python/mujoco_gate.py's (``--json --native``, merged with ``--merge``):
``controllers`` holds, per controller, its MuJoCo run and (name + " (highmpc sim)") the same
controller in highmpc's own simulator from the same starts; ``rotor_drag`` (optional) the MuJoCo
runs with rotor drag on the same starts.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuned_rule import mcnemar, wilson  # noqa: E402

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


def first_n(c, n):
    """The controller's record on its first n starts (from its failed episodes)."""
    failed = [i for i in c["failed_episodes"] if i < n]
    k = n - len(failed)
    return {"name": c["name"], "passed": k, "episodes": n, "pass_rate": k / n, "pass_rate_ci95": wilson(k, n), "failed_episodes": failed}


def build(main_file, drag_file, ideal_file, out, note=None):
    d = json.loads(Path(main_file).read_text())
    for key, f in (("rotor_drag", drag_file), ("ideal_low_level", ideal_file)):
        if f:
            r = json.loads(Path(f).read_text())
            if r["seed"] != d["seed"] or r["mujoco_version"] != d["mujoco_version"]:
                raise SystemExit(f"{f}: seed or mujoco version differ from {main_file}")
            d[key + "_run"] = r
    files = [(k, Path(f).name) for k, f in (("rotor-drag", drag_file), ("ideal", ideal_file)) if f]
    d["made_by"] = (
        "python tools/mujoco_table.py --build "
        + " ".join([Path(main_file).name] + [f"--{k} {n}" for k, n in files])
        + " -o docs/results/mujoco.json ("
        + ", ".join([Path(main_file).name] + [n for _, n in files])
        + ": the stdout of command"
        + "".join(f", {'rotor_drag_run' if k == 'rotor-drag' else 'ideal_low_level_run'}.command" for k, _ in files)
        + ")"
    )
    if note:
        d["note"] = note
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(d, indent=2) + "\n")


def main(path="docs/results/mujoco.json"):
    d = json.loads(Path(path).read_text())
    by = {c["name"]: c for c in d["controllers"]}
    drag = d.get("rotor_drag_run")
    ideal = d.get("ideal_low_level_run")
    names = [n for n in by if not n.endswith(SIM)]
    head = ["controller", "MuJoCo (Crazyflie, motor lag, rate loop)"]
    head += ["highmpc's simulator", "only MuJoCo / only highmpc passed (p)", "act / solve [ms], median"]
    rows = []
    for n in names:
        c, s = by[n], by.get(n + SIM)
        row = [f"`{n}`", cell(c)]
        row.append(cell(s) if s else "–")
        p = pair(d["paired"], n, n + SIM)
        row.append(f"{p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.3f})" if p else "–")
        t = c.get("timing", {})
        row.append(f"{t['act_ms_median']:.3f} / {t['solve_ms_median']:.3f} = {t['act_over_solve']:.2f}×" if "act_ms_median" in t else "–")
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
    # the estimators' rows are compared with their controller without them below
    mj = [n for n in names if not by[n].get("estimation")]
    extra = []
    for i, a in enumerate(mj):
        for b in mj[i + 1 :]:
            p = pair(d["paired"], a, b)
            if p:
                extra.append(f"`{a}` vs `{b}` {p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.3f})")
    if extra:
        print()
        print("In MuJoCo, start by start (only the first / only the second passed): " + "; ".join(extra) + ".")
    for n in names:
        t = by[n].get("tuning")
        if t:
            per = ", ".join(
                f"{v:g}: {k}" + (f" ({m:.3f} m)" if m is not None else "") for v, k, m in zip(t["grid"], t["passes"], t["median_miss_m"])
            )
            step = t["grid"][1] - t["grid"][0] if len(t["grid"]) > 1 else 0.0
            print()
            print(
                f"`{n}`: V = {t['speed']:g} m/s, chosen in MuJoCo from V = {t['grid'][0]:g}–{t['grid'][-1]:g} m/s "
                f"(step {step:g}) on {t['starts']} tuning starts of their own (`{t['start_seeds']}`, seeds no "
                f"evaluation start uses); passes (median miss) per V: {per}; {t['rule']} "
                f"({t['passes'][t['grid'].index(t['speed'])]}/{t['starts']} on the tuning starts)."
            )
    for n in names:
        e = by[n].get("estimation")
        if not e:
            continue
        base = by[n].get("flown_as")
        base_name = next((m for m in names if m != n and by[m].get("flown_as") == base and not by[m].get("estimation")), None)
        on = ([f"estimators {' + '.join(e['estimate'])}"] if e.get("estimate") else []) + (
            [f"delay compensation {e['compensate_delay']:g} s"] if e.get("compensate_delay") is not None else []
        )
        parts = [", ".join(on)]
        if base_name:
            p = pair(d["paired"], n, base_name)
            parts.append(
                f"{cell(by[n])} against {cell(by[base_name])} for `{base_name}` without them; only with / only without "
                f"passed {p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.3f})"
            )
        if e.get("compensate_delay") is not None and e.get("estimate"):
            same = next(
                (
                    m
                    for m in names
                    if by[m].get("flown_as") == base
                    and (by[m].get("estimation") or {}).get("estimate") == e["estimate"]
                    and by[m]["estimation"].get("compensate_delay") is None
                ),
                None,
            )
            if same:
                p = pair(d["paired"], n, same)
                parts.append(
                    f"against `{same}` (no delay compensation) only with / only without passed "
                    f"{p['only_first_passed']} / {p['only_second_passed']} (p {p['p_value']:.3f})"
                )
        fe = by[n].get("final_estimates", {})
        desc = {"length": ("cord length", "m", 3), "damping": ("damping", "kg/s", 4), "thrust_scale": ("thrust scale", "", 3)}
        est = []
        for k, (label, unit, dec) in desc.items():
            if k in fe:
                q = fe[k]
                est.append(f"{label} {q['median']:.{dec}f} [{q['p10']:.{dec}f}, {q['p90']:.{dec}f}]{' ' + unit if unit else ''}")
        if "wind" in fe:
            q = fe["wind"]
            est.append("external acceleration (" + ", ".join(f"{m:.2f}" for m in q["median"]) + ") m/s²")
        if est:
            parts.append("last estimates of the episodes, median [10th, 90th percentile]: " + ", ".join(est))
        print()
        print(f"`{n}`: " + "; ".join(parts) + ".")
    if drag:
        n = drag["episodes"]
        parts = []
        for c in drag["controllers"]:
            nm = c["name"]
            if nm.endswith(SIM) or nm not in by:
                continue
            base = first_n(by[nm], n)
            fa, fb = set(c["failed_episodes"]), set(base["failed_episodes"])
            b_, c_ = len(fb - fa), len(fa - fb)
            parts.append(
                f"`{nm}` {cell(c)} with drag against {cell(base)} without; only with / only without passed "
                f"{b_} / {c_} (p {mcnemar(b_, c_):.3f})"
            )
        print()
        print(f"Rotor drag on (`--rotor-drag`), on the first {n} of the same starts: " + "; ".join(parts) + ".")
    if ideal:
        n = ideal["episodes"]
        parts = []
        for c in ideal["controllers"]:
            nm = c["name"]
            if nm.endswith(SIM):
                continue
            cells = [f"ideal low level {cell(c)}"]
            if nm in by:
                cells.append(f"MuJoCo as above {cell(first_n(by[nm], n))}")
            if nm + SIM in by:
                cells.append(f"highmpc's simulator {cell(first_n(by[nm + SIM], n))}")
            parts.append(f"`{nm}`: " + ", ".join(cells))
        print()
        print(
            f"With an ideal low level (`--ideal-low-level`: motors of τ = {ideal['motors']['tau_s']:g} s, rotors of "
            f"{ideal['motors']['f_max_n']:g} N, a rate loop of ω_n = {ideal['rate_loop']['natural_frequency']:g} rad/s "
            f"every {ideal['rate_loop']['dt']:g} s; above: τ = {d['motors']['tau_s']:g} s, {d['motors']['f_max_n']:g} N, "
            f"ω_n = {d['rate_loop']['natural_frequency']:g} rad/s, ζ = {d['rate_loop']['damping']:g}, every "
            f"{d['rate_loop']['dt']:g} s), on the first {n} of the same starts: "
            + "; ".join(parts)
            + "."
        )


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--build":
        ap = argparse.ArgumentParser()
        ap.add_argument("--build", required=True, metavar="MAIN")
        ap.add_argument("--rotor-drag")
        ap.add_argument("--ideal")
        ap.add_argument("-o", "--out", default="docs/results/mujoco.json")
        ap.add_argument("--note", help="a note on the runs (the machine, its load), copied into the JSON")
        a = ap.parse_args()
        build(a.build, a.rotor_drag, a.ideal, a.out, a.note)
    else:
        main(*sys.argv[1:])
