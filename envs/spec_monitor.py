"""The product of a base env and a specification's abstract graph, as a TorchRL transform.

:class:`SpecMonitor` runs a :class:`~autospec.specs.monitor.GraphMonitor` alongside the base env,
one step at a time, and appends the graph's progress to the observation, so that the whole task
is Markov for a memoryless policy (the standard reward-machine / product-MDP formulation).
:func:`make_task_env` builds the whole task as one env.

The memory lives in the tensordict (key ``"monitor"``, bool ``[N, V + E]``: reached flags,
then alive flags), so :class:`SpecMonitor` is stateless and works with collectors, partial
resets and ``env.rollout``.

Shaped reward (per step, on the new state ``s_{t+1}``; :class:`MonitorReward`)::

    r_t =  progress_bonus * (P(t+1) - P(t))
         + dense_weight * max_{e pending} clip(ρ_{β(target e)}(s_{t+1}), -c, 0) / c
         - violation_penalty * [violated at t+1]                       (c = dense_clip)

* ``P(t) = max_{v reached} frac(v)`` is the furthest stage reached, as a fraction of the task:
  ``frac(v) = depth(v) / (depth(v) + dist(v))`` with ``depth`` the longest path from the source
  to ``v`` and ``dist`` the fewest edges from ``v`` to a final vertex (``frac = 1`` on finals,
  ``0`` on the source and on vertices that cannot reach a final). ``P`` never decreases, so a
  successful episode collects exactly ``progress_bonus`` in stage bonuses whatever its path.
* "pending" edges are the useful alive edges whose target has not been reached yet (an edge
  stays alive after its target is reached; its target must not keep attracting the agent). With no
  pending edge the dense term is 0. Each step it lies in ``[-dense_weight, 0]``.
* :func:`make_task_env` defaults (:func:`default_reward`) ``dense_weight`` to ``0.5 / horizon``:
  a whole episode's dense penalty is at most 0.5, below the violation penalty (1.0), so ending
  an episode by violating the specification never pays; and ``dense_clip`` to the diagonal of
  the state space's bounds, so the dense term never saturates inside the world (a clip
  smaller than the distances involved would leave the agent without a gradient far from
  the target).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, StepCounter, Transform, TransformedEnv

from autospec.specs.graph import AbstractGraph
from autospec.specs.monitor import GraphMonitor

from .edge_task import finite_bounds

__all__ = ["MONITOR_KEY", "MonitorReward", "SpecMonitor", "default_reward", "make_task_env"]

MONITOR_KEY = "monitor"
"""Tensordict key of the monitor memory (bool ``[N, V + E]``)."""


@dataclass(frozen=True)
class MonitorReward:
    """Weights of the shaped reward of :class:`SpecMonitor` (formula in the module docstring)."""

    progress_bonus: float = 1.0
    """reward for completing the whole task, paid in stage increments (``P`` increases)"""
    dense_weight: float = 0.005
    """weight of the dense term; each step's dense term lies in ``[-dense_weight, 0]``"""
    dense_clip: float = 10.0
    """distance beyond which the dense term saturates (:func:`default_reward` uses the
    diagonal of the state space, so that it never does inside the world)"""
    violation_penalty: float = 1.0
    """subtracted on the step the specification becomes unsatisfiable"""

    def __post_init__(self) -> None:
        if not (self.dense_clip > 0 and self.dense_weight >= 0 and self.progress_bonus >= 0
                and self.violation_penalty >= 0):
            raise ValueError(f"MonitorReward: weights must be >= 0 and dense_clip > 0, got {self}")


