"""Train one edge of an AutoSpec scenario with your own TorchRL loop.

``autospec.edge_env`` hands out the edge's TorchRL env (the same one the search trains on);
everything else here is plain TorchRL 0.14: ``Collector``, ``GAE``, ``ClipPPOLoss`` and a
``ReplayBuffer``. Success is measured on the episodes each batch finishes, from the edge
task's ``("next", "success")`` flag, and at the end with AutoSpec's batched evaluation.

    python examples/own_torchrl_loop.py --frames 20480
"""

from __future__ import annotations

import argparse

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

import autospec
from autospec.trainers import evaluate


def train_edge(scenario: str = "default", edge: str = "start->MID1", *, frames: int = 20_480,
               num_envs: int = 64, steps_per_batch: int = 16, lr: float = 1e-3,
               seed: int = 0) -> dict:
    """PPO on one edge; returns the success rate of each batch's finished episodes, the
    losses of each batch and the final (deterministic) success probability.

    ``lr = 1e-3``: at 3e-3 this PPO learned the edge and then lost it again on two seeds of
    three (the rooms policy's heading is relative to the way to the target, where one
    heading serves everywhere and large steps overshoot it)."""
    torch.manual_seed(seed)
    torch.set_num_threads(1)                      # small networks: one thread is the fastest
    scenario = autospec.load_scenario(scenario)
    env = autospec.edge_env(scenario, edge, num_envs=num_envs, seed=seed)
    obs_dim = env.observation_spec["observation"].shape[-1]
    act_dim = env.action_spec.shape[-1]

    actor = ProbabilisticActor(
        TensorDictModule(nn.Sequential(MLP(in_features=obs_dim, out_features=2 * act_dim,
                                           num_cells=[64, 64]), NormalParamExtractor()),
                         in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], distribution_class=TanhNormal,
        distribution_kwargs={"low": -1.0, "high": 1.0}, return_log_prob=True)
    critic = ValueOperator(MLP(in_features=obs_dim, out_features=1, num_cells=[64, 64]),
                           in_keys=["observation"])
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=True)
    loss_fn = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=1e-3)
    optim = torch.optim.Adam(loss_fn.parameters(), lr=lr)

    frames_per_batch = num_envs * steps_per_batch
    collector = Collector(env, actor, frames_per_batch=frames_per_batch, total_frames=frames,
                          auto_register_policy_transforms=False)
    buffer = ReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                          sampler=SamplerWithoutReplacement(), batch_size=512)
    success_rates, losses = [], []
    for data in collector:                                    # [num_envs, steps_per_batch]
        done = data["next", "done"]
        if bool(done.any()):                                  # episodes finished in the batch
            success_rates.append(float(data["next", "success"][done].float().mean()))
        with torch.no_grad():
            gae(data)                                         # "advantage", "value_target"
        buffer.extend(data.reshape(-1))
        batch_loss = []
        for _ in range(4):                                    # epochs
            for minibatch in buffer:
                loss = loss_fn(minibatch)
                total = loss["loss_objective"] + loss["loss_critic"] + loss["loss_entropy"]
                optim.zero_grad()
                total.backward()
                nn.utils.clip_grad_norm_(loss_fn.parameters(), 1.0)
                optim.step()
                batch_loss.append(loss["loss_critic"].item())
        losses.append(sum(batch_loss) / len(batch_loss))
    collector.shutdown()

    final = evaluate(actor, lambda n: autospec.edge_env(scenario, edge, num_envs=n), n=200)
    return {"success_rates": success_rates, "critic_losses": losses, "final_p": final.p,
            "final_ci": final.ci}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="default")
    parser.add_argument("--edge", default="start->MID1")
    parser.add_argument("--frames", type=int, default=20_480)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = train_edge(args.scenario, args.edge, frames=args.frames, seed=args.seed)
    rates = out["success_rates"]
    print(f"training success: first batch {rates[0]:.2f}, last batch {rates[-1]:.2f}")
    print(f"evaluation: p = {out['final_p']:.3f} "
          f"[{out['final_ci'][0]:.2f}, {out['final_ci'][1]:.2f}]")


if __name__ == "__main__":
    main()
