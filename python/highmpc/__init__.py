"""highmpc: learning high-level policies for model predictive control.

The swinging-gate quadrotor of Song & Scaramuzza (IROS 2020) from Python:

* :class:`Mpc` -- the interior-point NMPC (Riccati recursion): ``solve``, warm-started
  closed loops (``shift`` + ``solve(..., warm=True)``) and ``solve_batch`` over many
  traversal times in parallel with the GIL released.
* :func:`search` -- Algorithm 1 at one start (the gate search); :func:`policy_search` --
  Algorithm 1 for any reward function over any decision vector.
* :class:`Policy` -- the trained MLP high-level policy (``highmpc train``'s safetensors file);
  :func:`save_policy` writes one from numpy/PyTorch weights.
* :class:`ClosedLoop` and :func:`fly` -- the closed loop stepped from Python on any track (the
  swinging gate is the one-gate track ``"single"``, the default), and a whole native
  single-gate episode.
* :class:`SwingingGateEnv` -- the Gymnasium environment, registered as
  ``highmpc/SwingingGate-v0`` on import.
* :class:`Controller` -- the plant-free controller to drop into any simulator:
  ``act(t, quad, gates)`` with what the simulator measures returns a :class:`Command` (thrust
  per unit mass, body rates, the decision, the solve's status and time).
* :class:`GateTrackEnv` -- a track of gates (``mg2``: two swinging gates, one traversal time
  per gate ahead) as the Gymnasium environment ``highmpc/GateTrack-v0``; ``ClosedLoop(track=
  "mg2")`` steps it from Python (:class:`TrackLoop`, its former name, is kept as an alias).
"""

from ._highmpc import (
    OBS_DIM,
    BatchSolution,
    ClosedLoop,
    Command,
    Controller,
    DisturbanceEstimator,
    GateEstimator,
    Mpc,
    Policy,
    PolicySearchResult,
    SearchResult,
    Solution,
    TrackLoop,
    fly,
    policy_search,
    search,
    tune_heuristic,
    difficulty,
)
from ._export import save_policy
from .env import GateTrackEnv, SwingingGateEnv

__all__ = [
    "OBS_DIM",
    "BatchSolution",
    "ClosedLoop",
    "Command",
    "Controller",
    "DisturbanceEstimator",
    "GateEstimator",
    "GateTrackEnv",
    "Mpc",
    "Policy",
    "PolicySearchResult",
    "SearchResult",
    "Solution",
    "SwingingGateEnv",
    "TrackLoop",
    "fixed_start",
    "fly",
    "policy_search",
    "save_policy",
    "search",
    "tune_heuristic",
    "difficulty",
]


def fixed_start():
    """The paper's fixed start ``(quad, gate)``: hovering at (-1, 0, 2), the gate released
    from theta = pi/2 at rest (the start of the J* regression value and of ``highmpc search``).
    """
    import numpy as np

    quad = np.array([-1.0, 0.0, 2.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    gate = np.array([np.pi / 2, 0.0])
    return quad, gate


def _register():
    from gymnasium.envs.registration import register, registry

    if "highmpc/SwingingGate-v0" not in registry:
        register(id="highmpc/SwingingGate-v0", entry_point="highmpc.env:SwingingGateEnv")
    if "highmpc/GateTrack-v0" not in registry:
        register(id="highmpc/GateTrack-v0", entry_point="highmpc.env:GateTrackEnv")


_register()
