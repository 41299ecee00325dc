"""Solve the MPC at the paper's fixed start and plot the plan with matplotlib.

    pip install ./python matplotlib
    python examples/python/solve_and_plot.py [out.png]

High-MPC at t_tra = 1.25 s against standard MPC: planned y-z path against the gate centre
predicted at the nodes, and the planned inputs with their bounds.
"""

import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import highmpc

quad, gate = highmpc.fixed_start()
mpc = highmpc.Mpc()
high = mpc.solve(quad, gate, t_tra=1.25, mode="high")
std = mpc.solve(quad, gate, mode="standard")
print(f"High-MPC: {high.status}, J = {high.objective:.6f}, {high.iterations} iterations, {high.solve_ms:.2f} ms")
print(f"standard: {std.status}, J = {std.objective:.6f}, {std.iterations} iterations, {std.solve_ms:.2f} ms")

t = np.arange(mpc.horizon + 1) * mpc.dt
fig, ax = plt.subplots(1, 2, figsize=(11, 4))
ax[0].plot(high.x[:, 1], high.x[:, 2], "r-", label="High-MPC, t_tra = 1.25 s")
ax[0].plot(std.x[:, 1], std.x[:, 2], "b-", label="standard MPC")
ax[0].plot(high.gate_position[:, 1], high.gate_position[:, 2], "k--", label="gate centre (predicted)")
k = int(round(1.25 / mpc.dt))
ax[0].plot(*high.gate_position[k, 1:], "ko")
ax[0].plot(*high.x[k, 1:3], "ro")
ax[0].set_xlabel("y [m]")
ax[0].set_ylabel("z [m]")
ax[0].legend()
for i, name in enumerate(["c [m/s²]", "ωx", "ωy", "ωz"]):
    ax[1].step(t[:-1], high.u[:, i], where="post", label=name)
ax[1].set_xlabel("t [s]")
ax[1].legend()
ax[1].set_title("High-MPC inputs")
out = sys.argv[1] if len(sys.argv) > 1 else "plan.png"
fig.tight_layout()
fig.savefig(out, dpi=120)
print("wrote", out)
