"""The refinement operators of AutoSpec (appendix A.1, Algorithms 2–7), as pure functions.

Each operator is ``(graph, edge, rollouts, options=None, **overrides) -> RefinedGraph``:
``rollouts`` are evaluation episodes of the edge's current policy — :class:`Rollouts`, or
TorchRL data converted once at the boundary (:meth:`Rollouts.coerce`: a TensorDict such as an
``env.rollout(...)`` output or a collector batch, or a ``ReplayBuffer`` such as
``EvalResult.buffer``); ``options`` a :class:`RefineOptions` (any field can be overridden by
keyword). Nothing is trained or mutated; a refusal is a :class:`RefinedGraph` with
``graph=None`` and a record whose ``reason`` says why. :func:`register_operator` adds an
operator of one's own under a name that :func:`candidates` and ``[search] operators`` accept.

=============  =================================================================================
``reach``      ``β(u') := β(u') ∩ hull(states of successful rollouts inside β(u'))`` (Alg. 2)
``avoid``      ``β(e) := β(e) \\ hull(last k states of rollouts that violated / ended outside
               β(e))`` (Alg. 3)
``seq``        both on one edge (Alg. 4), whichever has evidence
``add``        waypoint ``w``, ``β(w) = hull(midpoints of successes) ∩ β(e)``; ``e`` becomes
               ``u -> w -> u'``, both legs with safety ``β(e)`` (Alg. 5)
``past``       ``β(u) := β(u) ∩ {successful side of a linear SVM on start states}`` (Alg. 6)
``or``         for each other parent ``u_i`` of ``u'``: a copy ``c_i`` of ``u_i`` and the detour
               ``u -> c_i -> u'`` with safeties ``β(e)`` and ``β(e) ∩ β(e_i)`` (Alg. 7, on a copy)
=============  =================================================================================

Soundness (Theorem 1): every change only shrinks a region of an existing path or adds a path
whose satisfaction implies that of the refined edge, so ``ζ ⊨ G_r ⇒ ζ ⊨ G``. Each record lists
the inclusions this rests on; :func:`autospec.refine.soundness.check_records` verifies them.

Hulls. A hull of sample states has those states on its boundary, where robustness is 0 =
outside; every hull is therefore built with a positive ``margin`` (facets pushed out by
``margin * scale``) and, for degenerate samples (a single point, points on a line...), a
``thickness * scale`` half-width along the missing directions (``Polytope.note`` explains,
and the note is copied into the record's evidence). ``scale`` is the longest side of the
bounding box of all valid rollout states over the hull's dims (1 if that is 0). Enlarging a
hull stays sound because it is always intersected with (or removed from) the original region.

Hull and SVM dims: ``options.dims`` if given, else the dims of the region being refined
(ReachRefine: ``β(u')``; AvoidRefine: ``β(e)``, falling back to ``β(u')``; AddRefine:
``β(u') ∪ β(e)``; PastRefine: ``β(u)``), else every state dimension. Samples of more than
2000 distinct points are first reduced to the extreme points of their hull (same hull).

When an operator declines (``graph is None``; ``record.reason`` says which rule):

* reach / add: no successful rollout (or none with a state inside the target);
* avoid: no rollout violated ``β(e)`` or ended outside it; or the hull to remove holds more
  than ``max_start_covered`` of the start states;
* seq: both of its parts declined;
* past: ``u`` is the graph source; one class only; every SVM solver failed; ``w = 0``;
  balanced training accuracy ``< min_balanced_accuracy``; successful starts kept
  ``< min_success_kept``; failed starts removed ``< min_failed_removed``;
* or: no other parent of ``u'`` that is not an ancestor of ``u``.

New vertex names: AddRefine's waypoint ``fresh_name(f"{u}_add")``, OrRefine's copies
``fresh_name(f"{u_i}_or")`` (``fresh_name`` appends ``#2``, ``#3`` ... on a clash).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator, Sequence

import numpy as np
import torch

from autospec.settings import ConfigBase, ConfigError, setting
from autospec.specs.graph import AbstractGraph, Edge, EdgeKey, Vertex
from autospec.specs.hull import convex_hull
from autospec.specs.regions import Complement, Intersection, Polytope, Region

from .records import Containment, RefinedGraph, RefinementRecord
from .rollouts import RolloutSource, Rollouts
from .svm import DEFAULT_SOLVERS, SVMError, fit_linear_svm

__all__ = ["RefineOptions", "reach_refine", "avoid_refine", "seq_refine", "add_refine",
           "past_refine", "or_refine", "candidates", "OPERATOR_ORDER", "OPERATORS",
           "Operator", "register_operator", "operator_names"]

OPERATOR_ORDER: tuple[str, ...] = ("seq", "add", "past", "or")
"""The order in which :func:`candidates` tries operators: local changes first."""


@dataclass(frozen=True)
class RefineOptions(ConfigBase):
    """Knobs of the refinement operators (every field is also a keyword override); the
    scenario file's ``[search.refinement]`` table."""

    k: int = setting(2, ge=1)
    """AvoidRefine: last ``k`` states of each violating rollout form the removed hull (1..3)"""
    margin: float = setting(1e-3, gt=0)
    """hull facets are pushed outwards by ``margin * scale``, ``scale`` the rollouts' extent
    (> 0: samples count as inside; sound: hulls are intersected with, or removed from, the
    original region)"""
    thickness: float = setting(1e-2, gt=0)
    """degenerate hulls get half-width ``thickness * scale`` along directions not spanned"""
    dims: tuple[int, ...] | None = setting(None, ge=0)
    """state dims for hulls and the SVM; ``None``: the refined region's own dims"""
    max_start_covered: float = setting(0.5, ge=0, le=1)
    """AvoidRefine declines when the removed hull holds more than this fraction of the
    rollouts' start states (the edge would start unsafe)"""
    svm_C: float = setting(1.0, gt=0)
    """PastRefine: SVM hinge weight ``C``"""
    svm_class_weight: str | tuple[float, float] | None = "balanced"
    """PastRefine: SVM class weights (``"balanced"`` handles success/failure imbalance)"""
    svm_solvers: tuple[str, ...] = DEFAULT_SOLVERS
    """PastRefine: cvxpy solvers tried in order"""
    min_balanced_accuracy: float = setting(0.6, ge=0, le=1)
    """PastRefine declines below this balanced training accuracy (mean of the success and
    failure recalls; 0.5 is chance)"""
    min_failed_removed: float = setting(0.25, ge=0, le=1)
    """PastRefine declines when the kept side removes fewer than this fraction of the failed
    start states (the restriction would change little)"""
    min_success_kept: float = setting(0.5, ge=0, le=1)
    """PastRefine declines when the kept side holds fewer than this fraction of the
    successful start states"""
    or_parents: tuple[str, ...] | None = None
    """OrRefine: use only these other parents of the target (``None``: all)"""

    def __post_init__(self) -> None:
        for name in ("dims", "svm_solvers", "or_parents"):  # any sequence given in code
            v = getattr(self, name)
            if v is not None and not isinstance(v, (str, tuple)):
                object.__setattr__(self, name, tuple(v))
        if self.dims is not None:
            object.__setattr__(self, "dims", tuple(int(d) for d in self.dims))
        super().__post_init__()
        if self.dims is not None and (not self.dims or len(set(self.dims)) != len(self.dims)):
            raise ConfigError(f"must be distinct non-negative indices, got {self.dims}", "dims",
                              owner="RefineOptions")

    def updated(self, **overrides: Any) -> "RefineOptions":
        """A copy with some fields replaced (unknown names raise ``TypeError``)."""
        if not overrides:
            return self
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise TypeError(f"unknown refinement option(s) {unknown}; known: {sorted(names)}")
        return dataclasses.replace(self, **overrides)


