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
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from autospec.specs import Box, Region

__all__ = ["GeodesicField", "geodesic_field", "greedy_descent", "Descent"]

_NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))   # half of the 8-neighbourhood (undirected)


class GeodesicField:
    """Grid geodesic distance to ``target`` inside ``free ∩ safety`` (2-D states).

    :param free: boxes whose union is free space (2-D).
    :param target: the region to reach.
    :param safety: the region paths must stay in.
    :param cell: grid cell side, in state units (smaller: narrower passages resolved, slower).
    :param clearance: cells closer than this to a closed cell (a wall, the edge of the safe
        region) are *tight*: a step into or out of one costs ``1 + tight_cost`` times its
        length (half that for one tight end). Paths then keep off walls and corners where they
        can — a policy that follows them with real steps does not catch a door's corner — and
        passages narrower than twice the clearance (a sliver between lava and a wall) cost
        more than their length. 0 measures plain length. Connectivity never changes.
    :param tight_cost: the extra cost factor of tight steps.
    :raises ValueError: for a non-2-D world, an empty free space or a bad cell size.
    """

    def __init__(self, free: Sequence[Box], target: Region, safety: Region, cell: float, *,
                 clearance: float = 0.0, tight_cost: float = 3.0) -> None:
        if not (isinstance(cell, (int, float)) and math.isfinite(cell) and cell > 0):
            raise ValueError(f"GeodesicField: cell must be a positive number, got {cell!r}")
        for name, v in (("clearance", clearance), ("tight_cost", tight_cost)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"GeodesicField: {name} must be a number >= 0, got {v!r}")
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
        tight = open_ & ~self._erode(open_, math.ceil(clearance / self.cell - 1e-9))
        self.distance = torch.from_numpy(
            self._dijkstra(open_, sources, tight, tight_cost).astype(np.float32))
        self.open_cells = int(open_.sum())
        self._reachable = self._dilate(torch.isfinite(self.distance))
        self._direction = self._descent_directions()
        finite = self.distance[torch.isfinite(self.distance)]
        self.max_distance = float(finite.max()) if finite.numel() else 0.0
        """the longest finite distance (the reward's scale must cover it)"""

    def _descent_directions(self, lookahead: int = 4) -> torch.Tensor:
        """``[H, W, 2]``: unit vector from each cell's centre to the cell ``lookahead`` steps
        down the field (each step: the 8-neighbour minimising its distance plus the step's
        length — the next cell of the shortest path, up to ties and the clearance factors the
        distances already include); ``nan`` in target cells, in cells that cannot reach it and
        where the path does not move."""
        h, w = self.shape
        dist = self.distance.double()
        pad = torch.nn.functional.pad(dist[None, None], (1, 1, 1, 1), value=math.inf)[0, 0]
        best = torch.full_like(dist, math.inf)
        here = torch.arange(h * w).reshape(h, w)
        nxt = here
        ii, jj = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
        steps = sorted(((a, b) for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b),
                       key=lambda o: abs(o[0]) + abs(o[1]))         # straight steps win ties
        for di, dj in steps:
            d = pad[1 + di:1 + di + h, 1 + dj:1 + dj + w] + self.cell * math.hypot(di, dj)
            better = d < best
            best = torch.where(better, d, best)
            nxt = torch.where(better, (ii + di) * w + (jj + dj), nxt)
        stay = (dist == 0) | ~torch.isfinite(dist)     # sources and cut-off cells end paths
        flat = torch.where(stay, here, nxt).reshape(-1)
        end = here.reshape(-1)
        for _ in range(lookahead):
            end = flat[end]
        vec = torch.stack(((end // w).reshape(h, w) - ii, (end % w).reshape(h, w) - jj),
                          dim=-1).float()
        norm = vec.norm(dim=-1, keepdim=True)
        return torch.where(norm > 0, vec / norm.clamp_min(1e-12), torch.full_like(vec, math.nan))

    def direction(self, state: torch.Tensor) -> torch.Tensor:
        """``[..., 2]`` unit direction of the shortest path from states ``[..., 2]`` (``nan``
        where there is none to follow: inside the target or cut off from it)."""
        return self._direction[self._cells(state)]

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

    @staticmethod
    def _erode(open_: np.ndarray, r: int) -> np.ndarray:
        """Cells whose whole ``(2r + 1)^2`` neighbourhood is open (outside the grid: closed)."""
        if r <= 0:
            return open_.copy()
        closed = torch.nn.functional.pad(torch.from_numpy(~open_).float()[None, None],
                                         (r, r, r, r), value=1.0)
        near = torch.nn.functional.max_pool2d(closed, 2 * r + 1, stride=1)[0, 0]
        return open_ & ~(near.numpy() > 0)

    def _dijkstra(self, open_: np.ndarray, sources: np.ndarray, tight: np.ndarray,
                  tight_cost: float) -> np.ndarray:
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
            ta = tight[0:h - di, max(0, -dj):w - max(0, dj)][both]
            tb = tight[di:h, max(0, dj):w - max(0, -dj)][both]
            rows.append(a[both])
            cols.append(b[both])
            factor = 1.0 + tight_cost * (ta.astype(np.float64) + tb.astype(np.float64)) / 2
            weights.append(self.cell * math.hypot(di, dj) * factor)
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
                   cell: float, clearance: float = 0.0) -> GeodesicField:
    """A :class:`GeodesicField`, cached: every env copy of an edge (training, checks,
    evaluation) shares one computation."""
    key = (tuple(free), target, safety, float(cell), float(clearance))
    field = _CACHE.get(key)
    if field is None:
        field = _CACHE[key] = GeodesicField(free, target, safety, cell, clearance=clearance)
        if len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    else:
        _CACHE.move_to_end(key)
    return field


@dataclass(frozen=True)
class Descent:
    """Outcome of :func:`greedy_descent`, per start state."""

    reached: torch.Tensor
    """``[n]`` bool: the target was reached (safely) within the horizon"""
    steps: torch.Tensor
    """``[n]`` long: the step that reached it (``-1`` where none did)"""
    violated: torch.Tensor
    """``[n]`` bool: a state outside the safety region was entered first"""
    final: torch.Tensor | None = None
    """``[n, 2]``: where each descent stopped (the arrival state where ``reached``)"""
    trajectory: torch.Tensor | None = None
    """``[n, T + 1, 2]`` states from the start on (``record=True``; frozen once stopped)"""

    @property
    def rate(self) -> float:
        return float(self.reached.float().mean()) if self.reached.numel() else 0.0


def greedy_descent(field: GeodesicField, target: Region, safety: Region,
                   step: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
                   starts: torch.Tensor, horizon: int, *, headings: int = 32,
                   record: bool = False) -> Descent:
    """Follow the field downhill with the real dynamics: an oracle for "is this edge feasible?".

    Every step tries ``headings`` full-speed actions ``(1, theta)`` (``theta`` evenly spaced in
    ``[-1, 1)``, the rooms action convention) from every state in one batched ``step`` call and
    keeps the one whose end point has the smallest geodesic distance (a target state counts as
    ``-inf``, an unsafe one as ``inf``: the field's cells overlap the unsafe region's edge). It needs no learning, so when it reaches the target from most starts within the
    edge horizon and a learner does not, the edge is a learning failure, not an infeasible task.

    One batched ``step`` call per time step (a diagnostic: the loop runs over the horizon, not
    over start states).

    :param step: batched dynamics ``(states [m, 2], actions [m, 2]) -> next states [m, 2]``.
    :param starts: ``[n, 2]`` start states in free space.
    :param record: keep every state (:attr:`Descent.trajectory`, for pictures).
    """
    n = starts.shape[0]
    theta = torch.linspace(-1.0, 1.0, headings + 1)[:-1]
    actions = torch.stack((torch.ones(headings), theta), dim=-1).repeat(n, 1)   # [n * H, 2]
    state = starts.to(torch.float32).clone()
    reached = torch.zeros(n, dtype=torch.bool)
    violated = torch.zeros(n, dtype=torch.bool)
    steps = torch.full((n,), -1, dtype=torch.long)
    visited = [state] if record else []
    for t in range(horizon):
        live = ~(reached | violated)
        if not live.any():
            break
        cand = step(state.repeat_interleave(headings, dim=0), actions).reshape(n, headings, 2)
        score = field(cand).double().masked_fill(~(safety.robustness(cand) > 0), math.inf)
        score = score.masked_fill(target.robustness(cand) > 0, -math.inf)
        nxt = cand[torch.arange(n), score.argmin(dim=1)]
        state = torch.where(live[:, None], nxt, state)
        bad = live & ~(safety.robustness(state) > 0)
        good = live & ~bad & (target.robustness(state) > 0)
        violated |= bad
        reached |= good
        steps[good] = t + 1
        if record:
            visited.append(state)
    return Descent(reached, steps, violated, state,
                   torch.stack(visited, dim=1) if record else None)
