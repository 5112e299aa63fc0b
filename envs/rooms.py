"""The rooms world: a point robot among walls and doors, ``N`` copies stepped in one tensor call.

Dynamics (one pure function, :func:`rooms_step`). The action ``(v, theta)`` in ``[-1, 1]^2`` is
mapped to a displacement (:func:`action_to_displacement`); ``v`` is clipped to ``[-1, 1]``, and
``theta`` outside it wraps round (a heading is periodic, so a policy whose actions overshoot the
box, ``PPOConfig.action_bound > 1``, turns on and has no preferred direction at the faces)::

    speed = MAX_STEP * (clip(v) + 1) / 2  in [0, 1]
    angle = pi * theta                    (theta = 1 and theta = -1: the same heading)
    s'    = s + speed * (cos angle, sin angle)

so the zero action moves half a unit along ``+x`` and every displacement of length ``<= 1`` is
reachable. The step is **refused** (the robot stays at ``s``) unless the whole closed segment
``[s, s']`` lies in free space (the closed union of room interiors and door rectangles, see
:mod:`autospec.envs.layouts`): a step that would enter a wall, cross a wall outside a door or clip
a door's corner is refused, even if its end point is free.

How the segment check works. Free space is a union of rectangles, but near any point only two
wall "slabs" matter: because ``room_size >= 2 * MAX_STEP``, a step from ``s`` can reach only the
nearest wall strip across ``x`` (the open slab ``p k + room < x < p k + room + wall``,
``p = room + wall``) and the nearest one across ``y``. Inside the open x-slab a point is free iff
its ``y`` lies in the closed gap of one of the two doors of that strip next to ``s`` (blocked
doors and outer walls have an empty gap); likewise for ``y``. Every other point within reach of
``s`` is inside a room. So per axis the step is fine iff the segment misses the open slab
(an exact, division-free interval test) or the other coordinate's range over the part of the
segment inside the slab (Liang-Barsky clipping) fits inside one door gap. This is element-wise
tensor code over the whole batch (one table gather, no loops, no data-dependent branches); it
is computed in float64 on the float32 segment actually taken, so an accepted step is in free
space up to float64 rounding (~1e-14). ``rooms_step(..., compiled=True)`` runs the same code
through ``torch.compile`` as one fused, vectorised loop (about 3-4x faster at large ``N``).

:class:`RoomsEnv` wraps it as a stateful :class:`torchrl.envs.EnvBase` with ``batch_size=[N]``:
keys ``"state"`` and ``"observation"`` (both the position ``(x, y)``, float32 ``[N, 2]``),
``"action"`` ``[N, 2]``, ``"reward"`` (always 0: tasks add rewards, see
:mod:`autospec.envs.edge_task`), ``"done"``/``"terminated"`` (always False).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass
from functools import lru_cache

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded
from torchrl.envs import EnvBase

from .base_specs import set_base_specs
from .layouts import MAX_STEP, NINE_ROOMS, RoomsLayout
from .samplers import RegionSampler, StartSampler, StartSamplerSlot

__all__ = [
    "LayoutTensors",
    "RoomsEnv",
    "action_to_displacement",
    "in_free_space",
    "layout_tensors",
    "rooms_step",
]

_INF = math.inf


@dataclass(frozen=True, eq=False)
class LayoutTensors:
    """A layout compiled to the lookup table the dynamics need (built by :func:`layout_tensors`).

    The neighbourhood of a point is indexed by ``(k, m)``: the nearest wall strip across ``x`` is
    strip ``k`` (between room rows ``k`` and ``k + 1``, ``-1 <= k <= rows - 1``) and across ``y``
    strip ``m``. Row ``(k + 1) * (cols + 1) + (m + 1)`` of ``gaps`` holds 8 numbers: the closed gaps
    ``(lo, hi)`` of the doors that cross x-strip ``k`` in room columns ``m`` and ``m + 1``
    (intervals in ``y``), then of the doors that cross y-strip ``m`` in room rows ``k`` and
    ``k + 1`` (intervals in ``x``). A missing door (blocked, or an outer wall) has the empty gap
    ``(+inf, -inf)``.
    """

    layout: RoomsLayout
    """The layout this was compiled from."""
    gaps: torch.Tensor
    """float64 ``[(rows + 1) * (cols + 1), 8]`` door gaps (see the class docstring)."""
    gaps_flat: torch.Tensor
    """``gaps`` flattened (row-major), for element gathers."""
    period: float
    """``room_size + wall``."""
    room_size: float
    """Side of a room."""
    wall: float
    """Wall thickness."""
    rows: int
    """Number of room rows."""
    cols: int
    """Number of room columns (the table has ``cols + 1`` entries per strip row)."""

    def to(self, device: torch.device | str) -> "LayoutTensors":
        """The same tables on ``device`` (itself when they are already there)."""
        if self.gaps.device == torch.device(device):
            return self
        gaps = self.gaps.to(device)
        return dataclasses.replace(self, gaps=gaps, gaps_flat=gaps.reshape(-1).contiguous())


@lru_cache(maxsize=64)
def layout_tensors(layout: RoomsLayout) -> LayoutTensors:
    """Compile ``layout`` into :class:`LayoutTensors` (cached per layout)."""
    R, C = layout.rows, layout.cols

    def gap(a: tuple[int, int], b: tuple[int, int]) -> tuple[float, float]:
        inside = all(0 <= r < R and 0 <= c < C for r, c in (a, b))
        g = layout.door_gap(a, b) if inside else None
        return (_INF, -_INF) if g is None else g

    rows = []
    for k in range(-1, R):
        for m in range(-1, C):
            rows.append((*gap((k, m), (k + 1, m)), *gap((k, m + 1), (k + 1, m + 1)),
                         *gap((k, m), (k, m + 1)), *gap((k + 1, m), (k + 1, m + 1))))
    gaps = torch.tensor(rows, dtype=torch.float64)
    return LayoutTensors(layout=layout, gaps=gaps, gaps_flat=gaps.reshape(-1).contiguous(),
                         period=layout.period, room_size=layout.room_size, wall=layout.wall,
                         rows=R, cols=C)


def action_to_displacement(action: torch.Tensor) -> torch.Tensor:
    """Map actions ``(v, theta)`` ``[..., 2]`` to displacements (``v`` clipped to ``[-1, 1]``).

    ``speed = MAX_STEP * (v + 1) / 2``, ``angle = pi * theta``,
    ``displacement = speed * (cos angle, sin angle)`` — exactly what :func:`rooms_step` adds.
    """
    speed = action[..., 0].clamp(-1.0, 1.0) * (0.5 * MAX_STEP) + 0.5 * MAX_STEP
    angle = action[..., 1] * math.pi
    return torch.stack((speed * torch.cos(angle), speed * torch.sin(angle)), dim=-1)


_TINY = 1e-300  # added to displacements so that 0 / 0 never happens (absorbed when |d| > 1e-284)


def _slab_excess(u: torch.Tensor, d: torch.Tensor, o: torch.Tensor, od: torch.Tensor,
                 alo: torch.Tensor, ahi: torch.Tensor, blo: torch.Tensor, bhi: torch.Tensor,
                 w: float) -> torch.Tensor:
    """``<= 0`` iff a segment is fine with respect to one wall slab (1-D float64 columns).

    ``u``: start offset from the slab's low face along the slab's axis, ``d``: displacement along
    it; ``o``, ``od``: the other coordinate and its displacement; ``(alo, ahi)``, ``(blo, bhi)``:
    the two door gaps (intervals of the other coordinate) next to the start.
    """
    e = u + d
    # > 0 iff the segment meets the open slab (0, w) along its axis (no division: exact)
    hit = torch.minimum(torch.maximum(u, e), torch.rsub(torch.minimum(u, e), w))
    # the part of the segment inside the closed slab, as a parameter interval [t0, t1]
    ds = d + _TINY
    ta = -u / ds
    tb = torch.rsub(u, w) / ds
    t0 = torch.minimum(ta, tb).clamp(min=0.0)
    t1 = torch.maximum(ta, tb).clamp(max=1.0)
    oa = o + t0 * od
    ob = o + t1 * od
    olo = torch.minimum(oa, ob)
    ohi = torch.maximum(oa, ob)
    # > 0 unless [olo, ohi] fits inside door a or door b
    outside = torch.minimum(torch.maximum(alo - olo, ohi - ahi),
                            torch.maximum(blo - olo, ohi - bhi))
    return torch.minimum(hit, outside)


def _segment_ok(sx: torch.Tensor, sy: torch.Tensor, dx: torch.Tensor, dy: torch.Tensor,
                gaps_flat: torch.Tensor, p: float, room: float, w: float,
                cols: int) -> torch.Tensor:
    """Whether segments ``(sx, sy) + [0, 1] (dx, dy)`` (1-D float64 columns) stay in free space.

    The start must be free and ``|d| <= room / 2`` (the layout guarantees ``MAX_STEP`` is).
    """
    # shifted index k + 1 of the nearest wall strip per axis (strip k is centred at
    # p k + room + w / 2); free start states keep it within [0, rows] x [0, cols]
    c = 1.5 * p - room - w / 2
    k1 = ((sx + c) * (1.0 / p)).floor()
    m1 = ((sy + c) * (1.0 / p)).floor()
    row = (k1 * (cols + 1) + m1).long()
    if torch.compiler.is_compiling():      # element gathers fuse into the vectorised loop
        g = [torch.take(gaps_flat, row * 8 + j) for j in range(8)]
    else:                                  # one row gather is cheaper op by op
        g = gaps_flat.view(-1, 8).index_select(0, row).unbind(1)
    ux = sx - k1 * p - (room - p)
    uy = sy - m1 * p - (room - p)
    vx = _slab_excess(ux, dx, sy, dy, g[0], g[1], g[2], g[3], w)
    vy = _slab_excess(uy, dy, sx, dx, g[4], g[5], g[6], g[7], w)
    return torch.maximum(vx, vy) <= 0


def _step_columns(sx32: torch.Tensor, sy32: torch.Tensor, a0: torch.Tensor, a1: torch.Tensor,
                  gaps_flat: torch.Tensor, p: float, room: float, w: float,
                  cols: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The dynamics on contiguous 1-D columns (float32 positions and actions): ``(x', y')``.

    Written as element-wise ops only, so that ``torch.compile`` fuses it into one vectorised
    loop; eager mode runs it as ~90 small ops.
    """
    speed = a0.clamp(-1.0, 1.0) * (0.5 * MAX_STEP) + 0.5 * MAX_STEP
    angle = a1 * math.pi
    ex32 = sx32 + speed * torch.cos(angle)
    ey32 = sy32 + speed * torch.sin(angle)
    # geometry in float64 on the float32 segment actually taken (exact differences)
    sx, sy = sx32.double(), sy32.double()
    ok = _segment_ok(sx, sy, ex32.double() - sx, ey32.double() - sy, gaps_flat, p, room, w, cols)
    return torch.where(ok, ex32, sx32), torch.where(ok, ey32, sy32)