def _options(options: RefineOptions | None, overrides: dict[str, Any]) -> RefineOptions:
    return (options if options is not None else RefineOptions()).updated(**overrides)


# ---------------------------------------------------------------------- shared helpers
def _prepare(graph: AbstractGraph, edge: Edge | EdgeKey,
             rollouts: RolloutSource) -> tuple[Edge, Rollouts]:
    """The boundary of every operator: the edge of ``graph`` and the rollouts as
    :class:`Rollouts` (a TensorDict or ReplayBuffer is converted here, once)."""
    if not isinstance(graph, AbstractGraph):
        raise TypeError(f"a refinement operator needs an AbstractGraph, got "
                        f"{type(graph).__name__}")
    rollouts = Rollouts.coerce(rollouts)
    key = edge.key if isinstance(edge, Edge) else (str(edge[0]), str(edge[1]))
    e = graph.edge(*key)
    graph.check_state_dim(rollouts.state_dim)
    return e, rollouts


def _dims(opts: RefineOptions, state_dim: int, *groups: Sequence[Region]) -> tuple[int, ...]:
    if opts.dims is not None:
        if max(opts.dims) >= state_dim:
            raise ValueError(f"RefineOptions.dims={opts.dims} but the rollout states have only "
                             f"{state_dim} dimension(s)")
        return opts.dims
    for group in groups:
        dims = sorted({d for r in group for d in r.dims})
        if dims:
            return tuple(dims)
    return tuple(range(state_dim))


