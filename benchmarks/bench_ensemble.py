"""What learning K edges at once as a stacked ensemble could gain: the measured ceiling.

    python -m benchmarks.bench_ensemble [--rounds 15] [--ks 1,2,4,8] [--out FILE]

Batched edge learning trains K edge policies in one process: their K gradient steps become
one ``torch.func.vmap`` call over stacked parameters (``stack_module_state`` +
``functional_call``, one fused Adam over the stacked tensors, per-member gradient clipping),
and their K policy forwards one vmapped forward, while each member still steps its own edge
env (its own start states, target and reward). Its premise is that small MLPs are
launch-bound, so K members would cost little more than one. This script measures that
premise on one real batch of the ``fast`` preset's 9-rooms edge (R00 -> R01), with the parts
of a PPO batch timed in turns (interleaved rounds), ``torch.set_num_threads(1)``:

* ``update``: K sequential gradient steps as the learner takes them
  (:class:`~autospec.trainers.ppo.FusedClipLoss`, clipping, fused Adam) against one vmapped
  step of K members (the same arithmetic; TanhNormal's log-density written out), at the
  ``fast`` (512) and ``paper`` (64) minibatch sizes;
* ``policy``: K policy forwards on 256 observations against one vmapped forward;
* ``env``: one ``step_and_maybe_reset`` of a 256-copy edge env (each member needs its own).

From these it derives the time per edge of one ``fast`` batch (8 env steps of 256 copies,
16 gradient steps of 512) for the learner as it is and for a K-member ensemble, and their
ratio: the most an ensemble can gain per core. The search's pool already runs one learner
per core, so that ratio is also the ceiling of an ensemble's edges per minute over the pool
(which the issue asks to be >= 3). Saves ``benchmarks/results/ensemble.json``.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import platform
from pathlib import Path

import torch
from torch import nn
from torch.func import functional_call, stack_module_state, vmap

from autospec.trainers import PPOConfig
from autospec.trainers.ppo import FusedClipLoss, _gradient_step, make_actor, make_adam, make_value

from .bench_learner_levers import _batch, _loss, interleaved
from .bench_ppo import rooms_edge

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "ensemble.json"
_LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)


class StackedMembers:
    """K actor and critic networks as stacked parameters, with one vmapped gradient step."""

    def __init__(self, k: int, obs_dim: int, action_dim: int, lr: float,
                 max_grad_norm: float) -> None:
        actors = [make_actor(obs_dim, action_dim).module[0].module for _ in range(k)]
        critics = [make_value(obs_dim).module for _ in range(k)]
        self.actor_params, self.actor_buffers = stack_module_state(actors)
        self.critic_params, self.critic_buffers = stack_module_state(critics)
        self.actor_base = copy.deepcopy(actors[0]).to("meta")
        self.critic_base = copy.deepcopy(critics[0]).to("meta")
        self.leaves = [*self.actor_params.values(), *self.critic_params.values()]
        self.optim = make_adam(self.leaves, lr)
        self.max_grad_norm = max_grad_norm
        self.clip_low, self.clip_high = math.log1p(-0.2), math.log1p(0.2)

    def policy(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(loc, scale)`` of every member on its own observations ``[K, n, obs_dim]``."""
        return vmap(self._policy)(self.actor_params, self.actor_buffers, obs)

    def _policy(self, params, buffers, obs):
        return functional_call(self.actor_base, (params, buffers), (obs,))

    def _member_loss(self, pa, ba, pc, bc, obs, action, old_log_prob, advantage, target):
        advantage = (advantage - advantage.mean()) / advantage.std().clamp_min(1e-6)
        loc, scale = self._policy(pa, ba, obs)
        pre = torch.atanh(action.clamp(-1 + 1e-6, 1 - 1e-6))
        log_prob = (-0.5 * ((pre - loc) / scale) ** 2 - scale.log() - _LOG_SQRT_2PI
                    - torch.log1p(-action.square() + 1e-6)).sum(-1)
        log_weight = (log_prob - old_log_prob).unsqueeze(-1)
        gain = torch.minimum(log_weight.exp() * advantage,
                             log_weight.clamp(self.clip_low, self.clip_high).exp() * advantage)
        value = functional_call(self.critic_base, (pc, bc), (obs,))
        critic = nn.functional.smooth_l1_loss(target, value, reduction="none")
        return (-gain).mean() + (0.5 * critic).mean()

    def step(self, batch: dict[str, torch.Tensor]) -> None:
        """One gradient step of every member on its own minibatch (tensors ``[K, m, ...]``)."""
        losses = vmap(self._member_loss)(self.actor_params, self.actor_buffers,
                                         self.critic_params, self.critic_buffers,
                                         batch["observation"], batch["action"],
                                         batch["action_log_prob"], batch["advantage"],
                                         batch["value_target"])
        self.optim.zero_grad()
        losses.sum().backward()                      # members share no parameter
        with torch.no_grad():                       # clip each member's gradient norm
            norms = torch.stack([g.grad.flatten(1).pow(2).sum(1) for g in self.leaves]).sum(0)
            scale = (self.max_grad_norm / (norms.sqrt() + 1e-6)).clamp(max=1.0)
            for leaf in self.leaves:
                leaf.grad.mul_(scale.view(-1, *[1] * (leaf.dim() - 1)))
        self.optim.step()


