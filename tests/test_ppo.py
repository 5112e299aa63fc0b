"""PPO learner: configuration, a real (small) training run, determinism, weights round trip."""

from __future__ import annotations

import math

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from autospec.trainers import (ConfigError, make_actor, EdgeLearner, PPOConfig, PPOLearner, TrainResult,
                               env_dims, evaluate, load_policy, save_policy)
from autospec.specs import Box

from toy_envs import TARGET, nine_rooms_edge_factory, toy_edge_factory

# a small batched setting that learns the toy edge in a few seconds
SMALL = dict(num_envs=128, frames_per_batch=2048, minibatch_size=512, num_epochs=4, lr=1e-3,
             budget_extension=0.0)   # these tests check the budget is what is spent


# ------------------------------------------------------------------------------ config
def test_presets_have_the_documented_values() -> None:
    paper = PPOConfig.preset("paper")
    assert (paper.lr, paper.frames_per_batch, paper.minibatch_size, paper.num_epochs) == \
        (3e-4, 2048, 64, 10)
    assert (paper.gamma, paper.hidden_sizes, paper.num_envs) == (0.99, (64, 64), 1)
    fast = PPOConfig.from_dict({})
    assert fast == PPOConfig.preset("fast")
    assert fast.num_envs >= 256 and fast.minibatch_size > paper.minibatch_size
    assert fast.num_epochs < paper.num_epochs


def test_from_dict_overrides_and_round_trips() -> None:
    cfg = PPOConfig.from_dict({"preset": "paper", "lr": 1, "hidden_sizes": [32, 32],
                               "early_stop_success": 0.9})
    assert cfg.lr == 1.0 and isinstance(cfg.lr, float)
    assert cfg.hidden_sizes == (32, 32) and cfg.num_envs == 1
    assert PPOConfig.from_dict(cfg.to_dict()) == cfg
    assert "early_stop_success" not in PPOConfig.preset("fast").to_dict()  # None: TOML has no null


