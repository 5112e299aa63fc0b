"""The edge task: turn a base env into the reach-avoid task of one abstract-graph edge ``u -> u'``.

:func:`make_edge_env` returns
``TransformedEnv(base, Compose(EdgeTaskTransform(...), StepCounter(horizon)))`` after installing
the edge's start sampler on the base env (the states where the source vertex was reached).
Keys of each step's ``"next"``:

* ``"state"`` — unchanged, the physical state regions talk about;
* ``"observation"`` — ``cat(base observation, TargetFeatures(state))``; in 2-D that is the
  paper's ``(x, y, angle, distance)`` to the target's anchor point — with "geodesic" shaping,
  the angle of the first stretch of the shortest path and its length instead (the policy sees
  the way its reward measures);
* ``"reward"`` — DiRL-style shaped reward (below);
* ``"success"`` / ``"violated"`` — bool ``[N, 1]``: the target was reached while safe / the safety
  region was left;
* ``"terminated"`` — OR-ed with ``success | violated``; ``"truncated"`` after ``horizon`` steps.

The ``"action"`` goes to the base env as it is, or, with ``EdgeReward.action_frame = "path"``
(the rooms worlds' default), with its heading turned by the observed angle feature
(:func:`path_frame_to_world`): heading 0 then follows the way to the target.

Reward (:class:`EdgeReward`), evaluated on the state ``s'`` after each step (``s`` before it),
with ``phi(s) = clamp(rho_target(s), -scale, scale) / scale`` in ``[-1, 1]``::

    r = phi(s')                                             # shaping = "distance" (DiRL's)
      | phi(s') - phi(s)                                    # shaping = "progress"
        + success_bonus     * [success]                     # the step that reaches the target
        - violation_penalty * [violated]                    # the step that leaves the safe set

"distance" pays every step by how far the target still is, so waiting close to it beats a
detour that first leads away. "progress" is potential-based shaping (Ng, Harada & Russell,
1999): it sums to ``phi(end) - phi(start)`` over any episode, so a detour costs nothing in the
end and the optimal policies are those of the unshaped reach task.

``rho`` is the region robustness (signed distance; ``±inf`` for EVERYTHING/NOTHING, hence the
clamp). ``scale`` defaults to the diameter of the base env's bounded state spec (so the target
term is never saturated inside the world), else 100. ``violation_penalty`` defaults to the
horizon: since the target term is ``>= -1`` per step, ending an episode by leaving the safe set
is never better than staying safe until the horizon. A step that reaches the target *and* leaves
the safe set is a violation, not a success (DiRL: success needs every state safe). Episodes start
with ``success = violated = False``: reaching is judged on states after steps, so a start state
already inside the target succeeds on the first step that stays there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs import Compose, EnvBase, StepCounter, Transform, TransformedEnv

from autospec.settings import ConfigBase, setting
from autospec.specs import EVERYTHING, Region, SpecError

from .geodesic import GeodesicField, geodesic_field
from .samplers import NearTargetSampler, StartSampler

__all__ = [
    "EdgeReward",
    "TargetFeatures",
    "edge_geodesic",
    "EdgeTaskTransform",
    "finite_bounds",
    "make_edge_env",
    "num_target_features",
    "path_frame_to_world",
    "target_anchor",
    "target_features",
]

SHAPINGS = ("distance", "progress", "geodesic")
"""the reward shapings of :class:`EdgeReward`"""

ACTION_FRAMES = ("world", "path")
"""the frames an edge policy's heading may be given in (:attr:`EdgeReward.action_frame`)"""

DEFAULT_SCALE = 100.0
"""Robustness scale used when the base env's state spec is unbounded."""


def num_target_features(state_dim: int) -> int:
    """How many features :func:`target_features` adds: 2 in 2-D (angle, distance), else D + 1."""
    return 2 if state_dim == 2 else state_dim + 1


