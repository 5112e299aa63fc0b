"""Generated rooms tasks: a seed draws a layout, regions, a specification and edge horizons.

Every task is a scenario (:func:`task_toml` writes its TOML text, which the ordinary scenario
loader reads as ``generated:<seed>``) annotated by the geodesic oracle
(:mod:`autospec.envs.oracle`). The generator is deterministic in the seed: one
``numpy.random.Generator`` seeded with it draws everything, and the oracle's start states come
from ``torch.Generator``\\ s seeded from that generator.

The distribution (``generate_task(seed)``):

* **Shape** ``SHAPES[seed % 6]``, so every block of six seeds holds each shape once:

  - ``chain``: ``achieve A; achieve B[; achieve C]`` — two or three legs, each to a room centre
    at most ``k`` doors away; every edge feasible.
  - ``or``: ``(achieve M1; achieve GOAL) or (achieve M2; achieve GOAL)`` — ``M1 -> GOAL`` is
    infeasible (``GOAL`` at least ``k + 2`` doors from ``M1``). With probability 1/2 (the
    *crossed* variant) ``START -> M2`` is infeasible too and ``M1 -> M2`` is feasible, so every
    path of the original graph has an infeasible edge and only OrRefine's detour succeeds.
  - ``avoid``: ``achieve GOAL ensuring !LAVA`` — ``GOAL`` two rooms away in a straight line,
    a lava ball (radius 1.2-2.0) in the middle of the room between, on the straight way.
  - ``union``: ``achieve GOAL`` with ``GOAL = NEAR | FAR``, two whole rooms: ``NEAR`` at most
    ``k`` doors away, ``FAR`` out of reach within the horizon (ReachRefine's shape).
  - ``past``: ``achieve MID; achieve GOAL`` — ``MID`` covers two adjacent rooms whose shared
    door is blocked, both reachable from the start, the one that cannot reach ``GOAL`` within
    the horizon no farther (in doors) than the one that can (PastRefine's shape).
  - ``combo``: ``(B1); (B2)`` — an ``or``, ``union`` or ``past`` block, then an ``avoid`` block
    or a one-leg chain from the first block's goal (names of the second block end in ``2``).

  The blocks, the ``or`` variant, ``k`` and the chain's length are drawn once per seed, before
  any layout, so that rejected draws do not bias them.

* **Layout**: ``rows, cols`` uniform in 3..5; every door's width uniform in
  ``{1.5, 2, 2.5, 3}`` (centred); a random spanning tree of doors stays open (so the layout is
  always connected) and every other door is blocked with probability ``q ~ U[0.25, 0.5]``.
* **Regions**: DiRL's 2x2 room centres (``{ centre = [r, c] }``), whole rooms (``union``), a
  box over two rooms (``past``'s ``MID``), a ball (``LAVA``). The start region ``START`` is the
  centre of a uniformly drawn room. Rooms of different regions differ.
* **Horizon**: ``k`` (doors per feasible leg) is 2 for shapes with an ``avoid`` block (the
  detour), a ``past`` block (two rooms that share a wall cannot both be one door from a
  third on a grid) or a crossed ``or`` (``M2`` must be ``k + 2`` doors from the start and
  ``2 k`` at most), else 1 or 2; the edge horizon is ``10 k + 5 + U{0..3}`` steps (a door is 10 units from room centre
  to room centre, one unit per step at full speed); the task horizon is the edge horizon times
  the longest path's edges.
* **Checks** (a draw that fails any is discarded and the next is drawn, up to
  :data:`MAX_DRAWS`; :attr:`GeneratedTask.draws` counts them): every leg meant feasible is
  completed by the oracle from at least :data:`FEASIBLE` of its start states; every part meant
  infeasible is farther, along free and safe space, than the horizon can go (grid geodesic
  above :data:`GRID_STRETCH` times the horizon); ``past``'s ``MID -> GOAL`` succeeds from a
  share in ``[0.2, 0.8]`` of ``MID``.

**Annotations** (:class:`TaskOracle`, by :func:`annotate`): per edge of the original graph,
the share of start states (the start region for the source's edges, else uniform over the
source vertex's region, free part) that greedy descent completes within the edge horizon,
and the steps it needs; per path, the oracle chained along it (each edge from the previous
one's arrivals) and the best of them (the *oracle bound*); whether every path has an
infeasible edge (the chained success is at most :data:`INFEASIBLE`), so that only a
refinement can succeed.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
import torch

from autospec.specs import EVERYTHING, Ball, Box, Region, SpecError, parse
from autospec.specs.graph import AbstractGraph, compile_graph

from .geodesic import geodesic_field
from .layouts import MAX_STEP, Door, Room, RoomsLayout
from .oracle import (ORACLE_CELL, EdgeOracle, PathOracle, best_path_oracle, edge_oracle,
                     free_starts, rooms_dynamics)

__all__ = ["SHAPES", "GENERATED_PREFIX", "FEASIBLE", "INFEASIBLE", "GRID_STRETCH", "MAX_DRAWS",
           "ORACLE_STARTS", "CHECK_STARTS", "GeneratedTask", "TaskOracle", "generate_task", "annotate",
           "task_toml", "oracle_lines", "annotation_lines", "generated_seed", "layout_connected"]

SHAPES = ("chain", "or", "avoid", "union", "past", "combo")
"""The task shapes, in the order ``seed % 6`` picks them."""
GENERATED_PREFIX = "generated:"
"""Scenario names ``generated:<seed>`` are generated tasks."""
FEASIBLE = 0.95
"""a leg meant feasible: the oracle completes it from at least this share of its starts"""
INFEASIBLE = 0.05
"""an edge whose oracle rate is at most this counts as infeasible in the annotations"""
GRID_STRETCH = 1.1
"""a part meant infeasible: its grid geodesic exceeds this times the horizon's reach (the
grid over-estimates true path length by up to ~8%)"""
MAX_DRAWS = 500
"""draws per seed before the generator gives up with an error"""
ORACLE_STARTS = 128
"""start states per oracle run of the annotations"""
CHECK_STARTS = 64
"""start states per oracle run of the checks"""
DOOR_WIDTHS = (1.5, 2.0, 2.5, 3.0)
"""the widths a door is drawn from"""


# ------------------------------------------------------------------------------ the task
@dataclass(frozen=True)
class TaskOracle:
    """The oracle's annotations of a task (see the module docstring)."""

    edges: dict[str, EdgeOracle]
    """per edge ``"U->V"`` of the original graph"""
    paths: tuple[PathOracle, ...]
    """every source-to-final path, best first"""

    @property
    def bound(self) -> float:
        """The best oracle success over the paths of the original graph."""
        return self.paths[0].success if self.paths else 0.0

    @property
    def best_path(self) -> tuple[str, ...] | None:
        return self.paths[0].path if self.paths else None

    @property
    def infeasible_edges(self) -> tuple[str, ...]:
        return tuple(k for k, e in self.edges.items() if e.rate <= INFEASIBLE)

    @property
    def only_refinement(self) -> bool:
        """No path of the original graph succeeds from more than :data:`INFEASIBLE` of the
        start states: on every path some edge fails from where the path arrives."""
        return self.bound <= INFEASIBLE

    def to_dict(self) -> dict[str, Any]:
        return {"bound": self.bound, "best_path": list(self.best_path or ()),
                "only_refinement": self.only_refinement,
                "infeasible_edges": list(self.infeasible_edges),
                "edges": {k: e.to_dict() for k, e in self.edges.items()},
                "paths": [p.to_dict() for p in self.paths]}