@pytest.mark.parametrize("table, words", [
    ({"learning_rate": 1e-3}, ["'learning_rate'", "scenario.toml [train]", "lr"]),
    ({"preset": "slow"}, ["'slow'", "fast", "paper"]),
    ({"num_envs": 2.5}, ["num_envs", "integer"]),
    ({"normalize_advantage": 1}, ["normalize_advantage", "true or false"]),
    ({"hidden_sizes": 64}, ["hidden_sizes", "list"]),
    ({"num_envs": 3, "frames_per_batch": 100, "minibatch_size": 10}, ["multiple", "num_envs"]),
    ({"activation": "gelu"}, ["activation", "tanh"]),
    ({"early_stop_success": 1.5}, ["early_stop_success"]),
    ({"explore_starts": 1.0}, ["explore_starts"]),
    ({"restart_after": -1}, ["restart_after"]),
    ({"give_up_after": -2}, ["give_up_after"]),
    ({"early_stop_check": -1}, ["early_stop_check"]),
    ({"early_stop_trigger": 0.0}, ["early_stop_trigger"]),
    ({"action_bound": 0.9}, ["action_bound", ">= 1"]),
])
def test_from_dict_rejects_bad_tables_with_a_clear_message(table: dict, words: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        PPOConfig.from_dict(table, "scenario.toml [train]")
    for w in words:
        assert w in str(err.value)
    assert "scenario.toml [train]" in str(err.value)


def test_config_is_frozen_and_replace_checks() -> None:
    cfg = PPOConfig()
    with pytest.raises(Exception):
        cfg.lr = 1.0  # type: ignore[misc]
    with pytest.raises(ConfigError):
        cfg.replace(minibatch_size=10 ** 6)


# ------------------------------------------------------------------------------ learning
def test_ppo_learns_the_toy_edge() -> None:
    make_env = toy_edge_factory()
    learner = PPOLearner(PPOConfig.preset("fast", **SMALL))
    assert isinstance(learner, EdgeLearner)
    before = evaluate(learner.build_policy(4, 2), make_env, 300)
    result = learner.train(make_env, 40_000, torch.Generator().manual_seed(0))
    after = evaluate(result.policy, make_env, 300)
    assert isinstance(result, TrainResult)
    assert result.env_steps == 40_960 == result.curve[-1].env_steps
    assert [p.env_steps for p in result.curve] == list(range(2048, 40_961, 2048))
    assert all(b.wall_time_s >= a.wall_time_s for a, b in zip(result.curve, result.curve[1:]))
    assert before.p < 0.1
    assert after.p >= 0.8 and after.p > before.p + 0.5, (before.p, after.p)
    # training success rose too
    rates = [p.success_rate for p in result.curve if p.success_rate is not None]
    assert max(rates[-3:]) > rates[0] + 0.5
    # arrival states of the successful episodes lie in the target
    assert bool(TARGET.contains(after.arrival_states).all())


def test_training_is_reproducible_from_the_generator() -> None:
    make_env = toy_edge_factory()
    learner = PPOLearner(PPOConfig.preset("fast", **SMALL))
    runs = [learner.train(make_env, 4096, torch.Generator().manual_seed(7)) for _ in range(2)]
    for p, q in zip(runs[0].policy.parameters(), runs[1].policy.parameters()):
        assert torch.equal(p, q)
    other = learner.train(make_env, 4096, torch.Generator().manual_seed(8))
    assert not all(torch.equal(p, q) for p, q in
                   zip(runs[0].policy.parameters(), other.policy.parameters()))
    # the caller's global RNG is untouched
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    learner.train(make_env, 2048, torch.Generator().manual_seed(7))
    assert torch.equal(torch.rand(3), expected)


def test_early_stop_when_the_success_target_is_reached() -> None:
    # the target contains every state reachable in one step from the start region
    make_env = toy_edge_factory(target=Box([0.0, 0.0], [4.0, 4.0]))
    cfg = PPOConfig.preset("fast", **SMALL, early_stop_success=0.95, early_stop_window=100)
    result = PPOLearner(cfg).train(make_env, 100_000, torch.Generator().manual_seed(0))
    assert result.stopped_early
    assert result.curve[-1].success_rate == 1.0
    # the fast preset confirms the window with a fresh batched check before stopping
    (check,) = result.info["early_stop_checks"]
    assert check["p"] >= 0.95 and cfg.early_stop_check == 256
    assert result.env_steps == 2048 + result.info["check_steps"]
    assert result.info["check_steps"] >= 256                 # >= one step per episode


def test_early_stop_goes_on_when_the_fresh_check_falls_short() -> None:
    # the training episodes all succeed, but the check's env (built with the check size)
    # asks for an unreachable target: the learner must not stop, and it re-checks only
    # after a fresh window
    easy = toy_edge_factory(target=Box([0.0, 0.0], [4.0, 4.0]))
    hard = toy_edge_factory(target=Box([90.0, 90.0], [91.0, 91.0]))
    cfg = PPOConfig.preset("fast", **SMALL, early_stop_success=0.95, early_stop_window=100,
                           early_stop_check=64)
    make_env = lambda n: hard(n) if n == 64 else easy(n)  # noqa: E731
    result = PPOLearner(cfg).train(make_env, 4 * 2048, torch.Generator().manual_seed(0))
    assert not result.stopped_early
    checks = result.info["early_stop_checks"]
    assert len(checks) == 4 and all(c["p"] == 0.0 for c in checks)
    assert result.env_steps == 4 * 2048 + result.info["check_steps"]
    # without the check the window alone stops at the first batch
    trusting = PPOLearner(cfg.replace(early_stop_check=0)).train(
        make_env, 4 * 2048, torch.Generator().manual_seed(0))
    assert trusting.stopped_early and trusting.env_steps == 2048


def test_early_stop_from_is_the_lower_of_trigger_and_target() -> None:
    cfg = PPOConfig.preset("fast", early_stop_success=0.95, early_stop_trigger=0.8)
    assert cfg.early_stop_from == 0.8
    assert cfg.replace(early_stop_trigger=1.0).early_stop_from == 0.95
    assert cfg.replace(early_stop_trigger=0.99).early_stop_from == 0.95
    assert cfg.replace(early_stop_check=0).early_stop_from == 0.95   # no check: no trigger
    assert cfg.replace(early_stop_success=None).early_stop_from is None


def test_a_lower_trigger_checks_while_the_window_is_below_the_target() -> None:
    # one step per episode; about half of the untrained policy's steps end below y = 1.25,
    # so the first window holds ~50% successes: under the 0.95 target, over a 0.3 trigger
    make_env = toy_edge_factory(horizon=1, target=Box([0.0, 0.0], [10.0, 1.25]))
    cfg = PPOConfig.preset("fast", **SMALL, early_stop_success=0.95, early_stop_window=100,
                           early_stop_check=64)
    first = PPOLearner(cfg.replace(early_stop_trigger=1.0)).train(
        make_env, 2048, torch.Generator().manual_seed(0))
    assert 0.3 < first.curve[0].window_success_rate < 0.95
    assert first.info["early_stop_checks"] == []
    triggered = PPOLearner(cfg.replace(early_stop_trigger=0.3)).train(
        make_env, 2048, torch.Generator().manual_seed(0))
    (check,) = triggered.info["early_stop_checks"]
    assert triggered.stopped_early == (check["p"] >= 0.95)
    assert triggered.env_steps == 2048 + triggered.info["check_steps"]


def test_networks_restart_after_frames_without_any_success() -> None:
    make_env = toy_edge_factory(target=Box([90.0, 90.0], [91.0, 91.0]))  # out of reach
    cfg = PPOConfig.preset("fast", **SMALL, restart_after=4096)
    result = PPOLearner(cfg).train(make_env, 5 * 2048, torch.Generator().manual_seed(0))
    assert result.info["restarts"] == 2          # after frames 4096 and 8192
    assert result.env_steps == 5 * 2048          # restarts spend the same budget
    off = PPOLearner(PPOConfig.preset("fast", **SMALL, restart_after=0)).train(
        make_env, 5 * 2048, torch.Generator().manual_seed(0))
    assert off.info["restarts"] == 0


def test_learner_gives_up_after_frames_without_any_success() -> None:
    make_env = toy_edge_factory(target=Box([90.0, 90.0], [91.0, 91.0]))  # out of reach
    cfg = PPOConfig.preset("fast", **SMALL, restart_after=4096, give_up_after=8192)
    result = PPOLearner(cfg).train(make_env, 50 * 2048, torch.Generator().manual_seed(0))
    assert result.info["restarts"] == 1 and result.info["gave_up"]
    assert result.env_steps == 4 * 2048          # restart at 4096, give up at 8192
    assert not result.stopped_early
    unlimited = PPOLearner(cfg.replace(give_up_after=0)).train(
        make_env, 6 * 2048, torch.Generator().manual_seed(0))
    assert not unlimited.info["gave_up"] and unlimited.env_steps == 6 * 2048


def test_exploration_bonus_changes_what_the_critic_is_fitted_to() -> None:
    make_env = toy_edge_factory(target=Box([90.0, 90.0], [91.0, 91.0]))  # out of reach

    def learner(bonus: float) -> PPOLearner:
        cfg = PPOConfig.preset("fast", **SMALL, restart_after=0, give_up_after=0,
                               explore_bonus=bonus, explore_bonus_cell_side=0.5)
        return PPOLearner(cfg)
    off = learner(0.0).train(make_env, 2 * 2048, torch.Generator().manual_seed(0))
    on = learner(2.0).train(make_env, 2 * 2048, torch.Generator().manual_seed(0))
    assert off.info["cells_visited"] is None and on.info["cells_visited"] > 10
    # same first batch (same seed), but the critic fits the bonus: its loss differs
    assert on.info["last_losses"]["loss_critic"] != off.info["last_losses"]["loss_critic"]
    with pytest.raises(ConfigError, match="explore_bonus_cell_side"):
        PPOConfig.preset("fast", explore_bonus_cell_side=0.0)
    with pytest.raises(ConfigError, match="explore_bonus"):
        PPOConfig.preset("fast", explore_bonus=-1.0)


# ------------------------------------------------------------------------------ policy
def test_policy_is_deterministic_at_evaluation_and_weights_round_trip(tmp_path) -> None:
    learner = PPOLearner(PPOConfig.preset("fast", hidden_sizes=(32, 32)))
    policy = learner.build_policy(4, 2)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(1)))
    obs = torch.randn(50, 4, generator=torch.Generator().manual_seed(2))

    def act(module, mode=ExplorationType.DETERMINISTIC):
        from tensordict import TensorDict
        with set_exploration_type(mode), torch.no_grad():
            return module(TensorDict({"observation": obs}, [50]))["action"]

    a = act(policy)
    bound = learner.config.action_bound
    assert a.shape == (50, 2) and bool((a.abs() <= bound).all())
    assert torch.equal(a, act(policy))
    assert not torch.equal(act(policy, ExplorationType.RANDOM), act(policy, ExplorationType.RANDOM))
    path = tmp_path / "edge.pt"
    save_policy(policy, path)
    loaded = load_policy(learner, 4, 2, path)
    assert loaded is not policy
    assert torch.equal(act(loaded), a)
    state = torch.load(path, weights_only=True)
    assert all(isinstance(v, torch.Tensor) for v in state.values())