def _minibatches(flat, k: int, size: int) -> dict[str, torch.Tensor]:
    """K minibatches of ``size`` from the batch (one per member), stacked ``[K, size, ...]``."""
    keys = ("observation", "action", "action_log_prob", "advantage", "value_target")
    picks = [torch.randperm(flat.shape[0])[:size] for _ in range(k)]
    return {key: torch.stack([flat[key][p] for p in picks]) for key in keys}


def run(ks: list[int], rounds: int) -> dict:
    cfg = PPOConfig.preset("fast")
    flat, actor, critic, obs_dim, action_dim = _batch(cfg)
    loss_fn = _loss(actor, critic)
    fused, optim = FusedClipLoss(loss_fn), make_adam(loss_fn.parameters(), cfg.lr)
    out: dict = {"update": {}, "policy": {}, "env": {}}
    for size in (cfg.minibatch_size, 64):
        mb = flat[:size]
        single = interleaved({"one": lambda: _gradient_step(loss_fn, optim, mb, 0.5, fused)},
                             rounds, 10)["one"]
        for k in ks:
            members = StackedMembers(k, obs_dim, action_dim, cfg.lr, cfg.max_grad_norm)
            stacked = _minibatches(flat, k, size)
            out["update"][f"{size}_K{k}"] = {
                "sequential_us": single * k,
                "vmapped_us": interleaved({"v": lambda: members.step(stacked)}, rounds, 10)["v"]}
    obs = flat["observation"][:cfg.num_envs]
    net = actor.module[0].module
    with torch.no_grad():
        one = interleaved({"one": lambda: net(obs)}, rounds, 50)["one"]
        for k in ks:
            members = StackedMembers(k, obs_dim, action_dim, cfg.lr, cfg.max_grad_norm)
            many = obs.expand(k, *obs.shape).contiguous()
            out["policy"][f"K{k}"] = {
                "sequential_us": one * k,
                "vmapped_us": interleaved({"v": lambda: members.policy(many)}, rounds, 50)["v"]}
    make_env, _ = rooms_edge((0, 1), 60)
    env = make_env(cfg.num_envs)
    td = env.reset()

    def env_step():
        nonlocal td
        td["action"] = torch.rand(cfg.num_envs, action_dim) * 2 - 1
        _, td = env.step_and_maybe_reset(td)

    out["env"]["step_and_maybe_reset_us"] = interleaved({"e": env_step}, rounds, 20)["e"]
    out["ceiling"] = _ceiling(out, cfg, ks)
    return out


def _ceiling(out: dict, cfg: PPOConfig, ks: list[int]) -> dict[str, float]:
    """Per-edge time of one ``fast`` batch, learner vs K-member ensemble: their ratio per K."""
    steps = cfg.frames_per_batch // cfg.num_envs
    grads = cfg.num_epochs * math.ceil(cfg.frames_per_batch / cfg.minibatch_size)
    env_us = out["env"]["step_and_maybe_reset_us"]
    size = cfg.minibatch_size
    single = (steps * (env_us + out["policy"]["K1"]["sequential_us"])
              + grads * out["update"][f"{size}_K1"]["sequential_us"])
    ratios = {}
    for k in ks:
        ensemble = (steps * (k * env_us + out["policy"][f"K{k}"]["vmapped_us"])
                    + grads * out["update"][f"{size}_K{k}"]["vmapped_us"]) / k
        ratios[f"K{k}"] = single / ensemble
    return ratios


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--ks", default="1,2,4,8", help="ensemble sizes, comma-separated")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    ks = [int(k) for k in args.ks.split(",")]
    if 1 not in ks:
        ks = [1, *ks]
    result = run(ks, args.rounds)
    for name, rows in result["update"].items():
        print(f"update mb {name}: sequential {rows['sequential_us']:.0f} µs, "
              f"vmapped {rows['vmapped_us']:.0f} µs ({rows['sequential_us'] / rows['vmapped_us']:.2f}x)")
    for name, rows in result["policy"].items():
        print(f"policy {name}: sequential {rows['sequential_us']:.0f} µs, "
              f"vmapped {rows['vmapped_us']:.0f} µs")
    print(f"env step_and_maybe_reset (256 copies): {result['env']['step_and_maybe_reset_us']:.0f} µs")
    print("per-edge speed-up of a K-member ensemble over one learner (the ceiling per core): "
          + ", ".join(f"{k} {v:.2f}x" for k, v in result["ceiling"].items()))
    summary = {"threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
               "machine": platform.machine(), "torch": torch.__version__,
               "load_average_1min": os.getloadavg()[0], "rounds": args.rounds, **result}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(summary, indent=1))
    return summary


if __name__ == "__main__":
    main()