@dataclass(frozen=True)
class GeneratedTask:
    """One generated rooms task (build it with :func:`generate_task`)."""

    seed: int
    shape: str
    """one of :data:`SHAPES`"""
    variant: str
    """the blocks, e.g. ``"or(crossed)"`` or ``"past+avoid"``"""
    layout: RoomsLayout
    regions: dict[str, Region]
    """every region by name, as the scenario defines it"""
    region_toml: dict[str, str]
    """each region's TOML inline table"""
    formula: str
    edge_horizon: int
    task_horizon: int
    draws: int
    """draws the generator made for this seed (the last one passed every check)"""
    oracle: TaskOracle = field(repr=False)
    oracle_seed: int = 0
    """the seed of the annotations' start states (``annotate(..., seed=oracle_seed)``)"""

    @property
    def name(self) -> str:
        return f"generated_{self.seed}"

    @property
    def graph(self) -> AbstractGraph:
        return compile_graph(parse(self.formula, self.regions))


def generated_seed(name: str) -> int | None:
    """The seed of a scenario name ``generated:<seed>`` (None for other names).

    :raises SpecError: for ``generated:`` followed by anything but a non-negative integer.
    """
    if not name.startswith(GENERATED_PREFIX):
        return None
    tail = name[len(GENERATED_PREFIX):]
    if not tail.isdigit():
        raise SpecError(f"scenario {name!r}: a generated task is named generated:<seed> with a "
                        f"non-negative integer seed, e.g. generated:17")
    return int(tail)


