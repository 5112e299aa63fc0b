"""Estimate an edge policy's success probability from one batched rollout.

``evaluate(policy, make_env, n=500)`` builds ``make_env(n)`` — one env copy per episode —
and runs ``env.rollout(max_steps, policy, break_when_any_done=False)`` under
``ExplorationType.DETERMINISTIC``: ``n`` episodes in ``max_steps`` batched calls, no Python
loop over episodes. A copy whose episode ends early is reset by the rollout and keeps
simulating; those steps are counted (``env_steps``) but masked out (``mask``). A factory
with a ``max_copies`` (the PyBullet arm: each copy is a simulator that takes ~0.1 s and
~90 MB to build) gets rounds of that many copies instead (:func:`rollouts_in_rounds`).

The episodes come back as a TensorDict ``[episodes, time]`` (see :class:`EvalResult`) and in a
torchrl ``ReplayBuffer`` over ``LazyTensorStorage`` (one item per episode), for the refinement
operators; the arrival states of the successful episodes are the next edge's start states.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from scipy.stats import binomtest
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import EnvBase, StepCounter, TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from .protocol import MakeEnv, copies_per_call, seeded_env, seeded_torch

__all__ = ["EvalResult", "evaluate", "evaluate_best_mode", "FixedModePolicy", "wilson_interval",
           "episode_view", "find_horizon", "rollouts_in_rounds"]


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, ``k`` successes in ``n`` trials
    (``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")``).

    Inside ``[0, 1]`` and contains ``k / n``; ``n = 0`` gives the uninformative ``(0, 1)``.
    """
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"wilson_interval needs 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return 0.0, 1.0
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    p = k / n                  # the end points of k = 0 or k = n must hold k / n despite rounding
    return min(float(ci.low), p), max(float(ci.high), p)


@dataclass
class EvalResult:
    """Outcome of :func:`evaluate`.

    ``episodes`` is a TensorDict of batch ``[n, T]`` holding the raw rollout — ``"observation"``,
    ``"state"``, ``"action"`` and the ``"next"`` sub-tensordict (``("next", "state")``,
    ``("next", "reward")``, per-step ``("next", "success")`` / ``("next", "violated")``, ...) —
    plus, per step:

    * ``"mask"`` ``[n, T]`` — valid steps: up to and including the step that ended the episode;
    * ``"success"``, ``"violated"`` ``[n, T]`` — the episode's outcome, repeated over time (so
      ``episodes["state"][episodes["success"] & episodes["mask"]]`` are the states visited by
      successful episodes);
    * ``"start_state"``, ``"arrival_state"`` ``[n, T, D]`` — the episode's first state and its
      state at the step that ended it, repeated over time.

    The same tensors per episode (``[n]`` / ``[n, D]``) are fields of this class.
    """

    p: float
    """estimated success probability ``successes / n``"""
    ci: tuple[float, float]
    """95% Wilson interval of ``p``"""
    n: int
    """episodes evaluated"""
    successes: int
    """episodes that reached the target without violating safety"""
    violations: int
    """episodes that violated safety"""
    env_steps: int
    """every simulated env step (``n * T``, including the masked steps after an episode ended)"""
    valid_steps: int
    """steps inside episodes (``mask.sum()``)"""
    episodes: TensorDict
    """the rollout, ``[n, T]``, with the keys described above"""
    buffer: ReplayBuffer
    """``episodes`` in a ReplayBuffer (LazyTensorStorage), one item per episode"""
    success: torch.Tensor
    """``[n]`` bool, per-episode success"""
    violated: torch.Tensor
    """``[n]`` bool, per-episode violation"""
    lengths: torch.Tensor
    """``[n]`` int, steps in each episode"""
    start_states: torch.Tensor
    """``[n, D]`` first state of each episode"""
    arrival_states: torch.Tensor
    """``[k, D]`` end states of the ``k`` successful episodes (the next edge's start states)"""
    end_states: torch.Tensor
    """``[n, D]`` end state of every episode"""
    arrival_sim_states: torch.Tensor | None = None
    """``[k, S]`` the simulator states at the arrivals, for envs with a ``"sim_state"`` (the
    arm: joint positions and velocities), so that the next edge begins exactly there"""

    def summary(self) -> dict[str, float | int | list[float]]:
        """JSON-ready numbers (no tensors)."""
        return {"success_probability": self.p, "success_ci95": list(self.ci), "n": self.n,
                "successes": self.successes, "violations": self.violations,
                "env_steps": self.env_steps, "valid_steps": self.valid_steps}