def target_features(state: torch.Tensor, target_anchor: torch.Tensor) -> torch.Tensor:
    """Task features of a target anchor point seen from ``state``; a pure tensor function.

    :param state: ``[..., D]`` states.
    :param target_anchor: ``[D]`` or ``[..., D]`` anchor points (see :func:`target_anchor`).
        ``nan`` in a coordinate means "the target does not constrain it": that coordinate's
        offset counts as 0.
    :returns: for ``D == 2``: ``[..., 2]`` = ``(angle, distance)`` of the offset
        ``anchor - state`` (``angle = atan2(dy, dx)`` in ``[-pi, pi]``); otherwise
        ``[..., D + 1]`` = (unit direction, distance), the direction being 0 at distance 0.
    """
    if not state.is_floating_point():
        state = state.to(torch.get_default_dtype())
    anchor = target_anchor.to(dtype=state.dtype, device=state.device)
    if anchor.shape[-1] != state.shape[-1]:
        raise ValueError(f"target_features: anchor has {anchor.shape[-1]} coordinates, the state "
                         f"has {state.shape[-1]}")
    offset = torch.nan_to_num(anchor - state, nan=0.0)
    dist = torch.linalg.vector_norm(offset, dim=-1, keepdim=True)
    if state.shape[-1] == 2:
        return torch.cat((torch.atan2(offset[..., 1:2], offset[..., 0:1]), dist), dim=-1)
    direction = offset / dist.clamp_min(1e-12)
    return torch.cat((direction, dist), dim=-1)