# ------------------------------------------------------------------------------ layouts
def _rooms(layout: RoomsLayout) -> list[Room]:
    return [(r, c) for r in range(layout.rows) for c in range(layout.cols)]


def _hops(layout: RoomsLayout) -> dict[Room, dict[Room, int]]:
    """Doors crossed on the shortest room-to-room way (breadth-first over open doors)."""
    nbrs: dict[Room, list[Room]] = {room: [] for room in _rooms(layout)}
    for d in layout.open_doors():
        a, b = d.rooms
        nbrs[a].append(b)
        nbrs[b].append(a)
    out = {}
    for s in nbrs:
        dist = {s: 0}
        queue = deque([s])
        while queue:
            u = queue.popleft()
            for v in nbrs[u]:
                if v not in dist:
                    dist[v] = dist[u] + 1
                    queue.append(v)
        out[s] = dist
    return out


def layout_connected(layout: RoomsLayout) -> bool:
    """Whether every room can be reached from every other through open doors."""
    return len(_hops(layout)[(0, 0)]) == layout.rows * layout.cols


def _draw_layout(rng: np.random.Generator) -> RoomsLayout:
    rows, cols = (int(x) for x in rng.integers(3, 6, size=2))
    probe = RoomsLayout(rows=rows, cols=cols)
    pairs = list(probe.adjacent_pairs())
    parent = {room: room for room in _rooms(probe)}

    def root(x: Room) -> Room:
        while parent[x] != x:
            x = parent[x]
        return x
    tree: set[tuple[Room, Room]] = set()
    for i in rng.permutation(len(pairs)):            # random spanning tree (Kruskal)
        a, b = pairs[i]
        if root(a) != root(b):
            parent[root(a)] = root(b)
            tree.add(pairs[i])
    q = float(rng.uniform(0.25, 0.5))
    blocked = tuple(p for p in pairs if p not in tree and rng.random() < q)
    widths = rng.choice(DOOR_WIDTHS, size=len(pairs))
    doors = tuple(Door(p, float(w)) for p, w in zip(pairs, widths)
                  if p not in blocked and float(w) != probe.door_width)
    return RoomsLayout(rows=rows, cols=cols, doors=doors, blocked=blocked, name="generated")


# ------------------------------------------------------------------------------ blocks
@dataclass
class _Check:
    start: Region
    target: Region
    safety: Region
    want: str            # "feasible" | "infeasible" | "partial"


@dataclass
class _Draft:
    """What the blocks drawn so far define."""

    layout: RoomsLayout
    hops: dict[Room, dict[Room, int]]
    k: int
    crossed: bool = False
    """an ``or`` block is the crossed variant"""
    regions: dict[str, Region] = field(default_factory=dict)
    toml: dict[str, str] = field(default_factory=dict)
    used: set[Room] = field(default_factory=set)
    checks: list[_Check] = field(default_factory=list)

    def d(self, a: Room, b: Room) -> int:
        return self.hops[a][b]

    def free(self) -> list[Room]:
        return [room for room in _rooms(self.layout) if room not in self.used]

    def centre(self, name: str, room: Room) -> Region:
        self.used.add(room)
        self.toml[name] = f"{{ centre = [{room[0]}, {room[1]}] }}"
        self.regions[name] = self.layout.room_centre(*room)
        return self.regions[name]

    def room(self, name: str, room: Room) -> Region:
        self.used.add(room)
        self.toml[name] = f"{{ room = [{room[0]}, {room[1]}] }}"
        self.regions[name] = self.layout.room_box(*room)
        return self.regions[name]

    def check(self, start: Region, target: Region, want: str,
              safety: Region = EVERYTHING) -> None:
        self.checks.append(_Check(start, target, safety, want))


def _pick(rng: np.random.Generator, options: Sequence[Any]) -> Any:
    return None if not options else options[int(rng.integers(len(options)))]


def _chain(rng, draft: _Draft, start: Room, start_name: str, suffix: str,
           legs: int) -> tuple[str, Room, str, str] | None:
    names = ["A", "B", "C"][:legs] if suffix == "" else [f"A{suffix}"]
    cur, cur_name, parts = start, start_name, []
    for name in names:
        nxt = _pick(rng, [r for r in draft.free() if 1 <= draft.d(cur, r) <= draft.k])
        if nxt is None:
            return None
        draft.check(draft.regions[cur_name], draft.centre(name, nxt), "feasible")
        parts.append(f"achieve {name}")
        cur, cur_name = nxt, name
    return "; ".join(parts), cur, cur_name, "chain"


