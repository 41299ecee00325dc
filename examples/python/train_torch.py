"""Train the MLP policy in PyTorch from `highmpc collect`'s .npz files and fly it.

    highmpc collect --samples 10000 --out data
    pip install torch
    python examples/python/train_torch.py data policy.safetensors

The network and normalisation are those of `highmpc train`: nn.Sequential(Linear(9, 32), ReLU,
Linear(32, 32), ReLU, Linear(32, 1)) on inputs standardised per feature, regressing the
standardised t_tra with the mean squared error. highmpc.save_policy writes the file that
highmpc.Policy.load and `highmpc eval --policy` read. (CI does not install PyTorch.)
"""

import glob
import os
import sys

import numpy as np
import torch
from torch import nn

import highmpc

data_dir = sys.argv[1] if len(sys.argv) > 1 else "data"
out = sys.argv[2] if len(sys.argv) > 2 else "policy.safetensors"
files = sorted(glob.glob(os.path.join(data_dir, "*.npz")))
if not files:
    sys.exit(f"no .npz files in {data_dir}: run `highmpc collect --out {data_dir}` first")
obs = np.concatenate([np.load(f)["obs"] for f in files]).astype(np.float32)
# The single gate's labels: one column, [n, 1] (files of earlier versions: [n]).
t_tra = np.concatenate([np.load(f)["t_tra"].reshape(-1) for f in files]).astype(np.float32)
print(f"{len(obs)} samples from {len(files)} files")

rng = np.random.default_rng(0)
idx = rng.permutation(len(obs))
n_val = len(obs) // 10
val, train = idx[:n_val], idx[n_val:]
in_mean, in_std = obs[train].mean(0), np.maximum(obs[train].std(0), 1e-6)
out_mean, out_std = t_tra[train].mean(), max(t_tra[train].std(), 1e-6)
x = torch.from_numpy((obs - in_mean) / in_std)
y = torch.from_numpy((t_tra - out_mean) / out_std)[:, None]

torch.manual_seed(0)
net = nn.Sequential(nn.Linear(9, 32), nn.ReLU(), nn.Linear(32, 32), nn.ReLU(), nn.Linear(32, 1))
opt = torch.optim.Adam(net.parameters(), lr=1e-3)
for epoch in range(60):
    perm = torch.from_numpy(rng.permutation(train))
    for b in perm.split(64):
        opt.zero_grad()
        loss = nn.functional.mse_loss(net(x[b]), y[b])
        loss.backward()
        opt.step()
    with torch.no_grad():
        v = nn.functional.mse_loss(net(x[val]), y[val]).item() * out_std**2
    if epoch % 10 == 9:
        print(f"epoch {epoch + 1}: validation MSE {v:.5f} s²")

highmpc.save_policy(out, net.state_dict(), in_mean, in_std, out_mean, out_std)
policy = highmpc.Policy.load(out)
with torch.no_grad():
    torch_pred = net(x[val[:5]]).numpy()[:, 0] * out_std + out_mean
print("torch vs highmpc.Policy:", torch_pred, policy.predict(obs[val[:5]]))

passed = 0
for seed in range(20):
    loop = highmpc.ClosedLoop()
    loop.reset(*loop.random_start(seed))
    ep = highmpc.fly(loop.quad, loop.gate, policy=policy)
    passed += ep["passed"]
print(f"flown: {passed}/20 random starts through the gate")
