"""Type stubs of the native module ``highmpc._highmpc`` (PyO3 bindings of the highmpc crate)."""

import os
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
FloatArray = npt.NDArray[np.float64]
Config = Union[None, str, "os.PathLike[str]", Mapping[str, Any]]

#: Dimension of the observation ``o = s_quad - s_gate``.
OBS_DIM: int
#: The environments' step reward: ``pass``, ``miss_penalty``, ``miss_cap`` (see ``ClosedLoop.step``).
STEP_REWARD: Dict[str, float]

class Solution:
    """The result of one solve."""

    #: "converged", "acceptable", "max_iterations", "time_limit", "line_search_failed",
    #: "regularization_failed" or "non_finite".
    status: str
    #: Converged or acceptable: the plan can be used.
    success: bool
    #: The objective J at the returned iterate.
    objective: float
    #: Newton iterations.
    iterations: int
    #: Wall time of the solve [ms].
    solve_ms: float
    #: The scaled KKT error at the returned iterate.
    kkt_error: float
    #: The first input [c, wx, wy, wz], shape (4,).
    u0: FloatArray
    #: The planned states, shape (H+1, 10).
    x: FloatArray
    #: The planned inputs, shape (H, 4).
    u: FloatArray
    #: The predicted gate states (theta, theta_dot) at the nodes, shape (H+1, 2).
    gate: FloatArray
    #: The predicted gate centre positions at the nodes, shape (H+1, 3).
    gate_position: FloatArray
    #: With ``solve(..., sensitivities=[...])``: per name ("t_tra", "alpha", "x0", "gate") a
    #: dict of derivatives ``{"objective", "u0", "x", "u"}`` (dJ*/dp, du0/dp, dx/dp, du/dp;
    #: a vector parameter adds a last axis, e.g. ``x`` of "x0" has shape (H+1, 10, 10)).
    #: None without.
    sensitivity: Optional[Dict[str, Dict[str, Any]]]

class BatchSolution:
    """The results of a batch of solves; every attribute has the batch size N as its leading
    dimension."""

    #: The batch size N.
    size: int
    #: Status of each solve, shape (N,) (numpy str array).
    status: npt.NDArray[np.str_]
    #: Converged or acceptable, shape (N,).
    success: npt.NDArray[np.bool_]
    #: Objectives, shape (N,).
    objective: FloatArray
    #: Newton iterations, shape (N,).
    iterations: npt.NDArray[np.int64]
    #: Wall time of each solve [ms], shape (N,).
    solve_ms: FloatArray
    #: First inputs, shape (N, 4).
    u0: FloatArray
    #: Planned states, shape (N, H+1, 10).
    x: FloatArray
    #: Planned inputs, shape (N, H, 4).
    u: FloatArray
    def __len__(self) -> int: ...

class Mpc:
    """The gate MPC: the problem, its interior-point solver (Riccati recursion) and the
    solver's current iterate, the warm start of the next ``solve(..., warm=True)``.

    ``config``: None (the paper's defaults), the path of a TOML file, or a dict of its tables
    (``{"solver": {"tolerance": 1e-10}, "scenario": {"alpha": 12.0}}``); ``highmpc config``
    prints every key. Unknown keys and values out of range raise ValueError naming the key.
    """

    def __init__(self, config: Config = None) -> None: ...
    #: Node spacing dt [s].
    @property
    def dt(self) -> float: ...
    #: Number of intervals H.
    @property
    def horizon(self) -> int: ...
    #: The largest traversal time 2T = 2 H dt [s].
    @property
    def max_traversal_time(self) -> float: ...
    #: The effective configuration as TOML text.
    @property
    def config_toml(self) -> str: ...
    #: Whether the solver holds an iterate (a warm start).
    @property
    def has_iterate(self) -> bool: ...
    def solve(
        self,
        quad: ArrayLike,
        gate: ArrayLike,
        t_tra: Optional[float] = None,
        mode: str = "high",
        warm: bool = False,
        sensitivities: Optional[Sequence[str]] = None,
    ) -> Solution:
        """Solves from ``quad`` (10,) ``[px py pz qw qx qy qz vx vy vz]`` and ``gate`` (2,)
        ``(theta, theta_dot)``: High-MPC at traversal time ``t_tra`` in [0, 2T] s, or
        ``mode="standard"`` (t_tra not needed). ``warm=True`` starts from the held iterate
        (after ``shift``), cold when there is none. The quaternion is normalised. Raises
        ValueError naming the argument on bad input. ``sensitivities`` adds the exact
        derivatives of the solution (from its KKT matrix, no re-solve) with respect to those
        parameters in ``Solution.sensitivity``; RuntimeError if the solve did not converge."""
    def shift(self, dt: float) -> None:
        """Moves the held solution on by ``dt`` seconds (interpolated between nodes, held past
        the horizon), as between two control steps of a closed loop."""
    def reset(self) -> None:
        """Forgets the held solution: the next warm solve starts cold."""
    def solve_batch(
        self,
        quad: ArrayLike,
        gate: ArrayLike,
        t_tra: ArrayLike,
        mode: str = "high",
        threads: Optional[int] = None,
    ) -> BatchSolution:
        """Solves from one start for every traversal time of ``t_tra`` (N,), each cold, in
        parallel with the GIL released (``threads``: a pool of that many; default all cores).
        The results do not depend on the thread count."""

