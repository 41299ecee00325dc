"""A closed loop through the Gymnasium environment with the trained MLP choosing t_tra.

    highmpc train --data out/data --out policy.safetensors     # or reproduce's policy
    python examples/python/env_mlp_closed_loop.py policy.safetensors [episodes]

Each step the MLP maps the observation to t_tra (clipped to [0, 2T]), the environment solves the
warm-started MPC with it and flies one 0.02 s step. Prints the pass rate, and compares one
episode with the native loop (highmpc.fly): the same inputs, bit for bit.
"""

import sys

import gymnasium as gym
import numpy as np

import highmpc

policy = highmpc.Policy.load(sys.argv[1] if len(sys.argv) > 1 else "policy.safetensors")
episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 10
env = gym.make("highmpc/SwingingGate-v0")
t_max = env.unwrapped.t_max

passed, solve_ms = 0, []
for ep in range(episodes):
    obs, info = env.reset(seed=ep)
    start = (info["quad"], info["gate"])
    inputs, ret = [], 0.0
    truncated = False
    while not truncated:
        # The float64 observation (the float32 one rounds it) is what the native loop feeds the MLP.
        o = env.unwrapped.loop.observation()
        t_tra = float(np.clip(policy.predict(o), 0.0, t_max))
        obs, reward, terminated, truncated, info = env.step(np.array([t_tra]))
        ret += reward
        inputs.append(info["input"])
        solve_ms.append(env.unwrapped.last_solve_ms)
        if info["crossing"] is not None:
            c = info["crossing"]
            passed += c["passed"]
            print(f"episode {ep}: {'PASS' if c['passed'] else 'miss'} at t = {c['time']:.2f} s, miss {c['miss']:.3f} m, return {ret:.2f}")
    if ep == 0:
        native = highmpc.fly(*start, policy=policy)
        same = np.array_equal(np.array(inputs), native["input"])
        print("episode 0 identical to the native loop:", same)
print(f"passed {passed}/{episodes}; median solve {np.median(solve_ms):.3f} ms")
