"""SAC learner: a second implementation of the learner protocol that learns a one-edge task."""

from __future__ import annotations

import pytest
import torch

from autospec.trainers import (ConfigError, EdgeLearner, SACConfig, SACLearner, evaluate,
                               load_policy, save_policy)

from toy_envs import TARGET, toy_edge_factory


def test_sac_learns_the_toy_edge(tmp_path) -> None:
    make_env = toy_edge_factory()
    learner = SACLearner(SACConfig(num_envs=32, frames_per_batch=256, init_random_frames=1024,
                                   batch_size=256, utd_ratio=0.125))
    assert isinstance(learner, EdgeLearner)
    before = evaluate(learner.build_policy(4, 2), make_env, 300)
    result = learner.train(make_env, 5120, torch.Generator().manual_seed(0))
    after = evaluate(result.policy, make_env, 300)
    assert result.env_steps == 5120 and result.curve[-1].env_steps == 5120
    assert before.p < 0.1
    assert after.p >= 0.8 and after.p > before.p + 0.5, (before.p, after.p)
    assert bool(TARGET.contains(after.arrival_states).all())
    # the weights round trip through a state_dict file
    save_policy(result.policy, tmp_path / "sac.pt")
    again = evaluate(load_policy(learner, 4, 2, tmp_path / "sac.pt"), make_env, 300)
    assert again.p == after.p and torch.equal(again.episodes["action"], after.episodes["action"])


def test_sac_config_rejects_unknown_keys() -> None:
    with pytest.raises(ConfigError, match="'buffer'"):
        SACConfig.from_dict({"buffer": 10})
    assert SACConfig.from_dict(SACConfig().to_dict()) == SACConfig()


def test_sac_starts_from_warm_start_weights_and_refuses_ones_that_do_not_fit() -> None:
    learner = SACLearner(SACConfig(num_envs=8, frames_per_batch=64, init_random_frames=128,
                                   progress_bar=False))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(3)
        init = learner.build_policy(4, 2).state_dict()
    # the first batch is random frames only: no gradient step, the init's weights come back
    res = learner.train(toy_edge_factory(), 64, torch.Generator().manual_seed(0), init=init)
    assert all(torch.equal(v, init[k]) for k, v in res.policy.state_dict().items())
    with pytest.raises(ValueError, match="warm start: the weights do not fit"):
        learner.train(toy_edge_factory(), 64, torch.Generator().manual_seed(0),
                      init=learner.build_policy(5, 2).state_dict())
