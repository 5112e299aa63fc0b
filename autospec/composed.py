"""The composed (hierarchical) policy: follow a path of the abstract graph, one edge policy
per stage, switching to the next stage as soon as the current target region is reached.

Each stage keeps its edge's own horizon: a copy that has not reached the stage's target after
that many steps gives up (it acts with the zero action from then on, as do copies that have
completed the path). The composed policy is then exactly the policy whose success the path
estimate — the product of the edges' evaluations — predicts: each edge was evaluated with its
horizon, from where the previous edge arrives. A composed policy that let a stage run on until
the whole task's horizon would score above the estimate on slow edges, and one that packed
more stages into the task horizon than their horizons add up to would score below it
(``docs/results.md``, "The path estimate and the composed policy").

It is stateful: it remembers each copy's current stage and the steps spent in it between
calls. Call ``reset()`` before a new batch of episodes (``evaluate_composed`` does).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase

from autospec.envs.edge_task import TargetFeatures, path_frame_to_world
from autospec.envs.geodesic import GeodesicField
from autospec.specs import Region

__all__ = ["Stage", "ComposedPolicy", "ComposedResult", "evaluate_composed", "path_horizon"]


@dataclass(frozen=True, eq=False)
class Stage:
    """One edge of the path: its policy, the target region that ends it, the task features
    its policy observes (the edge env's, :class:`TargetFeatures`) and the steps it may take
    (its edge's horizon; ``None``: until the rollout ends)."""

    policy: TensorDictModule
    target: Region
    features: TargetFeatures
    horizon: int | None = None
    path_frame: bool = False
    """the policy's heading is relative to the way to the target (the edge env's
    ``action_frame = "path"``, :func:`~autospec.envs.edge_task.path_frame_to_world`)"""

    @staticmethod
    def of(policy: TensorDictModule, target: Region, state_dim: int,
           field: GeodesicField | None = None, horizon: int | None = None, *,
           path_frame: bool = False) -> "Stage":
        if horizon is not None and (isinstance(horizon, bool) or not isinstance(horizon, int)
                                    or horizon < 1):
            raise ValueError(f"Stage.of: horizon must be a positive int or None, got {horizon!r}")
        return Stage(policy, target, TargetFeatures.of(target, state_dim, field), horizon,
                     path_frame)


def path_horizon(stages: list[Stage]) -> int | None:
    """Steps a composed episode needs so that every stage can use its whole horizon (None if a
    stage has no horizon)."""
    if any(s.horizon is None for s in stages):
        return None
    return sum(int(s.horizon) for s in stages)


class ComposedPolicy(TensorDictModuleBase):
    """Maps ``"state"``/``"observation"`` to ``"action"`` (and ``"stage"``) along a path.

    ``"stage"`` is the stage each copy acts in: ``0 .. k-1``, ``k`` once the path is completed,
    ``k + 1`` once a stage has spent its horizon without reaching its target (given up).
    """

    def __init__(self, stages: list[Stage], action_dim: int) -> None:
        super().__init__()
        if not stages:
            raise ValueError("ComposedPolicy needs at least one stage")
        self.stages = stages
        self.policies = torch.nn.ModuleList([s.policy for s in stages])
        self.action_dim = action_dim
        self.in_keys = ["state", "observation"]
        self.out_keys = ["action", "stage"]
        self.completed = len(stages)
        """the ``"stage"`` value of a copy that has completed the path"""
        self.gave_up = len(stages) + 1
        """the ``"stage"`` value of a copy whose stage ran out of steps"""
        inf = torch.iinfo(torch.long).max
        self._horizons = torch.tensor([inf if s.horizon is None else s.horizon for s in stages]
                                      + [inf, inf], dtype=torch.long)
        self._stage: torch.Tensor | None = None
        self._clock: torch.Tensor | None = None

    def reset(self) -> None:
        """Forget every copy's stage (the next call starts all copies at stage 0)."""
        self._stage = None
        self._clock = None

    @torch.no_grad()
    def _advance(self, state: torch.Tensor) -> torch.Tensor:
        """Move each copy on past the targets its state is in, or give it up when its stage's
        steps are spent; returns the stage it acts in now."""
        n, k = state.shape[0], len(self.stages)
        if self._stage is None or self._stage.shape[0] != n:
            self._stage = torch.zeros(n, dtype=torch.long)
            self._clock = torch.zeros(n, dtype=torch.long)
        inside = torch.stack([s.target.contains(state) for s in self.stages], dim=1)  # [n, k]
        inside = torch.cat([inside, torch.zeros(n, 2, dtype=torch.bool)], dim=1)
        stage, clock = self._stage, self._clock
        for _ in range(k):  # a state may sit in several consecutive targets at once
            moved = inside.gather(1, stage[:, None]).squeeze(1)
            stage = stage + moved.long()
            clock = torch.where(moved, torch.zeros_like(clock), clock)
        spent = (stage < k) & (clock >= self._horizons[stage])
        stage = torch.where(spent, torch.full_like(stage, self.gave_up), stage)
        self._stage, self._clock = stage, clock + (stage < k).long()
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
            act = s.policy(sub)["action"]
            if s.path_frame:
                act = path_frame_to_world(act, feats)
            action[rows] = act.to(action.dtype)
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
    """``[n, T + 1]`` bool: states up to the one where the path was completed or given up (for
    pictures; the semantics only look at prefixes, so later states never change a verdict)"""
    horizon: int = 0
    """steps of the rollout: the sum of the stages' horizons"""
    stages_completed: tuple[int, ...] = ()
    """per stage, the episodes that reached its target within its horizon (the path's funnel:
    ``stages_completed[j] / stages_completed[j - 1]`` is edge ``j``'s end-to-end success)"""

    def summary(self) -> dict:
        return {"success_probability": self.success_probability,
                "success_ci95": list(self.success_ci95), "episodes": self.episodes,
                "env_steps": self.env_steps, "path_satisfied": self.path_satisfied,
                "soundness_violations": self.soundness_violations, "horizon": self.horizon,
                "stages_completed": list(self.stages_completed)}


def evaluate_composed(world, graph, path: tuple[str, ...], policies: dict, original,
                      n: int, generator: torch.Generator) -> ComposedResult:
    """Run the composed policy along ``path`` for ``n`` episodes in ONE batched rollout (in
    rounds of ``world.max_copies`` copies where the world caps them).

    Every stage gets its edge's horizon (``world.edge_horizon``, the horizon it was learned
    and evaluated with), and the rollout lasts their sum, so that the composed policy is the
    one the path estimate describes. The world's ``task_horizon`` does not bound it: a
    refinement that adds a waypoint adds that edge's steps.

    :param world: the :class:`~autospec.world.World` (base env, start distribution, horizons).
    :param graph: the graph the path belongs to (refined or not).
    :param policies: ``{(u, v): edge policy}`` for the path's edges.
    :param original: the ORIGINAL :class:`~autospec.specs.spec.Spec`; success is judged by it.
    """
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from autospec.envs.edge_task import edge_geodesic
    from autospec.specs.semantics import graph_satisfies, spec_satisfies
    from autospec.trainers.evaluate import rollouts_in_rounds, wilson_interval
    from autospec.trainers.protocol import copies_per_call, draw_seed

    env = world.make_base_env(copies_per_call(world, n))
    stages = []
    for u, v in zip(path, path[1:]):
        target = graph.target_region((u, v))
        field = edge_geodesic(env, target, graph.edge(u, v).safety, world.edge_reward)
        stages.append(Stage.of(policies[(u, v)], target, world.state_dim, field,
                               horizon=int(world.edge_horizon),
                               path_frame=world.edge_reward.action_frame == "path"))
    horizon = int(path_horizon(stages))
    env.set_start_sampler(world.initial)
    env.set_seed(draw_seed(generator))
    policy = ComposedPolicy(stages, int(env.action_spec.shape[-1]))
    policy.reset()
    with torch.random.fork_rng(devices=[]), set_exploration_type(ExplorationType.DETERMINISTIC), \
            torch.no_grad():
        torch.manual_seed(draw_seed(generator))

        def with_final_stage(rollout: TensorDictBase) -> TensorDictBase:
            final = policy._advance(rollout["next", "state"][:, -1])
            rollout["final_stage"] = final[:, None].expand(rollout.shape).clone()
            return rollout

        rollout = rollouts_in_rounds(env, policy, n, horizon, before=policy.reset,
                                     after=with_final_stage)
        final_stage = rollout["final_stage"][:, 0]
    env.close()
    states = torch.cat([rollout["state"][:, :1], rollout["next", "state"]], dim=1)
    ok = spec_satisfies(original, states)
    on_path = graph_satisfies(graph, states, path=path)
    k = int(ok.sum())
    stage = torch.cat([rollout["stage"], final_stage[:, None]], dim=1)          # [n, T + 1]
    finished = stage >= policy.completed
    mask = (finished.long().cumsum(1) - finished.long()) == 0
    reached = torch.where(stage == policy.gave_up, -1, stage).amax(dim=1)      # stages done
    completed = tuple(int((reached > j).sum()) for j in range(len(stages)))
    return ComposedResult(k / n, wilson_interval(k, n), n, int(rollout.numel()),
                          int(on_path.sum()), int((on_path & ~ok).sum()), states, ok, mask,
                          horizon, completed)