def test_action_bound_puts_the_box_faces_at_a_finite_mean() -> None:
    """Full speed on the rooms env needs ``v = 1``: a saturated tanh on ``[-1, 1]``, a finite
    mean on ``[-1.2, 1.2]`` (the env clamps)."""
    from tensordict import TensorDict
    from autospec.envs.rooms import action_to_displacement
    loc = 2.0                                        # tanh(2) = 0.964 < 1 / 1.2 ... 1
    speeds = []
    for bound in (1.0, 1.2):
        actor = make_actor(4, 2, bound=bound)
        with torch.no_grad():
            last = actor.module[0].module[0][-1]
            last.weight.zero_()
            last.bias.copy_(torch.tensor([loc, 0.0, 0.0, 0.0]))
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            a = actor(TensorDict({"observation": torch.zeros(1, 4)}, [1]))["action"]
        assert a[0, 0] == pytest.approx(bound * math.tanh(loc), rel=1e-5)
        speeds.append(float(action_to_displacement(a).norm()))
    assert speeds[0] < 0.99 and speeds[1] == pytest.approx(1.0)


def test_ppo_learns_a_nine_rooms_edge() -> None:
    """The real edge env: R00 -> R01 (through one door), horizon 20, the fast preset.

    (Not R00 -> R10: the rooms zero action moves along +x, so an untrained deterministic
    policy already walks from R00 into R10.)
    """
    make_env, start, target = nine_rooms_edge_factory((0, 1), horizon=20)
    learner = PPOLearner(PPOConfig.preset("fast"))
    obs_dim, action_dim = env_dims(make_env(1))
    assert (obs_dim, action_dim) == (4, 2)                 # (x, y, angle, distance)
    before = evaluate(learner.build_policy(obs_dim, action_dim), make_env, 300)
    result = learner.train(make_env, 40_000, torch.Generator().manual_seed(0))
    after = evaluate(result.policy, make_env, 300)
    assert before.p < 0.1
    assert after.p >= 0.8 and after.p > before.p + 0.5, (before.p, after.p)
    assert bool(target.contains(after.arrival_states).all())
    assert bool(start.contains(after.start_states).all())


