"""Regions: immutable, batched sets of states over chosen observation dimensions.

A region talks about the state dimensions listed in ``dims`` (indices into the last axis of a
state tensor). Every region answers, for states ``x`` of shape ``[..., D]``:

* ``robustness(x) -> [...]``: a signed, distance-like value, ``> 0`` inside and ``< 0`` outside.

  - :class:`Box`: the exact signed Euclidean distance to the boundary.
  - :class:`Ball`: exact, ``radius - ||x - centre||``.
  - :class:`Polytope` / :class:`Halfspace`: ``min_i (b_i - a_i . x) / ||a_i||``, i.e. minus the
    largest normalised constraint violation. Exact inside (distance to the nearest facet);
    outside it is a lower bound on the true distance (its magnitude never exceeds it).
  - Boolean combinations: ``&`` = min, ``|`` = max, ``~`` = negation, ``a - b`` = ``a & ~b``.
  - :data:`EVERYTHING` is ``+inf`` everywhere, :data:`NOTHING` is ``-inf``.

* ``contains(x)``: ``robustness(x) > 0`` (SpectRL: a predicate holds iff its value is positive).
  Boundaries therefore belong to neither a set nor its complement, which keeps every Boolean
  identity sound: ``contains(a & b)`` implies ``contains(a)``.
* ``sample(n, generator)``: rejection sampling from ``bounding_box()``; the result has shape
  ``[n, len(dims)]`` with columns in the order of ``dims``.

Regions are frozen dataclasses of plain Python floats, so they hash, compare and serialise
to JSON exactly (``to_dict`` / :func:`region_from_dict`).
"""

from __future__ import annotations

import math
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Iterable, Sequence

import numpy as np
import torch

from .errors import SpecError

__all__ = [
    "Region", "Box", "Ball", "Polytope", "Halfspace", "Intersection", "Union", "Complement",
    "Named", "Everything", "Nothing", "EVERYTHING", "NOTHING", "region_from_dict",
    "as_dims", "as_polytope", "NAME_PATTERN",
]

NAME_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
Floats = tuple[float, ...]


def as_dims(dims: Iterable[int] | None, k: int) -> tuple[int, ...]:
    """Normalise a ``dims`` argument: ``None`` means the first ``k`` dimensions."""
    out = tuple(range(k)) if dims is None else tuple(int(d) for d in dims)
    if len(out) != k:
        raise SpecError(f"region has {k} coordinates but dims={out} names {len(out)}")
    if any(d < 0 for d in out) or len(set(out)) != len(out):
        raise SpecError(f"dims must be distinct non-negative indices, got {out}")
    return out


def _floats(values: Any, what: str) -> Floats:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"{what} must be finite, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


