"""The Gymnasium environment ``highmpc/SwingingGate-v0``: the high-level decision of the paper
(the traversal time) as the action of a reinforcement-learning agent."""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ._highmpc import ClosedLoop

#: Reward for flying through the gate opening at the crossing.
PASS_REWARD = 10.0
#: Reward per metre of miss distance at the crossing (negative).
MISS_PENALTY = 2.0
#: The miss distance counted at most [m].
MISS_CAP = 5.0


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

    ``config`` is a TOML path or a dict of tables, as for :class:`highmpc.Mpc`.
    ``render_mode="rgb_array"``: ``render()`` returns the frame (540, 720, 3) uint8 of the 3-D
    view that ``highmpc fly`` animates (body axes, path flown, last plan, gate).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, mode="high", config=None, render_mode=None, timing=False):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: is {render_mode!r}, expected None or 'rgb_array'")
        self.loop = ClosedLoop(config=config, mode=mode)
        self.mode = mode
        self.timing = bool(timing)
        #: Wall time of the last step's MPC solve [ms].
        self.last_solve_ms = float("nan")
        self.render_mode = render_mode
        self.t_max = self.loop.max_traversal_time
        self.action_space = spaces.Box(0.0, np.float32(self.t_max), shape=(1,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(9,), dtype=np.float32)
        self._step_size = self.loop.step_size
        self._max_steps = self.loop.max_steps
        self._crossed = False
        self._steps = 0

    def _obs(self):
        return self.loop.observation().astype(np.float32)

    def _info(self, step=None):
        info = {
            "quad": self.loop.quad,
            "gate": self.loop.gate,
            "gate_position": self.loop.gate_position,
            "t": self.loop.t,
            "failures": self.loop.failures,
        }
        if step is not None:
            info.update(step)
        return info

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = options or {}
        if "quad" in options or "gate" in options:
            if "quad" not in options or "gate" not in options:
                raise ValueError("options: give both 'quad' and 'gate', or neither")
            quad, gate = options["quad"], options["gate"]
        else:
            quad, gate = self.loop.random_start(int(self.np_random.integers(0, 2**63 - 1)))
        self.loop.reset(quad, gate)
        self._crossed = False
        self._steps = 0
        return self._obs(), self._info()

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.size != 1:
            raise ValueError(f"action: has {a.size} values, expected 1 (t_tra)")
        t_tra = min(max(float(a[0]), 0.0), self.t_max)
        if t_tra != t_tra:
            raise ValueError("action: is NaN, expected t_tra in [0, 2T]")
        crossed_before = self._crossed
        out = self.loop.step(t_tra if self.mode == "high" else None)
        out["t_tra"] = t_tra if self.mode == "high" else None
        self.last_solve_ms = out["solve_ms"]
        if not self.timing:
            # Wall time differs between runs: Gymnasium's determinism check compares info.
            del out["solve_ms"]
        reward = 0.0
        if not crossed_before:
            c = out["crossing"]
            if c is None:
                reward = -self._step_size * out["distance"]
            else:
                self._crossed = True
                reward = (PASS_REWARD if c["passed"] else 0.0) - MISS_PENALTY * min(c["miss"], MISS_CAP)
        self._steps += 1
        truncated = self._steps >= self._max_steps
        obs = out.pop("observation").astype(np.float32)
        return obs, reward, False, truncated, out

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        return self.loop.render_rgb()