class SpecMonitor(Transform):
    """Runs a :class:`GraphMonitor` over a base env's ``"state"`` (stateless; memory in the td).

    Writes, at reset and every step: ``"monitor"`` bool ``[N, V + E]`` (the memory),
    ``"success"`` / ``"violated"`` bool ``[N, 1]`` and ``"observation"`` = the base
    observation (affinely mapped to ``[-1, 1]`` when ``obs_low``/``obs_high`` are given) followed
    by the memory as floats. On steps it also ORs ``success | violated`` into ``"terminated"``
    and ``"done"`` and adds the shaped reward to ``"reward"``. At reset the flags are reported
    but do not end the episode (the first step does, since both flags are sticky).

    :param graph: the abstract graph of the task.
    :param reward: reward weights (:class:`MonitorReward`).
    :param obs_low: lower bounds of the base observation (``[D_obs]``), or None.
    :param obs_high: upper bounds of the base observation, or None (no rescaling).
    :param state_key: the key the graph's regions are evaluated on.
    """

    def __init__(self, graph: AbstractGraph, reward: MonitorReward | None = None, *,
                 obs_low: torch.Tensor | None = None, obs_high: torch.Tensor | None = None,
                 state_key: str = "state") -> None:
        super().__init__(in_keys=[state_key, "observation"],
                         out_keys=["observation", MONITOR_KEY, "success", "violated"])
        self.monitor = GraphMonitor(graph)
        self.reward = reward or MonitorReward()
        self.state_key = state_key
        if (obs_low is None) != (obs_high is None):
            raise ValueError("SpecMonitor: give both obs_low and obs_high, or neither")
        if obs_low is not None:
            lo = torch.as_tensor(obs_low, dtype=torch.float32)
            hi = torch.as_tensor(obs_high, dtype=torch.float32)
            self._centre, self._half = (hi + lo) / 2, ((hi - lo) / 2).clamp(min=1e-6)
        else:
            self._centre = self._half = None

    # ------------------------------------------------------------------ helpers
    def _observation(self, obs: torch.Tensor, memory: torch.Tensor) -> torch.Tensor:
        if self._centre is not None:
            obs = (obs - self._centre.to(obs.device)) / self._half.to(obs.device)
        return torch.cat([obs.to(torch.float32), memory.to(torch.float32)], dim=-1)

    def _write(self, td: TensorDictBase, memory: torch.Tensor
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """Set ``"monitor"``, ``"success"``, ``"violated"``, ``"observation"``; return the flags."""
        success = self.monitor.success(memory).unsqueeze(-1)
        violated = self.monitor.violated(memory).unsqueeze(-1)
        td.set(MONITOR_KEY, memory)
        td.set("success", success)
        td.set("violated", violated)
        td.set("observation", self._observation(td.get("observation"), memory))
        return success, violated

    def shaped_reward(self, old: torch.Tensor, new: torch.Tensor, rob: torch.Tensor,
                      violated: torch.Tensor | None = None) -> torch.Tensor:
        """``[N]`` reward of the step from memory ``old`` to ``new``.

        :param rob: the new state's region robustness (:meth:`GraphMonitor.robustness`).
        :param violated: ``monitor.violated(new)`` if already computed (``[N]`` or ``[N, 1]``).
        """
        m, w = self.monitor, self.reward
        if violated is None:
            violated = m.violated(new)
        bonus = m.progress(new).sub_(m.progress(old)).mul_(w.progress_bonus)
        pending = m.alive(new) & ~m.reached(new)[:, m.edge_target] & m.useful_edge.to(new.device)
        target_rob = rob[:, m.edge_target_region].clamp(-w.dense_clip, 0.0)
        dense = target_rob.masked_fill(~pending, -math.inf).amax(-1)
        dense = dense.masked_fill(~pending.any(-1), 0.0)
        return (bonus.add_(dense, alpha=w.dense_weight / w.dense_clip)
                .sub_(violated.reshape(bonus.shape).to(bonus.dtype), alpha=w.violation_penalty))

    # ------------------------------------------------------------------ torchrl hooks
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
               ) -> TensorDictBase:
        # Fresh memory for every row: on a partial reset torchrl keeps the rows that were not
        # reset from the input tensordict (``_update_during_reset``), memory included.
        memory = self.monitor.init(tensordict_reset.get(self.state_key))
        self._write(tensordict_reset, memory)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase
              ) -> TensorDictBase:
        old = tensordict.get(MONITOR_KEY)
        rob = self.monitor.robustness(next_tensordict.get(self.state_key))
        new = self.monitor.advance(old, rob)
        success, violated = self._write(next_tensordict, new)
        end = success | violated
        for key in ("terminated", "done"):
            next_tensordict.set(key, next_tensordict.get(key) | end)
        reward = next_tensordict.get("reward")
        shaped = self.shaped_reward(old, new, rob, violated).unsqueeze(-1)
        next_tensordict.set("reward", reward + shaped.to(reward.dtype))
        return next_tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("SpecMonitor works inside a TransformedEnv only (it needs both s_t "
                           "and s_{t+1})")

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        shape = observation_spec.shape
        obs = observation_spec["observation"]
        m = self.monitor.memory_size
        observation_spec["observation"] = Unbounded(
            shape=(*obs.shape[:-1], obs.shape[-1] + m), dtype=torch.float32, device=obs.device)
        observation_spec[MONITOR_KEY] = Binary(n=m, shape=(*shape, m), dtype=torch.bool,
                                               device=obs.device)
        for key in ("success", "violated"):
            observation_spec[key] = Binary(n=1, shape=(*shape, 1), dtype=torch.bool,
                                           device=obs.device)
        return observation_spec


def default_reward(base_env: EnvBase, horizon: int) -> MonitorReward:
    """The default reward weights of a task env: ``dense_weight = 0.5 / horizon`` and
    ``dense_clip`` = the diagonal of the base env's ``"state"`` bounds (so the dense term never
    saturates inside the world; 10 when the state space is unbounded)."""
    bounds = finite_bounds(base_env.observation_spec["state"], per_copy=True)
    clip = 10.0 if bounds is None else \
        max(float(torch.linalg.vector_norm(bounds[1].double() - bounds[0].double())), 1e-6)
    return MonitorReward(dense_weight=0.5 / horizon, dense_clip=clip)


def make_task_env(base_env: EnvBase, graph: AbstractGraph, horizon: int,
                  reward: MonitorReward | None = None) -> TransformedEnv:
    """The whole task as one env: ``SpecMonitor(graph)`` + ``StepCounter(horizon)``.

    :param base_env: a batched base env with ``"state"`` and ``"observation"`` (its start
        distribution is whatever it has installed).
    :param graph: the task's abstract graph (``compile_graph(spec)``).
    :param horizon: steps per episode (truncation).
    :param reward: reward weights; default :func:`default_reward`. A ``Bounded`` base
        observation is rescaled to ``[-1, 1]`` from its spec bounds.
    """
    if horizon < 1:
        raise ValueError(f"make_task_env: horizon must be >= 1, got {horizon}")
    graph.check_state_dim(int(base_env.observation_spec["state"].shape[-1]))
    bounds = finite_bounds(base_env.observation_spec["observation"], per_copy=True)
    low, high = bounds if bounds is not None else (None, None)
    if reward is None:
        reward = default_reward(base_env, horizon)
    monitor = SpecMonitor(graph, reward, obs_low=low, obs_high=high)
    return TransformedEnv(base_env, Compose(monitor, StepCounter(horizon)))