class SearchResult:
    """The result of :func:`search` (Algorithm 1 at one start)."""

    #: The learned traversal time (the final mean) [s].
    t_tra: float
    #: The final variance [s^2].
    sigma: float
    #: Per iteration: the mean batch reward, shape (K,).
    mean_reward: FloatArray
    #: Per iteration: the mean the samples were drawn from, shape (K,).
    mu: FloatArray
    #: Per iteration: the variance the samples were drawn from, shape (K,).
    var: FloatArray
    #: Per iteration: the clipped samples, shape (K, N).
    samples: FloatArray
    #: Per iteration: the rewards, shape (K, N).
    rewards: FloatArray
    #: Per iteration: failed solves, shape (K,).
    failures: FloatArray
    #: Samples scored.
    solves: int
    #: MPC solves actually run (identical clipped samples share one).
    distinct_solves: int
    #: Newton iterations of all solves.
    newton_iterations: int
    #: Wall time of the search [s].
    wall_s: float
    #: "iteration_limit", "reward_tolerance" or "mean_converged".
    stop: str
    #: ``{"high": {...}, "standard": {...}}`` with ``yz_error_m`` and ``at_bounds_fraction``
    #: of the plans at ``t_tra``.
    traversal: Dict[str, Dict[str, float]]

class PolicySearchResult:
    """The result of :func:`policy_search`."""

    #: The final mean, shape (d,).
    mean: FloatArray
    #: The final covariance, shape (d, d).
    cov: FloatArray
    #: Per iteration: the mean batch reward, shape (K,).
    mean_reward: FloatArray
    #: Per iteration: the mean the samples were drawn from, shape (K, d).
    means: FloatArray
    #: Per iteration: the covariance the samples were drawn from, shape (K, d, d).
    covs: FloatArray
    #: Per iteration: the clipped samples, shape (K, N, d).
    samples: FloatArray
    #: Per iteration: the rewards (failed samples carry the batch's worst), shape (K, N).
    rewards: FloatArray
    #: Per iteration: the weights of the update, shape (K, N).
    weights: FloatArray
    #: Per iteration: samples whose reward was not finite, shape (K,).
    failures: FloatArray
    #: Reward evaluations in all.
    evaluations: int
    #: "iteration_limit", "reward_tolerance" or "mean_converged".
    stop: str

def search(
    quad: ArrayLike,
    gate: ArrayLike,
    seed: Optional[int] = None,
    samples: Optional[int] = None,
    iterations: Optional[int] = None,
    beta0: Optional[float] = None,
    mu0: Optional[float] = None,
    sigma0: Optional[float] = None,
    reward: Optional[str] = None,
    config: Config = None,
    threads: Optional[int] = None,
) -> SearchResult:
    """Algorithm 1 at the start (quad, gate) for the traversal time, as ``highmpc search``
    runs it (bit for bit). Unset arguments take the configuration's ``[search]`` values
    (seed 0, 30 samples, 15 iterations, beta0 3, mu0 0.5 s, sigma0 100 s^2, reward "paper";
    "reference" is the reference code's reward). Runs with the GIL released."""

