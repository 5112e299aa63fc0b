"""Geodesic distance to a target through free and safe space, on a grid (2-D worlds of boxes).

DiRL's edge reward measures how far the target is as the crow flies. In a maze that points at
walls: the straight line from a room to a target two doors away ends at a wall, and PPO waits
there. :class:`GeodesicField` measures the length of the shortest path instead — through free
space (a union of boxes, e.g. ``RoomsLayout.free_boxes()``) and the edge's safety region — so
the shaped reward pulls along the corridors and round the regions the edge must avoid.

The field is computed once per (free space, target, safety, cell size) on a grid of square
cells: a cell is *open* when it overlaps free space and its centre lies within half a cell
diagonal of the safety region; target cells (centre within half a diagonal of the target) are
the sources of a multi-source Dijkstra over the 8-connected open cells
(``scipy.sparse.csgraph``). A lookup is one gather. Distances over-estimate the true
geodesic by at most ~8% (8-connected grid) plus a cell; cells that cannot reach the target
are ``inf``.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from autospec.specs import Box, Region

__all__ = ["GeodesicField", "geodesic_field"]

_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))   # half of the 8-neighbourhood (undirected)


class GeodesicField:
    """Grid geodesic distance to ``target`` inside ``free ∩ safety`` (2-D states).

    :param free: boxes whose union is free space (2-D).
    :param target: the region to reach.
    :param safety: the region paths must stay in.
    :param cell: grid cell side, in state units (smaller: narrower passages resolved, slower).
    :raises ValueError: for a non-2-D world, an empty free space or a bad cell size.
    """

    def __init__(self, free: Sequence[Box], target: Region, safety: Region, cell: float) -> None:
        if not (isinstance(cell, (int, float)) and math.isfinite(cell) and cell > 0):
            raise ValueError(f"GeodesicField: cell must be a positive number, got {cell!r}")
        if not free:
            raise ValueError("GeodesicField: free space has no boxes")
        los = np.array([np.asarray(b.lo, dtype=np.float64) for b in free])
        his = np.array([np.asarray(b.hi, dtype=np.float64) for b in free])
        if los.shape[1] != 2:
            raise ValueError(f"GeodesicField: geodesic shaping is 2-D only, free space is "
                             f"{los.shape[1]}-D")
        self.cell = float(cell)
        self.origin = los.min(axis=0)
        shape = np.ceil((his.max(axis=0) - self.origin) / self.cell).astype(int)
        self.shape = (int(shape[0]), int(shape[1]))
        open_ = self._overlaps(los, his) & self._near(safety)
        sources = open_ & self._near(target)
        self.distance = torch.from_numpy(self._dijkstra(open_, sources).astype(np.float32))
        self.open_cells = int(open_.sum())
        self._reachable = self._dilate(torch.isfinite(self.distance))
        finite = self.distance[torch.isfinite(self.distance)]
        self.max_distance = float(finite.max()) if finite.numel() else 0.0
        """the longest finite distance (the reward's scale must cover it)"""

    def _centres(self) -> np.ndarray:
        i, j = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        return self.origin + (np.stack([i, j], axis=-1) + 0.5) * self.cell

    def _near(self, region: Region) -> np.ndarray:
        """Cells whose centre lies within half a cell diagonal of ``region``."""
        centres = torch.from_numpy(self._centres().reshape(-1, 2))
        rho = region.robustness(centres).double().numpy().reshape(self.shape)
        return rho > -self.cell * math.sqrt(0.5)

    def _overlaps(self, los: np.ndarray, his: np.ndarray) -> np.ndarray:
        """Cells that overlap some free box with positive area."""
        out = np.zeros(self.shape, dtype=bool)
        for lo, hi in zip(los, his):
            a = np.floor((lo - self.origin) / self.cell + 1e-9).astype(int)
            b = np.ceil((hi - self.origin) / self.cell - 1e-9).astype(int)
            a, b = np.maximum(a, 0), np.minimum(b, self.shape)
            out[a[0]:b[0], a[1]:b[1]] = True
        return out

    def _dijkstra(self, open_: np.ndarray, sources: np.ndarray) -> np.ndarray:
        dist = np.full(self.shape, np.inf)
        if not sources.any():
            return dist
        index = np.full(self.shape, -1, dtype=np.int64)
        index[open_] = np.arange(int(open_.sum()))
        rows, cols, weights = [], [], []
        h, w = self.shape
        for di, dj in _NEIGHBOURS:
            # cell (i, j) and its neighbour (i + di, j + dj), di >= 0
            a = index[0:h - di, max(0, -dj):w - max(0, dj)]
            b = index[di:h, max(0, dj):w - max(0, -dj)]
            both = (a >= 0) & (b >= 0)
            rows.append(a[both])
            cols.append(b[both])
            weights.append(np.full(int(both.sum()), self.cell * math.hypot(di, dj)))
        n = int(open_.sum())
        graph = coo_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                           shape=(n, n)).tocsr()
        found = dijkstra(graph, directed=False, indices=index[sources], min_only=True)
        dist[open_] = found
        return dist

    def _cells(self, state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Grid indices ``(i, j)`` of the cells holding states ``[..., 2]`` (clamped into it)."""
        ij = torch.floor((state.double() - torch.from_numpy(self.origin)) / self.cell).long()
        return (ij[..., 0].clamp(0, self.shape[0] - 1), ij[..., 1].clamp(0, self.shape[1] - 1))

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        """Geodesic distance ``[...]`` of states ``[..., 2]`` (that of the state's cell; ``inf``
        where the target cannot be reached)."""
        return self.distance[self._cells(state)]

    def reaches(self, state: torch.Tensor) -> torch.Tensor:
        """``[...]`` bool: whether the target can be reached from each state ``[..., 2]``.

        Over-approximates (never says False for a state that has a path): open cells cover free
        space and more, and a state counts if any cell of its 3x3 neighbourhood has a finite
        distance, so a state on a cell boundary is not judged by the closed cell next to it.
        """
        return self._reachable[self._cells(state)]

    @staticmethod
    def _dilate(finite: torch.Tensor) -> torch.Tensor:
        """Cells with a finite-distance cell in their 3x3 neighbourhood."""
        grid = finite.float()[None, None]
        return torch.nn.functional.max_pool2d(grid, 3, stride=1, padding=1)[0, 0].bool()


_CACHE: OrderedDict[tuple, GeodesicField] = OrderedDict()
_CACHE_SIZE = 32


def geodesic_field(free: Sequence[Box], target: Region, safety: Region,
                   cell: float) -> GeodesicField:
    """A :class:`GeodesicField`, cached: every env copy of an edge (training, checks,
    evaluation) shares one computation."""
    key = (tuple(free), target, safety, float(cell))
    field = _CACHE.get(key)
    if field is None:
        field = _CACHE[key] = GeodesicField(free, target, safety, cell)
        if len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return field
