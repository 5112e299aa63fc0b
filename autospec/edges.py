"""Learning one edge task, with a cache keyed by what defines the task.

An edge task is defined by its start states (and those of its evaluation), its target region,
its safety region, the horizon, the reward, the learner (class and configuration) and the run
seed. Two edges with the same definition — in two passes of the search, in two refinement
candidates, or before and after a crash — are learned once. The weights a learner starts from
(a warm start) are not part of the definition: one edge task has one cached outcome, whatever
warm start produced it, so the policy that earned a refinement its acceptance is the one every
later pass uses. The disk copy of the cache is the search's checkpoint: every learned edge is
written (policy ``state_dict`` + JSON metadata with the weights' SHA-256, atomically) as soon
as it is learned, and a resumed run finds it there. A checkpoint that does not hold up on
reload (:meth:`EdgeCache.read_checkpoint` raises) is learned again.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType

from autospec.envs.edge_task import EdgeReward, make_edge_env
from autospec.envs.geodesic import geodesic_field
from autospec.envs.samplers import StartSampler
from autospec.fingerprint import NOT_IDENTITY
from autospec.io import atomic_torch_save, atomic_write_json, file_sha256, read_json
from autospec.specs import Region
from autospec.trainers.evaluate import EvalResult, FixedModePolicy, evaluate, evaluate_best_mode
from autospec.trainers.protocol import EdgeLearner, draw_seed, env_dims
from autospec.world import World, sampler_fingerprint

if TYPE_CHECKING:
    from autospec.pool import EdgePool

__all__ = ["EdgeTask", "WarmStart", "EdgeOutcome", "EdgeCache", "CheckpointError",
           "learner_fingerprint", "learn_task", "learn_payload", "edge_generator"]


def learner_fingerprint(learner: EdgeLearner) -> str:
    """Class name and configuration of a learner (part of an edge task's identity)."""
    cfg = getattr(learner, "config", None)
    cfg_d = cfg.to_dict() if hasattr(cfg, "to_dict") else repr(cfg)
    if isinstance(cfg_d, dict):  # display and threading do not change what is learned
        cfg_d = {k: v for k, v in cfg_d.items() if k not in NOT_IDENTITY}
    return json.dumps({"learner": type(learner).__name__, "config": cfg_d}, sort_keys=True,
                      default=str)


@dataclass(frozen=True, eq=False)
class WarmStart:
    """Weights an edge's learner starts from: the policy of another edge of the same world
    (the search's: the last edge of the best path into the source vertex)."""

    key: str
    """task key of the edge the weights come from (recorded in the outcome's ``info``)"""
    weights: dict[str, torch.Tensor]
    """its policy's ``state_dict``"""

    @staticmethod
    def of(outcome: "EdgeOutcome") -> "WarmStart":
        return WarmStart(outcome.key, {k: v.detach().clone()
                                       for k, v in outcome.policy.state_dict().items()})


@dataclass(frozen=True, eq=False)
class EdgeTask:
    """What defines the task of one abstract edge."""

    start: StartSampler
    target: Region
    safety: Region
    horizon: int
    reward: EdgeReward = EdgeReward()
    warm: WarmStart | None = None
    """start the learner from these weights (``train(..., init=warm.weights)``) when the task
    is learned; not part of :meth:`key`"""
    eval_start: StartSampler | None = None
    """where the evaluation's episodes begin (default: ``start``); the search's hand-off
    gives held-out arrival states of the previous edge (``autospec/search.py``)"""

    def key(self, learner: EdgeLearner, seed: int) -> str:
        h = hashlib.sha256()
        parts = [sampler_fingerprint(self.start),
                 json.dumps(self.target.to_dict(), sort_keys=True),
                 json.dumps(self.safety.to_dict(), sort_keys=True),
                 str(self.horizon), learner_fingerprint(learner), str(seed)]
        if self.reward != EdgeReward():      # keys of default-reward tasks stay as they were
            parts.append(json.dumps(dataclasses.asdict(self.reward), sort_keys=True))
        if self.eval_start is not None:
            parts.append(f"eval:{sampler_fingerprint(self.eval_start)}")
        for part in parts:
            h.update(part.encode())
            h.update(b"|")
        return h.hexdigest()[:20]

    def env_factory(self, world: World, *, evaluation: bool = False) -> Callable[[int], EnvBase]:
        """``make_env(n)`` for learners (``evaluation=True``: for the evaluation, whose
        episodes begin at ``eval_start`` when it is set)."""
        start = self.eval_start if evaluation and self.eval_start is not None else self.start

        def make_env(n: int) -> EnvBase:
            return make_edge_env(world.make_base_env(n), self.target, self.safety, start,
                                 self.horizon, reward=self.reward)
        make_env.max_copies = world.max_copies          # see trainers.protocol.copies_per_call
        return make_env


@dataclass
class EdgeOutcome:
    """A learned (or reloaded) edge policy and its evaluation."""

    key: str
    policy: TensorDictModule
    evaluation: EvalResult
    train_steps: int
    train_wall_s: float
    curve: list[dict[str, Any]]
    eval_steps: int
    """env steps spent by the evaluation that produced ``evaluation`` in THIS process"""
    reloaded: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    deterministic: bool = True
    """whether the edge acts with its mean action (else it samples; see evaluate_best_mode)"""
    prior_eval_steps: int = 0
    """for a reloaded edge: env steps of the evaluation it was saved with (every mode tried)"""
    dims: tuple[int, int] = (0, 0)
    """(observation, action) dimensions of the policy's env, to rebuild it from weights"""

    @property
    def p(self) -> float:
        return self.evaluation.p

    @property
    def actor(self) -> TensorDictModule:
        """The policy as the edge was evaluated: sampling wrapped in a fixed mode if needed."""
        if self.deterministic:
            return self.policy
        return FixedModePolicy(self.policy, ExplorationType.RANDOM)

    def to_payload(self) -> dict[str, Any]:
        """Plain data (weights, not the module) to send between processes."""
        payload = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        payload["policy"] = {k: v.detach().clone() for k, v in self.policy.state_dict().items()}
        return payload

    @classmethod
    def from_payload(cls, payload: dict[str, Any], learner: EdgeLearner) -> "EdgeOutcome":
        """The outcome :meth:`to_payload` describes, its policy rebuilt by ``learner``."""
        policy = learner.build_policy(*payload["dims"])
        policy.load_state_dict(payload["policy"])
        return cls(**{**payload, "policy": policy})


def edge_generator(key: str, purpose: str) -> torch.Generator:
    """The generator an edge task's ``purpose`` ("train", "eval") draws from: derived from its
    key only, so an edge learns the same wherever and whenever it is learned."""
    digest = hashlib.sha256(f"{key}:{purpose}".encode()).hexdigest()
    return torch.Generator().manual_seed(int(digest[:15], 16))


REACH_CHECK_STARTS = 256
"""start states drawn to decide whether an edge's target can be reached at all"""
REACH_CHECK_CELL = 0.25
"""grid cell side of that check, in state units"""
GRID_STRETCH = 1.25
"""how much longer than the true shortest path the check's grid distance may be: an
8-connected grid over-estimates by at most ~8% plus a few cells (``GeodesicField``); the
rest is margin, so that no edge a policy could complete is skipped"""


def unreachable_reason(world: World, task: EdgeTask, key: str) -> str | None:
    """Why no policy can complete ``task``, or None when one may (or the world has no map,
    ``World.free_boxes``). Rooms worlds, on :class:`~autospec.envs.geodesic.GeodesicField`'s
    grid (which over-approximates paths):

    * the target is cut off from every start state by walls and the safety region;
    * with ``World.max_step``: the target is farther from every start state, along free and
      safe space, than the edge horizon's steps can go (grid distance above
      ``GRID_STRETCH * horizon * max_step`` plus four cells).
    """
    if world.free_boxes is None:
        return None
    starts = task.start(REACH_CHECK_STARTS, edge_generator(key, "reach"))
    field = geodesic_field(world.free_boxes, task.target, task.safety, REACH_CHECK_CELL)
    where = f"{REACH_CHECK_STARTS} start states (geodesic check on {REACH_CHECK_CELL}-unit cells)"
    if not bool(field.reaches(starts).any()):
        return f"no path through free and safe space from any of {where} to the target: not trained"
    if world.max_step is None:
        return None
    reach = GRID_STRETCH * task.horizon * world.max_step + 4 * REACH_CHECK_CELL
    distance = field(starts)
    distance = distance[torch.isfinite(distance)]   # `reaches` also counts neighbouring cells
    nearest = float(distance.min()) if distance.numel() else 0.0
    if nearest <= reach:
        return None
    return (f"the target is {nearest:.1f} units away along free and safe space from the nearest "
            f"of {where}; {task.horizon} steps of at most {world.max_step:g} cannot get there: "
            f"not trained")


def learn_task(world: World, learner: EdgeLearner, task: EdgeTask, key: str, budget: int,
               eval_episodes: int) -> EdgeOutcome:
    """Train ``learner`` on ``task`` for ``budget`` frames and evaluate the policy on
    ``eval_episodes`` episodes (one batched rollout per action mode). A task whose target
    cannot be reached at all (:func:`unreachable_reason`) is not trained: its untrained policy
    is evaluated, so that the search and the refinement operators see real rollouts."""
    make_env = task.env_factory(world)
    eval_env = task.env_factory(world, evaluation=True)
    probe = make_env(1)
    dims = env_dims(probe)
    probe.close()
    t0 = time.perf_counter()
    unreachable = unreachable_reason(world, task, key)
    evaluation = edge_generator(key, "eval")
    if unreachable is None:
        init = {} if task.warm is None else {"init": task.warm.weights}
        result = learner.train(make_env, budget, edge_generator(key, "train"), **init)
        policy, steps, curve, info = (result.policy, result.env_steps,
                                      [c.to_dict() for c in result.curve], dict(result.info))
        if task.warm is not None:
            info["warm_start"] = task.warm.key
        wall = time.perf_counter() - t0
        ev, deterministic, eval_steps = evaluate_best_mode(policy, eval_env, eval_episodes,
                                                           generator=evaluation)
    else:                                   # no mode can succeed: one evaluation is enough
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(draw_seed(edge_generator(key, "init")))
            policy = learner.build_policy(*dims)
        steps, curve, info = 0, [], {"unreachable": unreachable}
        wall = time.perf_counter() - t0
        ev = evaluate(policy, eval_env, eval_episodes, generator=evaluation)
        deterministic, eval_steps = True, ev.env_steps
    return EdgeOutcome(key, policy, ev, steps, wall, curve, eval_steps, info=info,
                       deterministic=deterministic, dims=dims)


def learn_payload(world: World, learner: EdgeLearner, task: EdgeTask, key: str, budget: int,
                  eval_episodes: int) -> dict[str, Any]:
    """:func:`learn_task` as plain data (:meth:`EdgeOutcome.to_payload`): what a pool worker
    sends back."""
    return learn_task(world, learner, task, key, budget, eval_episodes).to_payload()


class CheckpointError(ValueError):
    """An edge checkpoint that cannot be trusted: which file, and what is wrong with it."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")
        self.path, self.reason = path, reason


class EdgeCache:
    """Learns edge tasks on demand; remembers them in memory and (optionally) on disk."""

    def __init__(self, world: World, learner: EdgeLearner, *, seed: int, budget: int,
                 eval_episodes: int, directory: Path | None = None,
                 on_learned: Callable[[EdgeOutcome], None] | None = None,
                 pool: "EdgePool | None" = None,
                 log: Callable[[str], None] = print) -> None:
        self.world, self.learner, self.seed = world, learner, seed
        self.pool = pool
        self.budget, self.eval_episodes = budget, eval_episodes
        self.directory = directory
        self.on_learned = on_learned
        self.log = log
        """where a checkpoint that does not hold up on reload is reported (one line each)"""
        self._memory: dict[str, EdgeOutcome] = {}
        self.env_steps = 0
        """env steps of every edge this cache holds: training and evaluation, a reloaded edge
        counted at what it cost when it was learned"""
        self.reload_eval_steps = 0
        """env steps spent re-evaluating reloaded checkpoints (not in ``env_steps``)"""
        self.retrained: list[dict[str, str]] = []
        """``{"file", "reason"}`` of every checkpoint that was found broken and learned again"""

    def _paths(self, key: str) -> tuple[Path, Path]:
        assert self.directory is not None
        d = self.directory / key
        return d / "policy.pt", d / "meta.json"

    def prefetch(self, tasks: list[EdgeTask], *, speculative: bool = False) -> None:
        """Start learning ``tasks`` in the pool (if there is one) unless they are in memory or
        on disk already; ``speculative`` ones only on free workers (see ``EdgePool``)."""
        if self.pool is None:
            return
        for task in tasks:
            key = task.key(self.learner, self.seed)
            if key in self._memory or key in self.pool or self._on_disk(key):
                continue
            if not self.pool.submit(key, learn_payload, task, key, self.budget,
                                    self.eval_episodes, speculative=speculative):
                return

    def get(self, task: EdgeTask) -> EdgeOutcome:
        """The outcome of ``task``: from memory, from disk (re-evaluated), from the pool, or
        learned now."""
        key = task.key(self.learner, self.seed)
        if key in self._memory:
            return self._memory[key]
        make_env = task.env_factory(self.world, evaluation=True)
        outcome = self._load(key, make_env) if self.directory is not None else None
        if outcome is None:
            if self.pool is not None and key in self.pool:
                outcome = EdgeOutcome.from_payload(self.pool.take(key), self.learner)
            else:
                outcome = learn_task(self.world, self.learner, task, key, self.budget,
                                     self.eval_episodes)
            self.env_steps += outcome.train_steps + outcome.eval_steps
            self._save(outcome)
        else:
            self.env_steps += outcome.train_steps + outcome.prior_eval_steps
        self._memory[key] = outcome
        if self.on_learned is not None:
            self.on_learned(outcome)
        return outcome

    def _on_disk(self, key: str) -> bool:
        return self.directory is not None and all(p.exists() for p in self._paths(key))

    def _save(self, outcome: EdgeOutcome) -> None:
        if self.directory is None:
            return
        policy_path, meta_path = self._paths(outcome.key)
        obs_dim, action_dim = outcome.dims
        atomic_torch_save(policy_path, outcome.policy.state_dict())
        atomic_write_json(meta_path, {  # written last: its presence marks a complete entry
            "key": outcome.key, "obs_dim": obs_dim, "action_dim": action_dim,
            "sha256": file_sha256(policy_path),
            "train_steps": outcome.train_steps, "train_wall_s": outcome.train_wall_s,
            "curve": outcome.curve, "evaluation": outcome.evaluation.summary(),
            "eval_steps": outcome.eval_steps,
            "deterministic": outcome.deterministic, "info": outcome.info})

    def read_checkpoint(self, key: str) -> tuple[dict[str, Any], TensorDictModule]:
        """``key``'s checkpoint: its meta.json and its policy, rebuilt from policy.pt.

        :raises CheckpointError: meta.json does not parse or lacks a field; policy.pt is
            missing, does not match its SHA-256 in meta.json, cannot be read as weights, holds
            non-finite values or does not fit the policy.
        """
        policy_path, meta_path = self._paths(key)
        try:
            meta = read_json(meta_path)
            dims = (int(meta["obs_dim"]), int(meta["action_dim"]))
            [float(x) for x in meta["evaluation"]["success_ci95"]]
            int(meta["train_steps"]), float(meta["train_wall_s"]), list(meta["curve"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise CheckpointError(meta_path, f"not a checkpoint record "
                                             f"({type(e).__name__}: {e})") from None
        if not policy_path.exists():
            raise CheckpointError(policy_path, "missing beside its meta.json")
        if "sha256" in meta and file_sha256(policy_path) != meta["sha256"]:
            raise CheckpointError(policy_path, "its SHA-256 does not match the one in meta.json")
        try:
            state = torch.load(policy_path, weights_only=True)
        except Exception as e:  # noqa: BLE001 - truncated, garbage, or not plain weights
            raise CheckpointError(policy_path, f"cannot be read as weights "
                                               f"({type(e).__name__})") from None
        if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor)
                                                  for v in state.values()):
            raise CheckpointError(policy_path, "does not hold a state dict of tensors")
        if not all(bool(torch.isfinite(v).all()) for v in state.values()
                   if v.is_floating_point()):
            raise CheckpointError(policy_path, "holds non-finite weights")
        policy = self.learner.build_policy(*dims)
        try:
            policy.load_state_dict(state)
        except (RuntimeError, KeyError, ValueError) as e:
            first = str(e).strip().splitlines()[0][:200] if str(e).strip() else ""
            raise CheckpointError(policy_path, f"does not fit the policy ({first})") from None
        return meta, policy

    def _retrain(self, path: Path, reason: str) -> None:
        self.retrained.append({"file": str(path), "reason": reason})
        self.log(f"checkpoint {path}: {reason}; learning the edge again")

    def _load(self, key: str, make_env: Callable[[int], EnvBase]) -> EdgeOutcome | None:
        """The reloaded, re-evaluated checkpoint of ``key``; None when there is none (a
        policy.pt without meta.json is a save cut short) or it does not hold up (logged)."""
        policy_path, meta_path = self._paths(key)
        if not meta_path.exists():
            return None
        try:
            meta, policy = self.read_checkpoint(key)
        except CheckpointError as e:
            self._retrain(e.path, e.reason)
            return None
        ev, deterministic, eval_steps = evaluate_best_mode(
            policy, make_env, self.eval_episodes, generator=edge_generator(key, "eval"))
        self.reload_eval_steps += eval_steps
        lo, hi = (float(x) for x in meta["evaluation"]["success_ci95"])
        if ev.ci[1] < lo or ev.ci[0] > hi:  # the two 95% intervals do not even overlap
            self._retrain(policy_path, f"re-evaluates to p={ev.p:.3f} [{ev.ci[0]:.2f}, "
                                       f"{ev.ci[1]:.2f}], far outside its saved interval "
                                       f"[{lo:.2f}, {hi:.2f}]")
            return None
        return EdgeOutcome(key, policy, ev, int(meta["train_steps"]),
                           float(meta["train_wall_s"]), meta["curve"], eval_steps, reloaded=True,
                           info=meta.get("info", {}), deterministic=deterministic,
                           prior_eval_steps=int(meta.get("eval_steps",
                                                         meta["evaluation"].get("env_steps", 0))),
                           dims=(int(meta["obs_dim"]), int(meta["action_dim"])))