def _scale(rollouts: Rollouts, dims: tuple[int, ...]) -> float:
    pts = rollouts.states_where()[:, list(dims)]
    if pts.shape[0] == 0:
        return 1.0
    span = float((pts.amax(0) - pts.amin(0)).max())
    return span if span > 0 and np.isfinite(span) else 1.0


def _extreme_points(pts: torch.Tensor, threshold: int = 2000) -> np.ndarray:
    """The same convex hull from fewer points (keeps :func:`convex_hull`'s SVD small).

    Samples of at most ``threshold`` distinct points are returned as they are. Larger ones are
    reduced to the extreme points of their hull inside their affine span (found with a thin
    SVD, then Qhull in the span; one point for a single location, two for a line), which
    leaves the hull and the degenerate-case handling of :func:`convex_hull` unchanged.
    """
    arr = np.unique(pts.detach().cpu().double().numpy(), axis=0)
    if arr.shape[0] <= threshold:
        return arr
    centred = arr - arr.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    rank = int(np.sum(sv > 1e-9 * max(1.0, float(np.abs(arr).max()))))
    if rank == 0:
        return arr[:1]
    proj = centred @ vt[:rank].T
    if rank == 1:
        return arr[[int(proj[:, 0].argmin()), int(proj[:, 0].argmax())]]
    from scipy.spatial import ConvexHull, QhullError

    try:
        return arr[ConvexHull(proj).vertices]
    except (QhullError, ValueError):
        return arr


def _hull(points: torch.Tensor, dims: tuple[int, ...], opts: RefineOptions,
          scale: float) -> tuple[Polytope, dict[str, Any]]:
    """Hull of full states ``points [m, D]`` over ``dims``, and its evidence entry."""
    margin, thickness = opts.margin * scale, opts.thickness * scale
    hull = convex_hull(_extreme_points(points[:, list(dims)]), dims, margin=margin,
                       thickness=thickness)
    info = {"hull_dims": list(dims), "hull_points": int(points.shape[0]),
            "hull_facets": len(hull.b), "hull_margin": margin, "hull_thickness": thickness,
            "hull_note": hull.note or "full-dimensional hull"}
    return hull, info


def _declined(operator: str, key: EdgeKey, reason: str,
              evidence: dict[str, Any]) -> RefinedGraph:
    return RefinedGraph(None, RefinementRecord(operator, key, evidence, declined=True,
                                               reason=reason))


def _topo_sorted(graph: AbstractGraph, edges: Sequence[Edge]) -> list[EdgeKey]:
    pos = {v: i for i, v in enumerate(graph.topological_order())}
    return [e.key for e in sorted(edges, key=lambda e: (pos[e.source], pos[e.target]))]


def _replace_edge(graph: AbstractGraph, key: EdgeKey, new: Sequence[Edge]) -> AbstractGraph:
    """``graph`` with edge ``key`` replaced by ``new`` at the same position."""
    edges: list[Edge] = []
    for e in graph.edges:
        edges.extend(new if e.key == key else (e,))
    return dataclasses.replace(graph, edges=tuple(edges))


def _ancestors(graph: AbstractGraph, name: str) -> set[str]:
    out: set[str] = set()
    todo = [name]
    while todo:
        for e in graph.in_edges(todo.pop()):
            if e.source not in out:
                out.add(e.source)
                todo.append(e.source)
    return out


def _edge_json(e: Edge) -> dict[str, Any]:
    return {"source": e.source, "target": e.target, "safety": e.safety.to_dict()}


# ---------------------------------------------------------------------- Reach / Avoid parts
@dataclass(frozen=True)
class _Part:
    """One half of SeqRefine: the refined region or the reason it was not refined."""

    region: Region | None
    evidence: dict[str, Any] = field(default_factory=dict)
    reason: str = ""


def _reach_part(graph: AbstractGraph, e: Edge, rollouts: Rollouts,
                opts: RefineOptions) -> _Part:
    b = graph.vertex(e.target).region
    ev: dict[str, Any] = {"rollouts": rollouts.n, "successes": rollouts.n_success}
    if rollouts.n_success == 0:
        return _Part(None, ev, "no successful rollout: there is no evidence of where the "
                               f"target {e.target} is reachable")
    pts = rollouts.states_where(rollouts.success, b)
    ev["states_in_target"] = int(pts.shape[0])
    if pts.shape[0] == 0:
        return _Part(None, ev, f"no state of a successful rollout lies inside the target "
                               f"{e.target} (success flags disagree with the region)")
    dims = _dims(opts, rollouts.state_dim, (b,))
    hull, info = _hull(pts, dims, opts, _scale(rollouts, dims))
    ev.update(info)
    return _Part(Intersection.of(b, hull), ev,
                 f"target {e.target} tightened to the hull of {pts.shape[0]} state(s) where "
                 f"{rollouts.n_success} successful rollout(s) were inside it")