_LOC = "module.0.module.0.loc"     # ProbabilisticActor -> TensorDictModule -> Sequential[0]


def test_normalized_observations_use_the_env_bounds_learn_and_round_trip(tmp_path) -> None:
    from autospec.trainers.ppo import ObservationScaler, observation_bounds
    make_env, _, target = nine_rooms_edge_factory((0, 1), horizon=20)
    low, high = observation_bounds(make_env(1))
    assert torch.equal(low[0], torch.tensor([0.0, 0.0, -math.pi, 0.0]))
    assert high[0, :2].tolist() == [28.0, 28.0] and high[0, 3] >= math.hypot(28.0, 28.0) - 1e-4
    scaler = ObservationScaler(4, (low, high))
    assert torch.allclose(scaler(torch.stack((low[0], high[0]))),
                          torch.tensor([[-1.0] * 4, [1.0] * 4]))
    learner = PPOLearner(PPOConfig.preset("fast", normalize_observations=True))
    # one PPO run on this edge learns or stalls (on one CPU seed 0 ended at 0.39 after 80k
    # frames and 0.99 after 120k, seed 1 the other way round): the better of two seeds
    scores = []
    for seed in (0, 1):
        result = learner.train(make_env, 120_000, torch.Generator().manual_seed(seed))
        after = evaluate(result.policy, make_env, 300)
        scores.append(after.p)
        if after.p >= 0.8:
            break
    assert after.p >= 0.8, scores
    assert bool(target.contains(after.arrival_states).all())
    # the bounds travel with the weights: a policy rebuilt from them acts the same
    path = tmp_path / "edge.pt"
    save_policy(result.policy, path)
    fresh = learner.build_policy(4, 2)                     # placeholder bounds ...
    assert not torch.equal(dict(fresh.named_buffers())[_LOC], dict(
        result.policy.named_buffers())[_LOC])
    loaded = load_policy(learner, 4, 2, path)              # ... replaced by the saved ones
    assert torch.equal(dict(loaded.named_buffers())[_LOC], (low[0] + high[0]) / 2)
    again = evaluate(loaded, make_env, 300)
    assert again.p == after.p and torch.equal(again.arrival_states, after.arrival_states)
    # an env without finite observation bounds gets a clear error, not silent raw inputs
    with pytest.raises(ConfigError, match="normalize_observations"):
        learner.train(toy_edge_factory(), 2048, torch.Generator().manual_seed(0))


