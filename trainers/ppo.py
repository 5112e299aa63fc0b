"""Clipped PPO for one edge task, built from TorchRL parts.

``ProbabilisticActor`` (TanhNormal on ``[-1, 1]^A``) + ``ValueOperator``, ``GAE``,
``ClipPPOLoss`` and a ``Collector`` over the batched edge env. The minibatch epochs index the
flat batch by a fresh permutation per epoch (:class:`MinibatchSampler`: the draws of torchrl's
``SamplerWithoutReplacement``, without a ``ReplayBuffer`` round trip), and Adam is the fused
one. The update loop is :meth:`PPOLearner.train`; the configuration (and its presets) is
:class:`PPOConfig`.

Example::

    learner = PPOLearner(PPOConfig.preset("fast"))
    result = learner.train(make_env, budget=200_000, generator=torch.Generator().manual_seed(0))
    result.policy        # TensorDictModule "observation" -> "action"
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from autospec.envs.edge_task import finite_bounds

from .config import ConfigError, PPOConfig
from .evaluate import evaluate_best_mode
from .novelty import VisitCounts
from .starts import ExploringStarts
from .protocol import (CurvePoint, MakeEnv, OnBatch, SeededLearner, TrainResult, env_device,
                       env_dims, load_init, make_collector, on_device, same_device, seeded_env)

__all__ = ["PPOLearner", "make_actor", "make_value", "ObservationScaler", "observation_bounds",
           "SuccessTracker", "Clock", "ACTIVATIONS", "MinibatchSampler", "DirectWriteModule",
           "DirectWriteValue", "make_adam", "FusedClipLoss"]

ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}


class _DirectWrite:
    """Writes a module's output tensors straight into the tensordict.

    ``TensorDictModule`` passes every output through ``TensorDict.from_any``, which for a plain
    tensor returns it unchanged but first calls ``importlib.util.find_spec("pandas")`` (a
    ``sys.path`` scan; its cost: ``docs/results.md``).
    """

    def _write_to_tensordict(self, tensordict: TensorDictBase, tensors, tensordict_out=None,
                             out_keys=None) -> TensorDictBase:
        if tensordict_out is not None or self.inplace is not True or not all(
                isinstance(t, torch.Tensor) for t in tensors):
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        out_keys = self.out_keys_source if out_keys is None else out_keys
        if len(tensors) != len(out_keys):
            raise RuntimeError(f"{len(tensors)} tensors for the out_keys {out_keys}")
        for key, tensor in zip(out_keys, tensors):
            if key != "_":
                tensordict.set(key, tensor)
        return tensordict


class DirectWriteModule(_DirectWrite, TensorDictModule):
    """A ``TensorDictModule`` without the per-output ``from_any`` cost (see ``_DirectWrite``)."""


class DirectWriteValue(_DirectWrite, ValueOperator):
    """A ``ValueOperator`` without the per-output ``from_any`` cost (see ``_DirectWrite``)."""


SCALER_BUFFERS = ("loc", "half_width")
"""the buffers of :class:`ObservationScaler` (built per env, not carried by warm starts)"""


class ObservationScaler(nn.Module):
    """``(x - loc) / half_width``: a fixed affine map of observations onto ``[-1, 1]`` (buffers,
    so it is saved and loaded with the weights)."""

    def __init__(self, obs_dim: int, bounds: tuple[torch.Tensor, torch.Tensor] | None = None):
        super().__init__()
        lo, hi = bounds if bounds is not None else (-torch.ones(obs_dim), torch.ones(obs_dim))
        lo, hi = lo.reshape(-1, obs_dim)[0].float(), hi.reshape(-1, obs_dim)[0].float()
        self.register_buffer("loc", (lo + hi) / 2)
        self.register_buffer("half_width", ((hi - lo) / 2).clamp_min(1e-6))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.loc.to(x.dtype)) / self.half_width.to(x.dtype)


def observation_bounds(env: EnvBase) -> tuple[torch.Tensor, torch.Tensor]:
    """The finite ``(low, high)`` of an edge env's ``"observation"`` spec.

    :raises ConfigError: when the spec is not ``Bounded`` with finite bounds (then
        ``normalize_observations`` has nothing to normalise by).
    """
    spec = env.observation_spec["observation"]
    bounds = finite_bounds(spec)
    if bounds is None:
        raise ConfigError(f"normalize_observations: the env's observation spec is "
                          f"{type(spec).__name__}, not Bounded with finite bounds; turn the "
                          f"option off for this env")
    return bounds


def make_actor(obs_dim: int, action_dim: int, hidden_sizes: Sequence[int] = (64, 64),
               activation: str = "tanh", bound: float = 1.0, *, normalize: bool = False,
               obs_bounds: tuple[torch.Tensor, torch.Tensor] | None = None
               ) -> ProbabilisticActor:
    """A TanhNormal policy on ``[-bound, bound]^action_dim`` reading ``"observation"``.

    Writes ``"loc"``, ``"scale"``, ``"action"`` and ``"action_log_prob"``. Samples under
    ExplorationType.RANDOM, returns ``bound * tanh(loc)`` under DETERMINISTIC. The last layer
    starts near zero (mean action ~0, scale ~1), as in CleanRL. With ``bound > 1`` the env's
    clamp to ``[-1, 1]`` (every env here clamps) makes the faces of the action box reachable
    at a finite ``loc`` (see ``PPOConfig.action_bound``). ``normalize`` puts an
    :class:`ObservationScaler` of ``obs_bounds`` first (placeholder bounds when None: for
    loading saved weights, which carry the real ones).
    """
    net = MLP(in_features=obs_dim, out_features=2 * action_dim, num_cells=list(hidden_sizes),
              activation_class=ACTIVATIONS[activation])
    with torch.no_grad():
        net[-1].weight.mul_(0.01)
        net[-1].bias.zero_()
    layers = [ObservationScaler(obs_dim, obs_bounds)] if normalize else []
    module = DirectWriteModule(nn.Sequential(*layers, net, NormalParamExtractor()),
                               in_keys=["observation"], out_keys=["loc", "scale"])
    return ProbabilisticActor(module, in_keys=["loc", "scale"], out_keys=["action"],
                              distribution_class=TanhNormal,
                              distribution_kwargs={"low": -bound, "high": bound},
                              return_log_prob=True)


def make_value(obs_dim: int, hidden_sizes: Sequence[int] = (64, 64),
               activation: str = "tanh", *, normalize: bool = False,
               obs_bounds: tuple[torch.Tensor, torch.Tensor] | None = None) -> ValueOperator:
    """A state-value network ``"observation"`` -> ``"state_value"`` (``normalize``: as in
    :func:`make_actor`)."""
    net = MLP(in_features=obs_dim, out_features=1, num_cells=list(hidden_sizes),
              activation_class=ACTIVATIONS[activation])
    if normalize:
        net = nn.Sequential(ObservationScaler(obs_dim, obs_bounds), net)
    return DirectWriteValue(net, in_keys=["observation"])


class MinibatchSampler:
    """Minibatch indices of a flat batch of ``n`` transitions, epoch by epoch without
    replacement: the index stream of torchrl's ``ReplayBuffer`` with
    ``SamplerWithoutReplacement`` (``drop_last=False``) over a storage of ``n`` items.

    Like that sampler it draws with ``torch.randperm`` from torch's global RNG, the first
    permutation on first use and the next one when the last minibatch of an epoch is handed
    out (so the global RNG advances at the same points and training stays bit-identical to the
    buffer path).
    """

    def __init__(self, n: int, batch_size: int) -> None:
        self.n, self.batch_size = n, batch_size
        self._pending: torch.Tensor | None = None

    def epoch(self) -> Iterator[torch.Tensor]:
        """The minibatch index tensors of one pass over the batch."""
        perm = self._pending if self._pending is not None else torch.randperm(self.n)
        chunks = perm.split(self.batch_size)
        for i, chunk in enumerate(chunks):
            if i == len(chunks) - 1:
                self._pending = torch.randperm(self.n)
            yield chunk


def make_adam(params, lr: float) -> torch.optim.Adam:
    """Adam as the learners use it: the fused kernel (one call for all parameters)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