class Region(ABC):
    """Base class of every region. Subclasses are frozen dataclasses."""

    # ------------------------------------------------------------------ interface
    @property
    @abstractmethod
    def dims(self) -> tuple[int, ...]:
        """The state dimensions this region constrains (sorted for combinations)."""

    @abstractmethod
    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        """Robustness on full states ``x`` (``[..., D]``), dims already checked."""

    @abstractmethod
    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` over ``self.dims``; ``±inf`` where the region is unbounded."""

    @abstractmethod
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; :func:`region_from_dict` inverts it exactly."""

    # ------------------------------------------------------------------ derived
    @property
    def state_dim_required(self) -> int:
        """The smallest state dimension this region can be evaluated on."""
        return max(self.dims) + 1 if self.dims else 0

    def check_state_dim(self, state_dim: int, where: str = "") -> None:
        """Raise :class:`SpecError` if this region needs more than ``state_dim`` dims."""
        if self.state_dim_required > state_dim:
            at = f" ({where})" if where else ""
            raise SpecError(
                f"region {self.describe()}{at} uses state dims {self.dims} but the state has "
                f"only {state_dim} dimension(s)")

    def robustness(self, x: torch.Tensor) -> torch.Tensor:
        """Signed distance-like value of each state in ``x`` ``[..., D]``; shape ``[...]``."""
        if x.shape[-1] < self.state_dim_required:
            self.check_state_dim(x.shape[-1])
        if not torch.is_floating_point(x):
            x = x.to(torch.get_default_dtype())
        return self._robustness(x)

    def contains(self, x: torch.Tensor) -> torch.Tensor:
        """Boolean membership, ``robustness(x) > 0``."""
        return self.robustness(x) > 0

    def sample(self, n: int, generator: torch.Generator | None = None, *,
               max_draws: int = 2_000_000, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """Draw ``n`` states uniformly from the region by rejection from its bounding box.

        Returns ``[n, len(dims)]``. Raises :class:`SpecError` when the box is unbounded or when
        fewer than ``n`` of ``max_draws`` proposals land inside (empty or too thin a region).
        """
        lo, hi = self.bounding_box()
        if not self.dims:
            raise SpecError(f"cannot sample {self.describe()}: it constrains no dimension")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise SpecError(f"cannot sample {self.describe()}: its bounding box is unbounded "
                            f"(lo={lo.tolist()}, hi={hi.tolist()})")
        if np.any(hi < lo):
            raise SpecError(f"cannot sample {self.describe()}: the region is empty")
        lo_t = torch.as_tensor(lo, dtype=torch.float64)
        span = torch.as_tensor(hi - lo, dtype=torch.float64)
        width = self.state_dim_required
        idx = torch.tensor(self.dims, dtype=torch.long)
        chunks: list[torch.Tensor] = []
        got, drawn = 0, 0
        batch = max(4 * n, 4096)
        while got < n and drawn < max_draws:
            u = torch.rand(batch, len(self.dims), generator=generator, dtype=torch.float64)
            pts = lo_t + u * span
            full = torch.zeros(batch, width, dtype=torch.float64)
            full[:, idx] = pts
            keep = pts[self.contains(full)]
            chunks.append(keep)
            got += keep.shape[0]
            drawn += batch
        if got < n:
            raise SpecError(
                f"cannot sample {self.describe()}: only {got} of {drawn} proposals from its "
                f"bounding box fell inside; the region is empty or too thin to sample")
        return torch.cat(chunks)[:n].to(dtype)

    def describe(self) -> str:
        """A short human-readable description used in messages."""
        return type(self).__name__

    def named(self, name: str) -> "Named":
        """Attach a name (used by the text form and by drawings)."""
        return Named(name, self)

    # ------------------------------------------------------------------ algebra
    def __and__(self, other: "Region") -> "Region":
        return Intersection.of(self, other)

    def __or__(self, other: "Region") -> "Region":
        return Union.of(self, other)

    def __invert__(self) -> "Region":
        return Complement.of(self)

    def __sub__(self, other: "Region") -> "Region":
        return Intersection.of(self, Complement.of(other))


def _expand_box(region: Region, dims: tuple[int, ...], fill_lo: float,
                fill_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """``region``'s bounding box laid out over ``dims`` (missing dims get the fill values)."""
    lo = np.full(len(dims), fill_lo)
    hi = np.full(len(dims), fill_hi)
    rlo, rhi = region.bounding_box()
    pos = {d: i for i, d in enumerate(dims)}
    for j, d in enumerate(region.dims):
        lo[pos[d]], hi[pos[d]] = rlo[j], rhi[j]
    return lo, hi


def _select(x: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    if dims == tuple(range(x.shape[-1])):
        return x
    return x[..., list(dims)]


# ---------------------------------------------------------------------- constants
@dataclass(frozen=True)
class Everything(Region):
    """All states. Robustness ``+inf``."""

    @property
    def dims(self) -> tuple[int, ...]:
        return ()

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full(x.shape[:-1], math.inf, dtype=x.dtype, device=x.device)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0), np.zeros(0)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "everything"}

    def describe(self) -> str:
        return "true"


@dataclass(frozen=True)
class Nothing(Region):
    """No state. Robustness ``-inf``."""

    @property
    def dims(self) -> tuple[int, ...]:
        return ()

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full(x.shape[:-1], -math.inf, dtype=x.dtype, device=x.device)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0), np.zeros(0)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "nothing"}

    def describe(self) -> str:
        return "false"


EVERYTHING = Everything()
NOTHING = Nothing()


# ---------------------------------------------------------------------- concrete kinds
@dataclass(frozen=True)
class Box(Region):
    """Axis-aligned box ``lo <= x[dims] <= hi``; robustness is the exact signed distance."""

    lo: Floats
    hi: Floats
    box_dims: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        lo, hi = _floats(self.lo, "Box.lo"), _floats(self.hi, "Box.hi")
        if len(lo) != len(hi) or not lo:
            raise SpecError(f"Box.lo and Box.hi must have the same non-zero length, got "
                            f"{len(lo)} and {len(hi)}")
        if any(h < lo_ for lo_, h in zip(lo, hi)):
            raise SpecError(f"Box needs lo <= hi in every dimension, got lo={lo} hi={hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)
        object.__setattr__(self, "box_dims", as_dims(self.box_dims, len(lo)))

    @property
    def dims(self) -> tuple[int, ...]:
        return self.box_dims  # type: ignore[return-value]

    @cached_property
    def _t(self) -> tuple[torch.Tensor, torch.Tensor]:
        return torch.tensor(self.lo, dtype=torch.float64), torch.tensor(self.hi, dtype=torch.float64)

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        lo, hi = (t.to(dtype=x.dtype, device=x.device) for t in self._t)
        # Per-dimension elementwise ops: reductions over a tiny last axis are slow in torch.
        worst = sq_out = None
        for j, d in enumerate(self.dims):
            xd = x[..., d]
            gap = torch.maximum(lo[j] - xd, xd - hi[j])  # signed distance to the slab, < 0 inside
            out2 = gap.clamp(min=0).square()
            worst = gap if worst is None else torch.maximum(worst, gap)
            sq_out = out2 if sq_out is None else sq_out + out2
        # inside all outside-gaps are 0 and the value is -worst; outside it is -||gap+||
        return -(sq_out.sqrt() + worst.clamp(max=0))

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.lo), np.array(self.hi)

    def farthest_corner(self, point: Sequence[float]) -> np.ndarray:
        """The corner of the box farthest (Euclidean) from ``point`` (over ``dims``)."""
        p = np.asarray(point, dtype=np.float64)
        lo, hi = np.array(self.lo), np.array(self.hi)
        return np.where(np.abs(lo - p) > np.abs(hi - p), lo, hi)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "box", "lo": list(self.lo), "hi": list(self.hi), "dims": list(self.dims)}

    def describe(self) -> str:
        return f"Box(lo={list(self.lo)}, hi={list(self.hi)})"


@dataclass(frozen=True)
class Ball(Region):
    """Euclidean ball; robustness ``radius - ||x[dims] - centre||`` (exact)."""

    centre: Floats
    radius: float
    ball_dims: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        c = _floats(self.centre, "Ball.centre")
        if not c:
            raise SpecError("Ball.centre must not be empty")
        r = float(self.radius)
        if not (math.isfinite(r) and r >= 0):
            raise SpecError(f"Ball.radius must be finite and >= 0, got {self.radius}")
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "ball_dims", as_dims(self.ball_dims, len(c)))

    @property
    def dims(self) -> tuple[int, ...]:
        return self.ball_dims  # type: ignore[return-value]

    @cached_property
    def _c(self) -> torch.Tensor:
        return torch.tensor(self.centre, dtype=torch.float64)

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        c = self._c.to(dtype=x.dtype, device=x.device)
        return self.radius - torch.linalg.vector_norm(_select(x, self.dims) - c, dim=-1)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        c = np.array(self.centre)
        return c - self.radius, c + self.radius

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "ball", "centre": list(self.centre), "radius": self.radius,
                "dims": list(self.dims)}

    def describe(self) -> str:
        return f"Ball(centre={list(self.centre)}, radius={self.radius})"


@dataclass(frozen=True)
class Polytope(Region):
    """Convex polytope in H-representation ``A x[dims] <= b``.

    Robustness is ``min_i (b_i - a_i . x) / ||a_i||``: exact inside, a lower bound on the
    distance outside. ``note`` records how the polytope was made (e.g. a hull fallback); it does
    not take part in equality.
    """

    A: tuple[Floats, ...]
    b: Floats
    poly_dims: tuple[int, ...] | None = None
    note: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=np.float64)
        if A.ndim != 2 or A.shape[0] == 0 or A.shape[1] == 0:
            raise SpecError(f"Polytope.A must be a non-empty matrix, got shape {A.shape}")
        b = _floats(self.b, "Polytope.b")
        if len(b) != A.shape[0]:
            raise SpecError(f"Polytope has {A.shape[0]} rows in A but {len(b)} entries in b")
        if not np.all(np.isfinite(A)):
            raise SpecError("Polytope.A must be finite")
        norms = np.linalg.norm(A, axis=1)
        if np.any(norms == 0):
            raise SpecError("Polytope.A has an all-zero row (a constraint with no direction)")
        object.__setattr__(self, "A", tuple(tuple(float(v) for v in row) for row in A))
        object.__setattr__(self, "b", b)
        object.__setattr__(self, "poly_dims", as_dims(self.poly_dims, A.shape[1]))

    @property
    def dims(self) -> tuple[int, ...]:
        return self.poly_dims  # type: ignore[return-value]

    @property
    def A_np(self) -> np.ndarray:
        return np.asarray(self.A, dtype=np.float64)

    @property
    def b_np(self) -> np.ndarray:
        return np.asarray(self.b, dtype=np.float64)

    @cached_property
    def _t(self) -> tuple[torch.Tensor, torch.Tensor]:
        A, b = self.A_np, self.b_np
        n = np.linalg.norm(A, axis=1)
        return torch.tensor(A / n[:, None]), torch.tensor(b / n)

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        A, b = (t.to(dtype=x.dtype, device=x.device) for t in self._t)
        return (b - _select(x, self.dims) @ A.T).amin(dim=-1)

    @cached_property
    def _bbox(self) -> tuple[np.ndarray, np.ndarray]:
        from scipy.optimize import linprog

        A, b = self.A_np, self.b_np
        k = A.shape[1]
        lo, hi = np.full(k, -np.inf), np.full(k, np.inf)
        for j in range(k):
            for sign in (1.0, -1.0):
                c = np.zeros(k)
                c[j] = sign
                res = linprog(c, A_ub=A, b_ub=b, bounds=[(None, None)] * k, method="highs")
                if res.status == 2:  # infeasible: empty polytope
                    return np.full(k, np.inf), np.full(k, -np.inf)
                if res.status == 0:
                    if sign > 0:
                        lo[j] = res.fun
                    else:
                        hi[j] = -res.fun
        return lo, hi

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self._bbox

    def chebyshev_radius(self) -> float:
        """Radius of the largest inscribed ball (``<= 0`` for an empty polytope)."""
        return self.chebyshev_centre()[1]

    def chebyshev_centre(self) -> tuple[np.ndarray | None, float]:
        """Centre and radius of the largest inscribed ball (radius capped at ``1e9``);
        ``(None, -inf)`` when ``A x <= b`` is infeasible."""
        from scipy.optimize import linprog

        A, b = self.A_np, self.b_np
        n = np.linalg.norm(A, axis=1, keepdims=True)
        k = A.shape[1]
        c = np.zeros(k + 1)
        c[-1] = -1.0
        res = linprog(c, A_ub=np.hstack([A, n]), b_ub=b,
                      bounds=[(None, None)] * k + [(None, 1e9)], method="highs")
        if res.status != 0:
            return None, -math.inf
        return np.asarray(res.x[:k], dtype=np.float64), float(-res.fun)

    def vertices(self) -> np.ndarray:
        """The vertices ``[m, len(dims)]`` of a bounded polytope with an interior.

        Raises :class:`SpecError` when the polytope is unbounded or has no interior point
        (its vertices are then not a finite description of it). One dimension: the two ends
        of its interval; more: Qhull's half-space intersection around the Chebyshev centre.
        """
        lo, hi = self.bounding_box()
        centre, radius = self.chebyshev_centre()
        if centre is None or radius <= 0:
            raise SpecError(f"{self.describe()} has no interior point, so no vertices")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise SpecError(f"{self.describe()} is unbounded (lo={lo.tolist()}, "
                            f"hi={hi.tolist()}), so its vertices do not describe it")
        if len(self.dims) == 1:
            return np.array([[lo[0]], [hi[0]]])
        from scipy.spatial import HalfspaceIntersection

        halfspaces = np.hstack([self.A_np, -self.b_np[:, None]])
        return np.asarray(HalfspaceIntersection(halfspaces, centre).intersections)

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {"kind": "polytope", "A": [list(r) for r in self.A],
                             "b": list(self.b), "dims": list(self.dims)}
        if self.note:
            d["note"] = self.note
        return d

    def describe(self) -> str:
        return f"Polytope({len(self.b)} facets over dims {list(self.dims)})"


def Halfspace(normal: Sequence[float], offset: float,
              dims: Sequence[int] | None = None) -> Polytope:
    """The half-space ``normal . x[dims] <= offset`` (a one-row :class:`Polytope`)."""
    return Polytope((tuple(normal),), (offset,), None if dims is None else tuple(dims))


# ---------------------------------------------------------------------- combinations
def _union_dims(parts: Iterable[Region]) -> tuple[int, ...]:
    return tuple(sorted({d for p in parts for d in p.dims}))


class _Combination(Region):
    """Shared machinery of :class:`Intersection` and :class:`Union` (n-ary, flattened)."""

    parts: tuple[Region, ...]
    # subclass constants: the absorbing and neutral elements, the reducer, the JSON kind
    _absorbing: ClassVar[type[Region]]
    _neutral: ClassVar[type[Region]]
    _kind: ClassVar[str]
    _symbol: ClassVar[str]

    @staticmethod
    def _reduce(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    @classmethod
    def of(cls, *regions: Region) -> Region:
        """Flatten nested parts of the same kind, drop duplicates and neutral elements."""
        flat: list[Region] = []
        for r in regions:
            if isinstance(r, cls._absorbing):
                return r
            if isinstance(r, cls._neutral):
                continue
            items = r.parts if isinstance(r, cls) else (r,)
            flat.extend(p for p in items if p not in flat)
        if not flat:
            return cls._neutral()
        return flat[0] if len(flat) == 1 else cls(tuple(flat))

    @property
    def dims(self) -> tuple[int, ...]:
        return _union_dims(self.parts)

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        out = self.parts[0]._robustness(x)
        for p in self.parts[1:]:
            out = self._reduce(out, p._robustness(x))
        return out

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        dims = self.dims
        meet = isinstance(self, Intersection)
        lo = np.full(len(dims), -np.inf if meet else np.inf)
        hi = -lo
        for p in self.parts:
            plo, phi = _expand_box(p, dims, -np.inf, np.inf)
            lo = np.maximum(lo, plo) if meet else np.minimum(lo, plo)
            hi = np.minimum(hi, phi) if meet else np.maximum(hi, phi)
        return lo, hi

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self._kind, "parts": [p.to_dict() for p in self.parts]}

    def describe(self) -> str:
        return "(" + f" {self._symbol} ".join(p.describe() for p in self.parts) + ")"


@dataclass(frozen=True)
class Intersection(_Combination):
    """All parts hold; robustness is the minimum."""

    parts: tuple[Region, ...]
    _absorbing: ClassVar[type[Region]] = Nothing
    _neutral: ClassVar[type[Region]] = Everything
    _kind: ClassVar[str] = "and"
    _symbol: ClassVar[str] = "&"
    _reduce = staticmethod(torch.minimum)


@dataclass(frozen=True)
class Union(_Combination):
    """Some part holds; robustness is the maximum."""

    parts: tuple[Region, ...]
    _absorbing: ClassVar[type[Region]] = Everything
    _neutral: ClassVar[type[Region]] = Nothing
    _kind: ClassVar[str] = "or"
    _symbol: ClassVar[str] = "|"
    _reduce = staticmethod(torch.maximum)


@dataclass(frozen=True)
class Complement(Region):
    """Everything outside ``inner``; robustness is the negation."""

    inner: Region

    @staticmethod
    def of(region: Region) -> Region:
        if isinstance(region, Complement):
            return region.inner
        if isinstance(region, Everything):
            return NOTHING
        if isinstance(region, Nothing):
            return EVERYTHING
        return Complement(region)

    @property
    def dims(self) -> tuple[int, ...]:
        return self.inner.dims

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        return -self.inner._robustness(x)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        k = len(self.dims)
        return np.full(k, -np.inf), np.full(k, np.inf)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "not", "inner": self.inner.to_dict()}

    def describe(self) -> str:
        return "!" + self.inner.describe()


@dataclass(frozen=True)
class Named(Region):
    """A region with a name: the text form prints the name, drawings label it."""

    name: str
    region: Region

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.match(self.name):
            raise SpecError(f"region name {self.name!r} is not an identifier "
                            f"(letters, digits and '_', not starting with a digit)")
        if not isinstance(self.region, Region):
            raise SpecError(f"Named({self.name!r}) needs a Region, got {type(self.region).__name__}")

    @property
    def dims(self) -> tuple[int, ...]:
        return self.region.dims

    def _robustness(self, x: torch.Tensor) -> torch.Tensor:
        return self.region._robustness(x)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        return self.region.bounding_box()

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "named", "name": self.name, "region": self.region.to_dict()}

    def describe(self) -> str:
        return self.name


# ---------------------------------------------------------------------- deserialisation
def _need(d: dict[str, Any], key: str, path: str) -> Any:
    if key not in d:
        raise SpecError(f"{path}: missing key {key!r}")
    return d[key]


def region_from_dict(d: Any, path: str = "region") -> Region:
    """Inverse of ``Region.to_dict``. Errors name the key path of the bad entry."""
    if not isinstance(d, dict):
        raise SpecError(f"{path}: expected a table/object describing a region, got "
                        f"{type(d).__name__}")
    kind = _need(d, "kind", path)
    try:
        if kind == "everything":
            return EVERYTHING
        if kind == "nothing":
            return NOTHING
        if kind == "box":
            return Box(_need(d, "lo", path), _need(d, "hi", path), d.get("dims"))
        if kind == "ball":
            return Ball(_need(d, "centre", path), _need(d, "radius", path), d.get("dims"))
        if kind == "polytope":
            dims = d.get("dims")
            return Polytope(_need(d, "A", path), _need(d, "b", path),
                            None if dims is None else tuple(dims), d.get("note", ""))
        if kind in ("and", "or"):
            parts = _need(d, "parts", path)
            if not isinstance(parts, list) or not parts:
                raise SpecError(f"{path}.parts: expected a non-empty list")
            regions = [region_from_dict(p, f"{path}.parts[{i}]") for i, p in enumerate(parts)]
            return Intersection(tuple(regions)) if kind == "and" else Union(tuple(regions))
        if kind == "not":
            return Complement(region_from_dict(_need(d, "inner", path), f"{path}.inner"))
        if kind == "named":
            return Named(_need(d, "name", path),
                         region_from_dict(_need(d, "region", path), f"{path}.region"))
    except SpecError as e:
        if e.message.startswith(path):
            raise
        raise SpecError(f"{path}: {e.message}") from None
    except (TypeError, ValueError) as e:
        raise SpecError(f"{path}: {e}") from None
    raise SpecError(f"{path}: unknown region kind {kind!r} (expected one of box, ball, "
                    f"polytope, and, or, not, named, everything, nothing)")


def as_polytope(region: Region, *, drop_complements: bool = False) -> Polytope | None:
    """``region`` as one :class:`Polytope` ``A x[dims] <= b`` when it is a box, a polytope or
    an intersection of these (names are transparent), else None — e.g. a PastRefine split of
    a box, to draw or to take vertices of. ``drop_complements``: leave out the complements an
    intersection holds (``RED & !WALL`` gives RED's polytope), which is a superset of the
    region: for drawings, which draw the complemented region on its own."""
    parts: list[Region] = [region]
    rows: list[tuple[dict[int, float], float]] = []
    while parts:
        r = parts.pop()
        while isinstance(r, Named):
            r = r.region
        if isinstance(r, Intersection):
            parts.extend(r.parts)
        elif isinstance(r, Box):
            for j, d in enumerate(r.dims):
                rows += [({d: 1.0}, float(r.hi[j])), ({d: -1.0}, -float(r.lo[j]))]
        elif isinstance(r, Polytope):
            rows += [(dict(zip(r.dims, map(float, a))), float(beta))
                     for a, beta in zip(r.A, r.b)]
        elif isinstance(r, Complement) and drop_complements:
            continue
        elif not isinstance(r, Everything):
            return None
    if not rows:
        return None
    dims = sorted({d for coef, _ in rows for d in coef})
    A = tuple(tuple(coef.get(d, 0.0) for d in dims) for coef, _ in rows)
    return Polytope(A, tuple(beta for _, beta in rows), tuple(dims))
