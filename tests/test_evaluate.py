"""Evaluation: the Wilson interval, and one batched rollout kept as [episodes, time]."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from tensordict.nn import TensorDictModule

from autospec.trainers import EvalResult, evaluate, wilson_interval
from autospec.trainers import PPOLearner
from autospec.trainers.evaluate import find_horizon
from autospec.trainers.protocol import copies_per_call

from toy_envs import (OBSTACLE, START, TARGET, constant_policy, goal_policy,
                      nine_rooms_edge_factory, toy_edge_factory)


# ------------------------------------------------------------------------------ Wilson
@st.composite
def counts(draw) -> tuple[int, int]:
    n = draw(st.integers(1, 100_000))
    return draw(st.integers(0, n)), n


@given(counts())
def test_wilson_contains_the_estimate_and_stays_in_unit_interval(kn: tuple[int, int]) -> None:
    k, n = kn
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert hi - lo > 0


@given(counts(), st.integers(2, 50))
def test_wilson_narrows_with_more_trials_at_the_same_rate(kn: tuple[int, int], m: int) -> None:
    k, n = kn
    lo, hi = wilson_interval(k, n)
    lo_m, hi_m = wilson_interval(m * k, m * n)
    assert hi_m - lo_m < hi - lo


@given(counts())
def test_wilson_is_symmetric_under_swapping_successes_and_failures(kn: tuple[int, int]) -> None:
    k, n = kn
    lo, hi = wilson_interval(k, n)
    lo2, hi2 = wilson_interval(n - k, n)
    assert math.isclose(lo, 1 - hi2, abs_tol=1e-12) and math.isclose(hi, 1 - lo2, abs_tol=1e-12)


def test_wilson_known_values_and_edge_cases() -> None:
    lo, hi = wilson_interval(5, 10)
    assert (round(lo, 4), round(hi, 4)) == (0.2366, 0.7634)
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and round(hi, 4) == 0.1611
    assert wilson_interval(0, 0) == (0.0, 1.0)
    wide, narrow = wilson_interval(50, 100, confidence=0.99), wilson_interval(50, 100)
    assert wide[0] < narrow[0] and wide[1] > narrow[1]
    for bad in [(-1, 5), (6, 5), (0, -1)]:
        with pytest.raises(ValueError):
            wilson_interval(*bad)


# ------------------------------------------------------------------------------ rollouts
def _still_policy() -> TensorDictModule:
    """Never moves: the action (0, 0)."""
    return TensorDictModule(lambda obs: torch.zeros(obs.shape[:-1] + (2,)),
                            in_keys=["observation"], out_keys=["action"])


def test_evaluate_shapes_mask_and_step_counting() -> None:
    horizon, n = 20, 64
    make_env = toy_edge_factory(horizon)
    assert find_horizon(make_env(2)) == horizon
    res = evaluate(goal_policy(), make_env, n)
    assert isinstance(res, EvalResult)
    ep = res.episodes
    assert ep.batch_size == (n, horizon)
    assert ep["observation"].shape == (n, horizon, 4) and ep["state"].shape == (n, horizon, 2)
    assert ep["action"].shape == (n, horizon, 2) and ep["mask"].shape == (n, horizon)
    assert ep["start_state"].shape == ep["arrival_state"].shape == (n, horizon, 2)
    # the scripted policy reaches the target in 5-8 steps from every start
    assert res.p == 1.0 and res.successes == n and res.violations == 0
    assert res.ci[0] > 0.9 and res.ci[1] == 1.0
    assert bool(((res.lengths >= 5) & (res.lengths <= 8)).all())
    # mask: a prefix of each row, ending at the first done step
    mask = ep["mask"]
    assert bool(mask[:, 0].all())
    assert bool((mask[:, 1:] <= mask[:, :-1]).all())
    first_done = ep["next", "done"].squeeze(-1).float().argmax(dim=1)
    assert torch.equal(res.lengths, first_done + 1)
    # every simulated step is counted; the masked tail is the re-started episode
    assert res.env_steps == n * horizon and res.valid_steps == int(mask.sum()) < res.env_steps
    # start / arrival states
    assert bool(START.contains(res.start_states).all())
    assert res.arrival_states.shape == (n, 2) and bool(TARGET.contains(res.arrival_states).all())
    last = ep["next", "state"][torch.arange(n), res.lengths - 1]
    assert torch.equal(res.end_states, last)
    assert bool((ep["success"] == res.success[:, None]).all())
    # the replay buffer holds one item per episode
    assert len(res.buffer) == n
    assert res.buffer.sample(5)["state"].shape == (5, horizon, 2)
    summary = res.summary()
    assert summary["success_probability"] == 1.0 and summary["env_steps"] == n * horizon


def test_evaluate_counts_truncation_and_violations() -> None:
    horizon, n = 15, 40
    still = evaluate(_still_policy(), toy_edge_factory(horizon), n)
    assert still.p == 0.0 and still.successes == 0 and still.arrival_states.shape == (0, 2)
    assert bool(still.episodes["mask"].all())
    assert still.valid_steps == still.env_steps == n * horizon
    assert bool(still.episodes["next", "truncated"][:, -1].all())
    assert torch.equal(still.end_states, still.start_states)       # it never moved
    # straight to the goal runs into the obstacle: every episode is violated, none succeeds
    blocked = evaluate(goal_policy(), toy_edge_factory(horizon, with_obstacle=True), n)
    assert blocked.violations == n and blocked.successes == 0 and blocked.p == 0.0
    assert bool(OBSTACLE.contains(blocked.end_states).all())
    assert bool(blocked.violated.all()) and not bool(blocked.success.any())


def test_evaluate_with_a_short_rollout_leaves_episodes_unfinished() -> None:
    res = evaluate(goal_policy(), toy_edge_factory(20), 16, max_steps=3)
    assert res.episodes.batch_size == (16, 3) and res.env_steps == 48 == res.valid_steps
    assert res.successes == 0 and bool((res.lengths == 3).all())


def test_evaluate_is_reproducible_and_deterministic() -> None:
    from autospec.trainers import PPOLearner
    learner = PPOLearner()
    policy = learner.build_policy(4, 2)
    make_env = toy_edge_factory()
    a = evaluate(policy, make_env, 32, generator=torch.Generator().manual_seed(3))
    b = evaluate(policy, make_env, 32, generator=torch.Generator().manual_seed(3))
    c = evaluate(policy, make_env, 32, generator=torch.Generator().manual_seed(4))
    assert torch.equal(a.episodes["action"], b.episodes["action"])
    assert not torch.equal(a.start_states, c.start_states)
    # deterministic acting: the recorded actions are bound * tanh(loc) of the observations
    bound = learner.config.action_bound
    assert torch.allclose(a.episodes["action"], bound * torch.tanh(a.episodes["loc"]))
    with pytest.raises(ValueError, match="n >= 1"):
        evaluate(policy, make_env, 0)


def test_a_factory_with_max_copies_evaluates_in_rounds_of_that_many_copies() -> None:
    make_env, built = toy_edge_factory(10), []

    def capped(num_envs: int):
        built.append(num_envs)
        return make_env(num_envs)

    capped.max_copies = 8
    policy = PPOLearner().build_policy(4, 2)
    res = evaluate(policy, capped, 30, generator=torch.Generator().manual_seed(5))
    assert built == [8]                                 # one env of 8 copies, 4 rounds
    assert res.n == 30 and res.episodes.batch_size == (30, 10) and len(res.buffer) == 30
    assert res.env_steps == 30 * 10 and bool(START.contains(res.start_states).all())
    # the rounds draw fresh starts: no two episodes share a start state
    assert torch.unique(res.start_states, dim=0).shape[0] == 30
    scripted = evaluate(goal_policy(), capped, 30)        # every round's episodes succeed
    assert scripted.p == 1.0 and bool(TARGET.contains(scripted.arrival_states).all())
    again = evaluate(policy, capped, 30, generator=torch.Generator().manual_seed(5))
    assert torch.equal(res.episodes["action"], again.episodes["action"])
    assert copies_per_call(capped, 5) == 5 and copies_per_call(make_env, 500) == 500


def test_evaluate_on_a_nine_rooms_edge() -> None:
    """Full speed along +x from the centre of room (0, 0) goes through the door into R10."""
    make_env, start, target = nine_rooms_edge_factory((1, 0), horizon=20)
    res = evaluate(constant_policy((1.0, 0.0)), make_env, 100)
    assert res.episodes.batch_size == (100, 20) and res.episodes["observation"].shape[-1] == 4
    assert res.p == 1.0 and res.violations == 0
    assert bool(((res.lengths >= 9) & (res.lengths <= 12)).all())   # 8..12 units at 1 per step
    assert bool(target.contains(res.arrival_states).all())
    assert bool(start.contains(res.start_states).all())
    assert res.env_steps == 2000 and res.valid_steps == int(res.lengths.sum())
    # a policy that walks into the wall never arrives: every episode is truncated
    stuck = evaluate(constant_policy((1.0, 0.5)), make_env, 100)     # along +y, into the wall
    assert stuck.p == 0.0 and stuck.valid_steps == stuck.env_steps == 2000


# ------------------------------------------------------------------------------ modes
def _hesitant_actor():
    """Mean action: speed ~0 (stays); sampled actions: often fast along +x."""
    from autospec.trainers import make_actor
    actor = make_actor(4, 2)
    with torch.no_grad():
        last = actor.module[0].module[0][-1]
        last.weight.zero_()
        last.bias.copy_(torch.tensor([-3.0, 0.0, 1.5, -2.0]))  # loc (v, theta), raw scales
    return actor


def test_evaluate_best_mode_falls_back_to_sampling_when_the_mean_action_is_stuck() -> None:
    from autospec.envs.edge_task import make_edge_env
    from autospec.envs.layouts import NINE_ROOMS
    from autospec.envs.rooms import RoomsEnv
    from autospec.envs.samplers import FixedSampler
    from autospec.trainers import evaluate_best_mode

    def make_env(n):  # one step of +0.6 in x enters the centre of room (1, 0)
        return make_edge_env(RoomsEnv(NINE_ROOMS, n), NINE_ROOMS.room_centre(1, 0),
                             start_sampler=FixedSampler(torch.tensor([12.4, 4.0])), horizon=20)

    actor = _hesitant_actor()
    det = evaluate(actor, make_env, 200)
    ev, deterministic, steps = evaluate_best_mode(actor, make_env, 200)
    assert det.p == 0.0 and not deterministic and ev.p > 0.8
    assert steps == det.env_steps + ev.env_steps
    # an edge that always succeeds deterministically is evaluated once
    good = constant_policy([1.0, 0.0])
    ev2, det2, steps2 = evaluate_best_mode(good, make_env, 50)
    assert det2 and ev2.p == 1.0 and steps2 == ev2.env_steps


def test_fixed_mode_policy_samples_inside_a_deterministic_context() -> None:
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type
    from autospec.trainers import FixedModePolicy

    actor = _hesitant_actor()
    obs = TensorDict({"observation": torch.zeros(256, 4)}, batch_size=[256])
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        mean = actor(obs.clone())["action"]
        sampled = FixedModePolicy(actor, ExplorationType.RANDOM)(obs.clone())["action"]
    assert torch.allclose(mean, mean[:1].expand_as(mean))
    assert sampled[:, 0].std() > 0.1