def policy_search(
    reward_fn: Any,
    mean0: ArrayLike,
    cov0: ArrayLike,
    lower: Optional[ArrayLike] = None,
    upper: Optional[ArrayLike] = None,
    samples: int = 30,
    iterations: int = 15,
    beta0: float = 3.0,
    seed: int = 0,
    covariance_floor: float = 1e-6,
    reward_tol: Optional[float] = None,
    mean_tol: Optional[float] = None,
) -> PolicySearchResult:
    """Algorithm 1 for any reward: a Gaussian N(mean, cov) over a decision vector of
    dimension d improved by reward-weighted regression. ``reward_fn`` takes the (N, d) array
    of samples (clipped into ``[lower, upper]``; None: unbounded) and returns (N,) rewards
    (higher is better; non-finite ones count as failures). ``cov0`` is (d, d), or (d,) for a
    diagonal. An exception raised by ``reward_fn`` is re-raised. Stops after ``iterations``,
    or when ``|mean reward| <= reward_tol``, or when the mean moves less than ``mean_tol``."""

class Policy:
    """The MLP high-level policy of Algorithm 2:
    ``t_tra = output_mean + output_std * net((obs - input_mean) / input_std)``, 9 -> 32 -> 32 -> 1
    with ReLU, float32."""

    @staticmethod
    def load(path: Union[str, "os.PathLike[str]"]) -> "Policy":
        """Loads ``highmpc train``'s safetensors file (or one written by
        :func:`highmpc.save_policy`). OSError when unreadable, ValueError when invalid."""
    def predict(self, obs: ArrayLike) -> Any:
        """The traversal time [s] for an observation (9,) (a float) or a batch (n, 9) (an
        array (n,)); NaN where an observation is not finite. Not clipped to [0, 2T]."""
    @property
    def input_mean(self) -> FloatArray: ...
    @property
    def input_std(self) -> FloatArray: ...
    @property
    def output_mean(self) -> float: ...
    @property
    def output_std(self) -> float: ...