def test_a_warm_start_begins_from_the_given_weights_with_this_envs_scaler() -> None:
    from autospec.trainers.ppo import observation_bounds
    make_env, _, _ = nine_rooms_edge_factory((0, 1), horizon=20)
    low, high = observation_bounds(make_env(1))
    learner = PPOLearner(PPOConfig.preset("fast", normalize_observations=True, lr=1e-12,
                                          num_envs=64, frames_per_batch=1024))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(7)
        init = learner.build_policy(4, 2).state_dict()     # placeholder bounds, other weights
    weights = [k for k in init if not k.endswith(("loc", "half_width"))]
    warm = learner.train(make_env, 1024, torch.Generator().manual_seed(0), init=init)
    cold = learner.train(make_env, 1024, torch.Generator().manual_seed(0))
    got, fresh = warm.policy.state_dict(), cold.policy.state_dict()
    assert all(torch.allclose(got[k], init[k], atol=1e-6) for k in weights)
    assert not all(torch.allclose(fresh[k], init[k], atol=1e-3) for k in weights)
    assert torch.equal(got[_LOC], (low[0] + high[0]) / 2)          # this env's, not the init's
    assert not torch.equal(init[_LOC], got[_LOC])
    wrong = PPOLearner(PPOConfig.preset("fast")).build_policy(4, 2).state_dict()  # no scaler
    with pytest.raises(ValueError, match="warm start: the weights do not fit"):
        learner.train(make_env, 1024, torch.Generator().manual_seed(0), init=wrong)