def _or(rng, draft: _Draft, start: Room, start_name: str,
        suffix: str) -> tuple[str, Room, str, str] | None:
    k, d, free, crossed = draft.k, draft.d, draft.free(), draft.crossed
    options = [(m1, m2, g) for m1 in free if d(start, m1) <= k
               for g in free if g != m1 and d(m1, g) >= k + 2
               for m2 in free if m2 not in (m1, g) and d(m2, g) <= k
               and ((d(start, m2) >= k + 2 and d(m1, m2) <= k) if crossed
                    else d(start, m2) <= k)]
    choice = _pick(rng, options)
    if choice is None:
        return None
    m1n, m2n, gn = f"M1{suffix}", f"M2{suffix}", f"GOAL{suffix}"
    s = draft.regions[start_name]
    m1, m2, g = (draft.centre(n, r) for n, r in zip((m1n, m2n, gn), choice))
    draft.check(s, m1, "feasible")
    draft.check(m2, g, "feasible")
    draft.check(m1, g, "infeasible")
    draft.check(s, m2, "infeasible" if crossed else "feasible")
    if crossed:
        draft.check(m1, m2, "feasible")
    return (f"(achieve {m1n}; achieve {gn}) or (achieve {m2n}; achieve {gn})", choice[2], gn,
            "or(crossed)" if crossed else "or")


def _avoid(rng, draft: _Draft, start: Room, start_name: str,
           suffix: str) -> tuple[str, Room, str, str] | None:
    lay = draft.layout
    options = []
    for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        x, g = (start[0] + dr, start[1] + dc), (start[0] + 2 * dr, start[1] + 2 * dc)
        if not (0 <= g[0] < lay.rows and 0 <= g[1] < lay.cols):
            continue
        if x in draft.used or g in draft.used or not (lay.is_open(start, x)
                                                      and lay.is_open(x, g)):
            continue
        options.append((x, g, (dr, dc)))
    choice = _pick(rng, options)
    if choice is None:
        return None
    x, g, (dr, dc) = choice
    gn, lava = f"GOAL{suffix}", f"LAVA{suffix}"
    goal = draft.centre(gn, g)
    draft.used.add(x)
    centre = np.asarray(lay.room_centre(*x).lo) + 1.0
    shift = float(rng.uniform(-0.5, 0.5))
    centre = centre + shift * np.array([abs(dc), abs(dr)])     # across the way, not along it
    radius = round(float(rng.uniform(1.2, 2.0)), 2)
    cx, cy = (round(float(v), 2) for v in centre)
    draft.toml[lava] = f"{{ ball = [[{cx}, {cy}], {radius}] }}"
    draft.regions[lava] = Ball((cx, cy), radius)
    draft.check(draft.regions[start_name], goal, "feasible", ~draft.regions[lava])
    return f"achieve {gn} ensuring !{lava}", g, gn, "avoid"


def _union(rng, draft: _Draft, start: Room, start_name: str,
           suffix: str) -> tuple[str, Room, str, str] | None:
    k, d, free = draft.k, draft.d, draft.free()
    choice = _pick(rng, [(n, f) for n in free if 1 <= d(start, n) <= k
                         for f in free if d(start, f) >= k + 2])
    if choice is None:
        return None
    nn, fn, gn = f"NEAR{suffix}", f"FAR{suffix}", f"GOAL{suffix}"
    s = draft.regions[start_name]
    near, far = draft.room(nn, choice[0]), draft.room(fn, choice[1])
    draft.toml[gn] = f'{{ expr = "{nn} | {fn}" }}'
    draft.regions[gn] = near | far
    draft.check(s, draft.regions[gn], "feasible")
    draft.check(s, far, "infeasible")
    return f"achieve {gn}", choice[0], nn, "union"