def _avoid_part(graph: AbstractGraph, e: Edge, rollouts: Rollouts,
                opts: RefineOptions) -> _Part:
    c = e.safety
    b = graph.vertex(e.target).region
    outside = ~c.contains(rollouts.end_states)
    bad = rollouts.violated | outside
    ev: dict[str, Any] = {"rollouts": rollouts.n, "violated": rollouts.n_violated,
                          "ended_outside_safety": int(outside.sum()),
                          "selected": int(bad.sum()), "k": int(opts.k)}
    if not bool(bad.any()):
        return _Part(None, ev, "no rollout violated the safety constraint or ended outside "
                               "it: there is no evidence of what to avoid")
    pts = rollouts.last_k(int(opts.k), bad)
    ev["states"] = int(pts.shape[0])
    dims = _dims(opts, rollouts.state_dim, (c,), (b,))
    hull, info = _hull(pts, dims, opts, _scale(rollouts, dims))
    ev.update(info)
    starts_in = hull.contains(rollouts.start_states)
    ev["starts_inside_removed"] = int(starts_in.sum())
    succ_states = rollouts.states_where(rollouts.success)
    ev["successful_states_removed"] = int(hull.contains(succ_states).sum()) \
        if succ_states.shape[0] else 0
    frac = float(starts_in.float().mean()) if rollouts.n else 0.0
    if frac > opts.max_start_covered:
        return _Part(None, ev, f"the region to remove (hull of the last {opts.k} states of "
                               f"{int(bad.sum())} violating rollout(s)) holds {frac:.0%} of the "
                               f"start states (> {opts.max_start_covered:.0%}): the refined "
                               f"edge would start unsafe")
    return _Part(Intersection.of(c, Complement.of(hull)), ev,
                 f"safety of {e.source}->{e.target} loses the hull of the last {opts.k} "
                 f"state(s) of {int(bad.sum())} violating rollout(s)")


def _seq_like(operator: str, graph: AbstractGraph, edge: Edge | EdgeKey,
              rollouts: RolloutSource, opts: RefineOptions, reach: bool,
              avoid: bool) -> RefinedGraph:
    e, rollouts = _prepare(graph, edge, rollouts)
    u, v = e.key
    parts = {}
    if reach:
        parts["reach"] = _reach_part(graph, e, rollouts, opts)
    if avoid:
        parts["avoid"] = _avoid_part(graph, e, rollouts, opts)
    evidence = {name: dict(p.evidence, applied=p.region is not None, reason=p.reason)
                for name, p in parts.items()}
    if len(parts) == 1:
        evidence = dict(next(iter(evidence.values())))
    if all(p.region is None for p in parts.values()):
        reason = "; ".join(f"{n}: {p.reason}" if len(parts) > 1 else p.reason
                           for n, p in parts.items())
        return _declined(operator, e.key, reason, evidence)

    new = graph
    before: dict[str, Any] = {}
    after: dict[str, Any] = {}
    containments: list[Containment] = []
    retrain: list[EdgeKey] = [e.key]
    b_r = parts.get("reach", _Part(None)).region
    c_r = parts.get("avoid", _Part(None)).region
    if b_r is not None:
        b = graph.vertex(v).region
        new = new.with_vertex_region(v, b_r)
        before["target"], after["target"] = b.to_dict(), b_r.to_dict()
        containments.append(Containment(b_r, b, f"new target of {v} ⊆ old target "
                                                 f"(ReachRefine; shared by every edge into {v})"))
        others = [x for x in graph.in_edges(v) if x.key != e.key]
        retrain += _topo_sorted(graph, others)
    if c_r is not None:
        new = new.with_edge(Edge(u, v, c_r))
        before["safety"], after["safety"] = e.safety.to_dict(), c_r.to_dict()
        containments.append(Containment(c_r, e.safety, f"new safety of {u}->{v} ⊆ old "
                                                        f"safety (AvoidRefine)"))
    reason = "; ".join(f"{n}: {p.reason}" if len(parts) > 1 else p.reason
                       for n, p in parts.items())
    record = RefinementRecord(operator, e.key, evidence, before, after, False, reason,
                              tuple(containments))
    return RefinedGraph(new, record, tuple(retrain), (e.key,))