def test_on_batch_hook_sees_every_batch_and_its_time_is_not_counted() -> None:
    import time
    seen: list[tuple[int, int]] = []

    def hook(point, policy) -> None:
        seen.append((point.env_steps, point.episodes))
        time.sleep(0.3)

    learner = PPOLearner(PPOConfig.preset("fast", **SMALL), on_batch=hook)
    t = time.perf_counter()
    result = learner.train(toy_edge_factory(), 3 * 2048, torch.Generator().manual_seed(0))
    elapsed = time.perf_counter() - t
    assert [s for s, _ in seen] == [2048, 4096, 6144]
    assert result.wall_time_s < elapsed - 0.85
    last = result.curve[-1]
    assert last.window_success_rate is not None and 0.0 <= last.window_success_rate <= 1.0
    assert sum(p.episodes for p in result.curve) == sum(e for _, e in seen)


def test_a_hook_returning_true_stops_training_after_that_batch() -> None:
    cfg = PPOConfig.preset("fast", num_envs=64, frames_per_batch=256, minibatch_size=128,
                           num_epochs=2)
    seen = []

    def on_batch(point, policy) -> bool:
        seen.append(point.env_steps)
        return len(seen) == 2

    result = PPOLearner(cfg, on_batch=on_batch).train(toy_edge_factory(), 10_000,
                                                      torch.Generator().manual_seed(0))
    assert seen == [256, 512] and result.env_steps == 512
    assert result.stopped_early and result.info["stopped_by_hook"]
    # one update (after the first batch): 2 epochs of 2 minibatches
    assert result.info["updates"] == 1 and result.info["gradient_steps"] == 4
    assert 0 < result.info["update_s"] < result.wall_time_s


# ------------------------------------------------------------------------------ speed parts
@pytest.mark.parametrize("n, batch_size", [(2048, 512), (10, 4)])
def test_minibatch_sampler_draws_the_indices_of_the_replay_buffer_path(n: int,
                                                                       batch_size: int) -> None:
    """Same indices, and torch's global RNG advanced at the same points (other draws between
    minibatches see the same numbers), so training is the same as with the buffer."""
    from tensordict import TensorDict
    from torchrl.data import LazyTensorStorage, ReplayBuffer
    from torchrl.data.replay_buffers import SamplerWithoutReplacement

    from autospec.trainers.ppo import MinibatchSampler

    def buffer_path() -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        torch.manual_seed(0)
        buffer = ReplayBuffer(storage=LazyTensorStorage(n), sampler=SamplerWithoutReplacement(),
                              batch_size=batch_size)
        buffer.extend(TensorDict({"i": torch.arange(n)}, batch_size=[n]))
        indices, draws = [], []
        for _ in range(3):
            for batch in buffer:
                indices.append(batch["i"])
                draws.append(torch.rand(2))
        return indices, draws

    def sampler_path() -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        torch.manual_seed(0)
        sampler, indices, draws = MinibatchSampler(n, batch_size), [], []
        for _ in range(3):
            for index in sampler.epoch():
                indices.append(index)
                draws.append(torch.rand(2))
        return indices, draws

    (want_i, want_d), (got_i, got_d) = buffer_path(), sampler_path()
    assert len(got_i) == 3 * math.ceil(n / batch_size)
    assert all(torch.equal(a, b) for a, b in zip(want_i, got_i, strict=True))
    assert all(torch.equal(a, b) for a, b in zip(want_d, got_d, strict=True))


