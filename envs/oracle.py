"""The geodesic oracle of rooms worlds: can an edge, or a path of edges, be done at all?

Greedy descent of the geodesic field (:func:`~autospec.envs.geodesic.greedy_descent`) follows
the shortest path through free and safe space with the real dynamics, full speed, no noise and
no learning. :func:`edge_oracle` runs it from a batch of start states for one edge's horizon;
:func:`path_oracle` chains it along a path of an abstract graph, each edge starting where the
previous one arrived; :func:`best_path_oracle` takes the best path of a graph.

The oracle is a judge: what it reports bounds what a learner may be asked to do (an edge the
oracle completes and a learner does not is a learning failure). It never acts for a learner.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch

from autospec.specs import Box, Region
from autospec.specs.graph import AbstractGraph

from .geodesic import geodesic_field, greedy_descent
from .layouts import RoomsLayout
from .rooms import in_free_space, layout_tensors, rooms_step

__all__ = ["ORACLE_CELL", "EdgeOracle", "PathOracle", "edge_oracle", "path_oracle",
           "best_path_oracle", "rooms_dynamics", "free_starts"]

ORACLE_CELL = 0.25
"""grid cell side of the oracle's geodesic field, in state units"""

Step = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def rooms_dynamics(layout: RoomsLayout) -> Step:
    """The batched rooms dynamics of ``layout`` as ``step(states, actions) -> next states``."""
    tables = layout_tensors(layout)

    def step(state: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return rooms_step(state, action, tables)
    return step


def free_starts(layout: RoomsLayout, region: Region, n: int,
                generator: torch.Generator) -> torch.Tensor:
    """``<= n`` states drawn uniformly from ``region``, those in free space (a box over a block
    of rooms covers walls too)."""
    states = region.sample(n, generator).to(torch.float32)
    return states[in_free_space(states, layout_tensors(layout))]


@dataclass(frozen=True)
class EdgeOracle:
    """What greedy descent does on one edge from a batch of start states."""

    starts: int
    """start states tried"""
    rate: float
    """share of them brought to the target, safely, within the horizon"""
    steps_median: float | None
    """median steps of the successful descents (None: none succeeded)"""
    steps_max: int | None
    """most steps a successful descent took"""
    geodesic_median: float | None
    """median geodesic distance of the start states to the target (None: none can reach it)"""
    seconds: float
    """wall time of the descent"""
    arrivals: torch.Tensor = field(repr=False, compare=False, default=None)  # type: ignore[assignment]
    """``[k, 2]`` arrival states of the successful descents"""
    trajectory: torch.Tensor | None = field(repr=False, compare=False, default=None)
    """``[n, T + 1, 2]`` every descent's states (``record=True``)"""
    reached: torch.Tensor | None = field(repr=False, compare=False, default=None)
    """``[n]`` bool: which descents reached the target"""

    def to_dict(self) -> dict:
        return {"starts": self.starts, "rate": self.rate, "steps_median": self.steps_median,
                "steps_max": self.steps_max, "geodesic_median": self.geodesic_median}


def edge_oracle(free: Sequence[Box], step: Step, starts: torch.Tensor, target: Region,
                safety: Region, horizon: int, *, cell: float = ORACLE_CELL,
                record: bool = False) -> EdgeOracle:
    """Greedy descent of the geodesic field to ``target`` inside ``safety`` from ``starts``
    (``[n, 2]``, free space) for ``horizon`` steps of ``step`` (``record``: keep the
    trajectories)."""
    t0 = time.perf_counter()
    if starts.shape[0] == 0:
        return EdgeOracle(0, 0.0, None, None, None, 0.0, torch.zeros(0, 2))
    field_ = geodesic_field(tuple(free), target, safety, cell)
    d = greedy_descent(field_, target, safety, step, starts, horizon, record=record)
    geo = field_(starts)
    finite = torch.isfinite(geo)
    done = d.steps[d.reached]
    return EdgeOracle(
        int(starts.shape[0]), d.rate,
        float(done.float().median()) if done.numel() else None,
        int(done.max()) if done.numel() else None,
        float(geo[finite].median()) if finite.any() else None,
        time.perf_counter() - t0, d.final[d.reached], d.trajectory, d.reached)


@dataclass(frozen=True)
class PathOracle:
    """Greedy descent chained along one path of an abstract graph."""

    path: tuple[str, ...]
    """vertex names, source first"""
    success: float
    """share of the initial start states that complete every edge of the path"""
    edges: tuple[EdgeOracle, ...]
    """per edge, from the arrival states of the edge before"""

    def to_dict(self) -> dict:
        return {"path": list(self.path), "success": self.success}


def path_oracle(graph: AbstractGraph, path: Sequence[str], free: Sequence[Box], step: Step,
                starts: torch.Tensor, horizon: int, *, cell: float = ORACLE_CELL,
                record: bool = False) -> PathOracle:
    """Run :func:`edge_oracle` along ``path``: edge ``k + 1`` starts at edge ``k``'s arrivals
    (``record``: keep each edge's trajectories)."""
    n0 = int(starts.shape[0])
    states, rows = starts, []
    for u, v in zip(path, path[1:]):
        edge = graph.edge(u, v)
        row = edge_oracle(free, step, states, graph.target_region(edge), edge.safety, horizon,
                          cell=cell, record=record)
        rows.append(row)
        states = row.arrivals
    return PathOracle(tuple(path), states.shape[0] / n0 if n0 else 0.0, tuple(rows))


def best_path_oracle(graph: AbstractGraph, free: Sequence[Box], step: Step,
                     starts: torch.Tensor, horizon: int, *,
                     cell: float = ORACLE_CELL) -> tuple[PathOracle, ...]:
    """:func:`path_oracle` over every source-to-final path of ``graph``, best first (ties: in
    the graph's path order)."""
    found = [path_oracle(graph, p, free, step, starts, horizon, cell=cell) for p in graph.paths()]
    return tuple(sorted(found, key=lambda r: -r.success))