def _past(rng, draft: _Draft, start: Room, start_name: str,
          suffix: str) -> tuple[str, Room, str, str] | None:
    k, d, free, lay = draft.k, draft.d, draft.free(), draft.layout
    options = []
    for p in free:
        for q in ((p[0] + 1, p[1]), (p[0], p[1] + 1)):
            if q not in free or lay.is_open(p, q) or d(start, p) > k or d(start, q) > k:
                continue
            for good, bad in ((p, q), (q, p)):
                if d(start, bad) <= d(start, good):      # the wrong half is as near
                    options += [(good, bad, g) for g in free if g not in (p, q)
                                and d(good, g) <= k and d(bad, g) >= k + 2]
    choice = _pick(rng, options)
    if choice is None:
        return None
    good, bad, g = choice
    mn, gn = f"MID{suffix}", f"GOAL{suffix}"
    lo, hi = min(good, bad), max(good, bad)
    draft.used |= {good, bad}
    draft.toml[mn] = f"{{ rooms = [[{lo[0]}, {lo[1]}], [{hi[0]}, {hi[1]}]] }}"
    mid = draft.regions[mn] = Box(lay.room_box(*lo).lo, lay.room_box(*hi).hi)
    goal = draft.centre(gn, g)
    draft.check(draft.regions[start_name], mid, "feasible")
    draft.check(mid, goal, "partial")
    draft.check(lay.room_box(*bad), goal, "infeasible")
    return f"achieve {mn}; achieve {gn}", g, gn, "past"


_BLOCKS = {"or": _or, "avoid": _avoid, "union": _union, "past": _past}


# ------------------------------------------------------------------------------ drawing
@dataclass(frozen=True)
class _Plan:
    """What a seed draws once, before the layouts (so that rejected draws bias none of it)."""

    blocks: tuple[str, ...]
    k: int
    crossed: bool
    legs: int


def _plan(rng: np.random.Generator, shape: str) -> _Plan:
    if shape == "combo":
        blocks = (str(rng.choice(["or", "union", "past"])), str(rng.choice(["avoid", "chain"])))
    else:
        blocks = (shape,)
    crossed = bool(rng.random() < 0.5)
    needs_two = {"avoid", "past"} & set(blocks) or (crossed and "or" in blocks)
    k = 2 if needs_two else int(rng.integers(1, 3))
    return _Plan(blocks, k, crossed, int(rng.integers(2, 4)))


def _draw(rng: np.random.Generator, plan: _Plan) -> tuple[_Draft, str, str] | None:
    """One draw of a task of ``plan`` (None when the layout does not admit it)."""
    layout = _draw_layout(rng)
    blocks, k = plan.blocks, plan.k
    draft = _Draft(layout, _hops(layout), k, plan.crossed)
    start = _pick(rng, _rooms(layout))
    draft.centre("START", start)
    parts, cur, cur_name, labels = [], start, "START", []
    for i, block in enumerate(blocks):
        suffix = "" if i == 0 else str(i + 1)
        if block == "chain":
            out = _chain(rng, draft, cur, cur_name, suffix, plan.legs if len(blocks) == 1 else 1)
        else:
            out = _BLOCKS[block](rng, draft, cur, cur_name, suffix)
        if out is None:
            return None
        formula, cur, cur_name, label = out
        parts.append(formula)
        labels.append(label)
    formula = parts[0] if len(parts) == 1 else "; ".join(f"({p})" for p in parts)
    return draft, formula, "+".join(labels)


def _passes(draft: _Draft, horizon: int, gen: torch.Generator) -> bool:
    """Whether the oracle confirms every check of the draft (see the module docstring)."""
    lay = draft.layout
    free, step = lay.free_boxes(), rooms_dynamics(lay)
    reach = GRID_STRETCH * horizon * MAX_STEP
    for c in draft.checks:
        starts = free_starts(lay, c.start, CHECK_STARTS, gen)
        if c.want == "infeasible":
            field_ = geodesic_field(tuple(free), c.target, c.safety, ORACLE_CELL)
            if starts.shape[0] and float(field_(starts).min()) <= reach:
                return False
            continue
        rate = edge_oracle(free, step, starts, c.target, c.safety, horizon).rate
        if (c.want == "feasible" and rate < FEASIBLE) or \
                (c.want == "partial" and not 0.2 <= rate <= 0.8):
            return False
    return True


def annotate(layout: RoomsLayout, graph: AbstractGraph, start: Region, horizon: int,
             seed: int = 0) -> TaskOracle:
    """The oracle's annotations of ``graph`` in ``layout`` (see the module docstring)."""
    with _one_thread():
        return _annotate(layout, graph, start, horizon, seed)


def _annotate(layout: RoomsLayout, graph: AbstractGraph, start: Region, horizon: int,
              seed: int) -> TaskOracle:
    free, step = layout.free_boxes(), rooms_dynamics(layout)
    gen = torch.Generator().manual_seed(seed)
    edges = {}
    for e in graph.edges:
        region = start if e.source == graph.source else graph.vertex(e.source).region
        starts = free_starts(layout, region, ORACLE_STARTS, gen)
        edges[str(e)] = edge_oracle(free, step, starts, graph.target_region(e), e.safety,
                                    horizon)
    starts = free_starts(layout, start, ORACLE_STARTS, gen)
    return TaskOracle(edges, best_path_oracle(graph, free, step, starts, horizon))


