"""The procedurally generated 100-room gridworld of the AutoSpec paper (appendix A.3).

One draw of the generator, with its own ``torch.Generator`` seeded by ``seed``:

1. **Start and Goal**: one of the two diagonals of opposite corners, ``(TL, BR)`` or
   ``(TR, BL)``, uniformly; then which corner is Start, uniformly. A corner zone is the 2x2
   block of rooms in that corner ("top-left" = rooms ``(0, 0)``-``(1, 1)``, rows down).
2. **M1, M2, MG, MG1, MG2**, in that order: each uniformly over the 2x2 block positions
   (top-left room ``(r, c)``, ``0 <= r, c <= 8``) that overlap no block placed before.
3. **Doors**: every adjacent pair of rooms gets a door with probability ``door_prob`` (0.5), one
   Bernoulli draw per pair in :meth:`RoomsLayout.adjacent_pairs` order.

Decisions the appendix leaves open (ours):

* **Doors inside a region block are forced open** (after the draw, so the random stream does not
  depend on it): a region is one place, and "reaching M1" means reaching any of its rooms.
* **A region is exactly the free space of its block**: the union of the four room interiors
  and the open doors between them (so ``RegionSampler(region)`` never draws a state inside a
  wall, and membership is exact). Its bounding box is ``[10r, 10r + 18] x [10c, 10c + 18]`` for
  the block with top-left room ``(r, c)``; the box itself would include wall cells that a
  uniform sampler would hit 16% of the time.
* **Resampling rule (rejection sampling)**: at door probability 0.5 (the bond-percolation
  threshold) most draws cannot be solved, so the whole draw (placement and doors) is repeated
  from the same generator until Start -> (M1 or M2) -> MG -> (MG1 or MG2) -> Goal has a route
  through doors. Rooms joined by doors are an undirected graph, so that holds iff Start, MG and
  Goal are connected and at least one of M1/M2 and one of MG1/MG2 is connected to them. The
  result is therefore a sample of A.3's distribution *conditioned on solvability*; ``draws``
  says how many draws it took and ``open_branches`` which of M1, M2, MG1, MG2 are connected.
* **The spec omits "achieve Start"**: episodes begin in Start (``start_region`` is the env's
  start distribution), so the task's first real target is M1 or M2:
  ``"(achieve M1 or achieve M2); achieve MG; (achieve MG1 or achieve MG2); achieve Goal"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import numpy as np
import torch
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from autospec.specs import Named, Region, SpecError, Union

from .layouts import DoorKey, Room, RoomsLayout
from .rooms import RoomsEnv
from .samplers import RegionSampler

__all__ = [
    "GRIDWORLD100_FORMULA",
    "REGION_NAMES",
    "SPEC_TEXT",
    "Gridworld100",
    "generate_gridworld100",
    "room_components",
]

REGION_NAMES: tuple[str, ...] = ("Start", "Goal", "M1", "M2", "MG", "MG1", "MG2")
"""The logical regions of A.3, in placement order."""

SPEC_TEXT = "(achieve M1 or achieve M2); achieve MG; (achieve MG1 or achieve MG2); achieve Goal"
"""The task from Start (where episodes begin): Start -> (M1|M2) -> MG -> (MG1|MG2) -> Goal."""

GRIDWORLD100_FORMULA = SPEC_TEXT
"""Alias of :data:`SPEC_TEXT` (the name scenario files use)."""

_BLOCK = 2  # a region is a 2x2 block of rooms


@dataclass(frozen=True, eq=False)
class Gridworld100:
    """One generated 100-room world (immutable). Compare worlds by ``layout`` and ``blocks``."""

    seed: int
    """The generator seed."""
    layout: RoomsLayout
    """Rooms, walls and the doors that survived (blocked pairs listed in the layout)."""
    blocks: Mapping[str, Room]
    """Top-left room of each region's 2x2 block, by name."""
    regions: Mapping[str, Named]
    """Each region (the free space of its block, see the module docstring) as ``Named``, by name."""
    start_region: Region
    """Where episodes begin: the (unnamed) Start region; :meth:`start_sampler` is uniform on it."""
    spec_text: str
    """The specification in the text language, over the names in ``regions``."""
    draws: int
    """How many draws the rejection sampling took (1 = the first draw was solvable)."""
    open_branches: tuple[str, ...]
    """Which of M1, M2, MG1, MG2 lie on a route (connected to Start, MG and Goal)."""
    door_prob: float = field(default=0.5)
    """The door probability the world was drawn with."""

    def summary(self) -> dict:
        """A JSON-ready description: seed, draws, open branches, blocks and the layout."""
        return {"seed": self.seed, "draws": self.draws, "door_prob": self.door_prob,
                "open_branches": list(self.open_branches),
                "blocks": {k: list(v) for k, v in self.blocks.items()},
                "spec": self.spec_text, "layout": self.layout.to_dict()}

    def start_sampler(self) -> RegionSampler:
        """Uniform start states over :attr:`start_region`."""
        return RegionSampler(self.start_region, 2)

    def make_env(self, num_envs: int = 1, *, seed: int = 0, **kwargs) -> RoomsEnv:
        """A :class:`RoomsEnv` on this layout, starting uniformly in Start."""
        return RoomsEnv(self.layout, num_envs, start_sampler=self.start_sampler(), seed=seed,
                        **kwargs)


