"""Rooms layouts, the rooms dynamics and the RoomsEnv contract.

The central property: no rollout ever passes through a wall. It is checked against two
independent slow references written here from the documented geometry (not from the
dynamics' lookup tables): dense point sampling of every step's segment, and an exact
interval-cover test of the segment against the free rectangles.
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from torchrl.envs.utils import check_env_specs

from autospec.envs.layouts import (
    LAYOUTS,
    NINE_ROOMS,
    SIXTEEN_ROOMS,
    SIXTEEN_ROOMS_BLOCKED,
    Door,
    RoomsLayout,
    get_layout,
    room_box,
    room_centre,
)
from autospec.envs.rooms import (
    RoomsEnv,
    action_to_displacement,
    in_free_space,
    layout_tensors,
    rooms_step,
)
from autospec.envs.samplers import FixedSampler, RegionSampler, StateSetSampler
from autospec.specs import Box, SpecError

# ---------------------------------------------------------------------- slow references
def ref_rects(layout: RoomsLayout, kinds: list | None = None) -> np.ndarray:
    """Closed free rectangles ``[R, 2, 2]`` (lo/hi x dims) from the documented geometry.

    ``kinds`` (if given) receives "room", "door_x" (a door in a wall across x) or "door_y".
    """
    p, room = layout.room_size + layout.wall, layout.room_size
    kinds = [] if kinds is None else kinds
    rects = []
    for r in range(layout.rows):
        for c in range(layout.cols):
            rects.append(((p * r, p * c), (p * r + room, p * c + room)))
            kinds.append("room")
    blocked = {tuple(sorted(k)) for k in layout.blocked}
    custom = {d.rooms: d for d in layout.doors}
    for r in range(layout.rows):
        for c in range(layout.cols):
            for (r2, c2) in ((r + 1, c), (r, c + 1)):
                if r2 >= layout.rows or c2 >= layout.cols or ((r, c), (r2, c2)) in blocked:
                    continue
                d = custom.get(((r, c), (r2, c2)))
                width, offset = (layout.door_width, 0.0) if d is None else (d.width, d.offset)
                if r2 == r + 1:   # wall across x at [p r + room, p r + p]; gap along y
                    mid = p * c + room / 2 + offset
                    rects.append(((p * r + room, mid - width / 2), (p * r + p, mid + width / 2)))
                    kinds.append("door_x")
                else:             # wall across y; gap along x
                    mid = p * r + room / 2 + offset
                    rects.append(((mid - width / 2, p * c + room), (mid + width / 2, p * c + p)))
                    kinds.append("door_y")
    return np.array(rects, dtype=np.float64)


def ref_free(points: np.ndarray, rects: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Membership of points ``[..., 2]`` in the closed union of ``rects`` (dilated by ``tol``)."""
    pts = points[..., None, :]
    inside = ((pts >= rects[:, 0] - tol) & (pts <= rects[:, 1] + tol)).all(-1)
    return inside.any(-1)


