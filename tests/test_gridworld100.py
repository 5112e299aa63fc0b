"""The A.3 100-room generator: determinism, placement rules, connectivity, regions."""

from __future__ import annotations

from collections import deque

import pytest
import torch

from autospec.envs.gridworld100 import (
    REGION_NAMES,
    SPEC_TEXT,
    generate_gridworld100,
    room_components,
)
from autospec.envs.rooms import in_free_space
from autospec.specs import Named, SpecError

CORNERS = {(0, 0), (0, 8), (8, 0), (8, 8)}


def bfs(layout, sources):
    """Rooms reachable from ``sources`` through open doors (independent of the generator)."""
    seen, queue = set(sources), deque(sources)
    while queue:
        r, c = queue.popleft()
        for nb in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
            if (0 <= nb[0] < layout.rows and 0 <= nb[1] < layout.cols and nb not in seen
                    and layout.is_open((r, c), nb)):
                seen.add(nb)
                queue.append(nb)
    return seen


def rooms_of(top_left):
    r, c = top_left
    return {(r, c), (r + 1, c), (r, c + 1), (r + 1, c + 1)}


@pytest.fixture(scope="module")
def worlds():
    return [generate_gridworld100(seed) for seed in range(12)]


def test_deterministic_in_the_seed(worlds):
    again = generate_gridworld100(3)
    w = worlds[3]
    assert again.layout == w.layout and dict(again.blocks) == dict(w.blocks)
    assert again.draws == w.draws and again.open_branches == w.open_branches
    assert dict(again.regions) == dict(w.regions)
    assert len({x.layout for x in worlds}) == len(worlds)  # different seeds, different worlds


def test_placement_follows_a3(worlds):
    diagonals = set()
    for w in worlds:
        assert set(w.blocks) == set(REGION_NAMES)
        start, goal = w.blocks["Start"], w.blocks["Goal"]
        assert {start, goal} <= CORNERS
        assert start[0] != goal[0] and start[1] != goal[1]          # opposite corners
        diagonals.add(frozenset((start, goal)))
        cells = [rooms_of(tl) for tl in w.blocks.values()]
        assert sum(map(len, cells)) == len(set().union(*cells)) == 28  # no overlaps
        assert all(0 <= r <= 8 and 0 <= c <= 8 for r, c in w.blocks.values())
        assert w.layout.rows == w.layout.cols == 10
    assert len(diagonals) == 2                                        # both diagonals occur


def test_every_world_has_a_route_and_reports_its_branches(worlds):
    for w in worlds:
        reach = bfs(w.layout, list(rooms_of(w.blocks["Start"])))
        assert rooms_of(w.blocks["MG"]) <= reach and rooms_of(w.blocks["Goal"]) <= reach
        open_now = tuple(b for b in ("M1", "M2", "MG1", "MG2") if rooms_of(w.blocks[b]) <= reach)
        assert open_now == w.open_branches
        assert {"M1", "M2"} & set(open_now) and {"MG1", "MG2"} & set(open_now)
        assert w.draws >= 1
    assert any(w.draws > 1 for w in worlds)                         # resampling happens
    assert any(len(w.open_branches) < 4 for w in worlds)
    info = worlds[0].summary()
    assert info["draws"] == worlds[0].draws and set(info["blocks"]) == set(REGION_NAMES)


def test_doors_inside_regions_are_open_and_others_are_random(worlds):
    closed = total = 0
    for w in worlds:
        for tl in w.blocks.values():
            r, c = tl
            for a, b in (((r, c), (r + 1, c)), ((r, c), (r, c + 1)),
                         ((r + 1, c), (r + 1, c + 1)), ((r, c + 1), (r + 1, c + 1))):
                assert w.layout.is_open(a, b)
        inside = {frozenset((a, b)) for tl in w.blocks.values() for a in rooms_of(tl)
                  for b in rooms_of(tl)}
        for key in w.layout.adjacent_pairs():
            if frozenset(key) not in inside:
                total += 1
                closed += not w.layout.is_open(*key)
    # p = 0.5 before conditioning on a route (which favours open doors)
    assert 0.3 < closed / total < 0.55


def test_regions_are_named_free_space_of_their_blocks(worlds):
    w = worlds[0]
    for name, region in w.regions.items():
        assert isinstance(region, Named) and region.name == name
        r, c = w.blocks[name]
        lo, hi = region.bounding_box()
        assert lo.tolist() == [10.0 * r, 10.0 * c] and hi.tolist() == [10.0 * r + 18, 10.0 * c + 18]
        pts = region.sample(500, torch.Generator().manual_seed(0))
        assert in_free_space(pts, w.make_env(1).tables).all()
        centre = torch.tensor([[10.0 * r + 4, 10.0 * c + 4]])
        assert region.contains(centre).all()
    assert w.spec_text == SPEC_TEXT
    assert SPEC_TEXT.startswith("(achieve M1 or achieve M2); achieve MG;")
    assert "Start" not in SPEC_TEXT


def test_env_starts_in_start_and_steps(worlds):
    w = worlds[1]
    env = w.make_env(32, seed=0)
    out = env.rollout(30)
    assert w.regions["Start"].contains(out["state"][:, 0]).all()
    assert out["next", "state"].shape == (32, 30, 2)
    labels = room_components(w.layout)
    assert labels.shape == (10, 10)


def test_unsolvable_settings_give_a_clear_error():
    with pytest.raises(SpecError, match="no solvable world in 3 draws"):
        generate_gridworld100(0, door_prob=0.0, force_region_doors=False, max_draws=3)
    with pytest.raises(ValueError, match="door_prob"):
        generate_gridworld100(0, door_prob=1.5)
