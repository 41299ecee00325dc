"""highmpc: learning high-level policies for model predictive control (type stubs)."""

import os
from typing import Optional, Any, Mapping, Tuple, Union

import numpy.typing as npt

from ._highmpc import OBS_DIM as OBS_DIM
from ._highmpc import BatchSolution as BatchSolution
from ._highmpc import ClosedLoop as ClosedLoop
from ._highmpc import Mpc as Mpc
from ._highmpc import Policy as Policy
from ._highmpc import PolicySearchResult as PolicySearchResult
from ._highmpc import SearchResult as SearchResult
from ._highmpc import Solution as Solution
from ._highmpc import TrackLoop as TrackLoop
from ._highmpc import Controller as Controller
from ._highmpc import Command as Command
from ._highmpc import fly as fly
from ._highmpc import policy_search as policy_search
from ._highmpc import search as search
from .env import GateTrackEnv as GateTrackEnv
from .env import SwingingGateEnv as SwingingGateEnv

def fixed_start() -> Tuple[npt.NDArray[Any], npt.NDArray[Any]]:
    """The paper's fixed start (quad, gate): hovering at (-1, 0, 2), the gate released from
    theta = pi/2 at rest."""

def save_policy(
    path: Union[str, "os.PathLike[str]"],
    state_dict: Mapping[str, Any],
    input_mean: npt.ArrayLike,
    input_std: npt.ArrayLike,
    output_mean: npt.ArrayLike,
    output_std: npt.ArrayLike,
    track: Optional[str] = None,
) -> None:
    """Writes the MLP policy file that Policy.load, ``highmpc eval --policy`` and (for a
    track) ``eval --track`` read, from the state dict of ``nn.Sequential(nn.Linear(9 * m, 32),
    nn.ReLU(), nn.Linear(32, 32), nn.ReLU(), nn.Linear(32, m))`` (torch tensors or numpy
    arrays; m = 1 for the single gate) and the normalisation."""