def ref_segment_free(s: np.ndarray, e: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Exact: is each closed segment ``s -> e`` (``[n, 2]``) covered by the closed ``rects``?

    Liang-Barsky clip against every rectangle, then check the union of the parameter intervals
    covers [0, 1].
    """
    d = e - s
    n = s.shape[0]
    lo_t = np.zeros((n, len(rects)))
    hi_t = np.ones((n, len(rects)))
    for axis in range(2):
        lo = rects[None, :, 0, axis]
        hi = rects[None, :, 1, axis]
        sa, da = s[:, axis:axis + 1], d[:, axis:axis + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - sa) / da, (hi - sa) / da
        still = da == 0
        inside = (sa >= lo) & (sa <= hi)
        a = np.where(still, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        b = np.where(still, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        lo_t, hi_t = np.maximum(lo_t, a), np.minimum(hi_t, b)
    empty = lo_t > hi_t
    lo_t[empty], hi_t[empty] = 2.0, 2.0
    order = np.argsort(lo_t, axis=1)
    lo_s = np.take_along_axis(lo_t, order, 1)
    hi_s = np.take_along_axis(hi_t, order, 1)
    reach = np.zeros(n)
    covered_start = lo_s[:, 0] <= 0.0
    for j in range(len(rects)):
        extend = lo_s[:, j] <= reach + 1e-15
        reach = np.where(extend, np.maximum(reach, hi_s[:, j]), reach)
    return covered_start & (reach >= 1.0)


def eroded_rects(layout: RoomsLayout, delta: float) -> np.ndarray:
    """Rectangles whose union lies ``delta`` inside free space (rooms shrunk; doors shrunk along
    the wall and pushed 0.5 into both rooms, so room-door junctions stay covered)."""
    kinds: list[str] = []
    rects = ref_rects(layout, kinds).copy()
    reach = min(0.5, layout.room_size / 4)
    for i, kind in enumerate(kinds):
        (x0, y0), (x1, y1) = rects[i]
        if kind == "room":
            rects[i] = ((x0 + delta, y0 + delta), (x1 - delta, y1 - delta))
        elif kind == "door_x":
            rects[i] = ((x0 - reach, y0 + delta), (x1 + reach, y1 - delta))
        else:
            rects[i] = ((x0 + delta, y0 - reach), (x1 - delta, y1 + reach))
    return rects


def sample_free(layout: RoomsLayout, n: int, gen: torch.Generator) -> torch.Tensor:
    """Uniform-ish free start states: uniform over rooms' interiors and door rectangles."""
    rects = torch.as_tensor(ref_rects(layout), dtype=torch.float64)
    idx = torch.randint(len(rects), (n,), generator=gen)
    u = torch.rand(n, 2, generator=gen, dtype=torch.float64)
    lo, hi = rects[idx, 0], rects[idx, 1]
    return (lo + u * (hi - lo)).to(torch.float32)


# ---------------------------------------------------------------------- layouts
def test_builtin_layouts_have_the_dirl_doors():
    assert len(NINE_ROOMS.open_doors()) == 12 - 3
    assert not NINE_ROOMS.is_open((0, 1), (1, 1)) and not NINE_ROOMS.is_open((2, 1), (1, 1))
    assert NINE_ROOMS.is_open((0, 0), (1, 0))
    assert len(SIXTEEN_ROOMS.open_doors()) == 24
    assert len(SIXTEEN_ROOMS_BLOCKED.open_doors()) == 20
    assert not SIXTEEN_ROOMS_BLOCKED.is_open((3, 2), (2, 2))
    assert set(LAYOUTS) == {"nine_rooms", "sixteen_rooms", "sixteen_rooms_blocked"}
    assert get_layout("nine_rooms") is NINE_ROOMS
    with pytest.raises(SpecError, match="unknown rooms layout"):
        get_layout("ten_rooms")


def test_room_regions_follow_dirl_coordinates():
    assert room_centre(2, 1) == Box((23.0, 13.0), (25.0, 15.0))
    assert room_box(1, 2) == Box((10.0, 20.0), (18.0, 28.0))
    assert NINE_ROOMS.room_centre(0, 0) == Box((3.0, 3.0), (5.0, 5.0))
    assert NINE_ROOMS.door_gap((0, 0), (1, 0)) == (3.0, 5.0)       # gap along y
    assert NINE_ROOMS.door_box((0, 0), (1, 0)) == Box((8.0, 3.0), (10.0, 5.0))
    assert NINE_ROOMS.door_box((1, 1), (1, 2)) == Box((13.0, 18.0), (15.0, 20.0))
    assert NINE_ROOMS.door_box((0, 1), (1, 1)) is None
    assert NINE_ROOMS.extent == (28.0, 28.0)


def test_door_width_offset_and_normalisation():
    lay = RoomsLayout(rows=2, cols=2, doors=(Door(((1, 0), (0, 0)), width=1.0, offset=-3.5),),
                      blocked=(((1, 1), (0, 1)),))
    assert lay.door((0, 0), (1, 0)) == Door(((0, 0), (1, 0)), 1.0, -3.5)
    assert lay.door_gap((0, 0), (1, 0)) == (0.0, 1.0)
    assert lay.blocked == (((0, 1), (1, 1)),)
    same = RoomsLayout(rows=2, cols=2, blocked=(((0, 1), (1, 1)),),
                       doors=(Door(((0, 0), (1, 0)), 1.0, -3.5),))
    assert lay == same and hash(lay) == hash(same)
    wide = lay.with_door((0, 0), (0, 1), width=6.0)
    assert wide.door_gap((0, 0), (0, 1)) == (1.0, 7.0)
    assert not wide.with_blocked(((0, 0), (0, 1))).is_open((0, 0), (0, 1))
    assert RoomsLayout.from_dict(wide.to_dict()) == wide


@pytest.mark.parametrize("kwargs, match", [
    (dict(rows=0), "rows must be a positive int"),
    (dict(room_size=1.5), "room_size must be >= 2"),
    (dict(wall=0.0), "wall must be > 0"),
    (dict(door_width=9.0), "door_width must be in"),
    (dict(blocked=(((0, 0), (1, 1)),)), "not adjacent"),
    (dict(blocked=(((2, 2), (3, 2)),)), "outside the 3x3 grid"),
    (dict(doors=(Door(((0, 0), (0, 1)), width=4.0, offset=2.5),)), "outside the wall"),
    (dict(doors=(Door(((0, 0), (0, 1))),), blocked=(((0, 0), (0, 1)),)), "both blocked"),
    (dict(doors=(Door(((0, 0), (0, 1))), Door(((0, 1), (0, 0))))), "twice"),
])
def test_layout_validation_names_the_problem(kwargs, match):
    with pytest.raises(SpecError, match=match):
        RoomsLayout(**kwargs)


def test_in_free_space_matches_reference():
    lay = SIXTEEN_ROOMS_BLOCKED
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(20000, 2, generator=g) * 42 - 2
    got = in_free_space(pts, layout_tensors(lay)).numpy()
    want = ref_free(pts.double().numpy(), ref_rects(lay), tol=0.0)
    assert (got == want).all()
    assert 0.3 < got.mean() < 0.8
    assert not in_free_space(torch.tensor([[math.nan, 3.0]]), layout_tensors(lay)).any()


# ---------------------------------------------------------------------- dynamics
def step_one(layout, s, a):
    return rooms_step(torch.tensor([s], dtype=torch.float32),
                      torch.tensor([a], dtype=torch.float32), layout_tensors(layout))[0].tolist()


def action_for(dx: float, dy: float) -> list[float]:
    """The action whose displacement is (dx, dy) (length <= 1)."""
    return [2 * math.hypot(dx, dy) - 1, math.atan2(dy, dx) / math.pi]


def test_action_mapping():
    d = action_to_displacement(torch.tensor([[0.0, 0.0], [1.0, 0.5], [-1.0, 0.3], [5.0, -1.0]]))
    assert torch.allclose(d, torch.tensor([[0.5, 0.0], [0.0, 1.0], [0.0, 0.0], [-1.0, 0.0]]),
                          atol=1e-6)
    assert (torch.linalg.vector_norm(action_to_displacement(
        torch.rand(1000, 2, generator=torch.Generator().manual_seed(0)) * 4 - 2), dim=-1)
            <= 1 + 1e-6).all()
    # beyond the box: the speed clips, the heading wraps round (no direction is preferred)
    over = torch.tensor([[1.3, 1.2], [1.0, 0.4], [-0.2, -1.25]])
    same = torch.tensor([[1.0, -0.8], [1.0, -1.6], [-0.2, 0.75]])
    assert torch.allclose(action_to_displacement(over), action_to_displacement(same), atol=1e-6)
    tables = layout_tensors(NINE_ROOMS)
    start = torch.tensor([[4.0, 4.0]] * 3)
    assert torch.allclose(rooms_step(start, over, tables), rooms_step(start, same, tables),
                          atol=1e-5)


@pytest.mark.parametrize("start, disp, moves", [
    ((4.0, 4.0), (0.5, 0.5), True),          # inside a room
    ((7.5, 4.0), (1.0, 0.0), True),          # into the door below room (0, 0)
    ((7.5, 1.0), (1.0, 0.0), False),         # into the wall beside that door
    ((9.5, 4.0), (0.9, 0.0), True),          # through the door into room (1, 0)
    ((9.6, 4.9), (0.7, 0.5), False),         # end free, but the segment clips the door's corner
    ((9.6, 4.5), (0.7, 0.3), True),          # same door, stays inside the gap
    ((8.5, 5.0), (1.0, 0.0), True),          # sliding exactly along the door's edge
    ((7.9, 7.9), (0.7, 0.7), False),         # into the pillar between four rooms
    ((7.5, 14.0), (1.0, 0.0), False),        # the blocked door (0, 1)-(1, 1)
    ((0.3, 4.0), (-0.5, 0.0), False),        # the outer wall
    ((4.0, 0.0), (1.0, 0.0), True),          # along the outer wall's face (dy exactly 0)
    ((27.5, 27.5), (0.6, 0.0), False),       # outer wall at the far corner
])
def test_single_steps(start, disp, moves):
    end = step_one(NINE_ROOMS, start, action_for(*disp))
    expected = [start[0] + disp[0], start[1] + disp[1]] if moves else list(start)
    assert end == pytest.approx(expected, abs=1e-5)


def test_corner_doors_touching_the_pillar():
    """Doors pushed against the pillar: the step from one door to the other through the room's
    corner is free; the mirrored step through the pillar is not."""
    lay = RoomsLayout(rows=2, cols=2, doors=(Door(((0, 0), (1, 0)), 2.0, 3.0),
                                             Door(((0, 0), (0, 1)), 2.0, 3.0)))
    assert step_one(lay, (8.1, 7.5), action_for(-0.6, 0.6)) == pytest.approx([7.5, 8.1], abs=1e-5)
    assert step_one(lay, (8.3, 7.9), action_for(-0.4, 0.4)) == pytest.approx([8.3, 7.9])


def test_zero_speed_stays_and_batch_shapes():
    t = layout_tensors(NINE_ROOMS)
    s = torch.full((3, 4, 2), 4.0)
    out = rooms_step(s, torch.tensor([-1.0, 0.7]).expand(3, 4, 2), t)
    assert out.shape == (3, 4, 2) and out.dtype == torch.float32 and torch.equal(out, s)
    # a nan action is refused, never propagated into the state
    bad = rooms_step(s[0], torch.tensor([[math.nan, 0.0], [1.0, math.nan]] * 2), t)
    assert torch.equal(bad, s[0])


@st.composite
def layouts(draw):
    rows, cols = draw(st.integers(1, 3)), draw(st.integers(1, 3))
    room = draw(st.sampled_from([2.0, 3.0, 8.0]))
    wall = draw(st.sampled_from([0.25, 1.0, 2.0, 3.5]))
    lay = RoomsLayout(rows=rows, cols=cols, room_size=room, wall=wall,
                      door_width=min(2.0, room))
    doors, blocked = [], []
    for key in lay.adjacent_pairs():
        kind = draw(st.sampled_from(["default", "blocked", "custom", "edge"]))
        if kind == "blocked":
            blocked.append(key)
        elif kind in ("custom", "edge"):
            width = draw(st.floats(0.1, room))
            limit = room / 2 - width / 2
            offset = (draw(st.sampled_from([-limit, limit])) if kind == "edge"
                      else draw(st.floats(-limit, limit)))
            doors.append(Door(key, width, offset))
    return RoomsLayout(rows=rows, cols=cols, room_size=room, wall=wall,
                       door_width=min(2.0, room), doors=tuple(doors), blocked=tuple(blocked))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(layout=layouts(), seed=st.integers(0, 2**31 - 1), drift=st.floats(0.0, 1.0))
def test_no_rollout_passes_through_a_wall(layout, seed, drift):
    """Every step of random, wall-seeking rollouts is a segment in free space (soundness), and
    every refused step really touches a wall (completeness up to 1e-7)."""
    n, steps = 48, 30
    gen = torch.Generator().manual_seed(seed)
    tables = layout_tensors(layout)
    rects, inner = ref_rects(layout), eroded_rects(layout, 1e-7)
    s = sample_free(layout, n, gen)
    heading = torch.rand(n, generator=gen) * 2 - 1
    starts, ends, intended = [], [], []
    for _ in range(steps):
        noise = torch.rand(n, generator=gen) * 2 - 1
        a = torch.stack((torch.rand(n, generator=gen) * 2 - 1,
                         (heading * drift + noise * (1 - drift)).clamp(-1, 1)), -1)
        nxt = rooms_step(s, a, tables)
        starts.append(s)
        ends.append(nxt)
        intended.append(s + action_to_displacement(a))
        s = nxt
    S = torch.cat(starts).double().numpy()
    E = torch.cat(ends).double().numpy()
    want = torch.cat(intended).double().numpy()
    moved = (S != E).any(-1)
    # a step either goes exactly where the action says or stays put
    assert np.array_equal(E[moved], want[moved])
    assert np.array_equal(E[~moved], S[~moved])
    # soundness, dense sampling: every point of every taken segment is free
    t = np.linspace(0.0, 1.0, 65)[None, :, None]
    pts = S[:, None] + t * (E - S)[:, None]
    free = ref_free(pts, rects)
    assert free.all(), f"segment through a wall: {S[~free.all(1)][0]} -> {E[~free.all(1)][0]}"
    # soundness, exact: taken segments are covered by free rectangles (dilated by 1e-9)
    dil = rects.copy()
    dil[:, 0] -= 1e-9
    dil[:, 1] += 1e-9
    assert ref_segment_free(S[moved], E[moved], dil).all()
    # completeness: a refused step whose segment lies 1e-7 inside free space is a bug
    refused = ~moved & (np.abs(want - S).sum(-1) > 0)
    wrongly = ref_segment_free(S[refused], want[refused], inner)
    assert not wrongly.any(), f"refused a free step: {S[refused][wrongly][0]} -> " \
                              f"{want[refused][wrongly][0]}"


_COMPILED_CHECK = """
import numpy as np, torch
from test_rooms import SIXTEEN_ROOMS, layout_tensors, ref_free, ref_rects, rooms_step, sample_free
layout, n = SIXTEEN_ROOMS, 512
gen = torch.Generator().manual_seed(3)
tables, rects = layout_tensors(layout), ref_rects(layout)
s = sample_free(layout, n, gen)
for _ in range(25):
    a = torch.rand(n, 2, generator=gen) * 2 - 1
    eager = rooms_step(s, a, tables)
    fast = rooms_step(s, a, tables, compiled=True)
    moved_e, moved_f = (eager != s).any(-1), (fast != s).any(-1)
    assert (moved_e != moved_f).sum() <= 1   # decisions differ only on segments grazing a corner
    both = moved_e & moved_f
    assert torch.allclose(fast[both], eager[both], atol=1e-5)
    S, E = s.double().numpy(), fast.double().numpy()
    t = np.linspace(0.0, 1.0, 33)[None, :, None]
    assert ref_free(S[:, None] + t * (E - S)[:, None], rects).all()
    s = fast
print("compiled ok")
"""


def test_compiled_dynamics_agree_with_eager_and_stay_sound():
    """The torch.compile-d dynamics take the same decisions as eager (end points equal up to
    float32 cos/sin rounding) and never step through a wall. In a fresh process, with
    warnings as errors, so that the eager fallback cannot stand in for the compiler (one
    compile, ~10-30 s)."""
    proc = subprocess.run([sys.executable, "-W", "error::RuntimeWarning", "-c", _COMPILED_CHECK],
                          cwd=Path(__file__).parent, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "compiled ok" in proc.stdout, proc.stderr[-3000:]


def test_a_failing_compiler_falls_back_to_the_eager_dynamics_with_a_warning(monkeypatch):
    from autospec.envs import rooms

    def broken(*args):
        raise RuntimeError("no C++ compiler in this process")

    monkeypatch.setitem(rooms._COMPILED, "step", broken)
    tables = layout_tensors(NINE_ROOMS)
    gen = torch.Generator().manual_seed(0)
    s = sample_free(NINE_ROOMS, 64, gen)
    a = torch.rand(64, 2, generator=gen) * 2 - 1
    with pytest.warns(RuntimeWarning, match="no C\\+\\+ compiler in this process"):
        fast = rooms_step(s, a, tables, compiled=True)
    assert torch.equal(fast, rooms_step(s, a, tables))
    assert rooms._COMPILED["step"] is rooms._step_columns   # the next call goes eager directly


# ---------------------------------------------------------------------- the env
def test_env_specs_and_keys():
    env = RoomsEnv(NINE_ROOMS, 5)
    check_env_specs(env)
    td = env.reset()
    assert set(td.keys()) >= {"state", "observation", "done", "terminated"}
    assert td["state"].shape == (5, 2) and td["state"].dtype == torch.float32
    assert torch.equal(td["state"], td["observation"])
    assert env.state_dim == 2 and isinstance(env.generator, torch.Generator)
    out = env.rollout(7)
    assert out.batch_size == (5, 7)
    assert (out["next", "reward"] == 0).all() and not out["next", "done"].any()
    assert NINE_ROOMS.room_centre(0, 0).contains(out["state"][:, 0]).all()


def test_same_seed_same_trajectory_and_other_seed_differs():
    def run(seed):
        env = RoomsEnv(SIXTEEN_ROOMS, 8, start_sampler=RegionSampler(room_box(1, 1), 2),
                       seed=seed)
        return env.rollout(40)["next", "state"]

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a, b)
    assert not torch.equal(a, c)
    env = RoomsEnv(SIXTEEN_ROOMS, 8)
    env.set_seed(3)
    env.set_start_sampler(RegionSampler(room_box(1, 1), 2))
    assert torch.equal(env.rollout(40)["next", "state"], a)


def test_action_noise_perturbs_moves_reproducibly_and_never_crosses_walls():
    def run(noise, seed=3):
        env = RoomsEnv(NINE_ROOMS, 256, start_sampler=RegionSampler(room_box(0, 0), 2),
                       seed=seed, action_noise=noise)
        td = env.reset()
        states = [td["state"]]
        for _ in range(30):                     # always "full speed along +y"
            td = env.step(td.set("action", torch.tensor([[1.0, 0.5]]).expand(256, 2)))
            td = td["next"]
            states.append(td["state"])
        return torch.stack(states, 1)           # [256, 31, 2]

    still, noisy = run(0.0), run(0.2)
    assert torch.equal(run(0.2), noisy)             # the env's generator draws the noise
    assert not torch.equal(run(0.2, seed=4), noisy)
    step = (still[:, 1:] - still[:, :-1]).norm(dim=-1)
    assert torch.allclose(step[step > 0], torch.ones(()))  # no noise: exactly the action
    spread = noisy[:, 1:, 0] - noisy[:, :-1, 0]             # sideways (x) wobble per step
    assert float(spread.abs().max()) > 0.1
    tables = layout_tensors(NINE_ROOMS)
    assert bool(in_free_space(noisy.reshape(-1, 2), tables).all())
    with pytest.raises(ValueError, match="action_noise"):
        RoomsEnv(NINE_ROOMS, 2, action_noise=-0.1)


def test_partial_reset_touches_only_masked_rows():
    env = RoomsEnv(NINE_ROOMS, 6, start_sampler=RegionSampler(room_box(0, 0), 2), seed=1)
    last = env.rollout(5, auto_reset=False, tensordict=env.reset())[:, -1]["next"]
    before = env.positions
    assert torch.equal(before, last["state"])
    env.set_start_sampler(FixedSampler(torch.tensor([24.0, 24.0])))
    mask = torch.tensor([True, False, True, False, False, False]).unsqueeze(-1)
    # torchrl's contract: the input carries the data of the rows that are not reset
    after = env.reset(last.clone().set("_reset", mask))["state"]
    assert torch.equal(after[[0, 2]], torch.tensor([[24.0, 24.0], [24.0, 24.0]]))
    assert torch.equal(after[[1, 3, 4, 5]], before[[1, 3, 4, 5]])
    assert torch.equal(env.positions, after)


def test_start_sampler_errors_are_clear():
    env = RoomsEnv(NINE_ROOMS, 4, start_sampler=FixedSampler(torch.tensor([9.0, 1.0])))
    with pytest.raises(ValueError, match="lie in a wall"):
        env.reset()
    env.set_start_sampler(StateSetSampler(torch.zeros(3, 3)))
    with pytest.raises(ValueError, match=r"expected a tensor of shape \(4, 2\)"):
        env.reset()
    with pytest.raises(TypeError, match="callable"):
        env.set_start_sampler("R00")
    with pytest.raises(ValueError, match="num_envs"):
        RoomsEnv(NINE_ROOMS, 0)


def test_the_numpy_copy_of_the_benchmark_edge_steps_like_rooms_env() -> None:
    """The SB3 side of ``benchmarks/bench_vs_sb3.py`` runs this NumPy copy; it must agree with
    ``RoomsEnv`` + the edge task step by step, successes included."""
    from benchmarks.bench_vs_sb3 import edge_factory, lockstep_check

    check = lockstep_check(edge_factory(), 300, seed=1)
    assert check["episode_ends"]["success"] > 0
    assert max(check["max_abs_deviation"].values()) < 1e-4
