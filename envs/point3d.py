"""A cheap batched 3-D point-reach world with an invisible wall (a stand-in for PandaReach).

The point plays the end effector of panda-gym's ``PandaReach-v3``: the same workspace (the
reach task's goal range, ``x, y in [-0.15, 0.15]``, ``z in [0, 0.3]``), the same action scale
(an action in ``[-1, 1]^3`` asks for a displacement of ``0.05 * action`` metres per step) and the
same start (panda-gym's neutral end-effector position, :data:`NEUTRAL_EE`). All ``N`` copies
live in one ``[N, 3]`` tensor and move in one fused tensor function, :func:`point3d_step`.

Dynamics (pure, batched)::

    proposal = clamp(state + step_size * clamp(action, -1, 1), workspace.lo, workspace.hi)
    next     = state     if segment(state -> proposal) touches the wall (closed box)
               proposal  otherwise

The wall is an axis-aligned :class:`~autospec.specs.Box`. A step whose straight segment would
touch it — not just a step that would end inside it, so a 5 cm step cannot jump through a
2 cm slab — is **refused**: the point stays where it was (the rule of the rooms world, where a
step through a wall is refused). The test is against the *closed* box, so the point can never
stand on a face either: regions use ``contains = robustness > 0``, and a point on the face would
have ``!WALL`` robustness exactly 0, i.e. violate ``ensuring !WALL``. The wall is not part of
the observation: ``"observation"`` equals ``"state"`` (the position).

Because the workspace is convex and the proposal is clamped into it first, the segment the
wall test checks is the whole path of the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded
from torchrl.envs import EnvBase

from autospec.specs import Box, SpecError

from .base_specs import set_base_specs
from .samplers import FixedSampler, StartSampler, StartSamplerSlot

__all__ = [
    "NEUTRAL_EE", "PANDA_WORKSPACE", "PANDA_STEP_SIZE", "Point3DParams", "point3d_step",
    "segment_hits_box", "draw_starts", "draw_starts_and_sims", "Point3DEnv",
]

#: panda-gym's neutral end-effector position of ``PandaReach-v3`` (metres, world frame;
#: measured with ``panda_gym`` 3.0.7: the robot's base is at ``(-0.6, 0, 0)``).
NEUTRAL_EE: tuple[float, float, float] = (0.0384396701, 0.0, 0.1974001430)

#: The reach task's goal range (``goal_range = 0.3``): where PandaReach puts its goals.
PANDA_WORKSPACE: Box = Box((-0.15, -0.15, 0.0), (0.15, 0.15, 0.3))

#: panda-gym scales an end-effector action by 0.05 m ("limit maximum change in position").
PANDA_STEP_SIZE: float = 0.05


def _check_xyz_box(box: Box, what: str) -> None:
    if not isinstance(box, Box):
        raise SpecError(f"{what} must be a Box over dims (0, 1, 2), got {type(box).__name__}")
    if tuple(box.dims) != (0, 1, 2):
        raise SpecError(f"{what} must be a Box over dims (0, 1, 2) (x, y, z), got "
                        f"{box.describe()} over dims {box.dims}")


@dataclass(frozen=True)
class Point3DParams:
    """Geometry of the point world (immutable; shared by every copy of the batch)."""

    workspace: Box = PANDA_WORKSPACE
    """Where the point may be; every step's target is clamped into it."""
    wall: Box | None = None
    """The invisible wall (a closed box the point's path may not touch); ``None``: no wall."""
    step_size: float = PANDA_STEP_SIZE
    """Metres moved per step at ``|action| = 1`` along an axis (panda-gym: 0.05)."""

    def __post_init__(self) -> None:
        _check_xyz_box(self.workspace, "Point3DParams.workspace")
        if self.wall is not None:
            _check_xyz_box(self.wall, "Point3DParams.wall")
        if not (isinstance(self.step_size, (int, float)) and math.isfinite(self.step_size)
                and self.step_size > 0):
            raise SpecError(f"Point3DParams.step_size must be a finite number > 0, got "
                            f"{self.step_size!r}")
        object.__setattr__(self, "step_size", float(self.step_size))

    def tensors(self, dtype: torch.dtype = torch.float32,
                device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
        """The geometry as tensors: ``ws_lo, ws_hi`` and (with a wall) ``wall_lo, wall_hi``."""
        out = {"ws_lo": torch.tensor(self.workspace.lo, dtype=dtype, device=device),
               "ws_hi": torch.tensor(self.workspace.hi, dtype=dtype, device=device)}
        if self.wall is not None:
            out["wall_lo"] = torch.tensor(self.wall.lo, dtype=dtype, device=device)
            out["wall_hi"] = torch.tensor(self.wall.hi, dtype=dtype, device=device)
        return out


def segment_hits_box(p: torch.Tensor, q: torch.Tensor, lo: torch.Tensor,
                     hi: torch.Tensor) -> torch.Tensor:
    """Whether the straight segment ``p -> q`` touches the closed box ``[lo, hi]``.

    Slab test (Kay–Kajiya), batched over the leading dims: the segment ``p + t (q - p)``,
    ``t in [0, 1]``, meets the box iff the intersection of the per-axis parameter intervals
    is non-empty. An axis along which the segment does not move contributes ``(-inf, inf)``
    if ``p`` lies within the box's extent on that axis and the empty interval otherwise.

    :param p: segment starts ``[..., D]``.
    :param q: segment ends ``[..., D]``.
    :param lo: box lower corner ``[D]``.
    :param hi: box upper corner ``[D]``.
    :return: boolean ``[...]``; touching a face or an edge counts as hitting.
    """
    d = q - p
    moving = d != 0
    safe_d = torch.where(moving, d, torch.ones_like(d))
    t1 = (lo - p) / safe_d
    t2 = (hi - p) / safe_d
    within = (p >= lo) & (p <= hi)
    inf = torch.full_like(d, math.inf)
    t_in = torch.where(moving, torch.minimum(t1, t2), torch.where(within, -inf, inf))
    t_out = torch.where(moving, torch.maximum(t1, t2), torch.where(within, inf, -inf))
    enter = t_in.amax(dim=-1)
    leave = t_out.amin(dim=-1)
    return (enter <= leave) & (leave >= 0) & (enter <= 1)


def point3d_step(state: torch.Tensor, action: torch.Tensor, params: Point3DParams,
                 tensors: dict[str, torch.Tensor] | None = None,
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """One step of the point world (pure function of its arguments).

    :param state: positions ``[..., 3]``.
    :param action: actions ``[..., 3]``; clamped to ``[-1, 1]``.
    :param params: the geometry.
    :param tensors: ``params.tensors(state.dtype)`` precomputed (optional, for speed).
    :return: ``(next_state, refused)``: the new positions ``[..., 3]`` and a boolean ``[...]``
        that is true where the wall refused the step (there ``next_state == state``).
    """
    t = params.tensors(state.dtype, state.device) if tensors is None else tensors
    proposal = state + params.step_size * action.clamp(-1.0, 1.0)
    proposal = torch.minimum(torch.maximum(proposal, t["ws_lo"]), t["ws_hi"])
    if params.wall is None:
        return proposal, torch.zeros(state.shape[:-1], dtype=torch.bool, device=state.device)
    refused = segment_hits_box(state, proposal, t["wall_lo"], t["wall_hi"])
    return torch.where(refused.unsqueeze(-1), state, proposal), refused


def _reset_mask(tensordict: TensorDictBase | None, n: int,
                device: torch.device | str = "cpu") -> torch.Tensor:
    """The rows to reset, ``[n]`` bool on ``device``, from an optional ``"_reset"`` entry
    (``[n]`` or ``[n, 1]``)."""
    mask = None if tensordict is None else tensordict.get("_reset", None)
    if mask is None:
        return torch.ones(n, dtype=torch.bool, device=device)
    return mask.reshape(n, -1).any(-1).to(device)


def draw_starts(sampler: StartSampler, k: int, generator: torch.Generator, state_dim: int,
                env_name: str) -> torch.Tensor:
    """Call ``sampler(k, generator)`` and check what comes back (``[k, state_dim]``, finite);
    float32 on the generator's device."""
    return _checked_starts(sampler(k, generator), sampler, k, generator, state_dim, env_name)


def draw_starts_and_sims(sampler: StartSampler, k: int, generator: torch.Generator,
                         state_dim: int, env_name: str
                         ) -> tuple[torch.Tensor, torch.Tensor | None]:
    """:func:`draw_starts`, with the simulator states of the draws where the sampler knows
    them (its ``draw(k, generator) -> (states, sim_states | None)``; rows of ``nan``: none)."""
    draw = getattr(sampler, "draw", None)
    if draw is None:
        return draw_starts(sampler, k, generator, state_dim, env_name), None
    starts, sims = draw(k, generator)
    return _checked_starts(starts, sampler, k, generator, state_dim, env_name), sims


def _checked_starts(starts: Any, sampler: StartSampler, k: int, generator: torch.Generator,
                    state_dim: int, env_name: str) -> torch.Tensor:
    if not isinstance(starts, torch.Tensor):
        raise SpecError(f"{env_name}: the start sampler {sampler!r} returned "
                        f"{type(starts).__name__}, expected a Tensor[{k}, {state_dim}]")
    if tuple(starts.shape) != (k, state_dim):
        raise SpecError(f"{env_name}: the start sampler {sampler!r} returned shape "
                        f"{tuple(starts.shape)} for {k} start(s), expected ({k}, {state_dim})")
    starts = starts.to(generator.device, torch.float32)
    if not torch.isfinite(starts).all():
        raise SpecError(f"{env_name}: the start sampler {sampler!r} returned non-finite states")
    return starts


class Point3DEnv(StartSamplerSlot, EnvBase):
    """``N`` points in a 3-D workspace with an invisible wall; follows the base-env contract.

    Keys: ``"state"`` and ``"observation"``, both float32 ``[N, 3]`` (the position; the wall is
    not observed), ``"action"`` in ``[-1, 1]^3``, ``"reward"`` (always 0: the edge task supplies
    the reward), ``"done"`` / ``"terminated"`` (always false: the edge task decides).
    Start states come from the start sampler (default: :data:`NEUTRAL_EE`, like PandaReach's
    reset) and must lie in the workspace and outside the wall.

    :param num_envs: batch size ``N``.
    :param params: the geometry.
    :param start_sampler: ``(n, generator) -> Tensor[n, 3]``; see :meth:`set_start_sampler`.
    :param seed: seed of :attr:`generator` (the only source of randomness).
    :param device: where the state, the geometry tensors, :attr:`generator` and the specs live.
    """

    state_dim: int = 3

    def __init__(self, num_envs: int = 1, params: Point3DParams | None = None, *,
                 start_sampler: StartSampler | None = None, seed: int = 0,
                 device: torch.device | str = "cpu") -> None:
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"Point3DEnv: num_envs must be a positive int, got {num_envs!r}")
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        self.params = params if params is not None else Point3DParams()
        self.num_envs = num_envs
        self.observation_dim = 3
        self._t = self.params.tensors(torch.float32, self.device)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self._sampler: StartSampler = FixedSampler(torch.tensor(NEUTRAL_EE))
        if start_sampler is not None:
            self.set_start_sampler(start_sampler)
        self._state = torch.zeros(num_envs, 3, device=self.device)
        self._make_specs()

    # ------------------------------------------------------------------ torchrl
    def _make_specs(self) -> None:
        n = self.num_envs
        lo = self._t["ws_lo"].expand(n, 3).clone()
        hi = self._t["ws_hi"].expand(n, 3).clone()
        set_base_specs(self, Bounded(low=lo, high=hi, shape=(n, 3), dtype=torch.float32),
                       Bounded(low=lo.clone(), high=hi.clone(), shape=(n, 3), dtype=torch.float32),
                       action_dim=3)

    def _out(self, state: torch.Tensor) -> dict[str, torch.Tensor]:
        n, device = self.num_envs, self.device
        return {"state": state.clone(), "observation": state.clone(),
                "done": torch.zeros(n, 1, dtype=torch.bool, device=device),
                "terminated": torch.zeros(n, 1, dtype=torch.bool, device=device)}

    def _check_starts(self, starts: torch.Tensor) -> None:
        ws = self.params.workspace
        outside = ~((starts >= self._t["ws_lo"]) & (starts <= self._t["ws_hi"])).all(-1)
        if outside.any():
            bad = starts[outside][0].tolist()
            raise SpecError(f"Point3DEnv: start state {bad} lies outside the workspace "
                            f"{ws.describe()}")
        if self.params.wall is not None:
            inside = ((starts >= self._t["wall_lo"]) & (starts <= self._t["wall_hi"])).all(-1)
            if inside.any():
                bad = starts[inside][0].tolist()
                raise SpecError(f"Point3DEnv: start state {bad} lies in the wall "
                                f"{self.params.wall.describe()} (closed box)")

    def _reset(self, tensordict: TensorDictBase | None, **kwargs) -> TensorDictBase:
        mask = _reset_mask(tensordict, self.num_envs, self.device)
        k = int(mask.sum())
        state = self._state.clone()
        if k:
            starts = draw_starts(self._sampler, k, self.generator, 3, "Point3DEnv")
            self._check_starts(starts)
            state[mask] = starts
        self._state = state
        return TensorDict(self._out(state), batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").to(torch.float32)
        self._state, _ = point3d_step(self._state, action, self.params, self._t)
        out = self._out(self._state)
        out["reward"] = torch.zeros(self.num_envs, 1, device=self.device)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self.generator.seed()  # a non-deterministic seed, as torch does
        else:
            self.generator.manual_seed(int(seed))
