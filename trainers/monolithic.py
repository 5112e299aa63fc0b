"""The paper's "DRL" baseline: one PPO agent trained on the WHOLE task, no graph decomposition.

The agent sees the task through a *product* construction
(:func:`~autospec.envs.spec_monitor.make_task_env`): the
:class:`~autospec.envs.spec_monitor.SpecMonitor` transform runs the specification's abstract
graph alongside the base env and appends its progress to the observation, with a shaped reward
for the stages reached.

:func:`train_monolithic` reuses :class:`~autospec.trainers.ppo.PPOLearner` on the task env;
:func:`evaluate_monolithic` judges one batched rollout by the ORIGINAL specification's
semantics (:func:`~autospec.specs.semantics.spec_satisfies`), not by the monitor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from autospec.envs.spec_monitor import MonitorReward, default_reward, make_task_env
from autospec.specs.graph import AbstractGraph
from autospec.specs.semantics import spec_satisfies
from autospec.specs.spec import Spec

from .config import PPOConfig
from .evaluate import rollouts_in_rounds, wilson_interval
from .ppo import PPOLearner
from .protocol import TrainResult, copies_per_call, seeded_env, seeded_torch

__all__ = ["monolithic_config", "train_monolithic", "MonolithicEval", "evaluate_monolithic"]

MakeBaseEnv = Callable[[int], EnvBase]


# ---------------------------------------------------------------------------------- train
def monolithic_config(config: PPOConfig) -> PPOConfig:
    """The PPO settings the monolithic agent trains with: ``config`` without the edge
    heuristics ``restart_after``/``give_up_after`` (whole-task successes come long after a
    dense progress reward starts paying: they would throw the progress away) and without
    ``normalize_observations`` (the task env's monitor features are unbounded)."""
    return config.replace(restart_after=0, give_up_after=0, normalize_observations=False)


def train_monolithic(make_base_env: MakeBaseEnv, graph: AbstractGraph, horizon: int,
                     config: PPOConfig, budget: int, generator: torch.Generator,
                     reward: MonitorReward | None = None) -> TrainResult:
    """Train one PPO agent on the whole task (``make_task_env`` over ``make_base_env(n)``).

    :param make_base_env: ``n -> base env`` with ``n`` copies and the task's start distribution.
    :param graph: the task's abstract graph.
    :param horizon: steps per episode.
    :param config: PPO settings (:class:`~autospec.trainers.config.PPOConfig`), as
        :func:`monolithic_config` adapts them.
    :param budget: env frames (rounded up to whole PPO batches by the learner).
    :param generator: the only source of randomness.
    :param reward: reward weights (default: :func:`default_reward`).
    """
    if reward is None:
        probe = make_base_env(1)
        reward = default_reward(probe, horizon)
        probe.close()
    learner = PPOLearner(monolithic_config(config))
    result = learner.train(lambda n: make_task_env(make_base_env(n), graph, horizon, reward),
                           budget, generator)
    result.info["monolithic"] = {"horizon": horizon, "vertices": len(graph.vertices),
                                 "edges": len(graph.edges), "reward": asdict(reward)}
    return result


# ---------------------------------------------------------------------------------- evaluate
@dataclass
class MonolithicEval:
    """End-to-end evaluation of the monolithic policy, judged by the ORIGINAL specification."""

    success_probability: float
    success_ci95: tuple[float, float]
    episodes: int
    env_steps: int
    """every simulated env step, ``n * horizon`` (masked steps after an episode ended included)"""
    valid_steps: int
    """steps inside episodes"""
    states: torch.Tensor
    """``[n, T + 1, D]`` trajectories (start state first); ``mask`` marks the valid prefix"""
    mask: torch.Tensor
    """``[n, T + 1]`` bool, valid states of each episode"""
    success: torch.Tensor
    """``[n]`` bool: the episode satisfies the original specification"""
    monitor_success: torch.Tensor
    """``[n]`` bool: the monitor's verdict at the end of the episode (must equal ``success``)"""
    lengths: torch.Tensor = field(default_factory=lambda: torch.zeros(0, dtype=torch.long))
    """``[n]`` steps per episode"""

    @property
    def monitor_disagreements(self) -> int:
        """Episodes where the monitor and the specification's semantics disagree (must be 0)."""
        return int((self.success != self.monitor_success).sum())

    def summary(self) -> dict:
        """JSON-ready numbers."""
        return {"success_probability": self.success_probability,
                "success_ci95": list(self.success_ci95), "episodes": self.episodes,
                "env_steps": self.env_steps, "valid_steps": self.valid_steps,
                "monitor_disagreements": self.monitor_disagreements}


def evaluate_monolithic(policy: TensorDictModule, make_base_env: MakeBaseEnv,
                        graph: AbstractGraph, spec: Spec, horizon: int, n: int,
                        generator: torch.Generator, *, deterministic: bool = True
                        ) -> MonolithicEval:
    """``n`` episodes of ``policy`` on the task env in ONE batched rollout of ``horizon`` steps.

    Each episode is the one that starts at ``t = 0`` in its env copy; it ends at its first
    ``done`` (success, violation or the horizon). Its states ``s_0 .. s_k`` are judged by
    ``spec_satisfies(spec, states, mask)`` — the original specification, not the monitor.

    :param policy: ``"observation" -> "action"`` (trained on :func:`make_task_env`).
    :param graph: the graph the policy's monitor runs (``compile_graph(spec)`` for the baseline).
    :param spec: the ORIGINAL specification.
    :param generator: seeds the env and torch's RNG (inside ``fork_rng``).
    """
    if n < 1:
        raise ValueError(f"evaluate_monolithic needs n >= 1 episodes, got {n}")
    env = seeded_env(lambda k: make_task_env(make_base_env(k), graph, horizon),
                     copies_per_call(make_base_env, n), generator)
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with seeded_torch(generator), set_exploration_type(mode), torch.no_grad():
        rollout = rollouts_in_rounds(env, policy, n, horizon)
    env.close()
    done = rollout["next", "done"].squeeze(-1)                       # [n, T]
    step_valid = (done.cumsum(1) - done.long()) == 0                 # up to the first done
    lengths = step_valid.sum(1)
    states = torch.cat([rollout["state"][:, :1], rollout["next", "state"]], dim=1)
    mask = torch.cat([torch.ones(n, 1, dtype=torch.bool), step_valid], dim=1)
    ok = spec_satisfies(spec, states, mask)
    last = (lengths - 1).clamp(min=0)
    monitor_ok = rollout["next", "success"].squeeze(-1)[torch.arange(n), last]
    k = int(ok.sum())
    return MonolithicEval(k / n, wilson_interval(k, n), n, int(done.numel()),
                          int(step_valid.sum()), states, mask, ok, monitor_ok, lengths)
