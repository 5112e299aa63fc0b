"""The paper's "DRL" baseline: one PPO agent trained on the WHOLE task, no graph decomposition.

The agent sees the task through a *product* construction: a :class:`SpecMonitor` transform
runs the specification's abstract graph alongside the base env, one step at a time, and
appends the graph's progress to the observation, so that the whole task is Markov for a
memoryless policy (the standard reward-machine / product-MDP formulation).

The monitor (:class:`GraphMonitor`) is the incremental, boolean, per-step version of the
recurrence of :func:`autospec.specs.semantics.graph_value`. Per env copy it keeps

* ``reached_v`` (``[V]``): vertex ``v`` has been *arrived at* along a valid path so far
  (sticky), and
* ``alive_e`` (``[E]``): some path arrived at ``e``'s source at a time ``i <= t`` and every
  state since, ``s_i .. s_t``, lay in ``e``'s safety region ``β(e)``,

updated per new state ``s_t`` in topological order (``arrive_v(t)`` is not kept)::

    arrive_src(0) = s_0 in β(src)                     (the source arrives only at t = 0)
    arrive_v(t)   = OR_{e = u -> v} alive_e(t) AND s_t in β(v)
    alive_e(t)    = (alive_e(t-1) OR arrive_u(t)) AND s_t in β(e)
    reached_v(t)  = reached_v(t-1) OR arrive_v(t)

With ``contains = robustness > 0`` this is exactly ``graph_value(...) > 0`` on every prefix:
``success`` (some final vertex reached) equals :func:`~autospec.specs.semantics.graph_satisfies`
of the trajectory so far. ``violated`` means no path can still be completed: no final was
reached and no *useful* edge (one whose target is not the source and can still lead to a
final) is alive — once that happens nothing can ever arrive again. One step costs
``O(L)`` batched tensor ops over all vertices and edges at once (``L`` = the longest path, see
:meth:`GraphMonitor.advance`), independent of the episode length: the quantitative semantics
is never recomputed.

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

:func:`train_monolithic` reuses :class:`~autospec.trainers.ppo.PPOLearner` on the task env;
:func:`evaluate_monolithic` judges one batched rollout by the ORIGINAL specification's
semantics (:func:`~autospec.specs.semantics.spec_satisfies`), not by the monitor.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, StepCounter, Transform, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from autospec.specs.graph import AbstractGraph
from autospec.specs.regions import (Box, Complement, Everything, Intersection, Named, Nothing,
                                    Region, Union)
from autospec.specs.semantics import spec_satisfies
from autospec.specs.spec import Spec

from .config import PPOConfig
from .evaluate import wilson_interval
from .ppo import PPOLearner
from .protocol import TrainResult, draw_seed

__all__ = ["GraphMonitor", "MonitorReward", "SpecMonitor", "default_reward", "make_task_env",
           "monolithic_config",
           "train_monolithic",
           "MonolithicEval", "evaluate_monolithic", "MONITOR_KEY"]

MONITOR_KEY = "monitor"
"""Tensordict key of the monitor memory (bool ``[N, V + E]``)."""

MakeBaseEnv = Callable[[int], EnvBase]


# ---------------------------------------------------------------------------------- regions
_Program = tuple


class _RegionBank:
    """Evaluates many regions on the same states at once, sharing their leaves.

    ``bank(x)`` equals ``torch.stack([r.robustness(x) for r in regions], -1)``, but every
    distinct leaf region is evaluated once (``R20 & !R10`` and ``!R10`` share ``R10``) and all
    :class:`~autospec.specs.regions.Box` leaves over the same dims are evaluated together in one
    broadcast pass — the same element-wise formula as ``Box._robustness`` (per-dimension
    signed slab distances, then ``-(sqrt(sum gap+^2) + min(worst, 0))``), so the values agree
    exactly. ``&``/``|``/``~`` are ``min``/``max``/negation, as in the region algebra; other
    leaf kinds (balls, polytopes, ...) call their own ``robustness``.
    """

    def __init__(self, regions: tuple[Region, ...]) -> None:
        self.leaves: list[Region] = []
        self._leaf_index: dict[Region, int] = {}
        self.programs = [self._compile(r) for r in regions]
        groups: dict[tuple[int, ...], list[int]] = {}
        self.others: list[int] = []
        for i, leaf in enumerate(self.leaves):
            if type(leaf) is Box:
                groups.setdefault(tuple(leaf.dims), []).append(i)
            else:
                self.others.append(i)
        self.box_groups = []
        for dims, idx in groups.items():
            lo = torch.tensor([self.leaves[i].lo for i in idx], dtype=torch.float64)
            hi = torch.tensor([self.leaves[i].hi for i in idx], dtype=torch.float64)
            self.box_groups.append((dims, lo, hi, idx))
        self._cast: dict[tuple[torch.dtype, torch.device], list] = {}

    def _compile(self, r: Region) -> _Program:
        if isinstance(r, Named):
            return self._compile(r.region)
        if isinstance(r, Everything):
            return ("const", math.inf)
        if isinstance(r, Nothing):
            return ("const", -math.inf)
        if isinstance(r, Intersection):
            return ("min", tuple(self._compile(p) for p in r.parts))
        if isinstance(r, Union):
            return ("max", tuple(self._compile(p) for p in r.parts))
        if isinstance(r, Complement):
            return ("neg", self._compile(r.inner))
        if r not in self._leaf_index:
            self._leaf_index[r] = len(self.leaves)
            self.leaves.append(r)
        return ("leaf", self._leaf_index[r])

    def _groups(self, x: torch.Tensor) -> list:
        key = (x.dtype, x.device)
        if key not in self._cast:
            self._cast[key] = [(d, lo.to(x.dtype).to(x.device), hi.to(x.dtype).to(x.device), i)
                               for d, lo, hi, i in self.box_groups]
        return self._cast[key]

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """``[..., R]`` robustness of every region of the bank at states ``x`` ``[..., D]``."""
        if not torch.is_floating_point(x):
            x = x.to(torch.get_default_dtype())
        cols: list[torch.Tensor | None] = [None] * len(self.leaves)
        for dims, lo, hi, idx in self._groups(x):
            worst = sq_out = None
            for j, d in enumerate(dims):
                xd = x[..., d].unsqueeze(-1)
                gap = torch.maximum(lo[:, j] - xd, xd - hi[:, j])
                out2 = gap.clamp(min=0).square()
                worst = gap if worst is None else torch.maximum(worst, gap)
                sq_out = out2 if sq_out is None else sq_out + out2
            rob = -(sq_out.sqrt() + worst.clamp(max=0))                # [..., K]
            for k, i in enumerate(idx):
                cols[i] = rob[..., k]
        for i in self.others:
            cols[i] = self.leaves[i].robustness(x)

        def run(p: _Program) -> torch.Tensor:
            op = p[0]
            if op == "leaf":
                return cols[p[1]]
            if op == "const":
                return torch.full(x.shape[:-1], p[1], dtype=x.dtype, device=x.device)
            if op == "neg":
                return -run(p[1])
            out = run(p[1][0])
            for q in p[1][1:]:
                out = torch.minimum(out, run(q)) if op == "min" else torch.maximum(out, run(q))
            return out

        return torch.stack([run(p) for p in self.programs], dim=-1)


# ---------------------------------------------------------------------------------- monitor
class GraphMonitor:
    """Incremental boolean semantics of an :class:`AbstractGraph` (see the module docstring).

    Pure tensor functions over a memory ``[N, V + E]`` (bool): columns ``0..V-1`` are
    ``reached_v`` in ``graph.vertices`` order, columns ``V..V+E-1`` are ``alive_e`` in
    ``graph.edges`` order. Every distinct region of the graph is evaluated once per state.

    :param graph: the abstract graph to monitor.
    """

    def __init__(self, graph: AbstractGraph) -> None:
        self.graph = graph
        names = [v.name for v in graph.vertices]
        index = {n: i for i, n in enumerate(names)}
        self.num_vertices, self.num_edges = len(names), len(graph.edges)
        self.source = index[graph.source]
        regions: list[Region] = []
        slot: dict[Region, int] = {}

        def reg(r: Region) -> int:
            if r not in slot:
                slot[r] = len(regions)
                regions.append(r)
            return slot[r]

        self.regions: tuple[Region, ...]
        self.vertex_region = torch.tensor([reg(v.region) for v in graph.vertices])
        self.edge_region = torch.tensor([reg(e.safety) for e in graph.edges], dtype=torch.long)
        self.regions = tuple(regions)
        self._bank = _RegionBank(self.regions)
        self.edge_source = torch.tensor([index[e.source] for e in graph.edges], dtype=torch.long)
        self.edge_target = torch.tensor([index[e.target] for e in graph.edges], dtype=torch.long)
        self.edge_target_region = self.vertex_region[self.edge_target]
        self.finals = torch.tensor([index[f] for f in graph.finals], dtype=torch.long)

        # depth: longest path from the source (edges into the source never count)
        order = graph.topological_order()
        level = {n: 0 for n in names}
        depth: dict[str, float] = {n: -math.inf for n in names}
        depth[graph.source] = 0.0
        for u in order:
            for e in graph.out_edges(u):
                if e.target == graph.source:
                    continue
                level[e.target] = max(level[e.target], level[u] + 1)
                depth[e.target] = max(depth[e.target], depth[u] + 1)
        # dist: fewest edges to a final vertex
        dist: dict[str, float] = {n: (0.0 if n in graph.finals else math.inf) for n in names}
        for u in reversed(order):
            for e in graph.out_edges(u):
                if e.target != graph.source:
                    dist[u] = min(dist[u], dist[e.target] + 1)
        frac = []
        for n in names:
            if n in graph.finals:
                frac.append(1.0)
            elif math.isinf(dist[n]) or math.isinf(depth[n]) or depth[n] == 0:
                frac.append(0.0)
            else:
                frac.append(depth[n] / (depth[n] + dist[n]))
        self.stage_fraction = torch.tensor(frac, dtype=torch.float32)
        """``frac(v)`` per vertex: the share of the task done once ``v`` is reached"""
        self.useful_edge = torch.tensor(
            [e.target != graph.source and not math.isinf(dist[e.target]) for e in graph.edges],
            dtype=torch.bool)
        """edges that can still lead to a final vertex"""

        self.rounds = max(level.values()) if names else 0
        """fixed-point rounds of :meth:`advance`: the longest path, in topological levels"""
        inc = torch.zeros(self.num_edges, self.num_vertices)
        for j, e in enumerate(graph.edges):
            if e.target != graph.source:          # the source arrives only at t = 0
                inc[j, index[e.target]] = 1.0
        self.incidence = inc
        """float ``[E, V]``: 1 where edge ``j`` arrives at vertex ``v`` (never at the source)"""

    # ------------------------------------------------------------------ sizes and views
    @property
    def memory_size(self) -> int:
        """``V + E``: columns of the memory."""
        return self.num_vertices + self.num_edges

    def reached(self, memory: torch.Tensor) -> torch.Tensor:
        """``[..., V]`` reached flags."""
        return memory[..., :self.num_vertices]

    def alive(self, memory: torch.Tensor) -> torch.Tensor:
        """``[..., E]`` alive flags."""
        return memory[..., self.num_vertices:]

    def success(self, memory: torch.Tensor) -> torch.Tensor:
        """``[...]``: a final vertex was reached (the trajectory so far satisfies the graph)."""
        return self.reached(memory)[..., self.finals].any(-1)

    def violated(self, memory: torch.Tensor) -> torch.Tensor:
        """``[...]``: no final reached and no useful edge alive — no continuation can satisfy."""
        alive = self.alive(memory) & self.useful_edge.to(memory.device)
        return ~self.success(memory) & ~alive.any(-1)

    def progress(self, memory: torch.Tensor) -> torch.Tensor:
        """``[...]`` float: the furthest stage reached, ``max_{v reached} frac(v)``, in [0, 1]."""
        frac = self.stage_fraction.to(memory.device)
        return (self.reached(memory).to(frac.dtype) * frac).amax(-1)

    # ------------------------------------------------------------------ the update
    def robustness(self, state: torch.Tensor) -> torch.Tensor:
        """``[..., R]``: the robustness of each distinct region of the graph at ``state``
        (columns in :attr:`regions` order; equal to each region's ``robustness``)."""
        return self._bank(state)

    def advance(self, memory: torch.Tensor | None, rob: torch.Tensor) -> torch.Tensor:
        """The memory after one more state, from its region robustness ``rob`` ``[N, R]``.

        ``memory=None`` starts a trajectory: ``rob`` is the first state's, and the source
        arrives there if the state lies in ``β(source)``.

        Within one state, arrivals chain along edges (a state may lie in several consecutive
        regions). The chain is resolved by a fixed point that is exact after
        :attr:`rounds` rounds, each a handful of batched ops over all vertices and edges::

            alive  = (alive_old | arrive[:, source of e]) & safe
            arrive = start | (alive @ incidence > 0) & inside
        """
        n, V = rob.shape[0], self.num_vertices
        inside = rob > 0
        inside_v = inside[:, self.vertex_region]
        safe = inside[:, self.edge_region]
        inc = self.incidence.to(rob.device)
        src = self.edge_source.to(rob.device)
        if memory is None:
            memory = torch.zeros(n, self.memory_size, dtype=torch.bool, device=rob.device)
            start = torch.zeros(n, V, dtype=torch.bool, device=rob.device)
            start[:, self.source] = inside_v[:, self.source]
        else:
            start = None
        alive_old = memory[:, V:]
        if start is None:                 # later steps: nothing arrives before edges do
            arrive = torch.zeros(n, V, dtype=torch.bool, device=rob.device)
        else:
            arrive = start
        for _ in range(self.rounds):
            alive = (alive_old | arrive.index_select(1, src)) & safe
            arrive = ((alive.to(inc.dtype) @ inc) > 0) & inside_v
            if start is not None:
                arrive = arrive | start
        alive = (alive_old | arrive.index_select(1, src)) & safe
        return torch.cat([memory[:, :V] | arrive, alive], dim=1)

    def init(self, state: torch.Tensor) -> torch.Tensor:
        """Memory ``[N, V + E]`` after the first state ``state`` ``[N, D]``."""
        return self.advance(None, self.robustness(state))

    def step(self, memory: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Memory after the next state ``state`` ``[N, D]``."""
        return self.advance(memory, self.robustness(state))

    def run(self, states: torch.Tensor) -> torch.Tensor:
        """Memories ``[B, T, V + E]`` after each prefix of ``states`` ``[B, T, D]`` (offline)."""
        mem = self.init(states[:, 0])
        out = [mem]
        for t in range(1, states.shape[1]):
            mem = self.step(mem, states[:, t])
            out.append(mem)
        return torch.stack(out, dim=1)


# ---------------------------------------------------------------------------------- transform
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
            obs = (obs - self._centre) / self._half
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
        pending = m.alive(new) & ~m.reached(new)[:, m.edge_target] & m.useful_edge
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
    bounds = _finite_bounds(base_env.observation_spec["state"])
    clip = 10.0 if bounds is None else \
        max(float(torch.linalg.vector_norm(bounds[1].double() - bounds[0].double())), 1e-6)
    return MonitorReward(dense_weight=0.5 / horizon, dense_clip=clip)


def _finite_bounds(spec: Any) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(low, high)`` of one copy of a ``Bounded`` spec with finite bounds, else None."""
    if not isinstance(spec, Bounded):
        return None
    lo = spec.low.reshape(-1, spec.shape[-1])[0]
    hi = spec.high.reshape(-1, spec.shape[-1])[0]
    if not bool(torch.isfinite(lo).all() and torch.isfinite(hi).all()):
        return None
    return lo, hi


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
    bounds = _finite_bounds(base_env.observation_spec["observation"])
    low, high = bounds if bounds is not None else (None, None)
    if reward is None:
        reward = default_reward(base_env, horizon)
    monitor = SpecMonitor(graph, reward, obs_low=low, obs_high=high)
    return TransformedEnv(base_env, Compose(monitor, StepCounter(horizon)))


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
    env = make_task_env(make_base_env(n), graph, horizon)
    env.set_seed(draw_seed(generator))
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with torch.random.fork_rng(devices=[]), set_exploration_type(mode), torch.no_grad():
        torch.manual_seed(draw_seed(generator))
        rollout = env.rollout(horizon, policy, break_when_any_done=False)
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
