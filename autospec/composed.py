"""The composed (hierarchical) policy: follow a path of the abstract graph, one edge policy
per stage, switching to the next stage as soon as the current target region is reached.

It is stateful: it remembers each copy's current stage between calls. Call ``reset()`` before
a new batch of episodes (``evaluate_composed`` does). Rows that have completed the path act
with the zero action.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase

from autospec.envs.edge_task import TargetFeatures
from autospec.envs.geodesic import GeodesicField
from autospec.specs import Region

__all__ = ["Stage", "ComposedPolicy"]


@dataclass(frozen=True, eq=False)
class Stage:
    """One edge of the path: its policy, the target region that ends it and the task features
    its policy observes (the edge env's, :class:`TargetFeatures`)."""

    policy: TensorDictModule
    target: Region
    features: TargetFeatures

    @staticmethod
    def of(policy: TensorDictModule, target: Region, state_dim: int,
           field: GeodesicField | None = None) -> "Stage":
        return Stage(policy, target, TargetFeatures.of(target, state_dim, field))


class ComposedPolicy(TensorDictModuleBase):
    """Maps ``"state"``/``"observation"`` to ``"action"`` (and ``"stage"``) along a path."""

    def __init__(self, stages: list[Stage], action_dim: int) -> None:
        super().__init__()
        if not stages:
            raise ValueError("ComposedPolicy needs at least one stage")
        self.stages = stages
        self.policies = torch.nn.ModuleList([s.policy for s in stages])
        self.action_dim = action_dim
        self.in_keys = ["state", "observation"]
        self.out_keys = ["action", "stage"]
        self._stage: torch.Tensor | None = None

    def reset(self) -> None:
        """Forget every copy's stage (the next call starts all copies at stage 0)."""
        self._stage = None

    @torch.no_grad()
    def _advance(self, state: torch.Tensor) -> torch.Tensor:
        n, k = state.shape[0], len(self.stages)
        if self._stage is None or self._stage.shape[0] != n:
            self._stage = torch.zeros(n, dtype=torch.long)
        inside = torch.stack([s.target.contains(state) for s in self.stages], dim=1)  # [n, k]
        inside = torch.cat([inside, torch.zeros(n, 1, dtype=torch.bool)], dim=1)
        stage = self._stage
        for _ in range(k):  # a state may sit in several consecutive targets at once
            stage = stage + inside.gather(1, stage[:, None]).squeeze(1).long()
        self._stage = stage
        return stage

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        state, obs = tensordict["state"], tensordict["observation"]
        stage = self._advance(state)
        action = torch.zeros(*state.shape[:-1], self.action_dim, dtype=obs.dtype)
        for j, s in enumerate(self.stages):
            rows = stage == j
            if not rows.any():
                continue
            feats = s.features(state[rows]).to(obs.dtype)
            sub = TensorDict({"observation": torch.cat((obs[rows], feats), dim=-1)},
                             batch_size=[int(rows.sum())])
            action[rows] = s.policy(sub)["action"].to(action.dtype)
        tensordict.set("action", action)
        tensordict.set("stage", stage.clone())
        return tensordict


@dataclass
class ComposedResult:
    """End-to-end evaluation of a composed policy, judged against the ORIGINAL specification."""

    success_probability: float
    success_ci95: tuple[float, float]
    episodes: int
    env_steps: int
    path_satisfied: int
    """trajectories that satisfy the (possibly refined) graph along the chosen path"""
    soundness_violations: int
    """trajectories that satisfy the refined path but NOT the original specification (must be 0)"""
    states: torch.Tensor
    """``[n, T + 1, D]`` trajectories (start state first)"""
    success: torch.Tensor
    """``[n]`` bool: satisfies the original specification"""
    mask: torch.Tensor
    """``[n, T + 1]`` bool: states up to the one where the path was completed (for pictures;
    the semantics only look at prefixes, so later states never change a verdict)"""

    def summary(self) -> dict:
        return {"success_probability": self.success_probability,
                "success_ci95": list(self.success_ci95), "episodes": self.episodes,
                "env_steps": self.env_steps, "path_satisfied": self.path_satisfied,
                "soundness_violations": self.soundness_violations}


def evaluate_composed(world, graph, path: tuple[str, ...], policies: dict, original,
                      n: int, generator: torch.Generator) -> ComposedResult:
    """Run the composed policy along ``path`` for ``n`` episodes in ONE batched rollout.

    :param world: the :class:`~autospec.world.World` (base env, start distribution, horizon).
    :param graph: the graph the path belongs to (refined or not).
    :param policies: ``{(u, v): edge policy}`` for the path's edges.
    :param original: the ORIGINAL :class:`~autospec.specs.spec.Spec`; success is judged by it.
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from autospec.envs.edge_task import edge_geodesic
    from autospec.specs.semantics import graph_satisfies, spec_satisfies
    from autospec.trainers.evaluate import wilson_interval
    from autospec.trainers.protocol import draw_seed

    env = world.make_base_env(n)
    stages = []
    for u, v in zip(path, path[1:]):
        target = graph.target_region((u, v))
        field = edge_geodesic(env, target, graph.edge(u, v).safety, world.edge_reward)
        stages.append(Stage.of(policies[(u, v)], target, world.state_dim, field))
    env.set_start_sampler(world.initial)
    env.set_seed(draw_seed(generator))
    policy = ComposedPolicy(stages, int(env.action_spec.shape[-1]))
    policy.reset()
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC), \
            torch.no_grad():
        torch.manual_seed(draw_seed(generator))
        rollout = env.rollout(world.task_horizon, policy, break_when_any_done=False)
    env.close()
    states = torch.cat([rollout["state"][:, :1], rollout["next", "state"]], dim=1)
    ok = spec_satisfies(original, states)
    on_path = graph_satisfies(graph, states, path=path)
    k = int(ok.sum())
    finished = torch.cat([rollout["stage"], rollout["stage"][:, -1:]], dim=1) >= len(stages)
    mask = (finished.long().cumsum(1) - finished.long()) == 0
    return ComposedResult(k / n, wilson_interval(k, n), n, int(rollout.numel()),
                          int(on_path.sum()), int((on_path & ~ok).sum()), states, ok, mask)
