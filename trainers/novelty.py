"""Count-based exploration: a reward bonus for reaching rarely visited places.

In a maze, the distance-shaped edge reward points through walls: the policy learns to press
against the wall nearest to the target and never meets the door three rooms away. Counting
visits per grid cell of the state space and paying ``coef / sqrt(N(cell))`` for each step's
next state (#Exploration, Tang et al. 2017; the count-based MBIE-EB bonus) makes unvisited
cells worth going to until they are known, and fades where training has been often. The
counts belong to one edge's training (they survive network restarts: they describe the world,
not the policy); evaluation never sees the bonus.

All tensor ops: one ``torch.unique`` per collected batch, no Python loop over states.
"""

from __future__ import annotations

import torch

from .starts import mix_columns

__all__ = ["VisitCounts"]


class VisitCounts:
    """Visit counts of the cells of a regular grid (side ``cell``) over the state space.

    :param cell: cell side length, in state units (> 0).
    :param coef: bonus scale: a step into a cell visited ``N`` times (this one included)
        earns ``coef / sqrt(N)``.
    """

    def __init__(self, cell: float, coef: float) -> None:
        if not cell > 0:
            raise ValueError(f"VisitCounts: cell must be > 0, got {cell}")
        if not coef >= 0:
            raise ValueError(f"VisitCounts: coef must be >= 0, got {coef}")
        self.cell, self.coef = float(cell), float(coef)
        self.keys = torch.zeros(0, dtype=torch.int64)
        """occupied cells (sorted keys)"""
        self.counts = torch.zeros(0, dtype=torch.float64)
        """visits of each occupied cell"""

    def cell_keys(self, states: torch.Tensor) -> torch.Tensor:
        """One int64 per state ``[..., D]`` naming its cell (see ``mix_columns``)."""
        return mix_columns(torch.floor(states.to(torch.float64) / self.cell).to(torch.int64))

    def update(self, states: torch.Tensor) -> torch.Tensor:
        """Count ``states`` ``[..., D]`` and return their bonus ``[...]`` (float32), each taken
        with the counts after the whole batch (order within a batch does not matter)."""
        keys = self.cell_keys(states).reshape(-1)
        merged, inverse = torch.unique(torch.cat((self.keys, keys)), return_inverse=True)
        counts = torch.zeros(merged.shape[0], dtype=torch.float64)
        counts.scatter_add_(0, inverse[:self.keys.shape[0]], self.counts)
        counts.scatter_add_(0, inverse[self.keys.shape[0]:],
                            torch.ones(keys.shape[0], dtype=torch.float64))
        self.keys, self.counts = merged, counts
        bonus = self.coef / counts[inverse[-keys.shape[0]:]].sqrt() if keys.shape[0] else \
            torch.zeros(0, dtype=torch.float64)
        return bonus.to(torch.float32).reshape(states.shape[:-1])

    @property
    def cells_visited(self) -> int:
        return int(self.keys.shape[0])