def room_components(layout: RoomsLayout) -> np.ndarray:
    """Connected components of the room graph (rooms joined by open doors), ``[rows, cols]``."""
    n = layout.rows * layout.cols
    doors = layout.open_doors()
    if doors:
        a = np.array([d.rooms[0][0] * layout.cols + d.rooms[0][1] for d in doors])
        b = np.array([d.rooms[1][0] * layout.cols + d.rooms[1][1] for d in doors])
        adj = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    else:
        adj = coo_matrix((n, n))
    _, labels = connected_components(adj, directed=False)
    return labels.reshape(layout.rows, layout.cols)


def _block_rooms(top_left: Room) -> list[Room]:
    r, c = top_left
    return [(r + i, c + j) for i in range(_BLOCK) for j in range(_BLOCK)]


def _block_region(layout: RoomsLayout, top_left: Room) -> Region:
    """The free space of a block: its room interiors and the open doors between its rooms."""
    rooms = _block_rooms(top_left)
    inside = set(rooms)
    parts: list[Region] = [layout.room_box(r, c) for r, c in rooms]
    for d in layout.open_doors():
        if d.rooms[0] in inside and d.rooms[1] in inside:
            box = layout.door_box(*d.rooms)
            if box is not None:
                parts.append(box)
    return Union.of(*parts)


def _draw_blocks(gen: torch.Generator, rows: int, cols: int) -> dict[str, Room]:
    last_r, last_c = rows - _BLOCK, cols - _BLOCK
    tl, tr, bl, br = (0, 0), (0, last_c), (last_r, 0), (last_r, last_c)
    diagonals = ((tl, br), (tr, bl))
    pair = diagonals[int(torch.randint(2, (), generator=gen))]
    swap = int(torch.randint(2, (), generator=gen))
    blocks = {"Start": pair[swap], "Goal": pair[1 - swap]}
    used = np.zeros((rows, cols), dtype=bool)
    for tlr in blocks.values():
        for r, c in _block_rooms(tlr):
            used[r, c] = True
    for name in REGION_NAMES[2:]:
        valid = [(r, c) for r in range(last_r + 1) for c in range(last_c + 1)
                 if not used[r:r + _BLOCK, c:c + _BLOCK].any()]
        if not valid:
            raise SpecError(f"gridworld: no room left for region {name} in a {rows}x{cols} grid")
        pos = valid[int(torch.randint(len(valid), (), generator=gen))]
        blocks[name] = pos
        used[pos[0]:pos[0] + _BLOCK, pos[1]:pos[1] + _BLOCK] = True
    return blocks


def generate_gridworld100(seed: int, *, door_prob: float = 0.5, rows: int = 10, cols: int = 10,
                          force_region_doors: bool = True,
                          max_draws: int = 100_000) -> Gridworld100:
    """Generate the A.3 world for ``seed`` (deterministic; see the module docstring).

    :param seed: seed of the generator's own ``torch.Generator``.
    :param door_prob: probability of a door between two adjacent rooms.
    :param rows: grid rows (A.3: 10).
    :param cols: grid columns (A.3: 10).
    :param force_region_doors: open every door inside a region's 2x2 block.
    :param max_draws: give up (``SpecError``) after this many unsolvable draws.
    """
    if not 0.0 <= door_prob <= 1.0:
        raise ValueError(f"door_prob must be in [0, 1], got {door_prob}")
    if rows < 2 * _BLOCK or cols < 2 * _BLOCK:
        raise ValueError(f"the grid must be at least {2 * _BLOCK}x{2 * _BLOCK}, got {rows}x{cols}")
    gen = torch.Generator().manual_seed(int(seed))
    probe = RoomsLayout(rows=rows, cols=cols)
    pairs: list[DoorKey] = list(probe.adjacent_pairs())
    for draw in range(1, max_draws + 1):
        blocks = _draw_blocks(gen, rows, cols)
        is_open = (torch.rand(len(pairs), generator=gen, dtype=torch.float64) < door_prob).numpy()
        if force_region_doors:
            region_of = {room: name for name, tl in blocks.items() for room in _block_rooms(tl)}
            for i, (a, b) in enumerate(pairs):
                if a in region_of and region_of[a] == region_of.get(b):
                    is_open[i] = True
        blocked = tuple(p for p, o in zip(pairs, is_open, strict=True) if not o)
        layout = RoomsLayout(rows=rows, cols=cols, blocked=blocked,
                             name=f"gridworld100_seed{seed}")
        labels = room_components(layout)
        comp = {name: {int(labels[r, c]) for r, c in _block_rooms(tl)}
                for name, tl in blocks.items()}
        spine = comp["Start"] & comp["MG"] & comp["Goal"]
        if not spine:  # force_region_doors=False may split a block; any shared component counts
            continue
        open_branches = tuple(b for b in ("M1", "M2", "MG1", "MG2") if comp[b] & spine)
        if not ({"M1", "M2"} & set(open_branches) and {"MG1", "MG2"} & set(open_branches)):
            continue
        regions = {name: Named(name, _block_region(layout, tl)) for name, tl in blocks.items()}
        start_region = regions["Start"].region
        return Gridworld100(seed=int(seed), layout=layout, blocks=MappingProxyType(dict(blocks)),
                            regions=MappingProxyType(regions), start_region=start_region,
                            spec_text=SPEC_TEXT, draws=draw, open_branches=open_branches,
                            door_prob=door_prob)
    raise SpecError(f"generate_gridworld100(seed={seed}, door_prob={door_prob}): no solvable "
                    f"world in {max_draws} draws (Start -> M1|M2 -> MG -> MG1|MG2 -> Goal never "
                    f"connected); raise door_prob or max_draws")
