"""The refinement operators read TorchRL data: an ``env.rollout`` output, a collector batch,
``EvalResult.episodes`` and its ``ReplayBuffer`` (``Rollouts.from_tensordict``)."""

from __future__ import annotations


import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer

import autospec
from autospec.refine import RolloutError, Rollouts, candidates, seq_refine
from autospec.scenario import load_scenario
from autospec.trainers import evaluate
from autospec.trainers.evaluate import episode_view

EDGE = ("start", "MID1")


@pytest.fixture(scope="module")
def demo():
    return load_scenario("default")


def _wobbly_policy():
    """Along the way to the target at full speed (the rooms edges' path frame), turned away from it wherever ``x < 4``
    (heading to MID1, ``x`` hardly changes): episodes that start there run into the wall,
    the others reach MID1 — both outcomes, for the operators."""
    def act(obs: torch.Tensor) -> torch.Tensor:
        turn = torch.where(obs[..., 0] < 4.0, 0.35, 0.0)
        return torch.stack((torch.ones_like(obs[..., -2]), torch.zeros_like(obs[..., -2]) + turn),
                           -1)                  # heading 0: along the way (the path frame)
    return TensorDictModule(act, in_keys=["observation"], out_keys=["action"])


def _env(demo, n: int):
    return autospec.edge_env(demo, "start->MID1", num_envs=n, seed=0)


def test_an_env_rollout_is_read_as_its_rows_first_episodes(demo):
    env = _env(demo, 64)
    rollout = env.rollout(40, _wobbly_policy(), break_when_any_done=False)
    assert "mask" not in rollout.keys()
    r = Rollouts.from_tensordict(rollout)
    view = episode_view(rollout)
    assert r.n == 64 and 0 < r.n_success < 64
    assert torch.equal(r.success, view["success"][:, 0])
    assert torch.equal(r.start_states, rollout["state"][:, 0].double())
    target = demo.graph.target_region(demo.graph.edge(*EDGE))
    assert bool(target.contains(r.end_states[r.success]).all())
    assert not bool(target.contains(r.end_states[~r.success]).any())
    assert int(r.lengths.max()) <= 15                     # the edge horizon, not the 40 steps
    # the default env.rollout stops when any copy is done; an unbatched rollout is one episode
    short = Rollouts.from_tensordict(env.rollout(40, _wobbly_policy()))
    assert short.n == 64 and short.states.shape[1] <= 16
    one = Rollouts.from_tensordict(rollout[0])
    assert one.n == 1 and torch.equal(one.states[0], r.states[0])


def test_operators_take_the_rollout_tensordict_itself(demo):
    rollout = _env(demo, 64).rollout(15, _wobbly_policy(), break_when_any_done=False)
    graph = demo.graph
    direct = seq_refine(graph, EDGE, rollout)
    converted = seq_refine(graph, EDGE, Rollouts.from_tensordict(rollout))
    assert not direct.declined
    assert direct.record.to_dict() == converted.record.to_dict()
    assert [c.record.to_dict() for c in candidates(graph, EDGE, rollout)] == \
        [c.record.to_dict() for c in candidates(graph, EDGE, Rollouts.from_tensordict(rollout))]
    with pytest.raises(TypeError, match="needs rollouts of the edge"):
        seq_refine(graph, EDGE, rollout["state"])


def test_a_collector_batch_gives_every_whole_episode_and_no_cut_one(demo):
    env = _env(demo, 16)
    collector = Collector(env, _wobbly_policy(), frames_per_batch=16 * 40, total_frames=16 * 80,
                          auto_register_policy_transforms=False)
    batches = list(collector)
    collector.shutdown()
    start_region = demo.regions["START"].region
    for batch in batches:                                  # the second begins mid-episode
        r = Rollouts.from_tensordict(batch)
        done, first = batch["next", "done"].squeeze(-1), batch["step_count"][:, 0, 0] == 0
        # whole episodes: those ending in the batch, less each row's first one if it began
        # before the batch
        whole = int(done.sum()) - int((done.any(1) & ~first).sum())
        assert r.n == whole > 0
        assert bool(start_region.contains(r.start_states).all())   # each starts at a reset
        assert r.n_success == int((batch["next", "success"].squeeze(-1) & done).sum()) - int(
            (batch["next", "success"].squeeze(-1) & done & ~first[:, None]
             & (done.cumsum(1) == 1)).sum())


