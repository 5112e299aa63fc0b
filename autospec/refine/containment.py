"""Deciding one set inclusion ``inner ⊆ outer`` between regions (sets of ``robustness > 0``).

:func:`check_containment` uses the cheapest method that applies, exact ones first:

1. **structural** — read off the region terms: ``inner == outer``; ``outer`` is
   :data:`EVERYTHING` or ``inner`` :data:`NOTHING`; ``inner`` an :class:`Intersection` with a
   part that is structurally inside ``outer``; ``outer`` a :class:`Union` with a part
   containing ``inner``; ``inner`` a ``Union`` of parts each inside ``outer``. :class:`Named`
   wrappers are transparent. Each rule is a set identity.
2. **lp** — a convex linear ``inner`` (Box / Polytope / Intersection of these) against a
   linear ``outer``: ``inner`` is the open polytope ``{A x < b}``; it lies in ``{a x < β}`` iff
   ``max a·x`` over its closure is ``<= β``. One HiGHS LP per facet of ``outer``, after a
   Chebyshev-ball LP that detects an empty ``inner``. The same LP decides ``inner ⊆ ¬X`` for
   a linear ``X`` (``inner ∩ X`` has no interior point).
3. **geometry** — closed forms where a ball is involved: box ⊆ ball by the farthest corner,
   polytope ⊆ ball by its vertices, ball ⊆ polytope by the support function ``a·c + r‖a‖``
   per facet, ball ⊆ ball by ``‖c_i − c_o‖ + r_i <= r_o``, ball ⊆ ¬ball by
   ``‖c_i − c_o‖ >= r_i + r_o``; and complements by the reversed inclusion of their operands,
   ``¬A ⊆ ¬B`` iff ``B ⊆ A`` — exact when ``A`` and ``B`` are convex with an interior point
   (then ``{robustness >= 0}`` is the closure of the set and the set is the interior of its
   closure, so the boundary cases agree).
4. **sampling** (:mod:`autospec.refine.sampling`) — only where nothing exact applies: uniform
   points in a box around ``inner``, then rounds of shrinking Gaussian steps from the points
   of ``inner`` closest to the boundary of ``outer`` (where counter-examples hide: corners,
   thin shells). A pass is evidence, not proof; a counter-example refutes the inclusion.

An ``outer`` Intersection is checked part by part, an ``inner`` Union part by part; an
``inner`` Intersection is proved when one of its parts is proved inside ``outer``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from autospec.specs.errors import SpecError
from autospec.specs.regions import (Ball, Box, Complement, Everything, Intersection, Named,
                                    Nothing, Polytope, Region, Union, as_polytope)

from .records import EXACT_METHODS, ContainmentVerdict
from .sampling import sample_containment

__all__ = ["ContainmentVerdict", "check_containment", "EXACT_METHODS"]

_RANK = {"structural": 0, "lp": 1, "geometry": 1, "sampling": 2}
Rows = list[tuple[np.ndarray, float, tuple[int, ...]]]


# ---------------------------------------------------------------------- structural
def _strip(r: Region) -> Region:
    """Remove :class:`Named` wrappers (they do not change the set)."""
    while isinstance(r, Named):
        r = r.region
    return r


def _parts(r: Region, kind: type) -> tuple[Region, ...]:
    r = _strip(r)
    return tuple(_strip(p) for p in r.parts) if isinstance(r, kind) else (r,)


def _structural(inner: Region, outer: Region, depth: int = 0) -> str | None:
    """The rule proving ``inner ⊆ outer`` from the terms alone, or ``None``."""
    inner, outer = _strip(inner), _strip(outer)
    if depth > 32:
        return None
    if inner == outer:
        return "inner == outer"
    if isinstance(outer, Everything):
        return "outer is EVERYTHING"
    if isinstance(inner, Nothing):
        return "inner is NOTHING"
    if isinstance(outer, Intersection):  # inside every part of outer
        inner_parts = _parts(inner, Intersection)
        if all(p in inner_parts for p in _parts(outer, Intersection)):
            return "every part of outer is a part of inner"
        rules = [_structural(inner, p, depth + 1) for p in outer.parts]
        if all(rules):
            return "inner is inside every part of outer"
    if isinstance(inner, Intersection):  # some part of inner is inside outer
        for p in inner.parts:
            if _strip(p) == outer:
                return "outer is a part of inner (an intersection)"
        for p in inner.parts:
            rule = _structural(p, outer, depth + 1)
            if rule:
                return f"a part of inner is inside outer ({rule})"
    if isinstance(outer, Union):
        for p in outer.parts:
            rule = _structural(inner, p, depth + 1)
            if rule:
                return f"inner is inside a part of outer ({rule})"
    if isinstance(inner, Union):
        rules = [_structural(p, outer, depth + 1) for p in inner.parts]
        if all(rules):
            return "every part of inner (a union) is inside outer"
    return None


# ---------------------------------------------------------------------- linear programs
def _linear_rows(r: Region) -> Rows | None:
    """``[(a, beta, dims)]`` with ``r = {a·x[dims] < beta for all rows}``, or None if ``r`` is
    not an intersection of boxes/polytopes."""
    if all(isinstance(p, Everything) for p in _parts(r, Intersection)):
        return []
    poly = as_polytope(r)
    if poly is None:
        return None
    rows: Rows = []
    for a, beta in zip(poly.A_np, poly.b_np, strict=True):
        nz = np.flatnonzero(a)                  # each row over the dims it constrains
        rows.append((a[nz], float(beta), tuple(poly.dims[i] for i in nz)))
    return rows


def _dense(rows: Rows, pos: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((len(rows), len(pos)))
    b = np.zeros(len(rows))
    for i, (a, beta, dims) in enumerate(rows):
        for coef, d in zip(a, dims, strict=True):
            A[i, pos[d]] += coef
        b[i] = beta
    return A, b


def _full_state(x: np.ndarray, dims: list[int]) -> tuple[float, ...]:
    width = (max(dims) + 1) if dims else 0
    full = np.zeros(width)
    full[dims] = x
    return tuple(float(v) for v in full)


def _rows_dims(*row_sets: Rows) -> list[int]:
    return sorted({d for rows in row_sets for _, _, ds in rows for d in ds})


def _interior(rows: Rows, dims: list[int]) -> tuple[np.ndarray | None, float]:
    """Chebyshev centre and radius of ``{A x < b}`` over ``dims`` (radius ``<= 0``: empty)."""
    if not rows:
        return np.zeros(len(dims)), math.inf
    A, b = _dense(rows, {d: i for i, d in enumerate(dims)})
    # a row whose coefficients cancel (``0 < β``) holds everywhere or nowhere
    zero = np.linalg.norm(A, axis=1) == 0
    if np.any(b[zero] <= 0):
        return None, -math.inf
    if np.all(zero):
        return np.zeros(len(dims)), math.inf
    return Polytope(tuple(map(tuple, A[~zero])), tuple(b[~zero])).chebyshev_centre()


def _lp_check(inner_rows: Rows, outer_rows: Rows, tol: float) -> ContainmentVerdict:
    from scipy.optimize import linprog

    dims = _rows_dims(inner_rows, outer_rows)
    pos = {d: i for i, d in enumerate(dims)}
    A, b = _dense(inner_rows, pos)
    k = len(dims)
    free = [(None, None)] * k
    if len(inner_rows) and _interior(inner_rows, dims)[1] <= 0.0:
        return ContainmentVerdict(True, "lp", "inner is empty (no interior point: Chebyshev "
                                  "radius <= 0), so the inclusion holds vacuously")
    Ao, bo = _dense(outer_rows, pos)
    worst = -math.inf
    for i in range(len(outer_rows)):
        res = linprog(-Ao[i], A_ub=A if len(inner_rows) else None,
                      b_ub=b if len(inner_rows) else None, bounds=free, method="highs")
        if res.status == 3:
            return ContainmentVerdict(False, "lp", f"inner is unbounded in the direction of "
                                      f"facet {i} of outer ({Ao[i].tolist()} . x <= {bo[i]})")
        if res.status != 0:
            raise RuntimeError(f"check_containment: HiGHS failed on facet {i}: {res.message}")
        value = -float(res.fun)
        scale = max(1.0, abs(bo[i]), float(np.abs(Ao[i]).sum()))
        slack = (value - bo[i]) / scale
        worst = max(worst, slack)
        if value > bo[i] + tol * scale:
            return ContainmentVerdict(
                False, "lp", f"facet {i} of outer is violated inside inner: max "
                f"{Ao[i].tolist()} . x = {value:.6g} > {bo[i]:.6g}",
                counterexample=_full_state(np.asarray(res.x), dims))
    return ContainmentVerdict(True, "lp", f"all {len(outer_rows)} facet(s) of outer hold on "
                              f"inner (largest relative LP slack {worst:.3g} <= {tol:g})")


def _lp_disjoint(inner_rows: Rows, other_rows: Rows) -> ContainmentVerdict:
    """``inner ⊆ ¬X`` for linear ``X`` with an interior: iff ``inner ∩ X`` is empty."""
    dims = _rows_dims(inner_rows, other_rows)
    centre, radius = _interior(inner_rows + other_rows, dims)
    if radius <= 0:
        return ContainmentVerdict(True, "lp", "inner and the complemented region share no "
                                  "interior point (Chebyshev radius of the intersection <= 0)")
    if not math.isfinite(radius) or centre is None:
        centre = np.zeros(len(dims)) if centre is None else centre
    return ContainmentVerdict(False, "lp", f"inner and the complemented region overlap (an "
                              f"inscribed ball of radius {min(radius, 1e9):.3g})",
                              counterexample=_full_state(centre, dims))


# ---------------------------------------------------------------------- geometry
def _solid_convex(r: Region) -> bool:
    """A convex region with an interior point (its closure is ``{robustness >= 0}``)."""
    r = _strip(r)
    if isinstance(r, Box):
        return all(h > lo for lo, h in zip(r.lo, r.hi))
    if isinstance(r, Ball):
        return r.radius > 0
    rows = _linear_rows(r)
    if rows is None or not rows:
        return False
    return _interior(rows, _rows_dims(rows))[1] > 0


def _ball_vs_linear(ball: Ball, rows: Rows, tol: float) -> ContainmentVerdict:
    """Ball ⊆ linear region: ``a·c + r‖a‖ <= β`` on every facet (the support function)."""
    if ball.radius == 0:
        return ContainmentVerdict(True, "geometry", "inner is a ball of radius 0 (empty)")
    where = {d: j for j, d in enumerate(ball.dims)}
    c = np.asarray(ball.centre)
    for i, (a, beta, dims) in enumerate(rows):
        free = [d for coef, d in zip(a, dims) if coef != 0 and d not in where]
        if free:
            return ContainmentVerdict(False, "geometry", f"facet {i} of outer constrains dim "
                                      f"{free[0]}, which the inner ball leaves unbounded")
        dot = sum(coef * c[where[d]] for coef, d in zip(a, dims))
        top = dot + ball.radius * float(np.linalg.norm(a))
        scale = max(1.0, abs(beta), float(np.abs(a).sum()))
        if top > beta + tol * scale:
            x = c.copy()
            for coef, d in zip(a, dims):
                x[where[d]] += ball.radius * coef / np.linalg.norm(a) * (1 - 1e-9)
            return ContainmentVerdict(False, "geometry", f"facet {i} of outer: max over the "
                                      f"ball {top:.6g} > {beta:.6g}",
                                      counterexample=_full_state(x, list(ball.dims)))
    return ContainmentVerdict(True, "geometry", f"the ball's support function stays within all "
                              f"{len(rows)} facet(s) of outer")


def _linear_vs_ball(rows: Rows, ball: Ball, tol: float) -> ContainmentVerdict | None:
    """Polytope (or box) ⊆ ball: every vertex in the closed ball. ``None`` where the polytope
    is unbounded only along dims the ball ignores (no finite vertex set to read)."""
    dims = _rows_dims(rows, [(np.ones(len(ball.dims)), 0.0, ball.dims)])
    centre, radius = _interior(rows, dims)
    if radius <= 0:
        return ContainmentVerdict(True, "geometry", "inner is empty (no interior point), so the "
                                  "inclusion holds vacuously")
    pos = {d: i for i, d in enumerate(dims)}
    bidx = [pos[d] for d in ball.dims]
    c = np.asarray(ball.centre)
    A, b = _dense(rows, pos)
    if rows:
        poly = Polytope(tuple(map(tuple, A)), tuple(b))
        lo, hi = poly.bounding_box()
    else:
        lo, hi = np.full(len(dims), -np.inf), np.full(len(dims), np.inf)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    if not np.all(bounded[bidx]):
        j = next(i for i in bidx if not bounded[i])
        x = np.asarray(centre, dtype=np.float64)
        for sign in (1.0, -1.0):  # walk along the unbounded dim until outside the ball
            far = x.copy()
            far[j] += sign * (np.linalg.norm(x[bidx] - c) + ball.radius + 1.0)
            if not rows or bool(np.all(A @ far < b)):
                return ContainmentVerdict(False, "geometry", f"inner is unbounded along dim "
                                          f"{dims[j]}, which the ball bounds",
                                          counterexample=_full_state(far, dims))
        return ContainmentVerdict(False, "geometry", f"inner is unbounded along dim {dims[j]}, "
                                  f"which the ball bounds")
    if not np.all(bounded):
        return None
    box = _is_box_rows(rows)
    vertices = _box_corner(lo, hi, bidx, c) if box else poly.vertices()
    dist = np.linalg.norm(vertices[:, bidx] - c, axis=1)
    worst = int(dist.argmax())
    if dist[worst] > ball.radius + tol * max(1.0, ball.radius):
        # a point of inner just inside the farthest vertex (towards the interior point)
        x = vertices[worst] + 1e-6 * (np.asarray(centre) - vertices[worst])
        ok = bool(np.all(A @ x < b)) and float(np.linalg.norm(x[bidx] - c)) >= ball.radius
        return ContainmentVerdict(False, "geometry", f"a vertex of inner lies at distance "
                                  f"{dist[worst]:.6g} > radius {ball.radius:.6g} from the centre",
                                  counterexample=_full_state(x, dims) if ok else None)
    what = "farthest corner" if box else f"farthest of {len(vertices)} vertices"
    return ContainmentVerdict(True, "geometry", f"the {what} of inner lies at distance "
                              f"{dist[worst]:.6g} <= radius {ball.radius:.6g}")


def _is_box_rows(rows: Rows) -> bool:
    return all(len(dims) == 1 for _, _, dims in rows)


def _box_corner(lo: np.ndarray, hi: np.ndarray, bidx: list[int], c: np.ndarray) -> np.ndarray:
    """The farthest corner of the box ``[lo, hi]`` from ``c`` (over the ball's coordinates)."""
    corner = lo.copy()
    corner[bidx] = Box(lo[bidx], hi[bidx]).farthest_corner(c)
    return corner[None, :]


def _ball_vs_ball(inner: Ball, outer: Ball, tol: float,
                  complement: bool = False) -> ContainmentVerdict:
    """Ball ⊆ ball (``complement``: ball ⊆ ¬ball, i.e. disjoint)."""
    if inner.radius == 0:
        return ContainmentVerdict(True, "geometry", "inner is a ball of radius 0 (empty)")
    where = {d: j for j, d in enumerate(inner.dims)}
    if not complement and any(d not in where for d in outer.dims):
        return ContainmentVerdict(False, "geometry", "outer bounds a dim the inner ball leaves "
                                  "unbounded")
    if complement and tuple(outer.dims) != tuple(inner.dims):
        return ContainmentVerdict(False, "sampling", "balls over different dims")
    ci = np.asarray(inner.centre)
    proj = ci[[where[d] for d in outer.dims]]
    gap = float(np.linalg.norm(proj - np.asarray(outer.centre)))
    scale = tol * max(1.0, outer.radius)
    if complement:
        if gap >= inner.radius + outer.radius - scale:
            return ContainmentVerdict(True, "geometry", f"the balls are disjoint: centre "
                                      f"distance {gap:.6g} >= {inner.radius + outer.radius:.6g}")
        towards = (np.asarray(outer.centre) - ci) / gap if gap > 0 else np.eye(len(ci))[0]
        x = ci + towards * min(gap, inner.radius * (1 - 1e-9))
        return ContainmentVerdict(False, "geometry", f"the balls overlap: centre distance "
                                  f"{gap:.6g} < {inner.radius + outer.radius:.6g}",
                                  counterexample=_full_state(x, list(inner.dims)))
    if gap + inner.radius <= outer.radius + scale:
        return ContainmentVerdict(True, "geometry", f"centre distance {gap:.6g} + inner radius "
                                  f"{inner.radius:.6g} <= outer radius {outer.radius:.6g}")
    away = np.zeros(len(ci))
    direction = (proj - np.asarray(outer.centre)) / gap if gap > 0 else np.eye(len(proj))[0]
    for j, d in enumerate(outer.dims):
        away[where[d]] = direction[j]
    x = ci + away * inner.radius * (1 - 1e-9)
    return ContainmentVerdict(False, "geometry", f"centre distance {gap:.6g} + inner radius "
                              f"{inner.radius:.6g} > outer radius {outer.radius:.6g}",
                              counterexample=_full_state(x, list(inner.dims)))


def _geometry(inner: Region, outer: Region, tol: float) -> ContainmentVerdict | None:
    """An exact verdict where a closed form applies, else ``None``."""
    in_rows = _linear_rows(inner)
    if isinstance(outer, Complement):
        other = _strip(outer.inner)
        if isinstance(inner, Complement) and _solid_convex(other):
            v = _exact(other, _strip(inner.inner), tol)
            if v is not None and (v.holds or _solid_convex(inner.inner)):
                return ContainmentVerdict(v.holds, "geometry", f"¬A ⊆ ¬B iff B ⊆ A, and B ⊆ A "
                                          f"was {v.status} ({v.method}: {v.detail})",
                                          _complement_witness(v, inner, outer))
            return None
        other_rows = _linear_rows(other)
        if in_rows is not None and other_rows is not None and _solid_convex(other):
            return _lp_disjoint(in_rows, other_rows)
        if isinstance(inner, Ball) and isinstance(other, Ball) and other.radius > 0:
            v = _ball_vs_ball(inner, other, tol, complement=True)
            return v if v.method == "geometry" else None
        return None
    if isinstance(outer, Ball):
        if isinstance(inner, Ball):
            return _ball_vs_ball(inner, outer, tol)
        if in_rows is not None:
            return _linear_vs_ball(in_rows, outer, tol)
        return None
    out_rows = _linear_rows(outer)
    if isinstance(inner, Ball) and out_rows is not None:
        return _ball_vs_linear(inner, out_rows, tol)
    return None


def _complement_witness(v: ContainmentVerdict, inner: Complement,
                        outer: Complement) -> tuple[float, ...] | None:
    """A state of ``¬A`` outside ``¬B`` from the reversed check's point of ``B`` outside ``A``
    (kept only if it really is one: on the boundary of ``A`` it is in neither)."""
    if v.holds or v.counterexample is None:
        return None
    x = torch.tensor([v.counterexample], dtype=torch.float64)
    width = max(inner.state_dim_required, outer.state_dim_required, x.shape[1])
    x = torch.nn.functional.pad(x, (0, width - x.shape[1]))
    ok = bool(inner.contains(x).all()) and not bool(outer.contains(x).any())
    return tuple(float(t) for t in x[0]) if ok else None


# ---------------------------------------------------------------------- entry point
def _combine(verdicts: list[ContainmentVerdict], what: str) -> ContainmentVerdict:
    bad = next((v for v in verdicts if not v.holds), None)
    method = max((v.method for v in verdicts), key=_RANK.__getitem__)
    if bad is not None:
        return ContainmentVerdict(False, bad.method, f"{what}: {bad.detail}", bad.counterexample,
                                  bad.samples)
    return ContainmentVerdict(True, method, f"{what}: " + "; ".join(v.detail for v in verdicts),
                              None, sum(v.samples for v in verdicts))


def _exact(inner: Region, outer: Region, tol: float) -> ContainmentVerdict | None:
    """An exact verdict (structural, LP or geometry), or ``None`` where only sampling can
    tell."""
    rule = _structural(inner, outer)
    if rule:
        return ContainmentVerdict(True, "structural", rule)
    inner, outer = _strip(inner), _strip(outer)
    split = ((inner, p) for p in outer.parts) if isinstance(outer, Intersection) else \
        ((p, outer) for p in inner.parts) if isinstance(inner, Union) else None
    if split is not None:  # every part must hold
        verdicts = [_exact(i, o, tol) for i, o in split]
        refuted = next((v for v in verdicts if v is not None and not v.holds), None)
        if refuted is not None:
            return refuted
        return _combine(verdicts, "each part") if all(verdicts) else None
    inner_rows, outer_rows = _linear_rows(inner), _linear_rows(outer)
    if inner_rows is not None and outer_rows is not None:
        return _lp_check(inner_rows, outer_rows, tol)
    try:
        exact = _geometry(inner, outer, tol)
    except SpecError:  # a degenerate polytope Qhull cannot enumerate: leave it to sampling
        exact = None
    if exact is not None:
        return exact
    # sufficient rules: a part of an inner intersection, or inside a part of an outer union
    pairs = [(p, outer, "a part of inner is inside outer") for p in inner.parts] \
        if isinstance(inner, Intersection) else []
    pairs += [(inner, p, "inner is inside a part of outer") for p in outer.parts] \
        if isinstance(outer, Union) else []
    for i, o, what in pairs:
        v = _exact(i, o, tol)
        if v is not None and v.holds:
            return ContainmentVerdict(True, v.method, f"{what} ({v.detail})")
    return None


def check_containment(inner: Region, outer: Region, *, samples: int = 20000,
                      generator: torch.Generator | None = None, tol: float = 1e-9,
                      sampling_extent: float = 1e3) -> ContainmentVerdict:
    """Decide ``inner ⊆ outer`` (see the module docstring for the methods, exact ones first).

    :param samples: points drawn when no exact method applies (half uniform, half near the
        boundary of ``outer``).
    :param generator: randomness of the sampling (default: a generator seeded with 0).
    :param tol: relative tolerance of the LPs and closed forms.
    :param sampling_extent: half-width used for sides of the sampling box that neither
        region bounds.
    """
    if not isinstance(inner, Region) or not isinstance(outer, Region):
        raise TypeError(f"check_containment needs two Regions, got {type(inner).__name__} and "
                        f"{type(outer).__name__}")
    exact = _exact(inner, outer, tol)
    if exact is not None:
        return exact
    kw: dict[str, Any] = dict(samples=samples, generator=generator, tol=tol,
                              sampling_extent=sampling_extent)
    inner_s, outer_s = _strip(inner), _strip(outer)
    if isinstance(outer_s, Intersection):
        return _combine([check_containment(inner_s, p, **kw) for p in outer_s.parts],
                        "each part of outer")
    if isinstance(inner_s, Union):
        return _combine([check_containment(p, outer_s, **kw) for p in inner_s.parts],
                        "each part of inner")
    return sample_containment(inner_s, outer_s, int(samples), generator, float(sampling_extent))
