"""Exploring starts (trainers/starts.py) and the success tracker that ignores them."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from autospec.envs.edge_task import make_edge_env
from autospec.envs.layouts import NINE_ROOMS
from autospec.envs.rooms import RoomsEnv
from autospec.envs.samplers import FixedSampler, RegionSampler
from autospec.trainers.config import ConfigError, PPOConfig
from autospec.trainers.ppo import SuccessTracker
from autospec.trainers.starts import ExploringStarts

ORIGIN = torch.tensor([4.0, 4.0])


def _batch(states: torch.Tensor, violated=None, success=None, before=None) -> TensorDict:
    n, t, d = states.shape
    false = torch.zeros(n, t, 1, dtype=torch.bool)
    before = states - 0.5 if before is None else before  # the states the steps started from
    return TensorDict({"state": before,
                       "next": {"state": states,
                                "violated": false if violated is None else violated,
                                "success": false.clone() if success is None else success}},
                      batch_size=[n, t])


def test_fraction_is_checked():
    for bad in (0.0, 1.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="fraction"):
            ExploringStarts(FixedSampler(ORIGIN), bad)
    with pytest.raises(ConfigError, match="explore_starts"):
        PPOConfig.preset("fast", explore_starts=1.0)


def test_draws_from_the_base_until_states_are_observed_then_mixes():
    starts = ExploringStarts(FixedSampler(ORIGIN), 0.5)
    g = torch.Generator().manual_seed(0)
    assert torch.equal(starts(100, g), ORIGIN.expand(100, 2))
    visited = torch.stack([torch.full((4,), 10.0), torch.arange(4.0)], -1)  # 4 states, [4, 2]
    starts.observe(_batch(visited.reshape(2, 2, 2)))
    out = starts(2000, g)
    from_pool = starts.issued_by_pool(out)
    assert 0.45 < from_pool.float().mean() < 0.55
    assert torch.equal(out[~from_pool], ORIGIN.expand(int((~from_pool).sum()), 2))
    # every pooled start is one of the observed states
    assert (out[from_pool][:, None] == visited[None]).all(-1).any(-1).all()


def test_violating_and_successful_states_never_enter_the_pool():
    starts = ExploringStarts(FixedSampler(ORIGIN), 0.9, pool_size=3)
    states = torch.arange(12.0).reshape(1, 6, 2)
    violated = torch.tensor([True, False, False, False, False, False]).reshape(1, 6, 1)
    success = torch.tensor([False, True, False, False, False, False]).reshape(1, 6, 1)
    starts.observe(_batch(states, violated, success))
    # the newest 3 of the 4 admissible states are kept
    assert torch.equal(starts.pool, states[0, 3:])


def test_refused_steps_do_not_enter_the_pool():
    starts = ExploringStarts(FixedSampler(ORIGIN), 0.5)
    states = torch.arange(8.0).reshape(1, 4, 2)
    before = states.clone()
    before[0, 1] -= 1.0                                # only the second step moved
    starts.observe(_batch(states, before=before))
    assert torch.equal(starts.pool, states[0, 1:2])


def test_same_generator_same_draws():
    def run(seed):
        starts = ExploringStarts(RegionSampler(NINE_ROOMS.room_centre(0, 0), 2), 0.5)
        starts.observe(_batch(torch.rand(4, 8, 2, generator=torch.Generator().manual_seed(1))))
        return starts(64, torch.Generator().manual_seed(seed))
    assert torch.equal(run(3), run(3))
    assert not torch.equal(run(3), run(4))


def test_install_wraps_the_base_envs_sampler():
    env = make_edge_env(RoomsEnv(NINE_ROOMS, 4), NINE_ROOMS.room_centre(0, 1))
    own = env.base_env.start_sampler
    starts = ExploringStarts.install(env, 0.5)
    assert env.base_env.start_sampler is starts and starts.base is own
    assert ExploringStarts.install(env, 0.0) is None


def test_tracker_counts_only_episodes_that_began_at_own_starts():
    starts = ExploringStarts(FixedSampler(ORIGIN), 0.5)
    pooled = torch.tensor([7.0, 7.0])
    starts._issued = pooled[None]                      # as if handed out by __call__
    n, t = 2, 4
    state = ORIGIN.expand(n, t, 2).clone()
    step_count = torch.tensor([[0, 1, 0, 1], [2, 3, 0, 1]]).reshape(n, t, 1)
    state[0, 2] = pooled                               # row 0: 2nd episode is an exploring start
    done = torch.tensor([[False, True, False, True], [False, True, False, True]])
    success = torch.ones(n, t, 1, dtype=torch.bool)
    data = TensorDict({"state": state, "step_count": step_count,
                       "next": {"done": done.reshape(n, t, 1), "success": success}},
                      batch_size=[n, t])
    tracker = SuccessTracker(window=10, starts=starts)
    rate, count = tracker.update(data)
    # row 0: the first episode counts, the pooled one does not; row 1: both count (the first
    # began in an earlier batch, which the tracker assumes was an own start)
    assert count == 3 and rate == 1.0
    # the carried flag: row 0's last episode was pooled, so its end in the next batch is ignored
    data2 = data.clone()
    data2["step_count"] = torch.tensor([[2, 3, 4, 5], [2, 3, 4, 5]]).reshape(n, t, 1)
    _, count2 = tracker.update(data2)
    assert count2 == 2  # only row 1's two ends


def test_cell_draws_spread_over_where_training_has_been():
    # 1000 visited states crowd one corner, 10 lie far away: uniform draws almost never
    # restart far away, cell draws do so for about half of the pool starts
    crowd = torch.rand(1000, 2, generator=torch.Generator().manual_seed(0)) * 0.1
    visited = torch.cat([crowd, 10.0 + crowd[:10]])
    batch = _batch(visited[None])
    far = {}
    for cells in (0, 4):
        starts = ExploringStarts(FixedSampler(ORIGIN), 0.5, cells=cells)
        starts.observe(batch)
        out = starts(4000, torch.Generator().manual_seed(1))
        pooled = out[starts.issued_by_pool(out)]
        assert (pooled[:, None] == visited[None]).all(-1).any(-1).all()
        far[cells] = float((pooled[:, 0] > 5).float().mean())
    assert far[0] < 0.05 and 0.4 < far[4] < 0.6
    with pytest.raises(ValueError, match="cells"):
        ExploringStarts(FixedSampler(ORIGIN), 0.5, cells=-1)
    with pytest.raises(ConfigError, match="explore_starts_cells_per_dim"):
        PPOConfig.preset("fast", explore_starts_cells_per_dim=-2)


def _lava_edge_env(num_envs: int = 8):
    """9 rooms, R00 -> R20 ensuring !LAVA (a ball in the middle of the room between)."""
    from autospec.envs.edge_task import EdgeReward
    from autospec.specs import Ball, Complement

    lava = Ball([14.0, 4.0], 1.5)
    env = make_edge_env(RoomsEnv(NINE_ROOMS, num_envs), NINE_ROOMS.room_centre(2, 0),
                        Complement(lava), RegionSampler(NINE_ROOMS.room_centre(0, 0), 2),
                        horizon=40, reward=EdgeReward(shaping="geodesic"))
    return env, lava


def test_near_target_starts_are_free_safe_states_no_farther_than_the_edge_starts():
    from autospec.envs.rooms import in_free_space, layout_tensors

    env, lava = _lava_edge_env()
    task = env.transform[0]
    near = task.near_target_sampler(env.base_env)
    starts = env.base_env.start_sampler(256, torch.Generator().manual_seed(0))
    assert near.radius == pytest.approx(float(task._distance(starts).max()))
    x = near(4000, torch.Generator().manual_seed(1))
    assert x.shape == (4000, 2)
    assert bool(in_free_space(x, layout_tensors(NINE_ROOMS)).all())
    assert not bool(lava.contains(x).any()) and not bool(task.target.contains(x).any())
    d = task._distance(x)
    assert bool((d <= near.radius).all() and (d > 0).all())
    # uniform over that set: states right beside the target and as far as the start rooms
    assert float(d.min()) < 2.0 and float(d.max()) > near.radius - 2.0
    # the same generator seed gives the same states
    assert torch.equal(x, near(4000, torch.Generator().manual_seed(1)))


def test_a_share_of_exploring_starts_comes_from_near_the_target_and_is_not_counted_as_own():
    env, _ = _lava_edge_env(num_envs=4)
    starts = ExploringStarts.install(env, 0.5, near_share=0.5)
    assert starts.near is not None and starts.pool is None
    gen = torch.Generator().manual_seed(0)
    drawn = starts(4000, gen)
    issued = starts.issued_by_pool(drawn)
    # no pool yet: only the near-target quarter replaces the edge's own starts
    assert 0.2 < float(issued.float().mean()) < 0.3
    assert bool(NINE_ROOMS.room_centre(0, 0).contains(drawn[~issued]).all())
    assert not bool(NINE_ROOMS.room_centre(0, 0).contains(drawn[issued]).all())
    # without a map of the free space there is nothing near the target to draw from
    plain = ExploringStarts.install(env, 0.5, near_share=0.0)
    assert plain.near is None
