"""Writing a policy file that :meth:`highmpc.Policy.load` reads, from numpy or PyTorch weights."""

import json
import os
import struct

import numpy as np

#: The tensors of the file, with their shapes: PyTorch's ``nn.Sequential(nn.Linear(9, 32),
#: nn.ReLU(), nn.Linear(32, 32), nn.ReLU(), nn.Linear(32, 1))`` state dict plus the
#: normalisation.
TENSORS = {
    "0.weight": (32, 9),
    "0.bias": (32,),
    "2.weight": (32, 32),
    "2.bias": (32,),
    "4.weight": (1, 32),
    "4.bias": (1,),
    "input_mean": (9,),
    "input_std": (9,),
    "output_mean": (1,),
    "output_std": (1,),
}


def _numpy(value):
    # torch tensors (detached, on the CPU) and anything array-like.
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float32)


def save_policy(path, state_dict, input_mean, input_std, output_mean, output_std):
    """Writes the MLP policy file (safetensors, float32) that :meth:`Policy.load` and
    ``highmpc eval --policy`` read.

    ``state_dict`` holds ``0.weight`` (32, 9), ``0.bias`` (32,), ``2.weight`` (32, 32),
    ``2.bias`` (32,), ``4.weight`` (1, 32) and ``4.bias`` (1,): the ``state_dict()`` of
    ``nn.Sequential(nn.Linear(9, 32), nn.ReLU(), nn.Linear(32, 32), nn.ReLU(),
    nn.Linear(32, 1))`` (torch tensors or numpy arrays). The policy computes
    ``t_tra = output_mean + output_std * net((obs - input_mean) / input_std)``.
    """
    tensors = {k: state_dict[k] for k in ("0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias")}
    tensors["input_mean"] = input_mean
    tensors["input_std"] = input_std
    tensors["output_mean"] = np.reshape(_numpy(output_mean), (1,))
    tensors["output_std"] = np.reshape(_numpy(output_std), (1,))
    header = {}
    blobs = []
    offset = 0
    for name, shape in TENSORS.items():
        a = _numpy(tensors[name])
        if a.shape != shape:
            raise ValueError(f"{name}: has shape {a.shape}, expected {shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: has non-finite values")
        data = np.ascontiguousarray(a, dtype="<f4").tobytes()
        header[name] = {"dtype": "F32", "shape": list(shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    tmp = os.fspath(path) + ".tmp"
    with open(tmp, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)
