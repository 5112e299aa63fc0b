"""The real PandaReach-v3 (PyBullet) base env: specs, stepping, the invisible wall, placement."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs

from autospec.envs.panda import (PandaEnv, PandaParams, WallTest, _segment_touches_box,
                                 make_panda_wall_env, panda_wall_task)
from autospec.envs.samplers import FixedSampler, RegionSampler
from autospec.specs import Box, SpecError

pytest.importorskip("panda_gym", reason="panda-gym is not installed (pip install -e '.[panda]')")

TASK = panda_wall_task()
WALL = TASK.regions["WALL"]
RED = TASK.regions["RED"]


@pytest.fixture(scope="module")
def env() -> Iterator[PandaEnv]:
    e = make_panda_wall_env(2, backend="pybullet", seed=0)
    assert isinstance(e, PandaEnv)
    yield e
    e.close()


@pytest.fixture(autouse=True)
def _default_sampler(env: PandaEnv) -> None:
    env.set_start_sampler(RegionSampler(TASK.start, 3))


def _in_closed_wall(x: torch.Tensor) -> torch.Tensor:
    lo, hi = torch.tensor(WALL.lo), torch.tensor(WALL.hi)
    return ((x >= lo) & (x <= hi)).all(-1)


class _Recorder:
    """Wraps a sampler and keeps what it returned."""

    def __init__(self, inner: RegionSampler) -> None:
        self.inner = inner
        self.drawn: list[torch.Tensor] = []

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        out = self.inner(n, generator)
        self.drawn.append(out.clone())
        return out


def test_check_env_specs(env: PandaEnv) -> None:
    check_env_specs(env)


def test_reset_and_step_move_the_end_effector(env: PandaEnv) -> None:
    td = env.reset()
    assert td["state"].shape == (2, 3) and td["state"].dtype == torch.float32
    assert td["observation"].shape == (2, 6)
    assert torch.equal(td["observation"][:, :3], td["state"])
    start = td["state"].clone()
    for _ in range(4):
        td["action"] = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        td = env.step(td)["next"]
    moved = td["state"] - start
    assert moved[0, 0] > 0.05 and abs(float(moved[0, 1])) < 0.01  # +x for row 0
    assert moved[1, 2] < -0.05 and abs(float(moved[1, 0])) < 0.01  # -z for row 1
    assert td["observation"][:, 3:].abs().max() > 0.01  # the velocity is observed
    assert (td["reward"] == 0).all() and not td["done"].any()


def _drive(env: PandaEnv, waypoints: list[tuple[float, float, float]],
           steps_each: int = 10) -> tuple[torch.Tensor, int]:
    """Proportional controller through waypoints: visited states ``[N, T, 3]``, refusals."""
    td = env.reset()
    states, refusals = [td["state"]], 0
    for wp in waypoints:
        target = torch.tensor(wp)
        for _ in range(steps_each):
            td["action"] = ((target - td["state"]) / 0.05).clamp(-1, 1)
            td = env.step(td)["next"]
            states.append(td["state"])
            refusals += int(env.last_refused.sum())
    return torch.stack(states, 1), refusals


def test_the_wall_is_respected_and_passable_underneath(env: PandaEnv) -> None:
    # push straight at the wall, go under it, rise behind it, push back at it from behind
    route = [(0.04, 0.12, 0.2), (0.04, 0.0, 0.05), (0.04, 0.11, 0.05), (0.04, 0.11, 0.2),
             (0.04, -0.05, 0.2)]
    states, refusals = _drive(env, route)
    assert refusals >= 4  # the wall did refuse steps (in front and behind it)
    assert not _in_closed_wall(states).any()
    assert (WALL.robustness(states) < -5e-4).all()  # the 1 mm margin holds: !WALL is robust
    assert RED.contains(states).any(-1).all()  # it reached RED, behind the wall, from below
    straight = states[:, :11]  # the first leg: straight at the wall, never past it
    assert (straight[..., 1] < WALL.lo[1]).all()


def test_start_placement_is_within_tolerance(env: PandaEnv) -> None:
    free = RegionSampler(TASK.workspace - WALL, 3)
    rec = _Recorder(free)
    env.set_start_sampler(rec)
    for _ in range(4):
        reached = env.reset()["state"]
        sampled = rec.drawn[-1]
        err = (reached - sampled).norm(dim=-1)
        assert (err < 1e-3).all(), err  # PandaParams.ik_tolerance (typically < 1e-5)
        assert (env.last_placement_error < 1e-3).all()


def test_partial_reset_places_only_masked_rows(env: PandaEnv) -> None:
    td = env.reset()
    td["action"] = torch.tensor([[0.5, -0.5, 0.0], [-0.5, 0.5, -0.5]])
    td = env.step(td)["next"]
    before = td["state"].clone()
    target = torch.tensor([-0.1, -0.1, 0.1])
    env.set_start_sampler(FixedSampler(target))
    td["_reset"] = torch.tensor([[False], [True]])
    after = env.reset(td)
    assert torch.allclose(after["state"][0], before[0], atol=1e-6)
    assert (after["state"][1] - target).norm() < 1e-3


def test_same_seed_same_trajectory(env: PandaEnv) -> None:
    def run() -> torch.Tensor:
        env.set_seed(3)
        td = env.reset()
        g = torch.Generator().manual_seed(0)
        states = [td["state"]]
        for _ in range(8):
            td["action"] = torch.rand(2, 3, generator=g) * 2 - 1
            td = env.step(td)["next"]
            states.append(td["state"])
        return torch.stack(states, 1)

    a, b = run(), run()
    assert torch.allclose(a, b, atol=1e-6)


def test_start_in_the_wall_is_an_error(env: PandaEnv) -> None:
    env.set_start_sampler(FixedSampler(torch.tensor([0.0, 0.06, 0.2])))
    with pytest.raises(SpecError, match="lies in the wall"):
        env.reset()


def test_unreachable_start_is_an_error() -> None:
    far = PandaEnv(1, PandaParams(), start_sampler=FixedSampler(torch.tensor([1.5, 0.0, 0.2])))
    try:
        with pytest.raises(SpecError, match="cannot place the end effector"):
            far.reset()
    finally:
        far.close()


def test_a_step_cannot_jump_through_a_thin_wall() -> None:
    """A 0.5 mm wall is thinner than one substep (up to ~5 mm): substep *segments* are checked.

    (Checking only where each substep ends lets this arm through to y = 0.15.)
    """
    thin = Box((-0.3, 0.03, -0.1), (0.3, 0.0305, 0.45))
    e = PandaEnv(1, PandaParams(wall=thin, wall_margin=0.0), start_sampler=FixedSampler(
        torch.tensor([0.0, 0.0, 0.15])))
    try:
        td = e.reset()
        ys = []
        for _ in range(6):
            td["action"] = torch.tensor([[0.0, 1.0, 0.0]])
            td = e.step(td)["next"]
            ys.append(float(td["state"][0, 1]))
            assert not bool(e.last_refused[0]) or ys[-1] < 0.03
        assert max(ys) < 0.03 and max(ys) > 0.0  # moved towards the wall, never past it
    finally:
        e.close()


def test_too_many_simulators_is_a_clear_error_before_any_is_built() -> None:
    from autospec.envs.panda import MAX_PANDA_ENVS

    with pytest.raises(ValueError, match="PyBullet simulator"):
        PandaEnv(MAX_PANDA_ENVS + 1)


def test_an_episode_begins_exactly_where_another_ended_joints_and_velocities_too(
        env: PandaEnv) -> None:
    """Arrival states handed on with their ``"sim_state"`` (the search's hand-off) put the arm
    in the very joint positions and velocities it had, not an IK pose at rest."""
    from autospec.envs.samplers import StateSetSampler
    from autospec.trainers.starts import ExploringStarts

    td = env.reset()
    for _ in range(4):                                  # moving: the velocities are not zero
        td = env.step(td.set("action", torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])))
        td = td["next"]
    state, sim, obs = td["state"].clone(), td["sim_state"].clone(), td["observation"].clone()
    assert sim.shape == (2, 18) and float(sim[:, 9:].abs().max()) > 1e-3
    env.set_start_sampler(StateSetSampler(state, sim))
    for _ in range(3):                                  # whichever row each copy draws
        again = env.reset()
        rows = [int((state - s).abs().sum(-1).argmin()) for s in again["state"]]
        assert torch.allclose(again["sim_state"], sim[rows], atol=1e-6)
        assert torch.allclose(again["observation"], obs[rows], atol=1e-5)   # velocity kept
    # without simulator states, the same positions are placed by IK, at rest
    env.set_start_sampler(StateSetSampler(state))
    placed = env.reset()
    assert torch.allclose(placed["state"], state[[int((state - s).abs().sum(-1).argmin())
                                                  for s in placed["state"]]], atol=1e-4)
    assert float(placed["observation"][:, 3:].abs().max()) < 1e-6
    # exploring starts keep the simulator states of the rows they leave to the base sampler
    starts = ExploringStarts(StateSetSampler(state, sim), 0.5,
                             near=StateSetSampler(state[:1] + 0.01), near_share=1.0)
    drawn, sims = starts.draw(64, torch.Generator().manual_seed(0))
    replaced = starts.issued_by_pool(drawn)
    assert bool(torch.isnan(sims[replaced]).all()) and bool(torch.isfinite(sims[~replaced]).all())


def test_an_arm_evaluation_builds_at_most_the_worlds_copies_and_runs_in_rounds() -> None:
    from autospec.edges import EdgeTask
    from autospec.env_config import PYBULLET_COPIES
    from autospec.scenario import load_scenario
    from autospec.trainers import evaluate

    scenario = load_scenario("panda_wall")
    world = scenario.world()
    assert world.max_copies == PYBULLET_COPIES
    built = []
    base = world.make_base_env

    def counted(n: int):
        built.append(n)
        return base(n)

    world = dataclasses.replace(world, make_base_env=counted)
    graph = scenario.graph
    edge = graph.edge("start", "RED")
    task = EdgeTask(world.initial, graph.target_region(edge.key), edge.safety,
                    world.edge_horizon, world.edge_reward)
    policy = TensorDictModule(lambda obs: torch.zeros(obs.shape[:-1] + (3,)),
                              in_keys=["observation"], out_keys=["action"])
    res = evaluate(policy, task.env_factory(world, evaluation=True), 2 * PYBULLET_COPIES)
    assert built == [PYBULLET_COPIES] and res.n == 2 * PYBULLET_COPIES
    assert res.episodes.batch_size == (2 * PYBULLET_COPIES, world.edge_horizon)
    assert torch.unique(res.start_states, dim=0).shape[0] == 2 * PYBULLET_COPIES


_COORD = st.floats(-0.2, 0.2, allow_nan=False)


@settings(max_examples=400, deadline=None)
@given(p=st.tuples(_COORD, _COORD, _COORD), q=st.tuples(_COORD, _COORD, _COORD),
       toward=st.floats(0.0, 1.0))
def test_the_wall_test_agrees_with_the_slab_rule(p: tuple[float, ...], q: tuple[float, ...],
                                                 toward: float) -> None:
    """The separating-axis shortcut gives the slab rule's answer on every segment, also on
    those that end at or near the wall's faces (``toward`` pulls ``q`` onto the wall)."""
    wall, margin = Box((-0.1, 0.05, -0.1), (0.08, 0.07, 0.15)), 1e-3
    face = (0.08 + margin, 0.05 - margin, 0.15)               # a corner of the inflated box
    q = tuple(b + toward * (f - b) for b, f in zip(q, face))
    test = WallTest(wall, margin)
    lo, hi = test.inflated
    if all(l <= x <= h for x, l, h in zip(p, lo, hi)):
        lo, hi = test.true
    assert test.touched_by(p, q) == _segment_touches_box(p, q, lo, hi)


def test_the_bound_client_steps_exactly_like_bullet_client() -> None:
    """Binding pybullet's functions once changes no call: the same actions give the same
    states as an env that calls through panda-gym's own ``BulletClient``."""
    bound, plain = (make_panda_wall_env(1, backend="pybullet", seed=3) for _ in range(2))
    try:
        copy = plain._copies[0]
        copy.client = copy.sim.physics_client = copy.client._inner
        actions = torch.rand(12, 1, 3, generator=torch.Generator().manual_seed(0)) * 2 - 1
        tds = [bound.reset(), plain.reset()]
        for a in actions:
            for i, e in enumerate((bound, plain)):
                tds[i]["action"] = a
                tds[i] = e.step(tds[i])["next"]
            assert torch.equal(tds[0]["sim_state"], tds[1]["sim_state"])
        assert "stepSimulation" in vars(bound._copies[0].client)       # bound once, kept
    finally:
        bound.close()
        plain.close()
