"""Writing a policy file that :meth:`highmpc.Policy.load` reads, from numpy or PyTorch weights.
The file itself is written by the native module (the format ``highmpc train`` writes)."""

import numpy as np

from ._highmpc import _save_policy


def _numpy(value):
    # torch tensors (detached, on the CPU) and anything array-like.
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float32)


def save_policy(path, state_dict, input_mean, input_std, output_mean, output_std, track=None):
    """Writes the MLP policy file (safetensors, float32) that :meth:`Policy.load`,
    ``highmpc eval --policy`` and, for a track, ``eval --track`` read.

    ``state_dict`` holds ``0.weight``, ``0.bias``, ``2.weight``, ``2.bias``, ``4.weight`` and
    ``4.bias``: the ``state_dict()`` of ``nn.Sequential(nn.Linear(9 * m, 32), nn.ReLU(),
    nn.Linear(32, 32), nn.ReLU(), nn.Linear(32, m))`` (torch tensors or numpy arrays), ``m = 1``
    for the single gate, ``m`` gates ahead on a track (then name the ``track``). The policy
    computes ``t_tra = output_mean + output_std * net((obs - input_mean) / input_std)``.
    """
    names = ("0.weight", "0.bias", "2.weight", "2.bias", "4.weight", "4.bias")
    tensors = {k: _numpy(state_dict[k]) for k in names}
    tensors["input_mean"] = _numpy(input_mean)
    tensors["input_std"] = _numpy(input_std)
    tensors["output_mean"] = np.atleast_1d(_numpy(output_mean))
    tensors["output_std"] = np.atleast_1d(_numpy(output_std))
    _save_policy(path, tensors, track)
