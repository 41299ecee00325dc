"""The closed-loop fixture data/closed_loop_single.json: step results of the closed loop on the
single gate and on the mg2 track, recorded from commit d7a46d8's build, where ``ClosedLoop``
(the single gate) and ``TrackLoop`` (a track) were two classes, before they became one.

``python python/tests/_closed_loop_fixture.py`` rewrites it with the installed build (only
ever against such a reference build: the test compares today's class with it). Each episode
keeps every 10th step's values in full (and the crossing's and the last), and a SHA-256 of
every step's float64 values (and statuses) in a fixed order: equal digests are equal flights,
bit for bit.
"""

import hashlib
import json
import pathlib

import numpy as np

import highmpc

PATH = pathlib.Path(__file__).parent / "data" / "closed_loop_single.json"
STEPS = 100

# (name, ClosedLoop keyword arguments, start seed or None for the fixed start, countdown T
# (t_tra = max(T - t, 0)) or None for standard MPC, perturbation seed)
SINGLE = [
    ("fixed-countdown-1.2", {}, None, 1.2, 0),
    ("seed-1-countdown-1.0", {}, 1, 1.0, 0),
    ("seed-2-countdown-1.4", {}, 2, 1.4, 0),
    ("seed-3-standard", {"mode": "standard"}, 3, None, 0),
    (
        "seed-4-perturbed-estimated",
        {"config": {"perturbation": {"gate_length_scale": 1.3}}, "estimate": ["gate"]},
        4,
        1.3,
        7,
    ),
]
# (name, start seed, countdowns per gate ahead or None for standard MPC)
MG2 = [("mg2-seed-5-countdown", 5, [0.9, 1.6]), ("mg2-seed-6-standard", 6, None)]

#: The step keys each kind of episode digests, in order (what the former class returned).
SINGLE_KEYS = ["quad", "gate", "gate_position", "input", "plan", "gate_plan", "observation",
               "reward", "distance", "failures"]
MG2_KEYS = ["quad", "gates", "gate_positions", "input", "observation", "reward", "distance",
            "next_gate", "failures"]
CROSSING_KEYS = ["time", "passed", "miss", "across", "along"]


def countdown(times, k, step):
    return None if times is None else [max(t - k * step, 0.0) for t in times]


def summary(steps, keys):
    """The fixture's record of an episode: ``steps`` are (decision, step dict) pairs."""
    h = hashlib.sha256()
    rows = []
    for k, (decision, out) in enumerate(steps):
        h.update(np.asarray([np.nan] if decision is None else decision, np.float64).tobytes())
        for key in keys:
            h.update(np.asarray(out[key], np.float64).tobytes())
        h.update(out["status"].encode())
        c = out["crossing"]
        h.update(b"-" if c is None else np.asarray([c[x] for x in CROSSING_KEYS], np.float64).tobytes())
        if k % 10 == 0 or c is not None or k == len(steps) - 1:
            row = {"step": k, "decision": decision, "status": out["status"]}
            row.update({key: np.asarray(out[key]).tolist() for key in keys if key not in ("plan", "gate_plan")})
            row["crossing"] = None if c is None else {x: c[x] for x in CROSSING_KEYS}
            rows.append(row)
    return {"sha256": h.hexdigest(), "rows": rows}


def fly_single(loop, start_seed, times, perturbation_seed, step=lambda loop, t: loop.step(t)):
    """An episode of ``loop`` on the single gate; ``step(loop, t_tra)`` takes one step."""
    quad, gate = highmpc.fixed_start() if start_seed is None else loop.random_start(start_seed)
    loop.reset(quad, gate, perturbation_seed)
    steps = []
    for k in range(STEPS):
        t = countdown(times, k, loop.step_size)
        steps.append((t, step(loop, None if t is None else t[0])))
    return summary(steps, SINGLE_KEYS)


def fly_track(loop, start_seed, times, step=lambda loop, t: loop.step(None if t is None else np.array(t))):
    """An episode of ``loop`` on a track; ``step(loop, times)`` takes one step."""
    quad, gates = loop.random_start(start_seed)
    loop.reset(quad, gates)
    steps = []
    for k in range(STEPS):
        t = countdown(times, k, loop.step_size)
        steps.append((t, step(loop, t)))
    return summary(steps, MG2_KEYS)


def main():
    single = []
    for name, kwargs, seed, T, pseed in SINGLE:
        rec = fly_single(highmpc.ClosedLoop(**kwargs), seed, None if T is None else [T], pseed)
        single.append(dict(name=name, kwargs=kwargs, seed=seed, countdown=T, perturbation_seed=pseed, **rec))
    mg2 = [dict(name=n, seed=s, countdowns=t, **fly_track(highmpc.TrackLoop(track="mg2"), s, t)) for n, s, t in MG2]
    data = {"recorded_with": "d7a46d8 (ClosedLoop and TrackLoop two classes)", "steps": STEPS,
            "single": single, "mg2": mg2}
    PATH.write_text(json.dumps(data, separators=(",", ":")) + "\n")
    print(PATH, PATH.stat().st_size)


if __name__ == "__main__":
    main()
