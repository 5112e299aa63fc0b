"""Incremental boolean semantics of an abstract graph: one state at a time, all copies at once.

:class:`GraphMonitor` is the per-step version of the recurrence of
:func:`autospec.specs.semantics.graph_value`. Per trajectory it keeps

* ``reached_v`` (``[V]``): vertex ``v`` has been *arrived at* along a valid path so far
  (sticky), and
* ``alive_e`` (``[E]``): some path arrived at ``e``'s source at a time ``i <= t`` and every
  state since, ``s_i .. s_t``, lay in ``e``'s safety region ``β(e)``,

updated per new state ``s_t`` in topological order (``arrive_v(t)`` is not kept)::

    arrive_src(0) = s_0 in β(src)                     (the source arrives only at t = 0)
    arrive_v(t)   = OR_{e = u -> v} alive_e(t) AND s_t in β(v)
    alive_e(t)    = (alive_e(t-1) OR arrive_u(t)) AND s_t in β(e)
    reached_v(t)  = reached_v(t-1) OR arrive_v(t)

With ``contains = robustness > 0`` this is exactly ``graph_value(...) > 0`` on every prefix:
``success`` (some final vertex reached) equals :func:`~autospec.specs.semantics.graph_satisfies`
of the trajectory so far. ``violated`` means no path can still be completed: no final was
reached and no *useful* edge (one whose target is not the source and can still lead to a
final) is alive — once that happens nothing can ever arrive again. One step costs
``O(L)`` batched tensor ops over all vertices and edges at once (``L`` = the longest path, see
:meth:`GraphMonitor.advance`), independent of the episode length: the quantitative semantics
is never recomputed.

The memory is one bool tensor ``[N, V + E]`` (reached flags, then alive flags), so a caller can
keep it wherever it likes (the :class:`~autospec.envs.spec_monitor.SpecMonitor` transform keeps
it in the tensordict).
"""

from __future__ import annotations

import math

import torch

from .graph import AbstractGraph
from .regions import Box, Complement, Everything, Intersection, Named, Nothing, Region, Union

__all__ = ["GraphMonitor"]


_Program = tuple


class _RegionBank:
    """Evaluates many regions on the same states at once, sharing their leaves.

    ``bank(x)`` equals ``torch.stack([r.robustness(x) for r in regions], -1)``, but every
    distinct leaf region is evaluated once (``R20 & !R10`` and ``!R10`` share ``R10``) and all
    :class:`~autospec.specs.regions.Box` leaves over the same dims are evaluated together in one
    broadcast pass — the same element-wise formula as ``Box._robustness`` (per-dimension
    signed slab distances, then ``-(sqrt(sum gap+^2) + min(worst, 0))``), so the values agree
    exactly. ``&``/``|``/``~`` are ``min``/``max``/negation, as in the region algebra; other
    leaf kinds (balls, polytopes, ...) call their own ``robustness``.
    """

    def __init__(self, regions: tuple[Region, ...]) -> None:
        self.leaves: list[Region] = []
        self._leaf_index: dict[Region, int] = {}
        self.programs = [self._compile(r) for r in regions]
        groups: dict[tuple[int, ...], list[int]] = {}
        self.others: list[int] = []
        for i, leaf in enumerate(self.leaves):
            if type(leaf) is Box:
                groups.setdefault(tuple(leaf.dims), []).append(i)
            else:
                self.others.append(i)
        self.box_groups = []
        for dims, idx in groups.items():
            lo = torch.tensor([self.leaves[i].lo for i in idx], dtype=torch.float64)
            hi = torch.tensor([self.leaves[i].hi for i in idx], dtype=torch.float64)
            self.box_groups.append((dims, lo, hi, idx))
        self._cast: dict[tuple[torch.dtype, torch.device], list] = {}

    def _compile(self, r: Region) -> _Program:
        if isinstance(r, Named):
            return self._compile(r.region)
        if isinstance(r, Everything):
            return ("const", math.inf)
        if isinstance(r, Nothing):
            return ("const", -math.inf)
        if isinstance(r, Intersection):
            return ("min", tuple(self._compile(p) for p in r.parts))
        if isinstance(r, Union):
            return ("max", tuple(self._compile(p) for p in r.parts))
        if isinstance(r, Complement):
            return ("neg", self._compile(r.inner))
        if r not in self._leaf_index:
            self._leaf_index[r] = len(self.leaves)
            self.leaves.append(r)
        return ("leaf", self._leaf_index[r])

    def _groups(self, x: torch.Tensor) -> list:
        key = (x.dtype, x.device)
        if key not in self._cast:
            self._cast[key] = [(d, lo.to(x.dtype).to(x.device), hi.to(x.dtype).to(x.device), i)
                               for d, lo, hi, i in self.box_groups]
        return self._cast[key]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """``[..., R]`` robustness of every region of the bank at states ``x`` ``[..., D]``."""
        if not torch.is_floating_point(x):
            x = x.to(torch.get_default_dtype())
        cols: list[torch.Tensor | None] = [None] * len(self.leaves)
        for dims, lo, hi, idx in self._groups(x):
            worst = sq_out = None
            for j, d in enumerate(dims):
                xd = x[..., d].unsqueeze(-1)
                gap = torch.maximum(lo[:, j] - xd, xd - hi[:, j])
                out2 = gap.clamp(min=0).square()
                worst = gap if worst is None else torch.maximum(worst, gap)
                sq_out = out2 if sq_out is None else sq_out + out2
            rob = -(sq_out.sqrt() + worst.clamp(max=0))                # [..., K]
            for k, i in enumerate(idx):
                cols[i] = rob[..., k]
        for i in self.others:
            cols[i] = self.leaves[i].robustness(x)

        def run(p: _Program) -> torch.Tensor:
            op = p[0]
            if op == "leaf":
                return cols[p[1]]
            if op == "const":
                return torch.full(x.shape[:-1], p[1], dtype=x.dtype, device=x.device)
            if op == "neg":
                return -run(p[1])
            out = run(p[1][0])
            for q in p[1][1:]:
                out = torch.minimum(out, run(q)) if op == "min" else torch.maximum(out, run(q))
            return out

        return torch.stack([run(p) for p in self.programs], dim=-1)


