"""The PPO update's speed levers, one at a time: interleaved A/B timings in one process.

    python -m benchmarks.bench_learner_levers [--rounds 30] [--out FILE]

On one real batch of the ``fast`` preset's 9-rooms edge (R00 -> R01, horizon 60; GAE done),
each lever is timed against its alternative, the variants taking turns round after round
(so load from other processes on a shared machine hits them alike). Reported: the median
microseconds per call of each variant and the ratio to the first (the old way):

* ``sample``: one minibatch from a ``ReplayBuffer`` (``LazyTensorStorage`` +
  ``SamplerWithoutReplacement``) vs indexing the flat batch with a permutation slice;
* ``write``: the critic's forward with ``ValueOperator`` (``from_any`` per output) vs
  :class:`~autospec.trainers.ppo.DirectWriteValue` (the actor inside ``ProbabilisticActor``
  is written by its sequence, without ``from_any``);
* ``adam``: ``Adam.step`` for-loop (torch's CPU default) vs ``foreach=True`` vs ``fused=True``;
* ``step``: a whole gradient step (``ClipPPOLoss`` forward, backward, clip, Adam) at the
  ``fast`` (512) and ``paper`` (64) minibatch sizes, old parts vs new parts (buffer
  sampling, ``from_any`` writes, for-loop Adam, ``ClipPPOLoss`` vs index sampling, direct
  writes, fused Adam, the fused loss);
* ``loss``: ``ClipPPOLoss`` forward + backward vs :class:`~autospec.trainers.ppo.FusedClipLoss`,
  the same arithmetic on plain tensors (bit-identical; adopted);
* ``ceiling``: where ``fast``'s frames per second are bounded. One batch costs its update
  (GAE and the 16 gradient steps, as the learner runs them) plus its collection: the
  collector on the real edge env, and on TorchRL's floor (:class:`benchmarks.bench_envs.
  TrivialEnv`: the same keys and ``N``, a step that computes nothing) with the same actor.
  ``frames_per_s`` turns each sum into frames per second: the update alone is what no faster
  env or collector can beat.

``torch.set_num_threads(1)`` throughout (the learners' setting).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.modules import ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from autospec.trainers import PPOConfig
from autospec.trainers.ppo import (FusedClipLoss, MinibatchSampler, _gradient_step, make_actor,
                                   make_adam, make_value)
from autospec.trainers.protocol import env_dims, make_collector

from .bench_envs import TrivialEnv
from .bench_ppo import rooms_edge

DEFAULT_OUT = Path(__file__).resolve().parent / "results" / "learner_levers.json"


def interleaved(variants: dict[str, Callable[[], object]], rounds: int,
                calls: int) -> dict[str, float]:
    """Median microseconds per call of each variant; variants take turns every round."""
    for fn in variants.values():                    # warm-up
        fn()
    times: dict[str, list[float]] = {k: [] for k in variants}
    for _ in range(rounds):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            times[name].append((time.perf_counter() - t0) / calls * 1e6)
    return {k: statistics.median(v) for k, v in times.items()}


def _batch(cfg: PPOConfig):
    """One collected batch of ``cfg`` on the edge, with GAE's keys, flat."""
    make_env, _ = rooms_edge((0, 1), 60)
    env = make_env(cfg.num_envs)
    obs_dim, action_dim = env_dims(env)
    actor = make_actor(obs_dim, action_dim)
    critic = make_value(obs_dim)
    collector = make_collector(env, actor, torch.device("cpu"),
                               frames_per_batch=cfg.frames_per_batch,
                               total_frames=cfg.frames_per_batch)
    data = next(iter(collector))
    collector.shutdown()
    with torch.no_grad():
        GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic,
            average_gae=False)(data)
    return data.reshape(-1), actor, critic, obs_dim, action_dim


def _loss(actor, critic) -> ClipPPOLoss:
    return ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_bonus=False,
                       critic_coeff=0.5, loss_critic_type="smooth_l1",
                       normalize_advantage=True, functional=False)


def _old_actor(obs_dim: int, action_dim: int):
    """The actor with plain ``TensorDictModule`` writes (weights equal to ``make_actor``'s)."""
    new = make_actor(obs_dim, action_dim)
    inner = new.module[0]
    new.module[0] = TensorDictModule(inner.module, in_keys=inner.in_keys,
                                     out_keys=inner.out_keys)
    return new


