"""Soundness checks for refinements (Theorem 1 of the AutoSpec paper).

Every refinement operator records the set inclusions its soundness rests on
(:class:`~autospec.refine.records.Containment`): a new target inside the old one, a new safety
region inside the old one, a waypoint inside the edge's safety, a restricted source region
inside the original. :func:`check_containment` decides one inclusion ``inner ⊆ outer`` (sets
of states with ``robustness > 0``) by the cheapest method that applies:

1. **structural** — read off the region terms: ``inner == outer``; ``outer`` is
   :data:`EVERYTHING` or ``inner`` :data:`NOTHING`; ``inner`` an :class:`Intersection` with a
   part that is structurally inside ``outer`` (in particular ``outer`` itself, or all of
   ``outer``'s parts); ``outer`` a :class:`Union` with a part containing ``inner``; ``inner``
   a ``Union`` of parts each inside ``outer``. :class:`Named` wrappers are transparent.
   Always exact (each rule is a set identity under ``contains = robustness > 0``).
2. **lp** — EXACT for a convex ``inner`` (Box / Polytope / Halfspace / Intersection of these)
   against a linear ``outer`` (Box / Polytope / Halfspace): ``inner`` is the open polytope
   ``{A x < b}``; it lies in the open half-space ``{a x < β}`` iff ``max a·x`` over its closure
   is ``<= β`` (an open convex set never attains the supremum of a linear function). One
   HiGHS linear program per facet of ``outer`` (``scipy.optimize.linprog``), after a
   Chebyshev-ball LP that detects an empty ``inner`` (then the inclusion holds vacuously).
   An ``outer`` Intersection is checked part by part and an ``inner`` Union part by part.
3. **sampling** — otherwise: uniform points in a box around ``inner`` (its bounding box,
   unbounded sides closed by ``outer``'s bounding box or ``±sampling_extent``), tested against
   both regions. Reports the number of points and the first counter-example; a pass is
   evidence, not proof.

:func:`check_records` runs every containment of a sequence of refinement records and returns a
JSON-ready :class:`SoundnessReport`. :func:`trajectory_soundness` is the end-to-end check of
Theorem 1 on trajectories: those satisfying the refined graph but not the original (must be 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Literal

import numpy as np
import torch

from autospec.specs.graph import AbstractGraph
from autospec.specs.regions import (Box, Everything, Intersection, Named, Nothing, Polytope,
                                    Region, Union)
from autospec.specs.semantics import graph_satisfies

from .records import RefinedGraph, RefinementRecord

__all__ = ["ContainmentVerdict", "check_containment", "SoundnessReport", "check_records",
           "TrajectoryCheck", "trajectory_soundness"]

Method = Literal["structural", "lp", "sampling"]
_RANK = {"structural": 0, "lp": 1, "sampling": 2}


@dataclass(frozen=True)
class ContainmentVerdict:
    """The outcome of :func:`check_containment`."""

    holds: bool
    """``inner ⊆ outer`` (for ``"sampling"``: no counter-example was found)"""
    method: Method
    """``"structural"`` and ``"lp"`` are exact; ``"sampling"`` is evidence only"""
    detail: str
    """how it was decided (the rule, the LP slack, the number of points ...)"""
    counterexample: tuple[float, ...] | None = None
    """a state (over dims ``0..max dim``) in ``inner`` but not in ``outer``, if one was found"""
    samples: int = 0
    """points of ``inner`` tested (sampling only)"""

    def to_dict(self) -> dict[str, Any]:
        return {"holds": self.holds, "method": self.method, "detail": self.detail,
                "counterexample": None if self.counterexample is None
                else list(self.counterexample), "samples": self.samples}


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
def _linear_rows(r: Region) -> list[tuple[np.ndarray, float, tuple[int, ...]]] | None:
    """``[(a, beta, dims)]`` with ``r = {a·x[dims] < beta for all rows}``, or None if ``r`` is
    not an intersection of boxes/polytopes."""
    r = _strip(r)
    if isinstance(r, Everything):
        return []
    if isinstance(r, Box):
        rows = []
        for j, d in enumerate(r.dims):
            rows.append((np.array([1.0]), r.hi[j], (d,)))
            rows.append((np.array([-1.0]), -r.lo[j], (d,)))
        return rows
    if isinstance(r, Polytope):
        return [(np.asarray(a, dtype=np.float64), float(beta), r.dims)
                for a, beta in zip(r.A, r.b, strict=True)]
    if isinstance(r, Intersection):
        out: list[tuple[np.ndarray, float, tuple[int, ...]]] = []
        for p in r.parts:
            rows = _linear_rows(p)
            if rows is None:
                return None
            out.extend(rows)
        return out
    return None


def _dense(rows: list[tuple[np.ndarray, float, tuple[int, ...]]],
           pos: dict[int, int]) -> tuple[np.ndarray, np.ndarray]:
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


def _lp_check(inner_rows: list, outer_rows: list, tol: float) -> ContainmentVerdict:
    from scipy.optimize import linprog

    dims = sorted({d for _, _, ds in inner_rows + outer_rows for d in ds})
    pos = {d: i for i, d in enumerate(dims)}
    A, b = _dense(inner_rows, pos)
    k = len(dims)
    free = [(None, None)] * k
    if len(inner_rows):
        # Chebyshev ball: the open polytope is empty iff the largest inscribed radius is <= 0
        norms = np.linalg.norm(A, axis=1, keepdims=True)
        c = np.zeros(k + 1)
        c[-1] = -1.0
        res = linprog(c, A_ub=np.hstack([A, norms]), b_ub=b, bounds=free + [(None, 1.0)],
                      method="highs")
        if res.status == 2 or (res.status == 0 and -res.fun <= 0.0):
            return ContainmentVerdict(True, "lp", "inner is empty (no interior point: "
                                      "Chebyshev radius <= 0), so the inclusion holds "
                                      "vacuously")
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


# ---------------------------------------------------------------------- sampling
def _sampling_check(inner: Region, outer: Region, samples: int,
                    generator: torch.Generator | None, extent: float) -> ContainmentVerdict:
    dims = sorted(set(inner.dims) | set(outer.dims))
    if not dims:  # both constant regions, e.g. EVERYTHING vs NOTHING
        x = torch.zeros(1, 1, dtype=torch.float64)
        ok = bool(outer.contains(x).all()) or not bool(inner.contains(x).any())
        return ContainmentVerdict(ok, "sampling", "constant regions compared on one state",
                                  None if ok else (0.0,), 1)
    pos = {d: i for i, d in enumerate(dims)}
    lo, hi = np.full(len(dims), -np.inf), np.full(len(dims), np.inf)
    for region, fill in ((inner, True), (outer, False)):
        rlo, rhi = region.bounding_box()
        for j, d in enumerate(region.dims):
            i = pos[d]
            if fill:
                lo[i], hi[i] = rlo[j], rhi[j]
            else:  # close unbounded sides of inner with outer's box, slightly enlarged
                pad = 0.1 * (rhi[j] - rlo[j]) + 1.0 if np.isfinite(rhi[j] - rlo[j]) else 0.0
                if not np.isfinite(lo[i]) and np.isfinite(rlo[j]):
                    lo[i] = rlo[j] - pad
                if not np.isfinite(hi[i]) and np.isfinite(rhi[j]):
                    hi[i] = rhi[j] + pad
    lo = np.where(np.isfinite(lo), lo, -extent)
    hi = np.where(np.isfinite(hi), hi, extent)
    if np.any(hi < lo):
        return ContainmentVerdict(True, "sampling", "inner's bounding box is empty, so inner "
                                  "is empty", None, 0)
    gen = generator if generator is not None else torch.Generator().manual_seed(0)
    width = max(dims) + 1
    idx = torch.tensor(dims, dtype=torch.long)
    lo_t, span = torch.as_tensor(lo), torch.as_tensor(hi - lo)
    tested, drawn = 0, 0
    while drawn < samples:
        m = min(samples - drawn, 65536)
        pts = lo_t + torch.rand(m, len(dims), generator=gen, dtype=torch.float64) * span
        full = torch.zeros(m, width, dtype=torch.float64)
        full[:, idx] = pts
        inside = inner.contains(full)
        bad = inside & ~outer.contains(full)
        tested += int(inside.sum())
        drawn += m
        if bool(bad.any()):
            x = full[bad.nonzero()[0, 0]]
            return ContainmentVerdict(False, "sampling", f"counter-example found among "
                                      f"{drawn} uniform points of the box lo={lo.tolist()} "
                                      f"hi={hi.tolist()}",
                                      tuple(float(v) for v in x), tested)
    note = "" if tested else " (none of them fell inside inner: inconclusive, inner may be " \
                             "empty or very thin)"
    return ContainmentVerdict(True, "sampling", f"no counter-example: {tested} of {drawn} "
                              f"uniform points of the box lo={lo.tolist()} hi={hi.tolist()} "
                              f"were in inner, all also in outer{note}", None, tested)


# ---------------------------------------------------------------------- entry point
def _combine(verdicts: list[ContainmentVerdict], what: str) -> ContainmentVerdict:
    bad = next((v for v in verdicts if not v.holds), None)
    method = max((v.method for v in verdicts), key=_RANK.__getitem__)
    if bad is not None:
        return ContainmentVerdict(False, bad.method, f"{what}: {bad.detail}", bad.counterexample,
                                  bad.samples)
    return ContainmentVerdict(True, method, f"{what}: " + "; ".join(v.detail for v in verdicts),
                              None, sum(v.samples for v in verdicts))


def check_containment(inner: Region, outer: Region, *, samples: int = 20000,
                      generator: torch.Generator | None = None, tol: float = 1e-9,
                      sampling_extent: float = 1e3) -> ContainmentVerdict:
    """Decide ``inner ⊆ outer`` (see the module docstring for the three methods).

    :param samples: uniform points drawn when neither structure nor an LP decides.
    :param generator: randomness of the sampling (default: a generator seeded with 0).
    :param tol: relative LP tolerance (a facet value may exceed its bound by ``tol * scale``).
    :param sampling_extent: half-width used for sides of the sampling box that neither
        region bounds.
    """
    if not isinstance(inner, Region) or not isinstance(outer, Region):
        raise TypeError(f"check_containment needs two Regions, got {type(inner).__name__} and "
                        f"{type(outer).__name__}")
    rule = _structural(inner, outer)
    if rule:
        return ContainmentVerdict(True, "structural", rule)
    inner_s, outer_s = _strip(inner), _strip(outer)
    if isinstance(outer_s, Intersection):
        return _combine([check_containment(inner_s, p, samples=samples, generator=generator,
                                           tol=tol, sampling_extent=sampling_extent)
                         for p in outer_s.parts], "each part of outer")
    if isinstance(inner_s, Union):
        return _combine([check_containment(p, outer_s, samples=samples, generator=generator,
                                           tol=tol, sampling_extent=sampling_extent)
                         for p in inner_s.parts], "each part of inner")
    inner_rows, outer_rows = _linear_rows(inner_s), _linear_rows(outer_s)
    if inner_rows is not None and outer_rows is not None:
        return _lp_check(inner_rows, outer_rows, tol)
    return _sampling_check(inner_s, outer_s, int(samples), generator, float(sampling_extent))


# ---------------------------------------------------------------------- reports
@dataclass(frozen=True)
class SoundnessReport:
    """Every containment of a sequence of refinement records, checked."""

    ok: bool
    """every containment holds"""
    checks: tuple[dict[str, Any], ...]
    """one JSON-ready entry per containment: operator, edge, why, verdict"""
    records: int
    """records examined"""
    declined: int
    """declined records (they have nothing to check)"""

    @property
    def failures(self) -> tuple[dict[str, Any], ...]:
        return tuple(c for c in self.checks if not c["verdict"]["holds"])

    def to_dict(self) -> dict[str, Any]:
        methods: dict[str, int] = {}
        for c in self.checks:
            methods[c["verdict"]["method"]] = methods.get(c["verdict"]["method"], 0) + 1
        return {"ok": self.ok, "records": self.records, "declined": self.declined,
                "containments": len(self.checks), "methods": methods,
                "checks": list(self.checks)}


def check_records(records: Iterable[RefinementRecord | RefinedGraph], *, samples: int = 20000,
                  generator: torch.Generator | None = None) -> SoundnessReport:
    """Check every :class:`Containment` of every (non-declined) record.

    ``records`` may hold :class:`RefinementRecord` or :class:`RefinedGraph` values (their
    ``record`` is used). A non-declined record without containments is reported as a failure:
    every operator that changes a graph must say what its soundness rests on.
    """
    checks: list[dict[str, Any]] = []
    n = declined = 0
    ok = True
    for item in records:
        rec = item.record if isinstance(item, RefinedGraph) else item
        if not isinstance(rec, RefinementRecord):
            raise TypeError(f"check_records needs RefinementRecord or RefinedGraph values, got "
                            f"{type(item).__name__}")
        n += 1
        if rec.declined:
            declined += 1
            continue
        if not rec.containments:
            ok = False
            checks.append({"operator": rec.operator, "edge": list(rec.edge),
                           "why": "record changes the graph but lists no containment",
                           "verdict": ContainmentVerdict(False, "structural",
                                                         "nothing to check").to_dict()})
            continue
        for c in rec.containments:
            v = check_containment(c.inner, c.outer, samples=samples, generator=generator)
            ok = ok and v.holds
            checks.append({"operator": rec.operator, "edge": list(rec.edge), "why": c.why,
                           "verdict": v.to_dict()})
    return SoundnessReport(ok, tuple(checks), n, declined)


@dataclass(frozen=True)
class TrajectoryCheck:
    """Theorem 1 on concrete trajectories: refined-satisfied ⇒ original-satisfied."""

    checked: int
    """trajectories judged"""
    refined_satisfied: int
    """trajectories satisfying the refined graph"""
    original_satisfied: int
    """trajectories satisfying the original graph"""
    violations: int
    """trajectories satisfying the refined graph but NOT the original (must be 0)"""
    violating: tuple[int, ...]
    """their indices (at most 20)"""

    @property
    def ok(self) -> bool:
        return self.violations == 0

    def to_dict(self) -> dict[str, Any]:
        return {"checked": self.checked, "refined_satisfied": self.refined_satisfied,
                "original_satisfied": self.original_satisfied, "violations": self.violations,
                "violating": list(self.violating)}


def trajectory_soundness(original: AbstractGraph, refined: AbstractGraph,
                         states: torch.Tensor, mask: torch.Tensor | None = None) -> TrajectoryCheck:
    """Judge ``states [B, T, D]`` against both graphs and count soundness violations."""
    sat_r = graph_satisfies(refined, states, mask)
    sat_o = graph_satisfies(original, states, mask)
    bad = sat_r & ~sat_o
    return TrajectoryCheck(int(states.shape[0]), int(sat_r.sum()), int(sat_o.sum()),
                           int(bad.sum()), tuple(int(i) for i in bad.nonzero().flatten()[:20]))