class ClosedLoop:
    """The closed loop stepped from Python, on any track of gates (the paper's swinging gate is
    the built-in one-gate track ``"single"``, the default): each ``step`` solves the
    warm-started MPC with the traversal times given (``t_tra`` for one gate ahead,
    ``traversal_times`` for one per gate ahead), applies its first input to the RK4-simulated
    quadrotor for one control step, moves every gate on and detects the crossing of the next
    gate's plane. On a track of several gates the crossed gate leaves the MPC; on ``single``
    the gate stays its target, as the paper flies it. A failed solve falls back to the last
    good plan (hover if none). Bit for bit the native loop. Both Gymnasium environments step
    it; :class:`TrackLoop` is its former name on a track."""

    def __init__(
        self,
        config: Config = None,
        mode: Optional[str] = "high",
        estimate: Optional[Union[str, Sequence[str]]] = None,
        compensate_delay: Optional[float] = None,
        *,
        track: str = "single",
    ) -> None:
        """``track`` by name only (the positional arguments are the single gate's). ``mode``: ``"high"`` (each step needs its times), ``"standard"`` (times ignored) or
        None (High-MPC when times are given, standard MPC when not)."""
    @property
    def estimation(self) -> Dict[str, Any]: ...
    def gate_estimate(self, i: int = 0) -> Optional[Dict[str, Any]]: ...
    def disturbance_estimate(self) -> Optional[Dict[str, Any]]: ...
    def random_start(self, seed: int) -> Tuple[FloatArray, FloatArray]:
        """A random start (quad (10,), gate): the gate (2,) on a one-gate track, else (K, 2)."""
    def reset(
        self,
        quad: ArrayLike,
        gate: Optional[ArrayLike] = None,
        perturbation_seed: int = 0,
        *,
        gates: Optional[ArrayLike] = None,
    ) -> None:
        """Starts an episode at quad and the gates' states: ``gate`` (2,) on a one-gate track or
        (K, 2), or ``gates`` (K, 2); one of the two."""
    def step(
        self, t_tra: Optional[Union[float, ArrayLike]] = None, traversal_times: Optional[ArrayLike] = None
    ) -> Dict[str, Any]:
        """One control step; returns ``t``, ``input`` (4,), ``status``, ``success``,
        ``iterations``, ``solve_ms``, ``plan`` (H+1, 10), ``gate_plan`` (H+1, 3), ``crossing``
        (``{"gate", "time", "passed", "miss", "across", "along"}`` at the step that crosses
        the next gate's plane, else None), ``quad``, ``gate`` (2,), ``gate_position`` (3,) (the
        first gate ahead's), ``gates`` (K, 2), ``gate_positions`` (K, 3), ``next_gate``,
        ``distance``, ``observation`` (9 m,), ``reward`` and ``failures``."""
    def observation(self) -> FloatArray:
        """The 9 m observation relative to each gate ahead (on ``single``, the paper's 9-D)."""
    def render_rgb(self) -> npt.NDArray[np.uint8]:
        """The current frame of ``highmpc fly``'s 3-D view, (540, 720, 3) uint8 (a track of one
        pendulum gate)."""
    def gate_geometry(self) -> Dict[str, Any]: ...
    @property
    def quad(self) -> FloatArray: ...
    @property
    def gate(self) -> FloatArray: ...
    @property
    def gate_position(self) -> FloatArray: ...
    @property
    def gates(self) -> FloatArray: ...
    @property
    def gate_positions(self) -> FloatArray: ...
    @property
    def crossing(self) -> Optional[Dict[str, Any]]: ...
    @property
    def crossings(self) -> List[Optional[Dict[str, Any]]]: ...
    @property
    def next_gate(self) -> int: ...
    @property
    def n_gates(self) -> int: ...
    @property
    def gates_ahead(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def goal(self) -> FloatArray: ...
    @property
    def mode(self) -> Optional[str]: ...
    @property
    def t(self) -> float: ...
    @property
    def steps_taken(self) -> int: ...
    @property
    def max_steps(self) -> int: ...
    @property
    def step_size(self) -> float: ...
    @property
    def max_traversal_time(self) -> float: ...
    @property
    def failures(self) -> int: ...

class TrackLoop(ClosedLoop):
    """The former name of :class:`ClosedLoop` on a track, kept for compatibility: the same
    class with the defaults ``track="mg2"`` and ``mode=None`` (a step without times is
    standard MPC)."""

    def __init__(
        self,
        track: str = "mg2",
        config: Config = None,
        estimate: Optional[Union[str, Sequence[str]]] = None,
        compensate_delay: Optional[float] = None,
    ) -> None: ...

def _save_policy(
    path: Union[str, "os.PathLike[str]"], tensors: Mapping[str, Any], track: Optional[str] = None
) -> None:
    """Writes a policy file from its ten float32 tensors by name (see ``highmpc.save_policy``)."""

def fly(
    quad: ArrayLike,
    gate: ArrayLike,
    policy: Optional[Policy] = None,
    countdown: Optional[float] = None,
    mode: str = "high",
    config: Config = None,
    record_plans: bool = False,
) -> Dict[str, Any]:
    """One native closed-loop episode with the MLP ``policy``, a countdown
    ``t_tra = max(countdown - t, 0)``, or ``mode="standard"``: a dict of per-step arrays
    (``t``, ``quad``, ``gate``, ``input``, ``t_tra``, ``status``, ``iterations``, ``solve_ms``,
    ``policy_ms``, ``plan`` with ``record_plans``) and ``final_quad``, ``final_gate``,
    ``failures``, ``passed``, ``crossing``."""

class Command:
    """What a :class:`Controller` commands for the next control period."""
    @property
    def thrust(self) -> float: ...
    @property
    def body_rates(self) -> FloatArray: ...
    @property
    def input(self) -> FloatArray: ...
    def collective_thrust(self, mass: float) -> float: ...
    @property
    def decision(self) -> Optional[List[float]]: ...
    @property
    def status(self) -> str: ...
    @property
    def success(self) -> bool: ...
    @property
    def source(self) -> str: ...
    @property
    def iterations(self) -> int: ...
    @property
    def solve_ms(self) -> float: ...
    @property
    def policy_ms(self) -> float: ...
    @property
    def next_gate(self) -> int: ...

class Controller:
    """The plant-free controller of a track: ``act(t, quad, gates)`` at every control step of
    your own simulator, with what it measures."""
    def __init__(
        self,
        controller: Optional[str] = None,
        policy: Any = None,
        track: str = "single",
        config: Config = None,
        period: Optional[float] = None,
        search_every: int = 5,
        estimate: Optional[Union[str, Sequence[str]]] = None,
        compensate_delay: Optional[float] = None,
    ) -> None:
        """``estimate``: the online estimators to switch on, ``"gate"`` (each gate's state and
        parameters from its measured angle or offset) and/or ``"disturbance"`` (the thrust scale
        and a constant wind from the measured state); ``compensate_delay``: the known actuation
        delay [s] to plan over (needs ``period``, a whole number of periods). Unset, the
        ``config``'s ``[estimation]`` table applies (all off by default)."""
    def reset(self) -> None: ...
    def act(self, t: float, quad: ArrayLike, gates: ArrayLike) -> Command: ...
    def act_with(
        self, t: float, quad: ArrayLike, gates: ArrayLike, traversal_times: Optional[ArrayLike] = None
    ) -> Command: ...
    @property
    def next_gate(self) -> int: ...
    @property
    def n_gates(self) -> int: ...
    @property
    def track(self) -> str: ...
    @property
    def controller(self) -> str: ...
    @property
    def dt(self) -> float: ...
    @property
    def plan(self) -> FloatArray: ...
    def stats(self) -> Dict[str, int]: ...
    @property
    def estimation(self) -> Dict[str, Any]:
        """``gate``, ``disturbance``, ``compensate_delay`` (bools) and ``delay`` [s] or None."""
    def gate_estimate(self, i: int) -> Optional[Dict[str, Any]]:
        """Gate ``i``'s latest estimate (gate estimation on, after the first step): ``kind``
        (``pendulum`` / ``slider``), ``time``, ``state``, ``state_std`` and ``length``,
        ``damping`` (pendulum) or ``speed``, ``travel`` (slider), each with ``*_std``."""
    def disturbance_estimate(self) -> Optional[Dict[str, Any]]:
        """The latest disturbance estimate (disturbance estimation on, after the first step):
        ``time``, ``thrust_scale``, ``wind`` (3 components [m/s²]) and ``std`` (4: the thrust
        scale's and the wind's)."""


class GateEstimator:
    """A gate's state and dynamics estimated online from its measured angle (pendulum) or
    offset (slider), with covariance: the estimator the controllers run."""

    def __init__(self, track: str = "single", gate: int = 0, config: Config = None) -> None: ...
    def update(self, t: float, measurement: float) -> Dict[str, Any]: ...
    @property
    def estimate(self) -> Optional[Dict[str, Any]]: ...
    def reset(self) -> None: ...

class DisturbanceEstimator:
    """The quadrotor's thrust scale and a constant external acceleration (wind), estimated
    online from the measured state and the inputs applied, with covariance."""

    def __init__(self, config: Config = None) -> None: ...
    def update(self, t: float, quad: ArrayLike, applied: ArrayLike) -> Dict[str, Any]: ...
    @property
    def estimate(self) -> Optional[Dict[str, Any]]: ...
    def reset(self) -> None: ...

def tune_heuristic(
    config: Config = None,
    grid: Optional[Sequence[float]] = None,
    starts: int = 100,
    seed: int = 0,
    jobs: Optional[int] = None,
    track: Optional[str] = None,
) -> Dict[str, Any]:
    """The tuned rule: the speed V of t_tra = distance / V passing most often on tuning starts
    of their own seed stream, in the configuration's world; with ``track``, one V for the
    track by its all-gates pass rate."""
    ...

def difficulty(
    axes: Optional[Sequence[str]] = None,
    config: Config = None,
    track: Optional[str] = None,
    controllers: Optional[Sequence[str]] = None,
    episodes: int = 50,
    seed: int = 0,
    policy: Optional[Union[str, "os.PathLike[str]"]] = None,
    tuning_grid: str = "1:8:0.5",
    tuning_starts: int = 20,
    search_every: int = 5,
    jobs: Optional[int] = None,
) -> Dict[str, Any]:
    """The map of ``highmpc difficulty``: each axis ``KEY=V1,V2,...`` swept alone around the
    configuration (on a track also ``track.gate[I].KEY`` / ``track.gate[*].KEY``), every
    controller on the same starts per cell, the tuned rule tuned again per cell; returns what
    difficulty.json holds."""
    ...
