"""Algorithm 1 on a reward of your own: the generic layer knows nothing of MPC.

    python examples/python/custom_reward.py

1. A toy: the maximiser of a 2-D function with a known maximum.
2. Your own decision variables through the MPC: choose (t_tra, alpha) so that the High-MPC plan
   passes the gate centre *and* uses little thrust, each batch solved in parallel by
   solve_batch (for a fixed alpha, so alpha is rounded onto a small grid here).
"""

import numpy as np

import highmpc

# 1. A quadratic with its maximum at (1.3, -0.7).
target = np.array([1.3, -0.7])
r = highmpc.policy_search(
    lambda z: -((z - target) ** 2).sum(axis=1),
    mean0=[0.0, 0.0],
    cov0=np.eye(2),
    lower=[-5.0, -5.0],
    upper=[5.0, 5.0],
    samples=30,
    iterations=15,
    beta0=3.0,
    seed=0,
)
print("toy: mean", r.mean, "(target", target, ")  std", np.sqrt(np.diag(r.cov)))
for k, (m, R) in enumerate(zip(r.means, r.mean_reward)):
    print(f"  iteration {k:2d}: mean reward {R:9.4f}  mu {m}")

# 2. A reward of your own on the MPC's plans: gate distance at t_tra plus a thrust penalty.
quad, gate = highmpc.fixed_start()
mpcs = {}


def reward(z):
    out = np.empty(len(z))
    alpha = np.round(z[:, 1])  # one Mpc per alpha value
    for a in np.unique(alpha):
        rows = np.flatnonzero(alpha == a)
        mpc = mpcs.setdefault(a, highmpc.Mpc(config={"scenario": {"alpha": float(a)}}))
        b = mpc.solve_batch(quad, gate, t_tra=z[rows, 0])
        k = np.clip(np.round(z[rows, 0] / mpc.dt).astype(int), 0, mpc.horizon)
        sol = mpc.solve(quad, gate, t_tra=1.0)  # the gate prediction is the same for every t_tra
        gate_pos = sol.gate_position[k]
        miss = np.linalg.norm(b.x[np.arange(len(rows)), k, :3] - gate_pos, axis=1)
        thrust = np.abs(b.u[:, :, 0] - 9.81).mean(axis=1)
        out[rows] = np.where(b.success, -miss - 0.01 * thrust, np.nan)
    return out


r = highmpc.policy_search(reward, mean0=[0.5, 10.0], cov0=np.diag([1.0, 25.0]), lower=[0.0, 1.0], upper=[4.0, 50.0], samples=20, iterations=10, seed=0)
print(f"MPC: t_tra = {r.mean[0]:.3f} s, alpha = {r.mean[1]:.1f}, final mean reward {r.mean_reward[-1]:.4f}")