class SuccessTracker:
    """Per-batch and rolling success rates of finished training episodes (no Python loops)."""

    def __init__(self, window: int, starts: ExploringStarts | None = None) -> None:
        self.window = window
        self.recent = torch.zeros(0, dtype=torch.bool)
        self.starts = starts
        self._row_own: torch.Tensor | None = None

    def update(self, data: TensorDictBase) -> tuple[float | None, int]:
        """Record the episodes that finished in ``data`` ``[num_envs, T]`` and began at the
        edge's own start states; returns (their success rate, count)."""
        done = data["next", "done"].reshape(data.shape)
        if self.starts is not None:
            done = done & self._own_starts(data)
        outcomes = data["next", "success"].reshape(data.shape)[done].cpu()
        self.recent = torch.cat([self.recent, outcomes])[-self.window:]
        n = int(outcomes.numel())
        return (float(outcomes.float().mean()) if n else None), n

    def _own_starts(self, data: TensorDictBase) -> torch.Tensor:
        """``[N, T]``: whether the episode each step belongs to began at the edge's own start
        states (not at an exploring start); carried across batches per env copy."""
        n, t = data.shape
        first = data["step_count"].reshape(n, t) == 0
        value = torch.ones(n, t, dtype=torch.bool, device=first.device)
        value[first] = ~self.starts.issued_by_pool(data["state"][first]).to(first.device)
        steps = torch.arange(t, device=first.device).expand(n, t)
        last_start = torch.where(first, steps, -1).cummax(dim=1).values
        carried = (self._row_own if self._row_own is not None
                   else torch.ones(n, dtype=torch.bool, device=first.device))
        own = torch.where(last_start >= 0, value.gather(1, last_start.clamp(min=0)),
                          carried[:, None])
        self._row_own = own[:, -1].clone()
        return own

    def clear(self) -> None:
        """Forget the recent window (the per-row episode origins are kept)."""
        self.recent = torch.zeros(0, dtype=torch.bool)

    @property
    def window_rate(self) -> float | None:
        """Success rate of the recent window (None before any episode finished)."""
        return float(self.recent.float().mean()) if self.recent.numel() else None

    def point(self, data: TensorDictBase, env_steps: int, wall_time_s: float) -> CurvePoint:
        """Record ``data``'s finished episodes and return the curve point of this batch."""
        rate, finished = self.update(data)
        return CurvePoint(env_steps, wall_time_s, rate, finished, self.window_rate)

    def reached(self, target: float | None) -> bool:
        """True when a full window of recent episodes has a success rate >= ``target``."""
        return (target is not None and self.recent.numel() >= self.window
                and float(self.recent.float().mean()) >= target)