def reach_refine(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
                 options: RefineOptions | None = None, **overrides: Any) -> RefinedGraph:
    """ReachRefine (Alg. 2): ``β(u') ∩ hull(states of successful rollouts inside β(u'))``.

    The target vertex changes in place, so every edge into ``u'`` is in ``retrain`` (the
    refined edge first). The edges out of ``u'`` keep their tasks and now start from a subset
    of their old start region, so they are not listed. Declines without a successful rollout.
    """
    return _seq_like("reach", graph, edge, rollouts, _options(options, overrides), True, False)


def avoid_refine(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
                 options: RefineOptions | None = None, **overrides: Any) -> RefinedGraph:
    """AvoidRefine (Alg. 3): ``β(e) \\ hull(last k states of the rollouts that violated or
    ended outside β(e))`` (``k = options.k``, default 2).

    Declines when no rollout violated, or when the removed hull holds more than
    ``options.max_start_covered`` of the start states.
    """
    return _seq_like("avoid", graph, edge, rollouts, _options(options, overrides), False, True)


def seq_refine(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
               options: RefineOptions | None = None, **overrides: Any) -> RefinedGraph:
    """SeqRefine (Alg. 4): ReachRefine and AvoidRefine on one edge.

    Applies whichever part has evidence (the evidence dict has one entry per part, each with
    ``applied`` and ``reason``); declines only when neither has.
    """
    return _seq_like("seq", graph, edge, rollouts, _options(options, overrides), True, True)


# ---------------------------------------------------------------------- AddRefine
def add_refine(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
               options: RefineOptions | None = None, **overrides: Any) -> RefinedGraph:
    """AddRefine (Alg. 5): a waypoint ``w`` with ``β(w) = hull(midpoints of successful
    rollouts) ∩ β(e)``; the edge ``u -> u'`` becomes ``u -> w -> u'``, both legs keeping
    ``β(e)``. The waypoint is named ``graph.fresh_name(f"{u}_add")``.

    Declines without a successful rollout.
    """
    opts = _options(options, overrides)
    e, rollouts = _prepare(graph, edge, rollouts)
    u, v = e.key
    c, b = e.safety, graph.vertex(v).region
    ev: dict[str, Any] = {"rollouts": rollouts.n, "successes": rollouts.n_success}
    if rollouts.n_success == 0:
        return _declined("add", e.key, "no successful rollout: there is no evidence of where "
                                       "a waypoint could lie", ev)
    mids = rollouts.midpoints(rollouts.success)
    dims = _dims(opts, rollouts.state_dim, (b, c))
    hull, info = _hull(mids, dims, opts, _scale(rollouts, dims))
    ev.update(info, midpoints=int(mids.shape[0]))
    region = Intersection.of(hull, c)
    w = graph.fresh_name(f"{u}_add")
    first, second = Edge(u, w, c), Edge(w, v, c)
    new = _replace_edge(graph.with_vertex(Vertex(w, region)), e.key, (first, second))
    record = RefinementRecord(
        "add", e.key, ev, {"edge": _edge_json(e)},
        {"waypoint": {"name": w, "region": region.to_dict()},
         "edges": [_edge_json(first), _edge_json(second)]},
        False, f"waypoint {w} at the hull of the midpoints of {rollouts.n_success} successful "
               f"rollout(s); {u}->{v} becomes {u}->{w}->{v}",
        (Containment(region, c, f"waypoint {w} ⊆ safety of {u}->{v}"),
         Containment(first.safety, c, f"safety of {u}->{w} ⊆ safety of {u}->{v}"),
         Containment(second.safety, c, f"safety of {w}->{v} ⊆ safety of {u}->{v}")))
    return RefinedGraph(new, record, (first.key, second.key), (first.key, second.key))