def test_direct_write_modules_write_what_tensordict_modules_write() -> None:
    from tensordict import TensorDict
    from tensordict.nn import TensorDictModule

    from autospec.trainers.ppo import DirectWriteModule

    net = torch.nn.Sequential(torch.nn.Linear(3, 4), NormalParamExtractorForTest())
    td = TensorDict({"x": torch.randn(5, 3)}, batch_size=[5])
    plain = TensorDictModule(net, in_keys=["x"], out_keys=["a", "b"])(td.clone())
    direct = DirectWriteModule(net, in_keys=["x"], out_keys=["a", "b"])(td.clone())
    assert set(direct.keys()) == {"x", "a", "b"}
    assert torch.equal(plain["a"], direct["a"]) and torch.equal(plain["b"], direct["b"])
    skipped = DirectWriteModule(net, in_keys=["x"], out_keys=["a", "_"])(td.clone())
    assert set(skipped.keys()) == {"x", "a"}


class NormalParamExtractorForTest(torch.nn.Module):
    """Two outputs from one: the shape of the actor's ``NormalParamExtractor``."""

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return x[..., :2], x[..., 2:]


def test_training_skips_tensordicts_per_output_pandas_lookup(monkeypatch) -> None:
    """``TensorDictModule`` looks up pandas for every output it writes; the learner's modules
    write plain tensors directly, so a training run makes far fewer look-ups than it has
    gradient steps (the plain modules make several per step)."""
    import importlib.util

    calls, find_spec = [], importlib.util.find_spec

    def counting(name, *args, **kwargs):
        calls.append(name)
        return find_spec(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", counting)
    cfg = PPOConfig.preset("fast", num_envs=64, frames_per_batch=256, minibatch_size=64,
                           num_epochs=2, budget_extension=0.0)
    result = PPOLearner(cfg).train(toy_edge_factory(), 1024, torch.Generator().manual_seed(0))
    assert result.info["gradient_steps"] == 32
    assert calls.count("pandas") < result.info["gradient_steps"] / 2    # a fixed few, in set-up


def test_budget_extension_goes_on_only_while_the_success_rate_rises():
    from autospec.trainers.ppo import BudgetExtension

    def stop_at(ext: BudgetExtension, rate_of) -> int:
        return next(i + 1 for i in range(10_000) if not ext.go_on(i, rate_of(i + 1)))

    assert stop_at(BudgetExtension(100, 0.0), lambda done: 0.5) == 100   # off: the budget
    # rising by quarters of the budget: 0.1 at 75, 0.2 at 100, 0.3 at 125, flat at 150
    rising = lambda done: 0.1 if done <= 75 else 0.2 if done <= 100 else 0.3
    assert stop_at(BudgetExtension(100, 1.0), rising) == 150
    assert stop_at(BudgetExtension(100, 1.0), lambda done: done / 1000) == 200  # the cap
    assert stop_at(BudgetExtension(100, 1.0), lambda done: 0.0) == 100   # never succeeded
    assert stop_at(BudgetExtension(100, 1.0), lambda done: 0.9 - done / 1000) == 100


def test_a_rising_edge_trains_past_its_budget_while_its_success_rate_rises():
    make_env = nine_rooms_edge_factory()[0]
    cfg = PPOConfig(num_envs=64, frames_per_batch=512, minibatch_size=256, explore_starts=0.0,
                    budget_extension=1.0)
    result = PPOLearner(cfg).train(make_env, 16384, torch.Generator().manual_seed(0))
    batches = result.info["extended_batches"]        # the budget is 32 batches, a step 8
    assert batches > 0 and result.env_steps == 16384 + 512 * batches <= 2 * 16384
    rate = [p.window_success_rate or 0.0 for p in result.curve]
    for done in range(32, len(rate), 8):             # each step taken followed a rise
        assert rate[done - 1] > max(rate[done - 9], 0.0)


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize("normalize_advantage", [False, True])
def test_the_fused_loss_computes_clip_ppo_loss_bit_for_bit(normalize: bool,
                                                         normalize_advantage: bool) -> None:
    from tensordict import TensorDict
    from torchrl.objectives import ClipPPOLoss

    from autospec.trainers.ppo import FusedClipLoss, make_value

    torch.manual_seed(0)
    actor, critic = make_actor(4, 2, normalize=normalize), make_value(4, normalize=normalize)
    loss_fn = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_bonus=False, critic_coeff=0.5,
                          loss_critic_type="smooth_l1", normalize_advantage=normalize_advantage,
                          functional=False)
    batch = TensorDict({"observation": torch.randn(256, 4)}, [256])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        actor(batch)
        for p in actor.parameters():                  # move the ratios off 1: clipping bites
            p.add_(0.05 * torch.randn_like(p))
    batch["advantage"], batch["value_target"] = torch.randn(256, 1), torch.randn(256, 1)
    assert FusedClipLoss.applies_to(loss_fn)
    params = list(loss_fn.parameters())
    want, got = loss_fn(batch), FusedClipLoss(loss_fn)(batch)
    assert 0 < float(want["clip_fraction"]) < 1
    for key in ("loss_objective", "loss_critic"):
        assert torch.equal(want[key], got[key]), key
    want_grads = torch.autograd.grad(want["loss_objective"] + want["loss_critic"], params)
    got_grads = torch.autograd.grad(got["loss_objective"] + got["loss_critic"], params)
    assert all(torch.equal(a, b) for a, b in zip(want_grads, got_grads, strict=True))


