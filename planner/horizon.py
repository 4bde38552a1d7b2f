"""Unknown space within the braking horizon: an obstacle there, only a cost (c_unk) beyond it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Horizon:
    """A local mask over fine grid cells: a lower bound on each cell centre's distance to unknown space."""

    origin: tuple[int, int, int]
    mask: np.ndarray
    need_m: float
