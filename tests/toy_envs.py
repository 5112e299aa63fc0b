"""A tiny batched edge task that follows the edge-env contract of ``autospec.envs.edge_task``.

The trainer tests use it (next to a real 9-rooms edge, :func:`nine_rooms_edge_factory`) so
that most of them depend on nothing but the contract:

* ``"observation"`` float32 ``[N, obs_dim]`` — what the agent sees;
* ``"state"`` float32 ``[N, D]`` — the physical state the regions talk about;
* ``"action"`` in ``[-1, 1]^A``;
* ``"reward"``; ``"terminated"`` on success or violation; ``"truncated"`` by a
  :class:`~torchrl.envs.StepCounter` horizon;
* bool flags ``"success"`` and ``"violated"`` ``[N, 1]`` in each step's ``"next"`` tensordict.

The world is a 2-D point in ``[0, size]^2`` that moves by ``step_size * action`` per step
(clipped to the square). Reward is the target's robustness at the new state (dense,
negative until the target is reached) plus ``violation_penalty`` on the step that leaves
the safe region — DiRL's edge reward.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase, StepCounter, TransformedEnv

from autospec.envs.samplers import StartSampler
from autospec.specs import EVERYTHING, Box, Region

__all__ = ["PointReachEnv", "make_toy_edge_env", "toy_edge_factory", "GoalSeeker", "goal_policy",
           "START", "TARGET", "OBSTACLE", "nine_rooms_edge_factory", "constant_policy"]


class PointReachEnv(EnvBase):
    """``N`` copies of a 2-D point-reach edge task held in tensors, stepped in one call.

    :param num_envs: number of parallel copies ``N``.
    :param target: the region to reach (over state dims 0, 1).
    :param safety: the region to stay in; leaving it terminates the episode as violated.
    :param start_sampler: ``(n, generator) -> [n, 2]`` start states for the rows being reset.
    :param size: side of the square world.
    :param step_size: largest displacement per step and per coordinate.
    :param violation_penalty: reward added on the step that violates safety.
    """

    def __init__(self, num_envs: int, target: Region, safety: Region,
                 start_sampler: StartSampler, *, size: float = 10.0, step_size: float = 1.0,
                 violation_penalty: float = -5.0) -> None:
        super().__init__(batch_size=torch.Size([num_envs]))
        self.target, self.safety, self.start_sampler = target, safety, start_sampler
        self.size, self.step_size, self.violation_penalty = size, step_size, violation_penalty
        lo, hi = target.bounding_box()
        self._goal = torch.tensor((lo + hi) / 2, dtype=torch.float32)
        self.rng = torch.Generator().manual_seed(0)
        self._state = torch.zeros(num_envs, 2)
        n = num_envs
        self.observation_spec = Composite(
            observation=Unbounded((n, 4), dtype=torch.float32),
            state=Bounded(0.0, size, (n, 2), dtype=torch.float32),
            success=Binary(n=1, shape=(n, 1), dtype=torch.bool),
            violated=Binary(n=1, shape=(n, 1), dtype=torch.bool),
            shape=(n,))
        self.action_spec = Bounded(-1.0, 1.0, (n, 2), dtype=torch.float32)
        self.reward_spec = Unbounded((n, 1), dtype=torch.float32)

    def _observe(self, s: torch.Tensor) -> torch.Tensor:
        return torch.cat([s / self.size, (self._goal - s) / self.size], dim=-1)

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        n = self.batch_size[0]
        if tensordict is not None and "_reset" in tensordict.keys():
            rows = tensordict["_reset"].reshape(n)
        else:
            rows = torch.ones(n, dtype=torch.bool)
        k = int(rows.sum())
        if k:
            self._state[rows] = self.start_sampler(k, self.rng).to(torch.float32)
        s = self._state.clone()
        flags = torch.zeros(n, 1, dtype=torch.bool)
        return TensorDict({"observation": self._observe(s), "state": s, "success": flags,
                           "violated": flags.clone()}, batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict["action"].clamp(-1.0, 1.0)
        s = (self._state + self.step_size * a).clamp(0.0, self.size)
        self._state = s
        success = self.target.contains(s).unsqueeze(-1)
        violated = ~self.safety.contains(s).unsqueeze(-1)
        reward = self.target.robustness(s).unsqueeze(-1).to(torch.float32)
        reward = reward + self.violation_penalty * violated
        return TensorDict({"observation": self._observe(s), "state": s.clone(), "reward": reward,
                           "success": success & ~violated, "violated": violated,
                           "terminated": success | violated, "done": success | violated},
                          batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(int(seed) if seed is not None else 0)


def make_toy_edge_env(num_envs: int, target: Region, safety: Region,
                      start_sampler: StartSampler, horizon: int, **kwargs) -> TransformedEnv:
    """``PointReachEnv`` wrapped in a ``StepCounter(horizon)`` (the edge-env contract)."""
    base = PointReachEnv(num_envs, target, safety, start_sampler, **kwargs)
    return TransformedEnv(base, StepCounter(max_steps=horizon))


START = Box([0.5, 0.5], [2.0, 2.0])
"""Start region of the standard toy edge."""
TARGET = Box([7.0, 7.0], [9.0, 9.0])
"""Target of the standard toy edge."""
OBSTACLE = Box([3.0, 3.0], [6.0, 6.0])
"""The box the obstacle variant must avoid (it blocks the straight line)."""


def toy_edge_factory(horizon: int = 20, *, with_obstacle: bool = False,
                     target: Region | None = None):
    """A ``make_env(num_envs)`` for the standard toy edge: from the lower-left corner
    ``START`` to ``TARGET`` (or ``target``); optionally avoiding ``OBSTACLE`` in between."""
    start = START
    target = TARGET if target is None else target
    safety = ~OBSTACLE if with_obstacle else EVERYTHING

    def sampler(n: int, generator: torch.Generator) -> torch.Tensor:
        return start.sample(n, generator)

    def make_env(num_envs: int) -> TransformedEnv:
        return make_toy_edge_env(num_envs, target, safety, sampler, horizon)

    return make_env


class GoalSeeker(torch.nn.Module):
    """A scripted policy for the toy env: full speed along the straight line to the goal."""

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        return (observation[..., 2:4] * 100.0).clamp(-1.0, 1.0)


def goal_policy() -> "TensorDictModule":
    """``GoalSeeker`` as a TensorDictModule ``"observation"`` -> ``"action"``."""
    from tensordict.nn import TensorDictModule
    return TensorDictModule(GoalSeeker(), in_keys=["observation"], out_keys=["action"])


def nine_rooms_edge_factory(target_room: tuple[int, int] = (1, 0), horizon: int = 20):
    """``make_env(num_envs)`` for a real 9-rooms edge (``autospec.envs.edge_task``): from the
    centre of room (0, 0) to the centre of ``target_room``, no safety constraint.

    Returns ``(make_env, start_region, target_region)``.
    """
    from autospec.envs.edge_task import make_edge_env
    from autospec.envs.layouts import NINE_ROOMS
    from autospec.envs.rooms import RoomsEnv
    from autospec.envs.samplers import RegionSampler

    start, target = NINE_ROOMS.room_centre(0, 0), NINE_ROOMS.room_centre(*target_room)
    sampler = RegionSampler(start, 2)

    def make_env(num_envs: int) -> TransformedEnv:
        return make_edge_env(RoomsEnv(NINE_ROOMS, num_envs), target, EVERYTHING, sampler, horizon)

    return make_env, start, target


def constant_policy(action: tuple[float, ...]) -> "TensorDictModule":
    """A TensorDictModule that always outputs ``action`` (one per row of ``"observation"``)."""
    from tensordict.nn import TensorDictModule
    a = torch.tensor(action, dtype=torch.float32)
    return TensorDictModule(lambda obs: a.expand(*obs.shape[:-1], a.numel()).clone(),
                            in_keys=["observation"], out_keys=["action"])