def path_frame_to_world(action: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
    """A heading action ``(v, theta)`` ``[..., 2]`` given in the path frame, in the world's:
    ``theta + angle / pi``, ``angle`` the first of the 2-D target ``features`` ``[..., 2]``.

    In the world's frame the zero action, near which an untrained policy starts, heads along
    +x: edges whose way leads along -x past an obstacle learned far worse than their mirror
    images (``docs/results.md``). In the path frame theta = 0 follows the way to the target,
    whatever its direction. The world wraps the heading round (theta lands in [-2, 2]).
    """
    heading = action[..., 1] + features[..., 0].to(action.dtype) * (1.0 / math.pi)
    return torch.stack((action[..., 0], heading), dim=-1)


@dataclass(frozen=True, eq=False)
class TargetFeatures:
    """The task features of one edge, ``state [..., D] -> [..., num_target_features(D)]``.

    Without a field: :func:`target_features` of the target's anchor. With a geodesic field
    (2-D): ``(angle, distance)`` of the shortest path through free and safe space — the angle
    of its first stretch (:meth:`GeodesicField.direction`) and its length — falling back to the
    anchor's where the field has no path to follow (inside the target, cut off from it). The
    edge env and the composed policy build the same one (:func:`edge_geodesic`), so an edge
    policy sees the same observation in both.
    """

    anchor: torch.Tensor
    field: GeodesicField | None = None

    @staticmethod
    def of(target: Region, state_dim: int, field: GeodesicField | None = None) -> "TargetFeatures":
        return TargetFeatures(target_anchor(target, state_dim), field)

    def __call__(self, state: torch.Tensor) -> torch.Tensor:
        straight = target_features(state, self.anchor)
        if self.field is None:
            return straight
        on_grid = state.cpu()                      # the field's grid lives on the CPU
        direction = self.field.direction(on_grid).to(straight.device, straight.dtype)
        distance = self.field(on_grid).to(straight.device, straight.dtype)
        angle = torch.atan2(direction[..., 1], direction[..., 0])
        ok = torch.isfinite(angle) & torch.isfinite(distance)
        return torch.where(ok[..., None], torch.stack((angle, distance), dim=-1), straight)


def target_anchor(target: Region, state_dim: int) -> torch.Tensor:
    """The point the task features point at: the centre of ``target``'s bounding box, ``[D]``.

    Fallbacks per coordinate: bounded on one side only (e.g. a half-space) -> that finite bound
    (the boundary the agent has to cross); unbounded on both sides or not constrained by the
    target at all -> ``nan`` (:func:`target_features` then ignores that coordinate).
    """
    target.check_state_dim(state_dim, where="edge target")
    anchor = torch.full((state_dim,), math.nan, dtype=torch.float32)
    lo, hi = target.bounding_box()
    for j, d in enumerate(target.dims):
        a, b = float(lo[j]), float(hi[j])
        if math.isfinite(a) and math.isfinite(b):
            anchor[d] = (a + b) / 2 if b >= a else math.nan  # empty box: nothing to point at
        elif math.isfinite(a):
            anchor[d] = a
        elif math.isfinite(b):
            anchor[d] = b
    return anchor


@dataclass(frozen=True)
class EdgeReward(ConfigBase):
    """Shaped reward of an edge task (see the module docstring for the formula); the scenario
    file's ``[reward]`` table."""

    scale: float | None = setting(None, gt=0)
    """Robustness at which the target term saturates at ±1; None: the state box diameter."""
    success_bonus: float = 1.0
    """Added on the step that reaches the target (safely)."""
    violation_penalty: float | None = None
    """Subtracted on the step that leaves the safety region; None: the horizon."""
    shaping: str = setting("distance", choices=SHAPINGS)
    """"distance" (the target robustness after each step, DiRL's), "progress" (its change
    over the step: potential-based, detours are not penalised) or "geodesic" ("distance" with
    the length of the shortest path through free and safe space instead of the straight
    line; rooms worlds only, see `autospec.envs.geodesic`)."""
    geodesic_cell: float = setting(0.25, gt=0)
    """Grid cell side of the "geodesic" distance, in state units (resolves passages about
    two cells wide)."""
    geodesic_clearance: float = setting(0.5, ge=0)
    """Steps closer than this to a wall or the safe set's edge count up to 4x their length in
    the "geodesic" distance (`GeodesicField`'s ``clearance``): paths keep off corners and
    slivers."""
    action_frame: str = setting("world", choices=ACTION_FRAMES)
    """the frame of the policy's heading in worlds whose action is one (rooms): "world" (the
    world's own: theta = 0 heads along +x) or "path" (theta = 0 heads along the observed
    angle feature, the first stretch of the way to the target; see `path_frame_to_world`)."""


def finite_bounds(spec: TensorSpec | None, *, per_copy: bool = False
                  ) -> tuple[torch.Tensor, torch.Tensor] | None:
    """``(low, high)`` of a ``Bounded`` spec whose bounds are all finite, else None.

    :param per_copy: return the bounds of one copy of a batched spec (``[D]``, its first row)
        instead of the whole ``[..., D]``.
    """
    if not isinstance(spec, Bounded):
        return None
    low, high = spec.space.low, spec.space.high
    if not bool(torch.isfinite(low).all() and torch.isfinite(high).all()):
        return None
    if per_copy:
        low, high = low.reshape(-1, spec.shape[-1])[0], high.reshape(-1, spec.shape[-1])[0]
    return low, high


def _state_box_diameter(env: EnvBase) -> float | None:
    bounds = finite_bounds(env.full_observation_spec.get("state", None), per_copy=True)
    if bounds is None:
        return None
    lo, hi = (b.double().cpu().numpy() for b in bounds)
    diam = float(np.linalg.norm(hi - lo))
    return diam if diam > 0 else None


class EdgeTaskTransform(Transform):
    """The reach-avoid task of one edge, as a TorchRL transform (use :func:`make_edge_env`).

    :param target: the region to reach.
    :param safety: the region to stay in (:data:`EVERYTHING` for no constraint).
    :param state_dim: dimension of the base env's ``"state"``.
    :param scale: robustness scale of the reward (resolved, > 0).
    :param success_bonus: reward added on success.
    :param violation_penalty: reward subtracted on violation.
    :param shaping: "distance", "progress" or "geodesic" (see :class:`EdgeReward`).
    :param geodesic: the distance field "geodesic" shaping measures with.
    """

    def __init__(self, target: Region, safety: Region, state_dim: int, *, scale: float,
                 success_bonus: float, violation_penalty: float,
                 shaping: str = "distance", geodesic: GeodesicField | None = None,
                 path_frame: bool = False) -> None:
        super().__init__(in_keys=["state", "observation"],
                         out_keys=["observation", "reward", "success", "violated"])
        target.check_state_dim(state_dim, where="edge target")
        safety.check_state_dim(state_dim, where="edge safety region")
        self.target = target
        self.safety = safety
        self.state_dim = state_dim
        self.scale = float(scale)
        self.success_bonus = float(success_bonus)
        self.violation_penalty = float(violation_penalty)
        self.progress = shaping == "progress"
        if (shaping == "geodesic") != (geodesic is not None):
            raise ValueError("EdgeTaskTransform: a geodesic field goes with shaping='geodesic' "
                             "and only with it")
        self.geodesic = geodesic
        self.features = TargetFeatures.of(target, state_dim, geodesic)
        self.num_features = num_target_features(state_dim)
        if path_frame and state_dim != 2:
            raise ValueError("EdgeTaskTransform: the path frame needs 2-D target features "
                             "(angle, distance)")
        self.path_frame = path_frame
        self.distance_bound = max(self.scale, geodesic.max_distance if geodesic else 0.0)
        """a bound of the distance feature, for the observation spec (features past it are
        not clipped: straight distances stay within the world's diameter)"""

    def _observe(self, td: TensorDictBase) -> None:
        obs = td.get("observation")
        feats = self.features(td.get("state")).to(obs.dtype)
        td.set("observation", torch.cat((obs, feats), dim=-1))

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        """The policy's path-frame action in the world's frame, for the base env (the step's
        input is a shallow copy, so the collected ``"action"`` stays the policy's own)."""
        if self.path_frame:
            feats = tensordict.get("observation")[..., -self.num_features:]
            tensordict.set("action", path_frame_to_world(tensordict.get("action"), feats))
        return tensordict

    def _reset(self, tensordict: TensorDictBase,
               tensordict_reset: TensorDictBase) -> TensorDictBase:
        self._observe(tensordict_reset)
        shape, device = (*tensordict_reset.batch_size, 1), tensordict_reset.get("state").device
        tensordict_reset.set("success", torch.zeros(shape, dtype=torch.bool, device=device))
        tensordict_reset.set("violated", torch.zeros(shape, dtype=torch.bool, device=device))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        state = next_tensordict.get("state")
        rho = self.target.robustness(state)
        safe = self.safety.robustness(state) > 0
        success = (rho > 0) & safe
        violated = ~safe
        shaped = self._potential(rho if self.geodesic is None else self._geodesic_rho(rho, state))
        if self.progress:
            shaped = shaped - self._potential(self.target.robustness(tensordict.get("state")))
        reward = shaped + self.success_bonus * success - self.violation_penalty * violated
        end = (success | violated).unsqueeze(-1)
        next_tensordict.set("reward", reward.unsqueeze(-1).to(torch.float32))
        next_tensordict.set("success", success.unsqueeze(-1))
        next_tensordict.set("violated", violated.unsqueeze(-1))
        next_tensordict.set("terminated", next_tensordict.get("terminated") | end)
        next_tensordict.set("done", next_tensordict.get("done") | end)
        self._observe(next_tensordict)
        return next_tensordict

    def _geodesic_rho(self, rho: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """Outside the target: minus the longer of the straight and the geodesic distance
        (the grid can put a state's cell at distance 0 while the state is not yet in)."""
        far = torch.maximum(-rho, self.geodesic(state.cpu()).to(rho.device, rho.dtype))
        return torch.where(rho > 0, rho, -far)

    def _potential(self, rho: torch.Tensor) -> torch.Tensor:
        return rho.clamp(-self.scale, self.scale) / self.scale

    def near_target_sampler(self, base_env: EnvBase, starts: int = 256
                            ) -> NearTargetSampler | None:
        """Free, safe states no farther from the target (by the reward's distance) than the
        farthest of ``starts`` draws of ``base_env``'s start sampler: what exploring starts
        draw from near the target. None where the world has no map of its free space (only
        rooms worlds have one) or no start state can reach the target."""
        layout = getattr(base_env, "layout", None)
        sampler = getattr(base_env, "start_sampler", None)
        if not hasattr(layout, "free_boxes") or sampler is None:
            return None
        distance = self._distance
        first = sampler(starts, torch.Generator().manual_seed(0)).to(torch.float32).cpu()
        d = distance(first)
        d = d[torch.isfinite(d)]
        if not d.numel() or float(d.max()) <= 0:
            return None
        return NearTargetSampler(tuple(layout.free_boxes()), self.target, self.safety,
                                 distance, float(d.max()))

    def _distance(self, state: torch.Tensor) -> torch.Tensor:
        """Distance to the target as the reward measures it (0 inside)."""
        rho = self.target.robustness(state).to(torch.float32)
        straight = (-rho).clamp(min=0.0)
        if self.geodesic is None:
            return straight
        return torch.where(rho > 0, torch.zeros_like(rho),
                           torch.maximum(straight, self.geodesic(state).to(torch.float32)))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError("EdgeTaskTransform needs the env step (it shapes rewards and "
                           "terminations); use it inside a TransformedEnv, not stand-alone")

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        obs = observation_spec["observation"]
        shape = (*obs.shape[:-1], obs.shape[-1] + self.num_features)
        observation_spec["observation"] = self._observation_spec(obs, shape)
        flag_shape = (*observation_spec.shape, 1)
        for key in ("success", "violated"):
            observation_spec[key] = Categorical(2, shape=flag_shape, dtype=torch.bool,
                                                device=obs.device)
        return observation_spec

    def _observation_spec(self, obs: TensorSpec, shape: tuple[int, ...]) -> TensorSpec:
        """``Bounded`` when the base observation is (the features' bounds appended: angle in
        ``[-pi, pi]`` or a unit direction, distance in ``[0, distance_bound]``), else
        ``Unbounded``. Learners may normalise by it (``PPOConfig.normalize_observations``)."""
        bounds = finite_bounds(obs)
        if bounds is None:
            return Unbounded(shape=shape, dtype=obs.dtype, device=obs.device)
        d = self.state_dim
        f_lo = [-math.pi, 0.0] if d == 2 else [-1.0] * d + [0.0]
        f_hi = [math.pi, self.distance_bound] if d == 2 else [1.0] * d + [self.distance_bound]
        lo, hi = (torch.cat((b, torch.tensor(f, dtype=obs.dtype, device=b.device)
                             .expand(*obs.shape[:-1], -1)), -1)
                  for b, f in zip(bounds, (f_lo, f_hi)))
        return Bounded(low=lo, high=hi, shape=shape, dtype=obs.dtype, device=obs.device)

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        reward = reward_spec["reward"]
        reward_spec["reward"] = Unbounded(shape=reward.shape, dtype=torch.float32,
                                          device=reward.device)
        return reward_spec


def make_edge_env(base_env: EnvBase, target: Region, safety: Region = EVERYTHING,
                  start_sampler: StartSampler | None = None, horizon: int = 20, *,
                  reward: EdgeReward = EdgeReward()) -> TransformedEnv:
    """The task of one edge ``u -> u'`` on ``base_env`` (see the module docstring).

    :param base_env: a batched AutoSpec base env (``"state"``, ``"observation"``, ``state_dim``,
        ``set_start_sampler``, ``generator``).
    :param target: the region ``beta(u')`` to reach.
    :param safety: the edge's safety region ``beta(e)`` (leaving it ends the episode).
    :param start_sampler: where episodes start (e.g. arrival states of the edge into ``u``);
        installed on ``base_env``. ``None`` keeps the base env's current sampler.
    :param horizon: steps per episode before truncation (DiRL: 20 per edge in 9 rooms).
    :param reward: reward shaping parameters.
    :returns: ``TransformedEnv(base_env, Compose(EdgeTaskTransform, StepCounter(horizon)))``.
    :raises SpecError: if a region needs more state dims than the base env has.
    :raises ValueError: for a bad horizon, a base env without the contract, or a start sampler
        whose draws have the wrong shape.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"make_edge_env: horizon must be a positive int, got {horizon!r}")
    for attr in ("state_dim", "set_start_sampler", "generator"):
        if not hasattr(base_env, attr):
            raise ValueError(f"make_edge_env: base env {type(base_env).__name__} lacks "
                             f"{attr!r} (not an AutoSpec base env)")
    if not isinstance(target, Region) or not isinstance(safety, Region):
        raise SpecError(f"make_edge_env: target and safety must be Regions, got "
                        f"{type(target).__name__} and {type(safety).__name__}")
    state_dim = int(base_env.state_dim)
    if start_sampler is not None:
        probe = start_sampler(2, torch.Generator().manual_seed(0))
        if not isinstance(probe, torch.Tensor) or tuple(probe.shape) != (2, state_dim):
            got = tuple(probe.shape) if isinstance(probe, torch.Tensor) else type(probe).__name__
            raise ValueError(f"make_edge_env: start sampler {start_sampler!r} draws {got} for "
                             f"n=2, expected (2, {state_dim})")
        base_env.set_start_sampler(start_sampler)
    scale = reward.scale or _state_box_diameter(base_env) or DEFAULT_SCALE
    field = edge_geodesic(base_env, target, safety, reward)
    if field is not None:
        scale = reward.scale or max(scale, field.max_distance)
    penalty = float(horizon) if reward.violation_penalty is None else reward.violation_penalty
    path_frame = reward.action_frame == "path"
    if path_frame and not getattr(base_env, "heading_action", False):
        raise ValueError(f"make_edge_env: action_frame='path' needs a world whose action is a "
                         f"heading (rooms); {type(base_env).__name__}'s is not — use "
                         f"action_frame='world'")
    task = EdgeTaskTransform(target, safety, state_dim, scale=scale,
                             success_bonus=reward.success_bonus, violation_penalty=penalty,
                             shaping=reward.shaping, geodesic=field, path_frame=path_frame)
    return TransformedEnv(base_env, Compose(task, StepCounter(max_steps=horizon)))


def edge_geodesic(base_env: EnvBase, target: Region, safety: Region,
                  reward: EdgeReward) -> GeodesicField | None:
    """The geodesic field of an edge under ``reward`` (None unless its shaping is "geodesic"),
    on a base env whose ``layout`` lists its free boxes."""
    if reward.shaping != "geodesic":
        return None
    layout = getattr(base_env, "layout", None)
    if not hasattr(layout, "free_boxes"):
        raise ValueError(f"make_edge_env: shaping='geodesic' needs a rooms world (a base env "
                         f"with a layout of free boxes); {type(base_env).__name__} has none — "
                         f"use shaping='distance' or 'progress'")
    return geodesic_field(layout.free_boxes(), target, safety, reward.geodesic_cell,
                          reward.geodesic_clearance)
