#!/usr/bin/env python3
"""Prints the README's estimation table (section "Evaluation under model mismatch, delay and
noise") from docs/results/estimation.json, so that every number in it is the committed JSON's.

    python3 tools/estimation_table.py [docs/results/estimation.json]
    python3 tools/estimation_table.py --build DIR -o docs/results/estimation.json

``--build`` collects DIR's ``off-NAME.json`` and ``on-NAME.json`` (``highmpc eval --json`` of the
same starts and controllers in one world, without and with the estimators) with the commands in
DIR/commands.json (``{"off-NAME": "highmpc eval ...", ...}``). Worlds are listed nominal first,
then by name.
"""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuned_rule import mcnemar, pct  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_JSON = ROOT / "docs/results/estimation.json"


def build(folder, out):
    folder = Path(folder)
    commands = json.loads((folder / "commands.json").read_text())
    worlds = []
    for off in sorted(folder.glob("off-*.json"), key=lambda p: (p.stem != "off-nominal", p.stem)):
        key = off.stem[4:]
        on = folder / f"on-{key}.json"
        worlds.append(
            {
                "key": key,
                "off": {"command": commands[f"off-{key}"], "eval": json.loads(off.read_text())},
                "on": {"command": commands[f"on-{key}"], "eval": json.loads(on.read_text())},
            }
        )
    Path(out).write_text(json.dumps({"worlds": worlds}, indent=1) + "\n")


# The perturbation's nominal values (every other key is nominal at 0).
NOMINAL = {"thrust_scale": 1.0, "gate_length_scale": 1.0, "gate_damping_scale": 1.0}


def label(perturbation):
    """The world of a run: its non-nominal perturbation keys, or "nominal"."""
    moved = [f"{k} = {v}" for k, v in perturbation.items() if v != NOMINAL.get(k, 0.0)]
    return ", ".join(moved) or "nominal"


def rate(c):
    lo, hi = c["pass_rate_ci95"]
    return f"{pct(c['pass_rate'])} % [{pct(lo)}, {pct(hi)}]"


def table(d):
    out = []
    worlds = d["worlds"]
    if not worlds:
        raise SystemExit("estimation.json: worlds: empty")
    names = [c["name"] for c in worlds[0]["off"]["eval"]["controllers"]]
    seeds = {w[s]["eval"]["seed"] for w in worlds for s in ("off", "on")}
    episodes = {w[s]["eval"]["episodes"] for w in worlds for s in ("off", "on")}
    if len(seeds) != 1 or len(episodes) != 1:
        raise SystemExit(f"estimation.json: one seed and episode count expected, found {seeds}, {episodes}")
    out.append(
        f"Seed {seeds.pop()}, {episodes.pop()} random starts per world, the same for every controller and both "
        "columns; pass rate [Wilson 95 %], off → on; p: exact McNemar, start by start."
    )
    out.append("")
    out.append("| world | estimator | " + " | ".join(names) + " |")
    out.append("|---|---|" + "---|" * len(names))
    for w in worlds:
        off = {c["name"]: c for c in w["off"]["eval"]["controllers"]}
        on = {c["name"]: c for c in w["on"]["eval"]["controllers"]}
        est = w["on"]["eval"]["estimation"]
        parts = [k for k in ("gate", "disturbance", "compensate_delay") if est.get(k)]
        world = label(w["off"]["eval"]["perturbation"])
        cells = []
        for n in names:
            a, b = off[n], on[n]
            fa, fb = set(a["failed_episodes"]), set(b["failed_episodes"])
            p = mcnemar(len(fa - fb), len(fb - fa))
            cells.append(f"{rate(a)} → {rate(b)} (p {p:.2g})")
        out.append(f"| {world} | {', '.join(parts).replace('_', ' ')} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("json", nargs="?", default=str(DEFAULT_JSON))
    ap.add_argument("--build", metavar="DIR")
    ap.add_argument("-o", "--out", default=str(DEFAULT_JSON))
    a = ap.parse_args(argv)
    if a.build:
        build(a.build, a.out)
        return
    try:
        d = json.loads(Path(a.json).read_text())
    except (OSError, ValueError) as e:
        raise SystemExit(f"{a.json}: {e}")
    print(table(d))


if __name__ == "__main__":
    main(sys.argv[1:])
