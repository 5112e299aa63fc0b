"""Soft actor-critic for one edge task: a second learner of the same protocol as PPO.

torchrl's ``SACLoss`` (two Q networks, learned temperature, no state-value net), ``SoftUpdate``
targets, a ``Collector`` over the batched edge env (uniform random actions for the first
``init_random_frames``) and a ``ReplayBuffer`` over ``LazyTensorStorage``. The policy is the
same TanhNormal actor as PPO's (:func:`~autospec.trainers.ppo.make_actor`), so weights,
evaluation and composition work the same way.
"""

from __future__ import annotations

import math

import torch
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.modules import MLP, ProbabilisticActor, ValueOperator
from torchrl.objectives import SACLoss, SoftUpdate

from .config import SACConfig
from .ppo import ACTIVATIONS, Clock, SuccessTracker, _progress, _report, make_actor
from .protocol import (MakeEnv, OnBatch, SeededLearner, TrainResult, env_device, env_dims,
                       load_init, make_collector, seeded_env)

__all__ = ["SACLearner", "make_qvalue"]


def make_qvalue(obs_dim: int, action_dim: int, hidden_sizes: tuple[int, ...] = (64, 64),
                activation: str = "relu") -> ValueOperator:
    """``("observation", "action")`` -> ``"state_action_value"``."""
    net = MLP(in_features=obs_dim + action_dim, out_features=1, num_cells=list(hidden_sizes),
              activation_class=ACTIVATIONS[activation])
    return ValueOperator(net, in_keys=["observation", "action"])


class SACLearner(SeededLearner):
    """The :class:`~autospec.trainers.protocol.EdgeLearner` that trains with SAC."""

    def __init__(self, config: SACConfig | None = None, *, on_batch: OnBatch | None = None) -> None:
        """:param config: the configuration (default: ``SACConfig()``).
        :param on_batch: optional hook called after each collected batch (see ``OnBatch``)."""
        self.config = config or SACConfig()
        self.on_batch = on_batch

    def build_policy(self, obs_dim: int, action_dim: int) -> ProbabilisticActor:
        """A fresh actor of the architecture :meth:`train` returns (for loading weights)."""
        return make_actor(obs_dim, action_dim, self.config.hidden_sizes, self.config.activation)

    def _train(self, make_env: MakeEnv, budget: int, generator: torch.Generator,
               init: dict[str, torch.Tensor] | None, device: torch.device) -> TrainResult:
        """SAC (see :meth:`SeededLearner.train`); ``init`` warm-starts the actor, the Q
        networks start fresh."""
        cfg, clock = self.config, Clock()
        env = seeded_env(make_env, cfg.num_envs, generator)
        home = env_device(env)                              # where the env's tensors live
        obs_dim, action_dim = env_dims(env)
        actor = self.build_policy(obs_dim, action_dim)
        load_init(actor, init)
        actor = actor.to(device)
        qvalue = make_qvalue(obs_dim, action_dim, cfg.hidden_sizes, cfg.activation).to(device)
        loss_fn = SACLoss(actor, qvalue, num_qvalue_nets=2, loss_function="l2",
                          alpha_init=cfg.alpha_init, target_entropy=-float(action_dim))
        loss_fn.make_value_estimator(gamma=cfg.gamma)
        target_update = SoftUpdate(loss_fn, tau=cfg.tau)
        optim = torch.optim.Adam(loss_fn.parameters(), lr=cfg.lr)
        buffer = ReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size, device=device),
                              batch_size=cfg.batch_size)
        n_batches = max(1, math.ceil(budget / cfg.frames_per_batch))
        collector = make_collector(env, actor, device, frames_per_batch=cfg.frames_per_batch,
                                   total_frames=n_batches * cfg.frames_per_batch,
                                   init_random_frames=cfg.init_random_frames)
        grad_steps = max(1, round(cfg.utd_ratio * cfg.frames_per_batch))
        tracker, curve = SuccessTracker(cfg.early_stop_window), []
        env_steps, stopped, losses = 0, False, {}
        bar = _progress(cfg.progress_bar, n_batches * cfg.frames_per_batch)
        for data in collector:
            env_steps += data.numel()
            curve.append(tracker.point(data, env_steps, clock.seconds()))
            _report(curve[-1], actor, self.on_batch, bar, clock, home)
            if tracker.reached(cfg.early_stop_success):
                stopped = True
                break
            data["next", "reward"] = data["next", "reward"] * cfg.reward_scale
            buffer.extend(data.reshape(-1))          # the storage moves it to its device
            if env_steps < cfg.init_random_frames:
                continue
            for _ in range(grad_steps):
                loss = loss_fn(buffer.sample())
                total = loss["loss_actor"] + loss["loss_qvalue"] + loss["loss_alpha"]
                optim.zero_grad()
                total.backward()
                optim.step()
                target_update.step()
            losses = {k: float(v.detach()) for k, v in loss.items() if k.startswith("loss_")}
        collector.shutdown()
        if bar is not None:
            bar.close()
        return TrainResult(policy=actor.to(home), curve=curve, env_steps=env_steps,
                           wall_time_s=clock.seconds(), stopped_early=stopped,
                           info={"learner": "sac", "last_losses": losses,
                                 "config": cfg.to_dict()})