# ---------------------------------------------------------------------- PastRefine
def past_refine(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
                options: RefineOptions | None = None, **overrides: Any) -> RefinedGraph:
    """PastRefine (Alg. 6): ``β(u) := β(u) ∩ H`` where ``H`` is the successful side of a
    soft-margin linear SVM (:func:`~autospec.refine.svm.fit_linear_svm`) separating the start
    states of successful from failed rollouts.

    ``retrain`` = the edges into ``u`` (they must now reach the smaller region, in topological
    order of their sources), then ``e``. Declines when ``u`` is the graph source (its region
    is everything and episodes start from the environment's initial distribution, which a
    specification cannot change), with one class only, when every solver fails, when the
    hyperplane has no direction, or when the separation is useless: balanced training accuracy
    below ``min_balanced_accuracy``, fewer than ``min_success_kept`` of the successful starts
    kept, or fewer than ``min_failed_removed`` of the failed starts removed.
    """
    opts = _options(options, overrides)
    e, rollouts = _prepare(graph, edge, rollouts)
    u = e.source
    ev: dict[str, Any] = {"rollouts": rollouts.n, "successes": rollouts.n_success,
                          "failures": rollouts.n - rollouts.n_success}
    if u == graph.source:
        return _declined("past", e.key, f"{u} is the graph source: its region is everything "
                                        f"and episodes start from the environment's initial "
                                        f"distribution, which a refinement cannot change", ev)
    a = graph.vertex(u).region
    starts = rollouts.start_states
    pos, neg = starts[rollouts.success], starts[~rollouts.success]
    if pos.shape[0] == 0 or neg.shape[0] == 0:
        which = "successful" if pos.shape[0] == 0 else "failed"
        return _declined("past", e.key, f"one class only: no {which} rollout, so there is "
                                        f"nothing to separate", ev)
    dims = _dims(opts, rollouts.state_dim, (a,))
    ev["svm_dims"] = list(dims)
    try:
        hp = fit_linear_svm(pos[:, list(dims)], neg[:, list(dims)], C=opts.svm_C,
                            class_weight=opts.svm_class_weight, solvers=opts.svm_solvers)
    except SVMError as err:
        return _declined("past", e.key, f"the SVM could not be fitted: {err.message}", ev)
    ev["svm"] = hp.to_dict()
    if not any(hp.w):
        return _declined("past", e.key, "the SVM found no separating direction (w = 0): the "
                                        "start states of successes and failures look alike", ev)
    side = hp.positive_side(dims)
    kept_pos = float(side.contains(pos).float().mean())
    kept_neg = float(side.contains(neg).float().mean())
    ev.update(successful_starts_kept=kept_pos, failed_starts_kept=kept_neg)
    if hp.balanced_accuracy < opts.min_balanced_accuracy:
        return _declined("past", e.key, f"separation useless: balanced training accuracy "
                                        f"{hp.balanced_accuracy:.2f} < "
                                        f"{opts.min_balanced_accuracy:.2f}", ev)
    if kept_pos < opts.min_success_kept:
        return _declined("past", e.key, f"separation useless: the kept side holds only "
                                        f"{kept_pos:.0%} of the successful start states "
                                        f"(< {opts.min_success_kept:.0%})", ev)
    if 1.0 - kept_neg < opts.min_failed_removed:
        return _declined("past", e.key, f"separation useless: the kept side still holds "
                                        f"{kept_neg:.0%} of the failed start states (removes "
                                        f"< {opts.min_failed_removed:.0%})", ev)
    region = Intersection.of(a, side)
    new = graph.with_vertex_region(u, region)
    into = _topo_sorted(graph, graph.in_edges(u))
    record = RefinementRecord(
        "past", e.key, ev, {"source": a.to_dict()}, {"source": region.to_dict()}, False,
        f"{u} keeps the side of a linear SVM ({hp.solver}) holding {kept_pos:.0%} of the "
        f"successful and {kept_neg:.0%} of the failed start states; the edges into {u} must "
        f"reach the smaller region",
        (Containment(region, a, f"new region of {u} ⊆ old region (PastRefine)"),))
    return RefinedGraph(new, record, tuple(into) + (e.key,), (e.key,))


