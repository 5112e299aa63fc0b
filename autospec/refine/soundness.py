"""Soundness checks for refinements (Theorem 1 of the AutoSpec paper: ``ζ ⊨ G_r ⇒ ζ ⊨ G``).

Three checks, from the most trusting to the least:

* :func:`check_records` — the inclusions each operator lists about itself
  (:class:`~autospec.refine.records.Containment`), each decided by
  :func:`~autospec.refine.containment.check_containment` (exact where geometry allows,
  sampled otherwise);
* :func:`~autospec.refine.mapping.check_graphs` — the inclusions Theorem 1 needs, derived from
  the original and the refined graph alone, whatever the record says;
* :func:`built_trajectories` — trajectories constructed to satisfy each changed path of the
  refined graph (points in every refined target, steps inside every refined safety region),
  judged against the original graph by :mod:`autospec.specs.semantics`; and
  :func:`trajectory_soundness` on any given trajectories (e.g. the final evaluation's).

Every verdict says whether it was ``"proved"`` or only ``"sampled"``;
:func:`~autospec.refine.mapping.combined_status` folds them into one flag.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np
import torch

from autospec.specs.graph import AbstractGraph
from autospec.specs.regions import Intersection, Region
from autospec.specs.semantics import graph_satisfies

from .containment import ContainmentVerdict, check_containment
from .mapping import GraphCheck, check_graphs, combined_status
from .records import RefinedGraph, RefinementRecord

__all__ = ["ContainmentVerdict", "check_containment", "SoundnessReport", "check_records",
           "TrajectoryCheck", "trajectory_soundness", "GraphCheck", "check_graphs",
           "combined_status", "BuiltCheck", "built_trajectories", "refinement_soundness"]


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

    @property
    def status(self) -> str:
        """``"proved"``, ``"sampled, no counterexample"`` or ``"violated"``."""
        return combined_status([c["verdict"]["status"] for c in self.checks])

    def to_dict(self) -> dict[str, Any]:
        methods: dict[str, int] = {}
        statuses: dict[str, int] = {}
        for c in self.checks:
            methods[c["verdict"]["method"]] = methods.get(c["verdict"]["method"], 0) + 1
            statuses[c["verdict"]["status"]] = statuses.get(c["verdict"]["status"], 0) + 1
        return {"ok": self.ok, "status": self.status, "records": self.records,
                "declined": self.declined, "containments": len(self.checks),
                "methods": methods, "statuses": statuses, "checks": list(self.checks)}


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


# ---------------------------------------------------------------------- built trajectories
@dataclass(frozen=True)
class BuiltCheck:
    """Theorem 1 on trajectories built to satisfy the changed paths of a refined graph."""

    paths: int
    """refined paths with a changed element that trajectories were built for"""
    built: int
    """trajectories built that satisfy the refined graph (checked by the judge)"""
    original_satisfied: int
    """of those, the ones that satisfy the original graph"""
    violations: int
    """built trajectories that do not satisfy the original graph (must be 0)"""
    unbuildable: tuple[dict[str, Any], ...]
    """paths where some refined region yielded no sample (too thin, or empty), and why"""
    counterexample: tuple[str, ...] | None = None
    """a refined path with a violating trajectory, if any"""

    @property
    def ok(self) -> bool:
        return self.violations == 0

    def to_dict(self) -> dict[str, Any]:
        return {"paths": self.paths, "trajectories_built": self.built,
                "original_satisfied": self.original_satisfied, "violations": self.violations,
                "unbuildable_paths": list(self.unbuildable),
                "counterexample_path": None if self.counterexample is None
                else list(self.counterexample)}


def _world_box(graphs: Iterable[AbstractGraph], state_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """A box over all ``state_dim`` dims holding every bounded region of ``graphs``, padded
    (dims no bounded region constrains get ``[-1, 1]``)."""
    lo, hi = np.full(state_dim, np.inf), np.full(state_dim, -np.inf)
    for g in graphs:
        for region in g.regions():
            rlo, rhi = region.bounding_box()
            for j, d in enumerate(region.dims):
                if np.isfinite(rlo[j]) and np.isfinite(rhi[j]) and rlo[j] <= rhi[j]:
                    lo[d], hi[d] = min(lo[d], rlo[j]), max(hi[d], rhi[j])
    unset = ~(np.isfinite(lo) & np.isfinite(hi))
    lo[unset], hi[unset] = -1.0, 1.0
    pad = 0.1 * (hi - lo) + 0.5
    return lo - pad, hi + pad


def _points_in(region: Region, n: int, box: tuple[np.ndarray, np.ndarray],
               gen: torch.Generator, max_draws: int) -> torch.Tensor:
    """Up to ``n`` full states in ``region``, uniform in its bounding box clipped to ``box``."""
    lo, hi = box[0].copy(), box[1].copy()
    rlo, rhi = region.bounding_box()
    for j, d in enumerate(region.dims):
        lo[d], hi[d] = max(lo[d], rlo[j]), min(hi[d], rhi[j])
    if np.any(hi < lo):
        return torch.zeros(0, len(lo), dtype=torch.float64)
    lo_t, span = torch.as_tensor(lo), torch.as_tensor(hi - lo)
    got: list[torch.Tensor] = []
    count = drawn = 0
    while count < n and drawn < max_draws:
        m = min(16384, max_draws - drawn)
        pts = lo_t + torch.rand(m, len(lo), generator=gen, dtype=torch.float64) * span
        keep = pts[region.contains(pts)]
        got.append(keep)
        count += keep.shape[0]
        drawn += m
    return torch.cat(got)[:n]


def _changed(original: AbstractGraph, refined: AbstractGraph, path: tuple[str, ...]) -> bool:
    names = {v.name: v.region for v in original.vertices}
    safeties = {e.key: e.safety for e in original.edges}
    return (any(names.get(v) != refined.vertex(v).region for v in path)
            or any(safeties.get(k) != refined.edge(*k).safety for k in zip(path, path[1:])))


def built_trajectories(original: AbstractGraph, refined: AbstractGraph, *,
                       state_dim: int | None = None, per_path: int = 32, steps: int = 2,
                       max_paths: int = 64, generator: torch.Generator | None = None,
                       max_draws: int = 65536) -> BuiltCheck:
    """Build trajectories that satisfy the refined graph and judge them by the original.

    For each source-to-final path of ``refined`` with a vertex or edge that differs from
    ``original`` (at most ``max_paths``), ``per_path`` trajectories: at each vertex ``u_j`` a
    state drawn from ``β(u_j) ∩ β(e_j) ∩ β(e_{j+1})``, and between consecutive vertices
    ``steps`` states drawn from the edge's safety ``β(e_j)``. The refined graph's judge must
    accept each (those it rejects are not counted as built); every built one that the original
    graph rejects is a violation of Theorem 1.
    """
    if steps < 1 or per_path < 1:
        raise ValueError(f"built_trajectories needs steps >= 1 and per_path >= 1, got {steps} "
                         f"and {per_path}")
    gen = generator if generator is not None else torch.Generator().manual_seed(0)
    need = max([g_.vertex(v.name).region.state_dim_required for g_ in (original, refined)
                for v in g_.vertices] + [e.safety.state_dim_required
                                         for g_ in (original, refined) for e in g_.edges] + [1])
    dim = max(need, state_dim or 0)
    box = _world_box((original, refined), dim)
    paths = built = orig_ok = bad = 0
    unbuildable: list[dict[str, Any]] = []
    witness: tuple[str, ...] | None = None
    for path in refined.paths():
        if paths >= max_paths:
            break
        if not _changed(original, refined, path):
            continue
        paths += 1
        edges = [refined.edge(a, b) for a, b in zip(path, path[1:])]
        pieces: list[torch.Tensor] = []
        for j, name in enumerate(path):
            parts = [refined.vertex(name).region] + [edges[k].safety for k in (j - 1, j)
                                                     if 0 <= k < len(edges)]
            pieces.append(_points_in(Intersection.of(*parts), per_path, box, gen, max_draws))
            if j < len(edges) and steps > 0:
                pieces.append(_points_in(edges[j].safety, per_path * steps, box, gen, max_draws))
        counts = [p.shape[0] for p in pieces]
        m = min(counts[0::2] + [c // steps for c in counts[1::2]])
        if m == 0:
            unbuildable.append({"path": list(path), "why": "a refined region (a target within "
                                "its safeties, or a safety set) gave no sample inside the "
                                "world box: empty or too thin"})
            continue
        cols = [p[:m * steps].reshape(m, steps, dim) if k % 2 else p[:m, None]
                for k, p in enumerate(pieces)]
        traj = torch.cat(cols, dim=1)
        sat_r = graph_satisfies(refined, traj, path=path)
        sat_o = graph_satisfies(original, traj)
        built += int(sat_r.sum())
        orig_ok += int((sat_r & sat_o).sum())
        worse = int((sat_r & ~sat_o).sum())
        bad += worse
        if worse and witness is None:
            witness = path
    return BuiltCheck(paths, built, orig_ok, bad, tuple(unbuildable), witness)


# ---------------------------------------------------------------------- a run's soundness
def refinement_soundness(original: AbstractGraph,
                         accepted: Sequence[tuple[AbstractGraph, RefinementRecord]], *,
                         state_dim: int | None = None, seed: int = 0,
                         samples: int = 20000) -> dict[str, Any]:
    """Every check of a run's accepted refinements, applied in order to ``original``.

    ``accepted`` holds ``(refined graph, record)`` per accepted refinement, each graph a
    refinement of the one before. Per refinement: the graph check of (previous, refined) and
    trajectories built for its changed paths; overall: the records' own containments and the
    graph check of (original, last refined graph). ``status`` folds every verdict:
    ``"proved"``, ``"sampled, no counterexample"`` or ``"violated"``.
    """
    gen = torch.Generator().manual_seed(seed)
    per: list[dict[str, Any]] = []
    before = original
    statuses: list[str] = []
    for graph, record in accepted:
        gc = check_graphs(before, graph, samples=samples, generator=gen)
        bt = built_trajectories(before, graph, state_dim=state_dim, generator=gen)
        statuses += [gc.status, "proved" if bt.ok else "violated"]
        per.append({"operator": record.operator, "edge": list(record.edge),
                    "ok": gc.ok and bt.ok, "graph_check": gc.to_dict(paths=False),
                    "built_trajectories": bt.to_dict()})
        before = graph
    records = check_records([rec for _, rec in accepted], samples=samples, generator=gen)
    overall = check_graphs(original, before, samples=samples, generator=gen) if accepted else None
    statuses.append(records.status)
    if overall is not None:
        statuses.append(overall.status)
    return {"status": combined_status(statuses),
            "ok": records.ok and all(p["ok"] for p in per) and (overall is None or overall.ok),
            "containments_ok": records.ok, "containments": records.to_dict(),
            "graph_check": None if overall is None else overall.to_dict(),
            "refinements": per,
            "built_trajectories": sum(p["built_trajectories"]["trajectories_built"] for p in per),
            "built_violations": sum(p["built_trajectories"]["violations"] for p in per)}
