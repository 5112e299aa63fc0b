"""The cheap 3-D point world: wall by segment, partial resets, seeding, specs, panda_wall geometry."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from autospec.envs.panda import PANDA_WALL_SPEC, make_panda_wall_env, panda_wall_task
from autospec.envs.point3d import (NEUTRAL_EE, PANDA_WORKSPACE, Point3DEnv, Point3DParams,
                                   point3d_step, segment_hits_box)
from autospec.envs.samplers import FixedSampler, RegionSampler, StateSetSampler
from autospec.specs import Box, SpecError
from autospec.specs.graph import compile_graph
from autospec.specs.text import regions_of

WALL = Box((-0.3, 0.05, 0.10), (0.3, 0.07, 0.45))


def _in_closed(x: torch.Tensor, box: Box) -> torch.Tensor:
    lo, hi = torch.tensor(box.lo, dtype=x.dtype), torch.tensor(box.hi, dtype=x.dtype)
    return ((x >= lo) & (x <= hi)).all(-1)


coord = st.floats(-0.2, 0.2, allow_nan=False)


@st.composite
def boxes(draw: st.DrawFn) -> Box:
    # corners on a 0.1 mm grid: a face at 3e-45 (a float32 subnormal, which CPUs may flush to 0)
    # would put a state the env keeps outside the wall exactly on its face in float32
    lo = [draw(st.integers(-1500, 1200)) / 10_000 for _ in range(3)]
    size = [draw(st.integers(50, 1000)) / 10_000 for _ in range(3)]
    return Box(lo, [a + s for a, s in zip(lo, size)])


# ---------------------------------------------------------------------- geometry
@given(p=st.lists(coord, min_size=3, max_size=3), q=st.lists(coord, min_size=3, max_size=3),
       box=boxes())
def test_segment_hits_box_agrees_with_dense_sampling(p: list[float], q: list[float],
                                                     box: Box) -> None:
    p_t, q_t = torch.tensor([p], dtype=torch.float64), torch.tensor([q], dtype=torch.float64)
    lo, hi = torch.tensor(box.lo, dtype=torch.float64), torch.tensor(box.hi, dtype=torch.float64)
    hit = bool(segment_hits_box(p_t, q_t, lo, hi))
    ts = torch.linspace(0, 1, 2001, dtype=torch.float64)[:, None]
    pts = p_t + ts * (q_t - p_t)
    strictly_inside = ((pts > lo) & (pts < hi)).all(-1).any()
    if strictly_inside:  # sound: a segment through the interior is always caught
        assert hit
    if hit:  # and not over-eager: some point of the segment is (numerically) in the box
        dist = torch.linalg.vector_norm((lo - pts).clamp(min=0) + (pts - hi).clamp(min=0), dim=-1)
        assert dist.min() < 1e-3 * (1 + float((q_t - p_t).norm()))


def test_segment_through_thin_wall_is_caught_though_both_ends_are_outside() -> None:
    p = torch.tensor([[0.0, 0.03, 0.2]])
    q = torch.tensor([[0.0, 0.08, 0.2]])  # jumps over the 2 cm slab in one 5 cm step
    lo, hi = torch.tensor(WALL.lo), torch.tensor(WALL.hi)
    assert not _in_closed(p, WALL).any() and not _in_closed(q, WALL).any()
    assert segment_hits_box(p, q, lo, hi).item()
    nxt, refused = point3d_step(p, torch.tensor([[0.0, 1.0, 0.0]]), Point3DParams(wall=WALL))
    assert refused.item() and torch.equal(nxt, p)


def test_touching_a_face_is_refused() -> None:
    p = torch.tensor([[0.0, 0.0, 0.2]])
    nxt, refused = point3d_step(p, torch.tensor([[0.0, 1.0, 0.0]]), Point3DParams(wall=WALL))
    assert refused.item() and torch.equal(nxt, p)  # would end exactly on the face y = 0.05


def test_step_moves_by_step_size_and_clamps_to_the_workspace() -> None:
    params = Point3DParams()
    s = torch.tensor([[0.0, 0.0, 0.1], [0.14, -0.14, 0.29]])
    a = torch.tensor([[1.0, -0.5, 0.0], [3.0, -3.0, 1.0]])
    nxt, refused = point3d_step(s, a, params)
    assert torch.allclose(nxt[0], torch.tensor([0.05, -0.025, 0.1]))
    assert torch.allclose(nxt[1], torch.tensor([0.15, -0.15, 0.3]))
    assert not refused.any()


@given(seed=st.integers(0, 2**31 - 1), wall=boxes(), n=st.integers(1, 64))
def test_random_rollouts_never_touch_the_wall(seed: int, wall: Box, n: int) -> None:
    params = Point3DParams(wall=wall)
    g = torch.Generator().manual_seed(seed)
    near = Box([v - 0.06 for v in wall.lo], [v + 0.06 for v in wall.hi])  # start near the wall
    starts = near.sample(4 * n + 64, g)
    starts = torch.minimum(torch.maximum(starts, torch.tensor(PANDA_WORKSPACE.lo)),
                           torch.tensor(PANDA_WORKSPACE.hi))
    starts = starts[~_in_closed(starts, wall)][:n]
    if starts.shape[0] == 0:
        return
    t = params.tensors()
    state = starts
    lo, hi = t["wall_lo"], t["wall_hi"]
    for _ in range(30):
        action = torch.rand(state.shape, generator=g) * 2 - 1
        nxt, refused = point3d_step(state, action, params, t)
        assert not segment_hits_box(state, nxt, lo, hi).any()  # the path, not just the end
        assert not _in_closed(nxt, wall).any()
        assert torch.equal(nxt[refused], state[refused])
        assert (wall.robustness(nxt) < 0).all()  # the spec's !WALL holds (robustness > 0)
        state = nxt


# ---------------------------------------------------------------------- the env contract
def test_check_env_specs_passes() -> None:
    check_env_specs(Point3DEnv(5, Point3DParams(wall=WALL)))
    check_env_specs(make_panda_wall_env(3, backend="point3d"))


def test_keys_shapes_and_default_start() -> None:
    env = Point3DEnv(4, Point3DParams(wall=WALL))
    td = env.reset()
    assert env.state_dim == 3
    for key in ("state", "observation"):
        assert td[key].shape == (4, 3) and td[key].dtype == torch.float32
    assert torch.allclose(td["state"], torch.tensor(NEUTRAL_EE).expand(4, 3))
    td["action"] = torch.tensor([[1.0, 0.0, 0.0]]).expand(4, 3)
    out = env.step(td)["next"]
    assert torch.allclose(out["state"][:, 0], torch.full((4,), NEUTRAL_EE[0] + 0.05))
    assert torch.equal(out["observation"], out["state"])
    assert (out["reward"] == 0).all() and not out["done"].any()


class _Recorder:
    """A sampler that records how it was called and returns distinct rows."""

    def __init__(self) -> None:
        self.calls: list[int] = []

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        self.calls.append(n)
        base = torch.tensor([-0.1, -0.1, 0.05])
        return base + 0.01 * torch.arange(1, n + 1, dtype=torch.float32)[:, None]


@given(mask_bits=st.lists(st.booleans(), min_size=6, max_size=6))
def test_partial_reset_uses_the_sampler_only_on_masked_rows(mask_bits: list[bool]) -> None:
    env = Point3DEnv(6, Point3DParams(wall=WALL))
    td = env.reset()
    td["action"] = torch.tensor([[0.3, -0.2, 0.1]]).expand(6, 3).clone()
    td = env.step(td)["next"]
    before = td["state"].clone()
    rec = _Recorder()
    env.set_start_sampler(rec)
    mask = torch.tensor(mask_bits)
    td["_reset"] = mask[:, None]
    after = env.reset(td)
    k = int(mask.sum())
    assert rec.calls == ([k] if k else [])
    assert torch.equal(after["state"][~mask], before[~mask])
    if k:
        assert torch.allclose(after["state"][mask], rec(k, env.generator))
    assert torch.equal(after["observation"], after["state"])


def test_same_seed_same_trajectory_and_different_seed_differs() -> None:
    def run(seed: int) -> torch.Tensor:
        env = make_panda_wall_env(8, backend="point3d", seed=seed)
        g = torch.Generator().manual_seed(123)
        td = env.reset()
        states = [td["state"]]
        for _ in range(20):
            td["action"] = torch.rand(8, 3, generator=g) * 2 - 1
            td = env.step(td)["next"]
            states.append(td["state"])
        return torch.stack(states, 1)

    assert torch.equal(run(7), run(7))
    assert not torch.equal(run(7), run(8))


def test_set_seed_reseeds_the_generator() -> None:
    env = Point3DEnv(3, start_sampler=RegionSampler(PANDA_WORKSPACE - WALL, 3),
                     params=Point3DParams(wall=WALL))
    env.set_seed(5)
    a = env.reset()["state"]
    env.set_seed(5)
    b = env.reset()["state"]
    assert torch.equal(a, b)


def test_rollout_batch_shape() -> None:
    env = Point3DEnv(16, Point3DParams(wall=WALL))
    r = env.rollout(10)
    assert r.batch_size == (16, 10)
    assert not _in_closed(r["next", "state"], WALL).any()


# ---------------------------------------------------------------------- errors
def test_start_inside_the_wall_is_an_error() -> None:
    env = Point3DEnv(2, Point3DParams(wall=WALL),
                     start_sampler=FixedSampler(torch.tensor([0.0, 0.06, 0.2])))
    with pytest.raises(SpecError, match="lies in the wall"):
        env.reset()


def test_start_outside_the_workspace_is_an_error() -> None:
    env = Point3DEnv(2, start_sampler=FixedSampler(torch.tensor([0.5, 0.0, 0.2])))
    with pytest.raises(SpecError, match="outside the workspace"):
        env.reset()


def test_sampler_of_the_wrong_shape_is_an_error() -> None:
    env = Point3DEnv(2, start_sampler=FixedSampler(torch.tensor([0.0, 0.0])))
    with pytest.raises(SpecError, match=r"returned shape \(2, 2\).*expected \(2, 3\)"):
        env.reset()
    with pytest.raises(TypeError, match="callable"):
        env.set_start_sampler(42)  # type: ignore[arg-type]


def test_bad_params_are_errors() -> None:
    with pytest.raises(SpecError, match="step_size"):
        Point3DParams(step_size=0.0)
    with pytest.raises(SpecError, match="dims"):
        Point3DParams(wall=Box((0.0, 0.0), (1.0, 1.0)))
    with pytest.raises(ValueError, match="num_envs"):
        Point3DEnv(0)


# ---------------------------------------------------------------------- panda_wall on the point
def _drive(env: Point3DEnv, waypoints: list[tuple[float, float, float]],
           steps_each: int = 8) -> torch.Tensor:
    """Proportional controller through waypoints; the visited states ``[N, T, 3]``."""
    td = env.reset()
    states = [td["state"]]
    for wp in waypoints:
        target = torch.tensor(wp)
        for _ in range(steps_each):
            td["action"] = ((target - td["state"]) / 0.05).clamp(-1, 1)
            td = env.step(td)["next"]
            states.append(td["state"])
    return torch.stack(states, 1)


def test_panda_wall_regions_parse_and_fit_the_workspace() -> None:
    task = panda_wall_task()
    assert task.spec_text == PANDA_WALL_SPEC
    assert set(task.regions) == {"RED", "GREEN", "WALL"}
    spec = task.spec()
    assert set(regions_of(spec)) == {"RED", "GREEN", "WALL"}
    assert len(compile_graph(spec).edges) == 2
    ws_lo, ws_hi = torch.tensor(PANDA_WORKSPACE.lo), torch.tensor(PANDA_WORKSPACE.hi)
    for name in ("RED", "GREEN"):
        lo, hi = task.regions[name].bounding_box()
        assert (torch.tensor(lo) >= ws_lo).all() and (torch.tensor(hi) <= ws_hi).all(), name
    red, wall = task.regions["RED"], task.regions["WALL"]
    # part of RED lies behind the wall (above its lower edge), part is reachable underneath
    assert red.bounding_box()[1][2] > wall.bounding_box()[0][2] > red.bounding_box()[0][2]
    assert (task.start.sample(200, torch.Generator().manual_seed(0))[:, 1] < wall.lo[1]).all()


def test_panda_wall_straight_approach_is_blocked_and_the_way_under_works() -> None:
    task = panda_wall_task()
    red, green, wall = (task.regions[k] for k in ("RED", "GREEN", "WALL"))
    env = make_panda_wall_env(4, backend="point3d", seed=1)
    straight = _drive(env, [(0.04, 0.11, 0.2)], steps_each=20)
    assert not red.contains(straight).any()  # the wall refuses the direct route
    under = _drive(env, [(0.04, 0.0, 0.05), (0.04, 0.11, 0.05), (0.04, 0.11, 0.15),
                         (0.04, 0.11, 0.05), (0.04, 0.0, 0.05), (-0.1, -0.08, 0.07)])
    assert red.contains(under).any(-1).all() and green.contains(under[:, -1]).all()
    assert (wall.robustness(under) < 0).all()
    assert math.isclose(float(under[..., 1].max()), 0.11, abs_tol=1e-5)


def test_state_set_sampler_restarts_from_arrival_states() -> None:
    env = make_panda_wall_env(5, backend="point3d")
    arrivals = torch.tensor([[0.04, 0.11, 0.05], [0.0, 0.09, 0.03]])
    env.set_start_sampler(StateSetSampler(arrivals))
    s = env.reset()["state"]
    assert all(any(torch.allclose(row, a) for a in arrivals) for row in s)


def test_reset_returns_a_new_tensordict() -> None:
    env = Point3DEnv(2)
    td_in = TensorDict({"_reset": torch.tensor([[True], [True]])}, batch_size=[2])
    out = env._reset(td_in)
    assert out is not td_in