class PPOLearner(SeededLearner):
    """The :class:`~autospec.trainers.protocol.EdgeLearner` that trains with clipped PPO."""

    def __init__(self, config: PPOConfig | None = None, *, on_batch: OnBatch | None = None) -> None:
        """:param config: the configuration (default: the ``fast`` preset).
        :param on_batch: optional hook called after each collected batch (see ``OnBatch``)."""
        self.config = config or PPOConfig.preset("fast")
        self.on_batch = on_batch

    def build_policy(self, obs_dim: int, action_dim: int,
                     obs_bounds: tuple[torch.Tensor, torch.Tensor] | None = None
                     ) -> ProbabilisticActor:
        """A fresh actor of the architecture :meth:`train` returns (for loading weights)."""
        cfg = self.config
        return make_actor(obs_dim, action_dim, cfg.hidden_sizes, cfg.activation,
                          cfg.action_bound, normalize=cfg.normalize_observations,
                          obs_bounds=obs_bounds)

    def _critic(self, obs_dim: int,
                obs_bounds: tuple[torch.Tensor, torch.Tensor] | None) -> ValueOperator:
        cfg = self.config
        return make_value(obs_dim, cfg.hidden_sizes, cfg.activation,
                          normalize=cfg.normalize_observations, obs_bounds=obs_bounds)

    def _train(self, make_env: MakeEnv, budget: int, generator: torch.Generator,
               init: dict[str, torch.Tensor] | None, device: torch.device) -> TrainResult:
        """PPO (see :meth:`SeededLearner.train`). ``init``: a ``state_dict`` of
        :meth:`build_policy`'s architecture (its observation scaler is replaced by this
        env's); mean and scale are the old edge's, the critic starts fresh, and restarts
        (``restart_after``) draw fresh weights, not ``init``. Stops early when
        ``config.early_stop_success`` is set and the success rate over the last
        ``config.early_stop_window`` training episodes reaches it."""
        cfg, clock = self.config, Clock()
        env = seeded_env(make_env, cfg.num_envs, generator)
        home = env_device(env)                              # where the env's tensors live
        starts = ExploringStarts.install(env, cfg.explore_starts,
                                         cfg.explore_starts_cells_per_dim,
                                         cfg.explore_starts_near_target)
        counts = (VisitCounts(cfg.explore_bonus_cell_side, cfg.explore_bonus)
                  if cfg.explore_bonus else None)
        obs_dim, action_dim = env_dims(env)
        bounds = observation_bounds(env) if cfg.normalize_observations else None
        actor = self.build_policy(obs_dim, action_dim, bounds)
        load_init(actor, init, keep=SCALER_BUFFERS)
        actor = actor.to(device)
        critic = self._critic(obs_dim, bounds).to(device)
        gae = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
        loss_fn = ClipPPOLoss(actor, critic, clip_epsilon=cfg.clip_epsilon,
                              entropy_bonus=cfg.entropy_coeff > 0, entropy_coeff=cfg.entropy_coeff,
                              critic_coeff=cfg.critic_coeff, loss_critic_type="smooth_l1",
                              normalize_advantage=cfg.normalize_advantage, functional=False)
        optim = make_adam(loss_fn.parameters(), cfg.lr)
        fused = FusedClipLoss(loss_fn) if FusedClipLoss.applies_to(loss_fn) else None
        sampler = MinibatchSampler(cfg.frames_per_batch, cfg.minibatch_size)
        n_batches = max(1, math.ceil(budget / cfg.frames_per_batch))
        extension = BudgetExtension(n_batches, cfg.budget_extension)
        collector = make_collector(env, actor, device, frames_per_batch=cfg.frames_per_batch,
                                   total_frames=extension.max_batches * cfg.frames_per_batch)
        tracker, curve = SuccessTracker(cfg.early_stop_window, starts), []
        env_steps, stopped, losses = 0, False, {}
        restarts, last_success, any_success, gave_up = 0, 0, 0, False
        checks, check_steps = [], 0
        hook_stop, update_s, gradient_steps = False, 0.0, 0
        bar = _progress(cfg.progress_bar, n_batches * cfg.frames_per_batch)
        for i, data in enumerate(collector):                # data: [num_envs, T]
            env_steps += data.numel()
            curve.append(tracker.point(data, env_steps, clock.seconds()))
            if starts is not None:
                starts.observe(data)
            if bool(data["next", "success"].any()):
                last_success = any_success = env_steps
            elif cfg.give_up_after and env_steps - any_success >= cfg.give_up_after:
                gave_up = True                              # never succeeds: stop spending
                break
            elif cfg.restart_after and env_steps - last_success >= cfg.restart_after:
                # stuck in a local optimum that never succeeds: fresh weights, same env
                actor.load_state_dict(self.build_policy(obs_dim, action_dim, bounds).state_dict())
                critic.load_state_dict(self._critic(obs_dim, bounds).state_dict())
                optim = make_adam(loss_fn.parameters(), cfg.lr)
                restarts, last_success = restarts + 1, env_steps
            if _report(curve[-1], actor, self.on_batch, bar, clock, home):
                stopped = hook_stop = True                  # the hook asked to stop
                break
            if tracker.reached(cfg.early_stop_from):
                if not cfg.early_stop_check:
                    stopped = True
                    break
                check, _, steps = evaluate_best_mode(on_device(actor, home), make_env,
                                                     cfg.early_stop_check, generator=generator)
                env_steps, check_steps = env_steps + steps, check_steps + steps
                checks.append({"env_steps": env_steps, "p": check.p})
                if check.p >= cfg.early_stop_success:
                    stopped = True
                    break
                tracker.clear()                             # judge the next window afresh
            if cfg.anneal_lr:
                for group in optim.param_groups:
                    group["lr"] = cfg.lr * (1.0 - i / n_batches)
            if counts is not None:
                data["next", "reward"] = data["next", "reward"] + counts.update(
                    data["next", "state"]).unsqueeze(-1)
            data["next", "reward"] = data["next", "reward"] * cfg.reward_scale
            t_update = time.perf_counter()
            if not same_device(device, home):
                data = data.to(device)
            with torch.no_grad():
                gae(data)                                   # "advantage", "value_target"
            flat = data.reshape(-1)
            for _ in range(cfg.num_epochs):
                for index in sampler.epoch():               # one pass without replacement
                    losses = _gradient_step(loss_fn, optim, flat[index], cfg.max_grad_norm,
                                            fused)
                    gradient_steps += 1
            update_s += time.perf_counter() - t_update
            if not extension.go_on(i, tracker.window_rate):
                break                                       # the budget, and no longer rising
        collector.shutdown()
        if bar is not None:
            bar.close()
        return TrainResult(policy=actor.to(home), curve=curve, env_steps=env_steps,
                           wall_time_s=clock.seconds(), stopped_early=stopped,
                           info={"learner": "ppo", "updates": len(curve) - int(stopped or gave_up),
                                 "restarts": restarts, "gave_up": gave_up,
                                 "early_stop_checks": checks, "check_steps": check_steps,
                                 "cells_visited": counts.cells_visited if counts else None,
                                 "last_losses": losses, "stopped_by_hook": hook_stop,
                                 "update_s": update_s, "gradient_steps": gradient_steps,
                                 "extended_batches": max(0, len(curve) - n_batches),
                                 "config": cfg.to_dict()})