def find_horizon(env: EnvBase) -> int | None:
    """The ``max_steps`` of the first ``StepCounter`` in ``env``'s transforms (None if none)."""
    while isinstance(env, TransformedEnv):
        transforms = env.transform if hasattr(env.transform, "__iter__") else [env.transform]
        for t in transforms:
            if isinstance(t, StepCounter) and t.max_steps is not None:
                return int(t.max_steps)
        env = env.base_env
    return None


def episode_view(rollout: TensorDictBase) -> TensorDict:
    """Annotate a ``[n, T]`` rollout with per-episode ``mask``/outcome/start/arrival keys.

    The episode of each row is the one that began at ``t = 0``: it ends at the first step
    whose ``("next", "done")`` is set (or at ``T - 1`` if none is).
    """
    done = rollout["next", "done"].squeeze(-1)                          # [n, T]
    n, T = done.shape
    done_before = done.cumsum(dim=1) - done.long()                      # ends strictly before t
    mask = done_before == 0
    lengths = mask.sum(dim=1)                                           # >= 1
    last = (lengths - 1).clamp(min=0)
    step_success = rollout["next", "success"].squeeze(-1) & mask
    step_violated = rollout["next", "violated"].squeeze(-1) & mask
    success = step_success.any(dim=1) & ~step_violated.any(dim=1)
    violated = step_violated.any(dim=1)
    state = rollout["state"]
    start = state[:, 0]
    arrival = rollout["next", "state"][torch.arange(n), last]
    D = state.shape[-1]
    out = rollout.clone(False)
    out["mask"] = mask
    out["success"] = success[:, None].expand(n, T).clone()
    out["violated"] = violated[:, None].expand(n, T).clone()
    out["start_state"] = start[:, None].expand(n, T, D).clone()
    out["arrival_state"] = arrival[:, None].expand(n, T, D).clone()
    if ("next", "sim_state") in rollout.keys(include_nested=True):
        sim = rollout["next", "sim_state"][torch.arange(n), last]
        out["arrival_sim_state"] = sim[:, None].expand(n, T, sim.shape[-1]).clone()
    return out


