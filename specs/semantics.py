"""Semantics of specifications and abstract graphs on batched trajectories.

Trajectories are ``states [B, T, D]`` with an optional prefix ``mask [B, T]`` (``True`` for the
valid steps of each trajectory; the valid steps must form a prefix).

:func:`graph_value` is the fast evaluator: one pass over time through the DAG, ``O(T x (V + E))``
batched tensor operations, after evaluating every distinct region once on all ``B x T``
states. For each edge ``e = u -> v`` it keeps ``W_e(t)``, the best value of a path that reached
``u`` at some ``i <= t`` and kept ``β(e)`` on ``[i, t]``::

    W_e(t)      = min(max(W_e(t-1), arrive_u(t)), safe_e(s_t))
    arrive_v(t) = max over edges e into v of min(W_e(t), β(v)(s_t))
    value       = max over valid t and final f of arrive_f(t)

The value is positive iff some path is satisfied (with ``contains = robustness > 0``).
:func:`reference_value` is a slow, direct transcription of the segment semantics in
:mod:`autospec.specs.spec` (``O(T^3)``), kept for tests.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Sequence

import torch

from .errors import SpecError
from .graph import AbstractGraph, compile_graph
from .regions import Region
from .spec import Achieve, Choose, Ensuring, Seq, Spec

__all__ = ["graph_value", "graph_satisfies", "spec_value", "spec_satisfies", "reference_value",
           "path_graph"]


def _check(states: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    if states.ndim != 3:
        raise SpecError(f"trajectories must have shape [batch, time, dim], got "
                        f"{tuple(states.shape)}")
    if mask is None:
        return torch.ones(states.shape[:2], dtype=torch.bool, device=states.device)
    if mask.shape != states.shape[:2]:
        raise SpecError(f"mask shape {tuple(mask.shape)} does not match trajectories "
                        f"{tuple(states.shape[:2])}")
    return mask.to(torch.bool)


def path_graph(graph: AbstractGraph, path: Sequence[str]) -> AbstractGraph:
    """The sub-graph made of one source-to-final path (vertex names)."""
    if not path or path[0] != graph.source:
        raise SpecError(f"a path must start at the source {graph.source!r}, got {list(path)}")
    if path[-1] not in graph.finals:
        raise SpecError(f"a path must end at a final vertex {list(graph.finals)}, got {path[-1]!r}")
    edges = tuple(graph.edge(u, v) for u, v in zip(path, path[1:]))
    names = list(dict.fromkeys(path))
    return AbstractGraph(tuple(graph.vertex(n) for n in names), edges, graph.source,
                         (path[-1],))


def graph_value(graph: AbstractGraph, states: torch.Tensor,
                mask: torch.Tensor | None = None,
                path: Sequence[str] | None = None) -> torch.Tensor:
    """Quantitative satisfaction of ``graph`` (or of one ``path`` of it): ``[B]``."""
    mask = _check(states, mask)
    if path is not None:
        graph = path_graph(graph, path)
    graph.check_state_dim(states.shape[-1])
    B, T, _ = states.shape
    rob_cache: dict[Region, torch.Tensor] = {}
    states_tm = states.transpose(0, 1).contiguous()  # time-major: each step reads one block

    def rob(region: Region) -> torch.Tensor:
        if region not in rob_cache:
            rob_cache[region] = region.robustness(states_tm)
        return rob_cache[region]

    order = graph.topological_order()
    incoming = {v: graph.in_edges(v) for v in order}
    outgoing = {v: graph.out_edges(v) for v in order}
    target_rob = {v: rob(graph.vertex(v).region) for v in order}
    safe_rob = {e.key: rob(e.safety) for e in graph.edges}
    finals = set(graph.finals)

    neg_inf = torch.full((B,), -math.inf, dtype=states.dtype, device=states.device)
    W = {e.key: neg_inf for e in graph.edges}
    best = neg_inf
    valid = mask.T.contiguous()
    for t in range(T):
        for v in order:
            if v == graph.source:
                arrive = target_rob[v][0] if t == 0 else neg_inf
            else:
                arrive = neg_inf
                for e in incoming[v]:
                    arrive = torch.maximum(arrive, W[e.key])
                arrive = torch.minimum(arrive, target_rob[v][t])
            for e in outgoing[v]:
                W[e.key] = torch.minimum(torch.maximum(W[e.key], arrive), safe_rob[e.key][t])
            if v in finals:
                best = torch.maximum(best, torch.where(valid[t], arrive, neg_inf))
    return best


def graph_satisfies(graph: AbstractGraph, states: torch.Tensor,
                    mask: torch.Tensor | None = None,
                    path: Sequence[str] | None = None) -> torch.Tensor:
    """Boolean satisfaction ``[B]`` (value > 0)."""
    return graph_value(graph, states, mask, path) > 0


def spec_value(spec: Spec, states: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
    """Quantitative semantics of ``spec`` on a batch, computed through its abstract graph."""
    return graph_value(compile_graph(spec), states, mask)


def spec_satisfies(spec: Spec, states: torch.Tensor,
                   mask: torch.Tensor | None = None) -> torch.Tensor:
    """Boolean semantics of ``spec`` on a batch (value > 0)."""
    return spec_value(spec, states, mask) > 0


def reference_value(spec: Spec, states: torch.Tensor, length: int | None = None) -> float:
    """Slow direct transcription of the segment semantics for ONE trajectory ``[T, D]``.

    ``value = max_k seg(spec, 0, k)`` where ``seg(phi, j, k)`` is the value of segment
    ``s_j..s_k``. ``O(T^3)`` per ``;`` — for tests only.
    """
    T = states.shape[0] if length is None else length
    robs: dict[int, list[float]] = {}

    def r(region: Region) -> list[float]:
        key = id(region)
        if key not in robs:
            robs[key] = [float(v) for v in region.robustness(states[:T])]
        return robs[key]

    @lru_cache(maxsize=None)
    def seg(node: Spec, j: int, k: int) -> float:
        if isinstance(node, Achieve):
            return r(node.target)[k]
        if isinstance(node, Ensuring):
            return min(seg(node.spec, j, k), min(r(node.constraint)[j:k + 1]))
        if isinstance(node, Seq):
            return max(min(seg(node.first, j, i), seg(node.second, i, k))
                       for i in range(j, k + 1))
        if isinstance(node, Choose):
            return max(seg(node.left, j, k), seg(node.right, j, k))
        raise SpecError(f"not a specification node: {node!r}")

    return max(seg(spec, 0, k) for k in range(T)) if T > 0 else -math.inf