class BudgetExtension:
    """When training may go on past its budget of ``batches`` (``PPOConfig.budget_extension``):
    in steps of a quarter of the budget, up to ``fraction`` of it, each taken only while the
    rolling success rate is above zero and above its value one step before."""

    def __init__(self, batches: int, fraction: float) -> None:
        self.batches = batches
        self.step = max(1, batches // 4)
        self.max_batches = batches + int(round(fraction * batches))
        self.rates: dict[int, float] = {}

    def go_on(self, i: int, rate: float | None) -> bool:
        """Whether batch ``i`` (0-based, just collected) is followed by another."""
        done = i + 1
        if done >= self.max_batches:
            return False
        if done < self.batches - self.step:
            return True
        if (self.batches - done) % self.step == 0:
            self.rates[done] = rate if rate is not None else 0.0
        if done < self.batches or (done - self.batches) % self.step:
            return True
        now, before = self.rates[done], self.rates.get(done - self.step, 0.0)
        return now > 0.0 and now > before


class FusedClipLoss:
    """``ClipPPOLoss``'s arithmetic without an entropy bonus, on plain tensors.

    The same operations in the same order as torchrl's loss (``functional=False``, no value
    clipping, no loss mask), so its values and gradients are bit-identical (a test checks),
    without the tensordict clone, gets, sets and diagnostics of each call: a gradient step
    takes 0.7x the time at the learners' minibatch sizes (``learner_levers.json``).
    """

    def __init__(self, loss_fn: ClipPPOLoss) -> None:
        actor, critic = loss_fn.actor_network, loss_fn.critic_network
        self.policy_net = actor.module[0].module           # observation -> (loc, scale)
        self.dist = actor.module[1]                        # the TanhNormal and its bounds
        self.value_net = critic.module                     # observation -> value
        self.clip_low, self.clip_high = loss_fn._clip_bounds      # log(1 -/+ clip_epsilon)
        self.critic_coeff = loss_fn.critic_coeff
        self.normalize_advantage = loss_fn.normalize_advantage

    @staticmethod
    def applies_to(loss_fn: ClipPPOLoss) -> bool:
        """Whether this loss computes what ``loss_fn`` does (the learners' configuration)."""
        return (not loss_fn.entropy_bonus and not loss_fn.clip_value and not loss_fn.functional
                and loss_fn.loss_critic_type == "smooth_l1" and loss_fn.advantage_norm is None)

    def __call__(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        obs = batch.get("observation")
        advantage = batch.get("advantage")
        if self.normalize_advantage and advantage.numel() > 1:
            eps = torch.finfo(torch.float).resolution      # torchrl's _standardize default
            advantage = (advantage - advantage.mean()) / advantage.std().clamp_min(eps)
        loc, scale = self.policy_net(obs)
        dist = self.dist.distribution_class(loc=loc, scale=scale,
                                            **self.dist.distribution_kwargs)
        log_prob = dist.log_prob(batch.get("action"))
        log_weight = (log_prob - batch.get("action_log_prob")).unsqueeze(-1)
        gain1 = log_weight.exp() * advantage
        gain2 = log_weight.clamp(self.clip_low, self.clip_high).exp() * advantage
        gain = torch.stack([gain1, gain2], -1).min(dim=-1).values
        value = self.value_net(obs)
        critic = nn.functional.smooth_l1_loss(batch.get("value_target"), value,
                                              reduction="none")
        return {"loss_objective": (-gain).mean(), "loss_critic": (self.critic_coeff * critic).mean()}


def _gradient_step(loss_fn: ClipPPOLoss, optim: torch.optim.Optimizer, batch: TensorDictBase,
                   max_grad_norm: float, fused: FusedClipLoss | None = None) -> dict[str, float]:
    """One clipped-PPO gradient step on a minibatch (with ``fused`` where given); returns the
    loss terms."""
    loss = fused(batch) if fused is not None else loss_fn(batch)
    total = loss["loss_objective"] + loss["loss_critic"]
    if "loss_entropy" in loss.keys():
        total = total + loss["loss_entropy"]
    optim.zero_grad()
    total.backward()
    nn.utils.clip_grad_norm_(loss_fn.parameters(), max_grad_norm)
    optim.step()
    return {k: float(v.detach()) for k, v in loss.items() if k.startswith("loss_")}


class Clock:
    """Wall time since creation, minus the time handed to :meth:`exclude` (hooks)."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()

    def seconds(self) -> float:
        return time.perf_counter() - self.t0

    def exclude(self, seconds: float) -> None:
        self.t0 += seconds


def _progress(enabled: bool, total: int):
    if not enabled:
        return None
    from tqdm.auto import tqdm
    from autospec.progress import edge_label

    return tqdm(total=total, unit="frames", desc=edge_label(), leave=False)


def _report(point: CurvePoint, policy: TensorDictModule, on_batch: OnBatch | None, bar,
            clock: Clock, home: torch.device) -> bool:
    """Progress bar and the user hook (whose time the clock leaves out; it gets the policy on
    the env's device); True when the hook returned True (asks the learner to stop)."""
    if bar is not None:
        bar.update(point.env_steps - bar.n)
        if point.window_success_rate is not None:
            bar.set_postfix(success=f"{point.window_success_rate:.2f}")
    if on_batch is not None:
        t = time.perf_counter()
        stop = on_batch(point, on_device(policy, home))
        clock.exclude(time.perf_counter() - t)
        return stop is True
    return False