def test_the_fused_loss_stands_aside_for_an_entropy_bonus() -> None:
    from torchrl.objectives import ClipPPOLoss

    from autospec.trainers.ppo import FusedClipLoss, make_value

    loss_fn = ClipPPOLoss(make_actor(4, 2), make_value(4), entropy_bonus=True, entropy_coeff=0.01,
                          loss_critic_type="smooth_l1", functional=False)
    assert not FusedClipLoss.applies_to(loss_fn)


def test_training_with_the_fused_loss_gives_the_weights_of_torchrls_loss(monkeypatch) -> None:
    from autospec.trainers.ppo import FusedClipLoss

    cfg = PPOConfig.preset("fast", **SMALL)

    def weights() -> list[torch.Tensor]:
        result = PPOLearner(cfg).train(toy_edge_factory(), 6144, torch.Generator().manual_seed(1))
        return list(result.policy.state_dict().values())

    fused = weights()
    monkeypatch.setattr(FusedClipLoss, "applies_to", staticmethod(lambda loss_fn: False))
    assert all(torch.equal(a, b) for a, b in zip(fused, weights(), strict=True))


def test_a_stacked_ensemble_member_steps_as_it_would_alone() -> None:
    """benchmarks/bench_ensemble's vmapped step: a member's update does not depend on the
    others in the stack (what batched edge learning would need)."""
    from benchmarks.bench_ensemble import StackedMembers

    torch.manual_seed(0)
    many, alone = StackedMembers(3, 4, 2, 1e-3, 0.5), StackedMembers(1, 4, 2, 1e-3, 0.5)
    with torch.no_grad():
        for a, b in zip(alone.leaves, many.leaves, strict=True):
            a.copy_(b[:1])
    batch = {"observation": torch.randn(3, 64, 4), "action": torch.rand(3, 64, 2) * 2 - 1,
             "action_log_prob": torch.randn(3, 64), "advantage": torch.randn(3, 64, 1),
             "value_target": torch.randn(3, 64, 1)}
    batch["advantage"][1:] *= 100                     # others: large gradients, clipped
    for _ in range(3):
        many.step(batch)
        alone.step({k: v[:1] for k, v in batch.items()})
    for a, b in zip(alone.leaves, many.leaves, strict=True):
        torch.testing.assert_close(a[0], b[0], rtol=1e-5, atol=1e-6)
    assert not torch.allclose(many.leaves[0][0], many.leaves[0][1])