@contextmanager
def _one_thread() -> Iterator[None]:
    """Run on one torch thread: the oracle's tensors are small, and a thread pool on a busy
    machine makes them many times slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


@lru_cache(maxsize=64)
def generate_task(seed: int) -> GeneratedTask:
    """The task of ``seed`` (deterministic; see the module docstring for the distribution).

    :raises SpecError: for a negative seed, or when :data:`MAX_DRAWS` draws all fail.
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SpecError(f"generate_task: the seed must be a non-negative int, got {seed!r}")
    with _one_thread():
        return _generate(seed)


def _generate(seed: int) -> GeneratedTask:
    rng = np.random.default_rng(seed)
    shape = SHAPES[seed % len(SHAPES)]
    plan = _plan(rng, shape)
    for draws in range(1, MAX_DRAWS + 1):
        drawn = _draw(rng, plan)
        if drawn is None:
            continue
        draft, formula, variant = drawn
        horizon = 10 * plan.k + 5 + int(rng.integers(0, 4))
        gen = torch.Generator().manual_seed(int(rng.integers(2**62)))
        if not _passes(draft, horizon, gen):
            continue
        graph = compile_graph(parse(formula, draft.regions))
        longest = max(len(p) - 1 for p in graph.paths())
        oracle_seed = int(rng.integers(2**62))
        oracle = _annotate(draft.layout, graph, draft.regions["START"], horizon, oracle_seed)
        return GeneratedTask(seed, shape, variant, draft.layout, dict(draft.regions),
                             dict(draft.toml), formula, horizon, horizon * longest, draws,
                             oracle, oracle_seed)
    raise SpecError(f"generate_task: no task of shape {shape!r} passed the oracle's checks in "
                    f"{MAX_DRAWS} draws for seed {seed}")


def oracle_lines(task: GeneratedTask) -> list[str]:
    """The oracle's annotations of ``task`` as lines of text."""
    return annotation_lines(task.oracle, task.edge_horizon, f", shape {task.variant}")


def annotation_lines(oracle: TaskOracle, horizon: int, what: str = "") -> list[str]:
    """:class:`TaskOracle` annotations as lines of text (``what`` follows the heading)."""
    best = " -> ".join(oracle.best_path or ()) or "none"
    return [f"oracle (greedy geodesic descent, {ORACLE_STARTS} starts, {horizon} "
            f"steps per edge){what}:",
            *(f"  {k}: {e.rate:.2f}" + (f" in {e.steps_median:.0f} steps (median)"
                                        if e.steps_median is not None else "")
              for k, e in oracle.edges.items()),
            f"  best path {best}: {oracle.bound:.2f}; only a refinement can succeed: "
            f"{'yes' if oracle.only_refinement else 'no'}"]


def task_toml(task: GeneratedTask) -> str:
    """The scenario file of ``task`` (no ``[search]``, ``[train]``, ``[reward]``: defaults)."""
    lay = task.layout
    blocked = ", ".join(f"[[{a[0]}, {a[1]}], [{b[0]}, {b[1]}]]" for a, b in lay.blocked)
    doors = ", ".join(f"{{ rooms = [[{a[0]}, {a[1]}], [{b[0]}, {b[1]}]], width = {d.width:g} }}"
                      for d in lay.doors for a, b in [d.rooms])
    regions = "\n".join(f"{n} = {t}" for n, t in task.region_toml.items())
    return "\n".join([
        f"# Generated by autospec.envs.tasks from seed {task.seed} ({task.draws} draws).",
        *(f"# {line}" for line in oracle_lines(task)),
        f'name = "{task.name}"',
        f'description = "generated {task.variant} task, {lay.rows}x{lay.cols} rooms, oracle '
        f'bound {task.oracle.bound:.2f}"',
        "",
        "[env]",
        'kind = "rooms"',
        f"rows = {lay.rows}",
        f"cols = {lay.cols}",
        f"blocked = [{blocked}]",
        f"doors = [{doors}]",
        'start = "START"',
        f"edge_horizon = {task.edge_horizon}",
        f"task_horizon = {task.task_horizon}",
        "",
        "[regions]",
        regions,
        "",
        "[spec]",
        f'formula = "{task.formula}"',
        "",
    ])