def test_the_evaluation_buffer_is_the_evaluation_episodes(demo):
    ev = evaluate(_wobbly_policy(), lambda n: _env(demo, n), n=48)
    from_buffer = Rollouts.from_tensordict(ev.buffer)
    from_episodes = Rollouts.from_episodes(ev.episodes)
    for field in ("states", "mask", "success", "violated"):
        assert torch.equal(getattr(from_buffer, field), getattr(from_episodes, field))
    assert from_buffer.n_success == ev.successes
    got = [c.record.to_dict() for c in candidates(demo.graph, EDGE, ev.buffer)]
    assert got == [c.record.to_dict() for c in candidates(demo.graph, EDGE, from_episodes)]


def test_data_that_is_not_an_edge_rollout_is_refused_by_name(demo):
    base = _env(demo, 4).base_env
    with pytest.raises(RolloutError, match=r"lacks key \('next', 'success'\)"):
        Rollouts.from_tensordict(base.rollout(3))
    with pytest.raises(RolloutError, match="replay buffer is empty"):
        Rollouts.from_tensordict(ReplayBuffer(storage=LazyTensorStorage(4)))


@st.composite
def collector_rows(draw):
    """Rows of a collector batch: each a run of episodes (lengths 1..6), the first possibly
    begun before the batch (``offset`` steps), the last possibly cut by its end."""
    T = draw(st.integers(1, 12))
    rows = []
    for _ in range(draw(st.integers(1, 4))):
        lengths, total = [], 0
        while total < T + 6:
            lengths.append(draw(st.integers(1, 6)))
            total += lengths[-1]
        offset = draw(st.integers(0, lengths[0] - 1))
        rows.append((lengths, offset, draw(st.lists(st.booleans(), min_size=len(lengths),
                                                    max_size=len(lengths)))))
    return T, rows


@given(collector_rows())
def test_a_collector_batch_yields_exactly_its_whole_episodes(batch):
    T, rows = batch
    n = len(rows)
    state, count = torch.zeros(n, T, 2), torch.zeros(n, T, 1, dtype=torch.long)
    done, success = torch.zeros(n, T, 1, dtype=torch.bool), torch.zeros(n, T, 1, dtype=torch.bool)
    traj = torch.zeros(n, T, dtype=torch.long)
    expected = []                                   # (start state, length, success) of each
    next_id = 0
    for i, (lengths, offset, wins) in enumerate(rows):
        t = -offset
        for j, (length, win) in enumerate(zip(lengths, wins)):
            steps = [s for s in range(t, t + length) if 0 <= s < T]
            for k, s in enumerate(range(t, t + length)):
                if 0 <= s < T:
                    state[i, s] = torch.tensor([i, s], dtype=torch.float32)
                    count[i, s] = k
                    traj[i, s] = next_id
            if steps and t + length - 1 < T:
                done[i, t + length - 1] = True
                success[i, t + length - 1] = win
                if t >= 0:
                    expected.append(((i, t), length, win))
            next_id += 1
            t += length
    td = TensorDict({"state": state, "step_count": count, ("collector", "traj_ids"): traj,
                     "next": TensorDict({"state": state + 0.5, "done": done, "success": success,
                                         "violated": torch.zeros_like(done)}, [n, T])}, [n, T])
    if not expected:
        with pytest.raises(RolloutError, match="no whole episode"):
            Rollouts.from_tensordict(td)
        return
    r = Rollouts.from_tensordict(td)
    got = sorted(((int(s[0]), int(s[1])), int(k), bool(w))
                 for s, k, w in zip(r.start_states, r.lengths, r.success))
    assert got == sorted(expected)