class GraphMonitor:
    """Incremental boolean semantics of an :class:`AbstractGraph` (see the module docstring).

    Pure tensor functions over a memory ``[N, V + E]`` (bool): columns ``0..V-1`` are
    ``reached_v`` in ``graph.vertices`` order, columns ``V..V+E-1`` are ``alive_e`` in
    ``graph.edges`` order. Every distinct region of the graph is evaluated once per state.

    :param graph: the abstract graph to monitor.
    """

    def __init__(self, graph: AbstractGraph) -> None:
        self.graph = graph
        names = [v.name for v in graph.vertices]
        index = {n: i for i, n in enumerate(names)}
        self.num_vertices, self.num_edges = len(names), len(graph.edges)
        self.source = index[graph.source]
        regions: list[Region] = []
        slot: dict[Region, int] = {}

        def reg(r: Region) -> int:
            if r not in slot:
                slot[r] = len(regions)
                regions.append(r)
            return slot[r]

        self.regions: tuple[Region, ...]
        self.vertex_region = torch.tensor([reg(v.region) for v in graph.vertices])
        self.edge_region = torch.tensor([reg(e.safety) for e in graph.edges], dtype=torch.long)
        self.regions = tuple(regions)
        self._bank = _RegionBank(self.regions)
        self.edge_source = torch.tensor([index[e.source] for e in graph.edges], dtype=torch.long)
        self.edge_target = torch.tensor([index[e.target] for e in graph.edges], dtype=torch.long)
        self.edge_target_region = self.vertex_region[self.edge_target]
        self.finals = torch.tensor([index[f] for f in graph.finals], dtype=torch.long)

        # depth: longest path from the source (edges into the source never count)
        order = graph.topological_order()
        level = {n: 0 for n in names}
        depth: dict[str, float] = {n: -math.inf for n in names}
        depth[graph.source] = 0.0
        for u in order:
            for e in graph.out_edges(u):
                if e.target == graph.source:
                    continue
                level[e.target] = max(level[e.target], level[u] + 1)
                depth[e.target] = max(depth[e.target], depth[u] + 1)
        # dist: fewest edges to a final vertex
        dist: dict[str, float] = {n: (0.0 if n in graph.finals else math.inf) for n in names}
        for u in reversed(order):
            for e in graph.out_edges(u):
                if e.target != graph.source:
                    dist[u] = min(dist[u], dist[e.target] + 1)
        frac = []
        for n in names:
            if n in graph.finals:
                frac.append(1.0)
            elif math.isinf(dist[n]) or math.isinf(depth[n]) or depth[n] == 0:
                frac.append(0.0)
            else:
                frac.append(depth[n] / (depth[n] + dist[n]))
        self.stage_fraction = torch.tensor(frac, dtype=torch.float32)
        """``frac(v)`` per vertex: the share of the task done once ``v`` is reached"""
        self.useful_edge = torch.tensor(
            [e.target != graph.source and not math.isinf(dist[e.target]) for e in graph.edges],
            dtype=torch.bool)
        """edges that can still lead to a final vertex"""

        self.rounds = max(level.values()) if names else 0
        """fixed-point rounds of :meth:`advance`: the longest path, in topological levels"""
        inc = torch.zeros(self.num_edges, self.num_vertices)
        for j, e in enumerate(graph.edges):
            if e.target != graph.source:          # the source arrives only at t = 0
                inc[j, index[e.target]] = 1.0
        self.incidence = inc
        """float ``[E, V]``: 1 where edge ``j`` arrives at vertex ``v`` (never at the source)"""

    # ------------------------------------------------------------------ sizes and views
    @property
    def memory_size(self) -> int:
        """``V + E``: columns of the memory."""
        return self.num_vertices + self.num_edges

    def reached(self, memory: torch.Tensor) -> torch.Tensor:
        """``[..., V]`` reached flags."""
        return memory[..., :self.num_vertices]

    def alive(self, memory: torch.Tensor) -> torch.Tensor:
        """``[..., E]`` alive flags."""
        return memory[..., self.num_vertices:]

    def success(self, memory: torch.Tensor) -> torch.Tensor:
        """``[...]``: a final vertex was reached (the trajectory so far satisfies the graph)."""
        return self.reached(memory)[..., self.finals].any(-1)

    def violated(self, memory: torch.Tensor) -> torch.Tensor:
        """``[...]``: no final reached and no useful edge alive — no continuation can satisfy."""
        alive = self.alive(memory) & self.useful_edge.to(memory.device)
        return ~self.success(memory) & ~alive.any(-1)

    def progress(self, memory: torch.Tensor) -> torch.Tensor:
        """``[...]`` float: the furthest stage reached, ``max_{v reached} frac(v)``, in [0, 1]."""
        frac = self.stage_fraction.to(memory.device)
        return (self.reached(memory).to(frac.dtype) * frac).amax(-1)

    # ------------------------------------------------------------------ the update
    def robustness(self, state: torch.Tensor) -> torch.Tensor:
        """``[..., R]``: the robustness of each distinct region of the graph at ``state``
        (columns in :attr:`regions` order; equal to each region's ``robustness``)."""
        return self._bank(state)

    def advance(self, memory: torch.Tensor | None, rob: torch.Tensor) -> torch.Tensor:
        """The memory after one more state, from its region robustness ``rob`` ``[N, R]``.

        ``memory=None`` starts a trajectory: ``rob`` is the first state's, and the source
        arrives there if the state lies in ``β(source)``.

        Within one state, arrivals chain along edges (a state may lie in several consecutive
        regions). The chain is resolved by a fixed point that is exact after
        :attr:`rounds` rounds, each a handful of batched ops over all vertices and edges::

            alive  = (alive_old | arrive[:, source of e]) & safe
            arrive = start | (alive @ incidence > 0) & inside
        """
        n, V = rob.shape[0], self.num_vertices
        inside = rob > 0
        inside_v = inside[:, self.vertex_region]
        safe = inside[:, self.edge_region]
        inc = self.incidence.to(rob.device)
        src = self.edge_source.to(rob.device)
        if memory is None:
            memory = torch.zeros(n, self.memory_size, dtype=torch.bool, device=rob.device)
            start = torch.zeros(n, V, dtype=torch.bool, device=rob.device)
            start[:, self.source] = inside_v[:, self.source]
        else:
            start = None
        alive_old = memory[:, V:]
        if start is None:                 # later steps: nothing arrives before edges do
            arrive = torch.zeros(n, V, dtype=torch.bool, device=rob.device)
        else:
            arrive = start
        for _ in range(self.rounds):
            alive = (alive_old | arrive.index_select(1, src)) & safe
            arrive = ((alive.to(inc.dtype) @ inc) > 0) & inside_v
            if start is not None:
                arrive = arrive | start
        alive = (alive_old | arrive.index_select(1, src)) & safe
        return torch.cat([memory[:, :V] | arrive, alive], dim=1)

    def init(self, state: torch.Tensor) -> torch.Tensor:
        """Memory ``[N, V + E]`` after the first state ``state`` ``[N, D]``."""
        return self.advance(None, self.robustness(state))

    def step(self, memory: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Memory after the next state ``state`` ``[N, D]``."""
        return self.advance(memory, self.robustness(state))

    def run(self, states: torch.Tensor) -> torch.Tensor:
        """Memories ``[B, T, V + E]`` after each prefix of ``states`` ``[B, T, D]`` (offline)."""
        mem = self.init(states[:, 0])
        out = [mem]
        for t in range(1, states.shape[1]):
            mem = self.step(mem, states[:, t])
            out.append(mem)
        return torch.stack(out, dim=1)