def run(rounds: int) -> dict[str, dict[str, float]]:
    cfg = PPOConfig.preset("fast")
    flat, actor, critic, obs_dim, action_dim = _batch(cfg)
    n, out = flat.shape[0], {}

    buffer = ReplayBuffer(storage=LazyTensorStorage(n), sampler=SamplerWithoutReplacement(),
                          batch_size=cfg.minibatch_size)
    buffer.extend(flat)
    sampler = MinibatchSampler(n, cfg.minibatch_size)
    indices = iter(())

    def index_sample():
        nonlocal indices
        index = next(indices, None)
        if index is None:
            indices = sampler.epoch()
            index = next(indices)
        return flat[index]

    out["sample"] = interleaved({"replay_buffer": buffer.sample, "index": index_sample},
                                rounds, 50)

    mb = flat[:cfg.minibatch_size].select("observation").clone()
    value_net = critic.module
    plain_critic = ValueOperator(value_net, in_keys=["observation"])
    with torch.no_grad():
        out["write"] = interleaved({"value_operator": lambda: plain_critic(mb.clone()),
                                    "direct_write": lambda: critic(mb.clone())}, rounds, 50)

    nets = {k: nn.Sequential(nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(),
                             nn.Linear(64, 4)) for k in ("default", "foreach", "fused")}
    opts = {"default": torch.optim.Adam(nets["default"].parameters(), lr=1e-3),
            "foreach": torch.optim.Adam(nets["foreach"].parameters(), lr=1e-3, foreach=True),
            "fused": torch.optim.Adam(nets["fused"].parameters(), lr=1e-3, fused=True)}
    for k, net in nets.items():                     # both actor and critic: twice the params
        for p in net.parameters():
            p.grad = torch.randn_like(p)
    out["adam"] = interleaved({k: o.step for k, o in opts.items()}, rounds, 50)

    for size in (cfg.minibatch_size, 64):
        variants = {}
        for name, fused in (("old", False), ("new", True)):
            a, c = make_actor(obs_dim, action_dim), make_value(obs_dim)
            if name == "old":
                a, c = _old_actor(obs_dim, action_dim), ValueOperator(c.module, ["observation"])
            loss_fn = _loss(a, c)
            opt = torch.optim.Adam(loss_fn.parameters(), lr=1e-3, fused=fused)
            if name == "old":
                buf = ReplayBuffer(storage=LazyTensorStorage(n),
                                   sampler=SamplerWithoutReplacement(), batch_size=size)
                buf.extend(flat)
                variants[name] = (lambda lf=loss_fn, o=opt, b=buf:
                                  _gradient_step(lf, o, b.sample(), 0.5))
            else:
                s = MinibatchSampler(n, size)
                state = {"it": iter(())}

                def step(lf=loss_fn, o=opt, s=s, state=state):
                    index = next(state["it"], None)
                    if index is None:
                        state["it"] = s.epoch()
                        index = next(state["it"])
                    return _gradient_step(lf, o, flat[index], 0.5, FusedClipLoss(lf))
                variants[name] = step
        out[f"step_{size}"] = interleaved(variants, rounds, 10)
    out[f"loss_{cfg.minibatch_size}"] = _loss_lever(flat[:cfg.minibatch_size], obs_dim,
                                                    action_dim, rounds)
    return out


def _loss_lever(mb, obs_dim: int, action_dim: int, rounds: int) -> dict[str, float]:
    """Forward + backward of ``ClipPPOLoss`` against
    :class:`~autospec.trainers.ppo.FusedClipLoss` (the same arithmetic on plain tensors,
    bit-identical; what the learner uses)."""
    actor, critic = make_actor(obs_dim, action_dim), make_value(obs_dim)
    loss_fn = _loss(actor, critic)
    fused = FusedClipLoss(loss_fn)

    def torchrl_loss() -> None:
        loss = loss_fn(mb)
        (loss["loss_objective"] + loss["loss_critic"]).backward()

    def fused_loss() -> None:
        loss = fused(mb)
        (loss["loss_objective"] + loss["loss_critic"]).backward()

    return interleaved({"clip_ppo_loss": torchrl_loss, "fused": fused_loss}, rounds, 10)


def ceiling(rounds: int) -> dict[str, dict[str, float]]:
    """Microseconds per ``fast`` batch of its update and of its collection (real edge env,
    TorchRL's trivial env), and the frames per second each sum allows."""
    cfg = PPOConfig.preset("fast")
    make_env, _ = rooms_edge((0, 1), 60)
    flat, actor, critic, obs_dim, action_dim = _batch(cfg)
    loss_fn = _loss(actor, critic)
    opt = make_adam(loss_fn.parameters(), cfg.lr)
    fused, sampler = FusedClipLoss(loss_fn), MinibatchSampler(flat.shape[0], cfg.minibatch_size)
    gae = GAE(gamma=cfg.gamma, lmbda=cfg.gae_lambda, value_network=critic, average_gae=False)
    data = flat.reshape(cfg.num_envs, -1)

    def update() -> None:
        with torch.no_grad():
            gae(data)
        batch = data.reshape(-1)
        for _ in range(cfg.num_epochs):
            for index in sampler.epoch():
                _gradient_step(loss_fn, opt, batch[index], cfg.max_grad_norm, fused)

    collectors = {name: make_collector(env, actor, torch.device("cpu"),
                                       frames_per_batch=cfg.frames_per_batch, total_frames=-1)
                  for name, env in (("collect_edge", make_env(cfg.num_envs)),
                                    ("collect_trivial", TrivialEnv(cfg.num_envs, obs_dim)))}
    iters = {name: iter(c) for name, c in collectors.items()}
    timings = interleaved({"update": update,
                           **{name: (lambda it=it: next(it)) for name, it in iters.items()}},
                          rounds, 1)
    for c in collectors.values():
        c.shutdown()
    frames = cfg.frames_per_batch
    us = timings["update"]
    allowed = {"update_only": frames / (us * 1e-6),
               "update_and_trivial_env": frames / ((us + timings["collect_trivial"]) * 1e-6),
               "update_and_edge_env": frames / ((us + timings["collect_edge"]) * 1e-6)}
    return {"us_per_batch": timings, "frames_per_s": allowed}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=30)
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    load_before = os.getloadavg()[0]
    levers = run(args.rounds)
    bounds = ceiling(args.rounds)
    for name, times in levers.items():
        first = next(iter(times.values()))
        cells = ", ".join(f"{k} {v:.0f} µs ({v / first:.2f}x)" for k, v in times.items())
        print(f"{name:>10}: {cells}")
    print("   ceiling: " + ", ".join(f"{k} {v:.0f} µs" for k, v in bounds["us_per_batch"].items())
          + " per batch of 2048 frames; frames/s allowed: "
          + ", ".join(f"{k} {v:,.0f}" for k, v in bounds["frames_per_s"].items()))
    result = {"threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
              "machine": platform.machine(), "torch": torch.__version__,
              "load_average_1min": {"before": load_before, "after": os.getloadavg()[0]},
              "rounds": args.rounds, "median_us_per_call": levers, "ceiling": bounds}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