_COMPILED: dict[str, object] = {}


def _compiled_step_columns():
    fn = _COMPILED.get("step")
    if fn is None:
        fn = _COMPILED["step"] = torch.compile(_step_columns, dynamic=False)
    return fn


def rooms_step(state: torch.Tensor, action: torch.Tensor, tables: LayoutTensors, *,
               compiled: bool = False) -> torch.Tensor:
    """The rooms dynamics: next states ``[..., 2]`` (float32) for states and actions ``[..., 2]``.

    Pure and batched. ``state`` must lie in free space (the env guarantees it). A step whose
    segment leaves free space is refused: the state is returned unchanged for that row.

    :param compiled: run the element-wise core through ``torch.compile`` (one fused, vectorised
        loop; the first call per batch size compiles for 5-30 s). Its vectorised cos/sin may
        differ from eager in the last float32 bit, so end points can differ by ~1e-6; the
        wall check always runs on the segment actually taken, so both are equally sound.
    """
    shape = state.shape
    s = state.reshape(-1, 2).to(torch.float32)
    a = action.reshape(-1, 2).to(torch.float32)
    args = (s[:, 0].contiguous(), s[:, 1].contiguous(), a[:, 0].contiguous(),
            a[:, 1].contiguous(), tables.gaps_flat, tables.period, tables.room_size,
            tables.wall, tables.cols)
    if not compiled:
        nx, ny = _step_columns(*args)
    else:
        try:
            nx, ny = _compiled_step_columns()(*args)
        except Exception as e:  # noqa: BLE001 - any compiler failure leaves the same dynamics
            _COMPILED["step"] = _step_columns
            warnings.warn(f"torch.compile of the rooms dynamics failed ({type(e).__name__}: "
                          f"{str(e).splitlines()[0][:200]}); stepping with the eager dynamics, "
                          f"which take the same decisions", RuntimeWarning, stacklevel=2)
            nx, ny = _step_columns(*args)
    return torch.view_as_real(torch.complex(nx, ny)).reshape(shape)