# ---------------------------------------------------------------------- OrRefine
def or_refine(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
              options: RefineOptions | None = None, **overrides: Any) -> RefinedGraph:
    """OrRefine (Alg. 7), applied to copies of the other parents.

    For each other parent ``u_i`` of ``u'`` (edge ``e_i = u_i -> u'``, or ``u_i -> w`` for a
    *twin* ``w`` of ``u'``: a vertex with the same region, as ``(a; g) or (b; g)`` compiles ``g``
    twice) it adds a vertex
    ``c_i = fresh_name(f"{u_i}_or")`` with ``β(c_i) = β(u_i)``, the edge ``u -> c_i`` with
    safety ``β(e)`` and the edge ``c_i -> u'`` with safety ``β(e) ∩ β(e_i)``. The paper
    tightens ``e_i`` itself; tightening a copy leaves the original branch ``... -> u_i -> u'``
    exactly as loose as it was (still sound: the detour keeps ``β(e)`` from ``u`` to ``u'``,
    so it satisfies ``e``). The original edge ``e`` stays.

    Parents that are ancestors of ``u`` (the graph source among them) are skipped and listed
    in the evidence: the paper's edge ``u -> u_i`` would close a cycle, and the detour would go
    back to an earlier stage. Declines when no parent remains. Needs no successful rollout.
    ``local_path`` is the detour through the first copy; ``alternatives`` holds all of them.
    """
    opts = _options(options, overrides)
    e, rollouts = _prepare(graph, edge, rollouts)
    u, v = e.key
    # A specification like (a; g) or (b; g) compiles g twice: a vertex with the same region
    # as u' is a twin of it, and its parents count as parents of u' (the detour ends at u').
    twins = {w.name for w in graph.vertices
             if w.name != v and w.name != graph.source and w.region == graph.vertex(v).region}
    parents = [x for x in graph.edges
               if (x.target == v or x.target in twins) and x.source != u]
    ev: dict[str, Any] = {"rollouts": rollouts.n, "successes": rollouts.n_success,
                          "other_parents": [x.source for x in parents],
                          "twins_of_target": sorted(twins)}
    skipped: dict[str, str] = {}
    if opts.or_parents is not None:
        known = {x.source for x in parents}
        unknown = sorted(set(opts.or_parents) - known)
        if unknown:
            raise ValueError(f"or_refine: or_parents {unknown} are not other parents of {v} "
                             f"(those are {sorted(known)})")
        for x in parents:
            if x.source not in opts.or_parents:
                skipped[x.source] = "not in or_parents"
        parents = [x for x in parents if x.source in opts.or_parents]
    ancestors = _ancestors(graph, u)
    viable = []
    for x in parents:
        if x.source in ancestors:
            skipped[x.source] = (f"{x.source} is an ancestor of {u}: the edge {u}->{x.source} "
                                 f"would close a cycle")
        else:
            viable.append(x)
    ev["skipped_parents"] = skipped
    if not viable:
        why = (f"{v} has no other parent than {u}" if not ev["other_parents"] else
               "every other parent of " + v + " was skipped (" +
               "; ".join(f"{p}: {r}" for p, r in skipped.items()) + ")")
        return _declined("or", e.key, why, ev)
    new = graph
    paths: list[tuple[EdgeKey, EdgeKey]] = []
    added: list[dict[str, Any]] = []
    containments: list[Containment] = []
    for x in viable:
        copy = new.fresh_name(f"{x.source}_or")
        region = graph.vertex(x.source).region
        to_copy, from_copy = Edge(u, copy, e.safety), Edge(copy, v, e.safety & x.safety)
        new = new.with_vertex(Vertex(copy, region)).with_edge(to_copy).with_edge(from_copy)
        paths.append((to_copy.key, from_copy.key))
        added.append({"copy_of": x.source, "vertex": copy, "region": region.to_dict(),
                      "edges": [_edge_json(to_copy), _edge_json(from_copy)]})
        containments += [
            Containment(to_copy.safety, e.safety, f"safety of {u}->{copy} ⊆ safety of {u}->{v}"),
            Containment(from_copy.safety, e.safety,
                        f"safety of {copy}->{v} ⊆ safety of {u}->{v} (the detour satisfies "
                        f"{u}->{v})"),
            Containment(from_copy.safety, x.safety,
                        f"safety of {copy}->{v} ⊆ safety of {x.source}->{v}"),
            Containment(region, graph.vertex(x.source).region,
                        f"region of {copy} ⊆ region of {x.source} (a copy)")]
    record = RefinementRecord(
        "or", e.key, ev, {"edge": _edge_json(e)}, {"copies": added}, False,
        f"added {len(paths)} detour(s) from {u} to {v} through copies of "
        f"{', '.join(x.source for x in viable)}",
        tuple(containments))
    retrain = tuple(k for p in paths for k in p)
    return RefinedGraph(new, record, retrain, paths[0], tuple(paths))


# ---------------------------------------------------------------------- registry, candidates
Operator = Callable[[AbstractGraph, EdgeKey, Rollouts, RefineOptions], RefinedGraph]
"""``(graph, edge, rollouts, options) -> RefinedGraph`` (see :func:`register_operator`)."""

OPERATORS: dict[str, Operator] = {
    "reach": reach_refine, "avoid": avoid_refine, "seq": seq_refine, "add": add_refine,
    "past": past_refine, "or": or_refine,
}
"""Every operator by name: the built-in ones and those added by :func:`register_operator`."""


