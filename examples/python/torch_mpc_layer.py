"""The MPC inside a PyTorch graph: a torch.autograd.Function whose forward is an MPC solve and
whose backward is the solution's exact sensitivity (no unrolling, no finite differences).

    pip install torch
    python examples/python/torch_mpc_layer.py

Here a learnable traversal time t_tra is fitted by gradient descent so that the planned
position at the gate time meets the gate centre: a miniature of learning a high-level policy
through a differentiable MPC. (CI does not install PyTorch.)
"""

import torch

import highmpc


class MpcPlan(torch.autograd.Function):
    """x = MPC(t_tra): the planned states (H+1, 10) as a function of the traversal time."""

    @staticmethod
    def forward(ctx, t_tra, mpc, quad, gate):
        r = mpc.solve(quad, gate, t_tra=float(t_tra), sensitivities=["t_tra"])
        if r.status != "converged":
            raise RuntimeError(f"MPC solve: {r.status}")
        ctx.save_for_backward(torch.from_numpy(r.sensitivity["t_tra"]["x"]))
        return torch.from_numpy(r.x)

    @staticmethod
    def backward(ctx, grad_x):
        (dx_dt,) = ctx.saved_tensors
        # A scalar parameter: dL/dt = <dL/dx, dx/dt>.
        return (grad_x * dx_dt).sum().reshape(1), None, None, None


mpc = highmpc.Mpc()
quad, gate = highmpc.fixed_start()
t_tra = torch.tensor([0.9], dtype=torch.float64, requires_grad=True)
optimiser = torch.optim.Adam([t_tra], lr=0.05)
dt = mpc.dt
gate_positions = mpc.solve(quad, gate, t_tra=1.0).gate_position
for step in range(40):
    optimiser.zero_grad()
    x = MpcPlan.apply(t_tra, mpc, quad, gate)
    # The node nearest the traversal time, and the gate centre predicted there (the gate's
    # prediction does not depend on t_tra).
    node = int(round(float(t_tra) / dt))
    target = torch.from_numpy(gate_positions[node])
    loss = ((x[node, 1:3] - target[1:3]) ** 2).sum()
    loss.backward()
    optimiser.step()
    with torch.no_grad():
        t_tra.clamp_(0.0, mpc.max_traversal_time)
    if step % 10 == 0 or step == 39:
        print(f"step {step:2d}  t_tra = {float(t_tra):.4f} s  y-z miss at node {node} = {float(loss) ** 0.5:.4f} m")