def rollouts_in_rounds(env: EnvBase, policy: TensorDictModuleBase, n: int, horizon: int, *,
                       before: Callable[[], None] | None = None,
                       after: Callable[[TensorDictBase], TensorDictBase] | None = None
                       ) -> TensorDictBase:
    """``n`` episodes ``[n, horizon]`` from rollouts of all of ``env``'s copies, as many
    rounds as it takes (one when ``env`` has ``n`` copies), each starting with a reset.

    :param before: called before each round (e.g. to reset a stateful policy).
    :param after: maps each round's rollout before the rounds are joined.
    """
    copies = int(env.batch_size[0])
    rounds = []
    for _ in range(-(-n // copies)):            # rounds of copies, not a loop over episodes
        if before is not None:
            before()
        rollout = env.rollout(horizon, policy, break_when_any_done=False)
        rounds.append(after(rollout) if after is not None else rollout)
    return rounds[0] if len(rounds) == 1 else torch.cat(rounds)[:n]


def evaluate(policy: TensorDictModule, make_env: MakeEnv, n: int = 500, *,
             max_steps: int | None = None, generator: torch.Generator | None = None,
             deterministic: bool = True, num_threads: int = 1) -> EvalResult:
    """Run ``n`` episodes of ``policy`` in one batched rollout of ``make_env(n)``.

    :param policy: maps ``"observation"`` -> ``"action"`` on a batch.
    :param make_env: the edge env factory of the learner protocol.
    :param n: episodes (= parallel env copies, unless the factory caps them: see
        :func:`~autospec.trainers.protocol.copies_per_call`).
    :param max_steps: rollout length; default: the env's ``StepCounter`` horizon (every
        episode then ends inside the rollout).
    :param generator: seeds the env (``env.set_seed``) and torch's RNG (inside ``fork_rng``);
        default: a fixed seed 0, so evaluation is reproducible.
    :param deterministic: act with ``ExplorationType.DETERMINISTIC`` (else sample).
    :param num_threads: torch threads during the rollout (0: leave torch's setting).
    """
    if n <= 0:
        raise ValueError(f"evaluate needs n >= 1 episodes, got {n}")
    generator = generator if generator is not None else torch.Generator().manual_seed(0)
    env = seeded_env(make_env, copies_per_call(make_env, n), generator)
    horizon = max_steps if max_steps is not None else find_horizon(env)
    if horizon is None:
        raise ValueError("evaluate: the env has no StepCounter horizon; pass max_steps")
    mode = ExplorationType.DETERMINISTIC if deterministic else ExplorationType.RANDOM
    with seeded_torch(generator, num_threads), set_exploration_type(mode), torch.no_grad():
        rollout = rollouts_in_rounds(env, policy, n, horizon)
    env.close()
    episodes = episode_view(rollout)
    success = episodes["success"][:, 0]
    violated = episodes["violated"][:, 0]
    mask = episodes["mask"]
    end_states = episodes["arrival_state"][:, 0]
    buffer = ReplayBuffer(storage=LazyTensorStorage(n))
    buffer.extend(episodes)
    k = int(success.sum())
    return EvalResult(p=k / n, ci=wilson_interval(k, n), n=n, successes=k,
                      violations=int(violated.sum()), env_steps=int(mask.numel()),
                      valid_steps=int(mask.sum()), episodes=episodes, buffer=buffer,
                      success=success, violated=violated, lengths=mask.sum(dim=1),
                      start_states=episodes["start_state"][:, 0],
                      arrival_states=end_states[success], end_states=end_states,
                      arrival_sim_states=(episodes["arrival_sim_state"][:, 0][success]
                                          if "arrival_sim_state" in episodes.keys() else None))


class FixedModePolicy(TensorDictModuleBase):
    """``policy`` run under a fixed exploration type, whatever the caller's context (so a
    composed policy evaluated deterministically can still sample one stage's actions)."""

    def __init__(self, policy: TensorDictModule, mode: ExplorationType) -> None:
        super().__init__()
        self.policy = policy
        self.mode = mode
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        with set_exploration_type(self.mode):
            return self.policy(tensordict)


def evaluate_best_mode(policy: TensorDictModule, make_env: MakeEnv, n: int = 500, *,
                       generator: torch.Generator | None = None,
                       num_threads: int = 1) -> tuple[EvalResult, bool, int]:
    """Evaluate deterministically and, unless every episode succeeded, also with sampled actions.

    A deterministic policy (the mean action) is usually the better one, but not always: one
    that learned to slide off a wall by the noise of its actions can get stuck on the mean.
    Returns ``(the better evaluation, whether it is the deterministic one, env steps of both)``;
    ties go to the deterministic policy.
    """
    generator = generator if generator is not None else torch.Generator().manual_seed(0)
    det = evaluate(policy, make_env, n, generator=generator, num_threads=num_threads)
    if det.successes == n:
        return det, True, det.env_steps
    sampled = evaluate(policy, make_env, n, generator=generator, deterministic=False,
                       num_threads=num_threads)
    steps = det.env_steps + sampled.env_steps
    return (sampled, False, steps) if sampled.p > det.p else (det, True, steps)
