"""The Gymnasium environments ``highmpc/SwingingGate-v0`` and ``highmpc/GateTrack-v0``: the
high-level decision of the paper (the traversal time; on a track, one per gate ahead) as the
action of a reinforcement-learning agent."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._highmpc import STEP_REWARD, ClosedLoop

# The step reward is the native loop's (``reward`` of ``ClosedLoop.step``);
# its constants, for reference:
#: Reward for flying through the gate opening at the crossing.
PASS_REWARD = STEP_REWARD["pass"]
#: Reward per metre of miss distance at the crossing (negative).
MISS_PENALTY = STEP_REWARD["miss_penalty"]
#: The miss distance counted at most [m].
MISS_CAP = STEP_REWARD["miss_cap"]


class SwingingGateEnv(gym.Env):
    """The swinging-gate quadrotor with the MPC in the loop.

    * **Action**: the traversal time ``t_tra`` in ``[0, 2T]`` seconds (``Box(0, 2T, (1,))``).
      Each step solves the warm-started MPC with it and applies the first input to the
      simulated quadrotor for one control step (0.02 s). With ``mode="standard"`` the action is
      ignored (standard MPC, ``w_k = 1``).
    * **Observation**: the paper's 9-D observation ``o = s_quad - s_gate`` (position, ZYX
      Euler angles and velocity differences), float32.
    * **Reward**: before the gate plane is crossed, ``-dt * d`` per step with ``d`` the
      distance from the quadrotor to the gate centre (dense shaping: approach the gate); at the
      step that crosses the gate plane, ``+10`` if the quadrotor flew through the opening, and
      ``-2 * min(miss, 5)`` with ``miss`` the distance from the gate centre in the gate plane
      [m]; afterwards ``0``. The best return is a pass through the centre.
    * **Episode**: ``reset(seed=...)`` draws the paper's random start (the configuration's
      ``[scenario.start]``); or ``reset(options={"quad": ..., "gate": ...})`` starts where
      given. ``truncated`` is set after ``simulation.steps`` steps (150: 3 s); the episode is
      never ``terminated``.
    * **info**: ``quad`` (10,), ``gate`` (2,) and ``gate_position`` (3,) after the step,
      ``distance`` to the gate centre, ``t``, ``t_tra``, ``input`` (4,), ``plan`` (H+1, 10) the
      planned states, ``gate_plan``
      (H+1, 3), ``status``, ``success``, ``iterations``, ``failures``, and ``crossing``: at
      the step that crosses the gate plane ``{"passed", "miss", "across", "along", "time"}``,
      else None. The solve's wall time is ``env.unwrapped.last_solve_ms``, and also
      ``info["solve_ms"]`` with ``timing=True`` (off by default: a wall time differs between
      runs, and Gymnasium's determinism check compares ``info``).

    ``config`` is a TOML path or a dict of tables, as for :class:`highmpc.Mpc`; its
    ``[perturbation]`` table makes the simulated world differ from the MPC's model (its random
    draws follow the episode's seed, or ``options["perturbation_seed"]``), and ``estimate=["gate", "disturbance"]`` /
    ``compensate_delay=SECONDS`` switch the controller's online estimators on (as in
    :class:`highmpc.Controller`).
    ``render_mode="rgb_array"``: ``render()`` returns the frame (540, 720, 3) uint8 of the 3-D
    view that ``highmpc fly`` animates (body axes, path flown, last plan, gate).

    ``track=`` (a built-in track name such as ``"mg2"``, or the path of a track file) flies a
    track of gates instead (see :class:`GateTrackEnv`, registered as ``highmpc/GateTrack-v0``);
    the swinging gate is the one-gate track ``"single"`` (the default), and both environments
    step the one :class:`highmpc.ClosedLoop`. On a track the action is one traversal time per
    gate ahead, ``Box(0, 2T, (m,))``; the observation is ``9 * m`` wide (the 9-D observation
    relative to each gate ahead; past the last gate, the goal); the reward above is earned gate
    by gate (``-dt * d`` towards the next gate, the pass reward and miss penalty at each
    crossing); ``reset(options={"quad": ..., "gates": (K, 2)})`` starts where given (``"gate"``
    and ``"gates"`` are accepted on every track); ``info`` always holds ``gates`` (K, 2),
    ``gate_positions`` (K, 3), ``next_gate``, ``crossings``, ``traversal_times`` (m,) and
    ``t_tra`` (the first of them), and ``gate``/``gate_position`` are the first gate ahead's.
    Only a track of one pendulum gate is rendered.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        mode="high",
        config=None,
        render_mode=None,
        timing=False,
        track=None,
        estimate=None,
        compensate_delay=None,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: is {render_mode!r}, expected None or 'rgb_array'")
        if mode not in ("high", "standard"):
            raise ValueError(f"mode: is {mode!r}, expected 'high' or 'standard'")
        self.track = track
        # One loop for every track: the swinging gate is the one-gate track "single".
        self.loop = ClosedLoop(
            track="single" if track is None else str(track),
            config=config,
            mode=mode,
            estimate=estimate,
            compensate_delay=compensate_delay,
        )
        if render_mode is not None:
            try:
                self.loop.gate_geometry()
            except ValueError as e:
                raise ValueError(f"render_mode: {e}; expected None") from None
        self._action_dim = self.loop.gates_ahead
        self.mode = mode
        self.timing = bool(timing)
        #: Wall time of the last step's MPC solve [ms].
        self.last_solve_ms = float("nan")
        self.render_mode = render_mode
        self.t_max = self.loop.max_traversal_time
        self.action_space = spaces.Box(
            0.0, np.float32(self.t_max), shape=(self._action_dim,), dtype=np.float32
        )
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(9 * self._action_dim,), dtype=np.float32
        )
        self._step_size = self.loop.step_size
        self._max_steps = self.loop.max_steps
        self._steps = 0

    def _obs(self):
        return self.loop.observation().astype(np.float32)

    def _info(self, step=None):
        info = {
            "quad": self.loop.quad,
            "gate": self.loop.gate,
            "gate_position": self.loop.gate_position,
            "gates": self.loop.gates,
            "gate_positions": self.loop.gate_positions,
            "next_gate": self.loop.next_gate,
            "crossings": self.loop.crossings,
            "t": self.loop.t,
            "failures": self.loop.failures,
        }
        if step is not None:
            info.update(step)
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        gate_keys = [k for k in ("gate", "gates") if k in options]
        if "quad" in options or gate_keys:
            if "quad" not in options or len(gate_keys) != 1:
                raise ValueError(
                    f"options: has {sorted(k for k in options if k in ('quad', 'gate', 'gates'))}, "
                    "expected 'quad' and one of 'gate' (one gate) or 'gates' (K, 2), or neither"
                )
            quad, gates = options["quad"], {gate_keys[0]: options[gate_keys[0]]}
            draws = int(options.get("perturbation_seed", 0))
        else:
            # One draw per episode, as before: it seeds the start and a perturbed world's
            # random draws (wind direction, noise).
            draws = int(self.np_random.integers(0, 2**63 - 1))
            quad, gate = self.loop.random_start(draws)
            gates = {"gate": gate}
        self.loop.reset(quad, perturbation_seed=draws, **gates)
        self._steps = 0
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.size != self._action_dim:
            raise ValueError(
                f"action: has {a.size} values, expected {self._action_dim} "
                "(one traversal time per gate ahead)"
            )
        if np.isnan(a).any():
            raise ValueError("action: contains NaN, expected traversal times in [0, 2T]")
        times = np.clip(a, 0.0, self.t_max)
        high = self.mode == "high"
        out = self.loop.step(traversal_times=times)
        out["t_tra"] = float(times[0]) if high else None
        out["traversal_times"] = times if high else None
        out["crossings"] = self.loop.crossings
        self.last_solve_ms = out["solve_ms"]
        if not self.timing:
            # Wall time differs between runs: Gymnasium's determinism check compares info.
            del out["solve_ms"]
        reward = out.pop("reward")
        self._steps += 1
        truncated = self._steps >= self._max_steps
        obs = out.pop("observation").astype(np.float32)
        return obs, float(reward), False, truncated, out

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.loop.render_rgb()


class GateTrackEnv(SwingingGateEnv):
    """A track of swinging gates, ``highmpc/GateTrack-v0``: :class:`SwingingGateEnv` with
    ``track="mg2"`` by default (two pendulum gates, then the goal; a 3 s horizon). The action is
    a traversal time per gate ahead, ``Box(0, 2T, (m,))`` with ``m = 2`` on ``mg2``; the
    observation is ``9 * m`` wide; the reward is earned gate by gate. Any track file or built-in
    name goes in ``track=``."""

    def __init__(
        self,
        track="mg2",
        mode="high",
        config=None,
        render_mode=None,
        timing=False,
        estimate=None,
        compensate_delay=None,
    ):
        super().__init__(
            mode=mode,
            config=config,
            render_mode=render_mode,
            timing=timing,
            track=track,
            estimate=estimate,
            compensate_delay=compensate_delay,
        )