def register_operator(name: str, fn: Operator, *, replace: bool = False) -> Operator:
    """Make ``fn`` a refinement operator called ``name``, for :func:`candidates` and the
    search (``[search] operators = ["seq", "add", name, ...]``). Returns ``fn``.

    The contract (``docs/operators.md`` has an example):

    * ``fn(graph, edge, rollouts, options)`` is a pure function: it trains nothing and
      changes none of its arguments. ``graph`` is the :class:`AbstractGraph`, ``edge`` the
      ``(source, target)`` key of the edge to refine, ``rollouts`` the edge policy's
      evaluation episodes as :class:`Rollouts` (already converted from the TensorDict or
      ReplayBuffer), ``options`` the search's :class:`RefineOptions`.
    * It returns a :class:`RefinedGraph` whose record has ``operator == name`` and
      ``edge == edge``: either a refinement — the new graph, ``retrain`` (the changed edges,
      in a learnable order), a non-empty ``local_path`` of the new graph from the edge's
      source to its target, and ``record.containments`` listing every inclusion its soundness
      rests on (``soundness.check_records`` verifies them after the run) — or a declined
      result, ``RefinedGraph(None, RefinementRecord(name, edge, declined=True, reason=...))``.

    :func:`candidates` checks the returned shape and raises ``TypeError`` / ``ValueError``
    naming the operator. ``replace=True`` overrides an operator of the same name (built-in
    ones included); otherwise a name clash raises ``ValueError``.
    """
    if not isinstance(name, str) or not name or any(c in name for c in " :\t\n"):
        raise ValueError(f"register_operator: the name must be a non-empty string without "
                         f"spaces or colons, got {name!r}")
    if not callable(fn):
        raise TypeError(f"register_operator({name!r}): fn must be callable (graph, edge, "
                        f"rollouts, options) -> RefinedGraph, got {type(fn).__name__}")
    if name in OPERATORS and not replace:
        raise ValueError(f"register_operator: an operator {name!r} exists already (pass "
                         f"replace=True to override it); registered: {list(OPERATORS)}")
    OPERATORS[name] = fn
    return fn


def operator_names(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` checked and resolved: registered operator names, each once.

    A name ``"module:op"`` imports ``module`` first (a module on the Python path that calls
    :func:`register_operator` when imported, so that scenario files run from the command line
    can name operators of one's own) and stands for the operator ``op`` it registers.
    """
    if isinstance(names, str) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"refinement operators must be a list of names, got {names!r}")
    resolved = []
    for name in names:
        module, sep, op = name.rpartition(":")
        if sep:
            import importlib

            try:
                importlib.import_module(module)
            except ImportError as e:
                raise ValueError(f"refinement operator {name!r}: cannot import {module!r} "
                                 f"({e})") from None
            if op not in OPERATORS:
                raise ValueError(f"refinement operator {name!r}: importing {module!r} "
                                 f"registered no operator {op!r}; registered: "
                                 f"{list(OPERATORS)}")
        resolved.append(op)
    unknown = [n for n in resolved if n not in OPERATORS]
    if unknown:
        raise ValueError(f"unknown refinement operator(s) {unknown}; registered: "
                         f"{list(OPERATORS)} (add one with autospec.register_operator)")
    if len(set(resolved)) != len(resolved):
        raise ValueError(f"refinement operators listed twice in {list(names)}")
    return tuple(resolved)


def _checked(name: str, key: EdgeKey, result: Any) -> RefinedGraph:
    """``result`` of operator ``name`` on edge ``key`` if it keeps the contract."""
    if not isinstance(result, RefinedGraph):
        raise TypeError(f"refinement operator {name!r} returned {type(result).__name__}, not "
                        f"a RefinedGraph")
    rec = result.record
    if rec.operator != name or tuple(rec.edge) != key:
        raise ValueError(f"refinement operator {name!r}: its record says operator "
                         f"{rec.operator!r} on edge {tuple(rec.edge)}, expected {name!r} on "
                         f"{key}")
    if result.declined:
        return result
    if not rec.containments:
        raise ValueError(f"refinement operator {name!r} lists no containments in its record: "
                         f"the soundness of its refinement of {key} cannot be checked")
    edges = {e.key for e in result.graph.edges}
    missing = [k for k in result.local_path if k not in edges]
    if not result.local_path or missing:
        raise ValueError(f"refinement operator {name!r}: local_path {list(result.local_path)} "
                         f"must be a non-empty path of the refined graph (missing: {missing})")
    return result


def candidates(graph: AbstractGraph, edge: Edge | EdgeKey, rollouts: RolloutSource,
               options: RefineOptions | None = None, *,
               operators: Sequence[str] = OPERATOR_ORDER, include_declined: bool = True,
               **overrides: Any) -> Iterator[RefinedGraph]:
    """Apply ``operators`` (default :data:`OPERATOR_ORDER`; any registered names) in order,
    lazily, to the rollouts converted once (:meth:`Rollouts.coerce`).

    Declined results are yielded too (``graph is None``; their records explain why) unless
    ``include_declined=False``. The search retrains each candidate and keeps the first whose
    local path reaches the threshold.
    """
    opts = _options(options, overrides)
    names = operator_names(operators)
    e, rollouts = _prepare(graph, edge, rollouts)
    for name in names:
        result = _checked(name, e.key, OPERATORS[name](graph, e.key, rollouts, opts))
        if include_declined or not result.declined:
            yield result