def in_free_space(points: torch.Tensor, tables: LayoutTensors) -> torch.Tensor:
    """Whether each point ``[..., 2]`` lies in the layout's (closed) free space; shape ``[...]``."""
    x = points.reshape(-1, 2).double()
    xmax, ymax = tables.layout.extent
    inside = (x[:, 0] >= 0) & (x[:, 0] <= xmax) & (x[:, 1] >= 0) & (x[:, 1] <= ymax)
    px = x[:, 0].nan_to_num(0.0).clamp(0.0, xmax)       # keep table lookups in range
    py = x[:, 1].nan_to_num(0.0).clamp(0.0, ymax)
    zero = torch.zeros_like(px)
    free = _segment_ok(px, py, zero, zero, tables.gaps_flat, tables.period, tables.room_size,
                       tables.wall, tables.cols)
    return (inside & free).reshape(points.shape[:-1])


class RoomsEnv(StartSamplerSlot, EnvBase):
    """``N`` copies of the rooms world in tensors (a stateful :class:`~torchrl.envs.EnvBase`).

    :param layout: the rooms layout (default: DiRL's 9 rooms).
    :param num_envs: number of copies ``N`` (``batch_size=[N]``).
    :param start_sampler: ``(n, generator) -> [n, 2]`` start states (default: uniform over the
        centre of room (0, 0), DiRL's start region).
    :param seed: seed of :attr:`generator`, which every random draw of the env uses.
    :param check_starts: verify that sampled start states lie in free space (cheap; a state in a
        wall would break the dynamics' invariant). Raises :class:`ValueError` otherwise.
    :param compile_dynamics: step with the ``torch.compile``-d dynamics (same rule, end points
        equal up to float32 rounding of cos/sin; the first step compiles for 5-30 s, so leave
        it off in tests and short scripts).
    :param action_noise: std of Gaussian actuation noise (see :attr:`action_noise`).
    :param device: where the state, the layout tables, :attr:`generator` and the specs live
        (start samplers draw on it, see :mod:`autospec.envs.samplers`).

    Keys: ``"state"`` / ``"observation"`` float32 ``[N, 2]`` (position; identical copies),
    ``"action"`` float32 ``[N, 2]`` in ``[-1, 1]``, ``"reward"`` ``[N, 1]`` (0),
    ``"done"`` / ``"terminated"`` bool ``[N, 1]`` (False). ``_reset`` honours the ``"_reset"``
    mask: only masked rows draw new start states.
    """

    state_dim: int = 2
    """Dimension of ``"state"``: the position ``(x, y)``."""
    heading_action: bool = True
    """The action is ``(v, theta)`` with the heading ``pi * theta``, wrapped round outside
    ``[-1, 1]``: an edge task may take theta relative to the way to its target
    (``EdgeReward.action_frame = "path"``)."""

    def __init__(self, layout: RoomsLayout = NINE_ROOMS, num_envs: int = 1, *,
                 start_sampler: StartSampler | None = None, seed: int = 0,
                 check_starts: bool = True, compile_dynamics: bool = False,
                 action_noise: float = 0.0, device: torch.device | str = "cpu") -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"RoomsEnv: num_envs must be a positive int, got {num_envs!r}")
        if not (isinstance(action_noise, (int, float)) and 0.0 <= action_noise < float("inf")):
            raise ValueError(f"RoomsEnv: action_noise must be a finite number >= 0, got "
                             f"{action_noise!r}")
        if not isinstance(layout, RoomsLayout):
            raise TypeError(f"RoomsEnv: layout must be a RoomsLayout, got {type(layout).__name__}")
        super().__init__(batch_size=torch.Size([num_envs]), device=device)
        device = self.device
        self.layout = layout
        self.tables = layout_tensors(layout).to(device)
        self.num_envs = num_envs
        self.check_starts = check_starts
        self.compile_dynamics = compile_dynamics
        self.action_noise = float(action_noise)
        """std of Gaussian noise added to every action before the move (actuation noise;
        drawn with :attr:`generator`; the step then clips ``v`` and wraps ``theta``); 0:
        deterministic"""
        self.generator = torch.Generator(device=device).manual_seed(int(seed))
        self._sampler: StartSampler = (
            start_sampler if start_sampler is not None
            else RegionSampler(layout.room_centre(0, 0), 2))
        self._state = torch.zeros(num_envs, 2, device=device)
        xmax, ymax = layout.extent
        high = torch.tensor([xmax, ymax], dtype=torch.float32, device=device)
        box = Bounded(low=torch.zeros(num_envs, 2, device=device),
                      high=high.expand(num_envs, 2), shape=(num_envs, 2), dtype=torch.float32,
                      device=device)
        set_base_specs(self, box.clone(), box.clone(), action_dim=2)

    # ------------------------------------------------------------------ contract
    @property
    def positions(self) -> torch.Tensor:
        """A copy of the current states ``[N, 2]``."""
        return self._state.clone()

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """Uniform actions in ``[-1, 1]^2`` drawn with :attr:`generator` (reproducible)."""
        a = torch.rand(self.num_envs, 2, generator=self.generator, device=self.device) * 2.0 - 1.0
        if tensordict is None:
            return TensorDict({"action": a}, batch_size=self.batch_size)
        tensordict.set("action", a)
        return tensordict

    # ------------------------------------------------------------------ EnvBase hooks
    def _draw_starts(self, n: int) -> torch.Tensor:
        starts = self._sampler(n, self.generator)
        if not isinstance(starts, torch.Tensor) or tuple(starts.shape) != (n, 2):
            got = tuple(starts.shape) if isinstance(starts, torch.Tensor) else type(starts).__name__
            raise ValueError(f"RoomsEnv: the start sampler {self._sampler!r} returned "
                             f"{got}, expected a tensor of shape ({n}, 2)")
        starts = starts.to(self.device, torch.float32)
        if self.check_starts:
            bad = ~in_free_space(starts, self.tables)
            if bool(bad.any()):
                first = starts[bad][0].tolist()
                raise ValueError(f"RoomsEnv({self.layout.name}): {int(bad.sum())} of {n} start "
                                 f"states from {self._sampler!r} lie in a wall or outside "
                                 f"the grid, e.g. {first}; sample from room interiors or doors")
        return starts

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self._state = self._draw_starts(self.num_envs).clone()
        else:
            rows = mask.reshape(self.num_envs)
            n = int(rows.sum())
            if n:
                state = self._state.clone()
                state[rows] = self._draw_starts(n)
                self._state = state
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return TensorDict({"state": self._state, "observation": self._state.clone(),
                           "done": false, "terminated": false.clone()},
                          batch_size=self.batch_size)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action")
        if self.action_noise:
            noise = torch.randn(action.shape, generator=self.generator,
                                device=self.device) * self.action_noise
            action = action + noise.to(action.dtype)       # the step clips v, wraps theta
        new = rooms_step(self._state, action, self.tables, compiled=self.compile_dynamics)
        self._state = new
        false = torch.zeros(self.num_envs, 1, dtype=torch.bool, device=self.device)
        return TensorDict({"state": new, "observation": new.clone(),
                           "reward": torch.zeros(self.num_envs, 1, device=self.device),
                           "done": false, "terminated": false.clone()},
                          batch_size=self.batch_size)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(torch.randint(0, 2**62, (), generator=self.generator,
                                     device=self.device))
        self.generator.manual_seed(int(seed))
