"""Provenance of a refinement: what changed, on what evidence, and why it is sound.

* :class:`Containment` — one set inclusion ``inner ⊆ outer`` that the refinement's soundness
  (Theorem 1) rests on, with the reason it matters; :mod:`autospec.refine.soundness` checks it.
* :class:`ContainmentVerdict` — how such an inclusion was decided: proved, refuted or
  only sampled.
* :class:`RefinementRecord` — one operator application (or its refusal), JSON-ready.
* :class:`RefinedGraph` — the new graph (``None`` when declined), its record, the edges to
  (re)learn and the local path that replaces the refined edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from autospec.specs.graph import AbstractGraph, EdgeKey
from autospec.specs.regions import Region

__all__ = ["Containment", "ContainmentVerdict", "EXACT_METHODS", "RefinementRecord",
           "RefinedGraph"]

Method = Literal["structural", "lp", "geometry", "sampling"]
EXACT_METHODS = frozenset({"structural", "lp", "geometry"})
"""the methods of :func:`~autospec.refine.containment.check_containment` that prove"""


@dataclass(frozen=True)
class Containment:
    """The claim ``inner ⊆ outer`` (as sets of states: ``contains(inner) ⇒ contains(outer)``)."""

    inner: Region
    """the refined (smaller) region"""
    outer: Region
    """the region of the original graph it must stay inside"""
    why: str
    """what Theorem 1 needs this inclusion for, e.g. ``"new target ⊆ old target of B"``"""

    def to_dict(self) -> dict[str, Any]:
        return {"inner": self.inner.to_dict(), "outer": self.outer.to_dict(), "why": self.why}


@dataclass(frozen=True)
class ContainmentVerdict:
    """The outcome of :func:`check_containment`."""

    holds: bool
    """``inner ⊆ outer`` (for ``"sampling"``: no counter-example was found)"""
    method: Method
    """``"structural"``, ``"lp"`` and ``"geometry"`` are exact; ``"sampling"`` is evidence"""
    detail: str
    """how it was decided (the rule, the LP slack, the number of points ...)"""
    counterexample: tuple[float, ...] | None = None
    """a state (over dims ``0..max dim``) in ``inner`` but not in ``outer``, if one was found"""
    samples: int = 0
    """points of ``inner`` tested (sampling only)"""

    @property
    def exact(self) -> bool:
        """Decided by an exact method (or refuted by a concrete counter-example)."""
        return self.method in EXACT_METHODS or self.counterexample is not None

    @property
    def status(self) -> str:
        """``"proved"``, ``"refuted"`` or ``"sampled"`` (holds on samples, not proved)."""
        if self.holds:
            return "proved" if self.method in EXACT_METHODS else "sampled"
        return "refuted"

    def to_dict(self) -> dict[str, Any]:
        return {"holds": self.holds, "status": self.status, "method": self.method,
                "detail": self.detail, "counterexample": None if self.counterexample is None
                else list(self.counterexample), "samples": self.samples}


@dataclass(frozen=True)
class RefinementRecord:
    """One application of a refinement operator to one edge.

    ``before`` / ``after`` hold region JSON (``Region.to_dict``) keyed by what changed, e.g.
    ``{"target": ..., "safety": ...}`` or ``{"vertex w": ...}``; ``evidence`` holds the counts
    of rollouts and states that were used and the hull notes, all plain JSON values.
    """

    operator: str
    """``"reach"``, ``"avoid"``, ``"seq"``, ``"add"``, ``"past"`` or ``"or"``"""
    edge: EdgeKey
    """the refined edge ``(source, target)``"""
    evidence: dict[str, Any] = field(default_factory=dict)
    """counts of rollouts/states used, hull notes, SVM summary, skipped parents, ..."""
    before: dict[str, Any] = field(default_factory=dict)
    """regions of the original graph that changed (JSON)"""
    after: dict[str, Any] = field(default_factory=dict)
    """their refined versions and any new regions (JSON)"""
    declined: bool = False
    """the operator refused (no evidence, useless separation, ...); ``reason`` says why"""
    reason: str = ""
    """a sentence: what was done, or why nothing was"""
    containments: tuple[Containment, ...] = ()
    """the inclusions the refinement's soundness rests on"""

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (regions through ``to_dict``, tuples as lists)."""
        return {
            "operator": self.operator,
            "edge": list(self.edge),
            "declined": self.declined,
            "reason": self.reason,
            "evidence": _jsonable(self.evidence),
            "before": _jsonable(self.before),
            "after": _jsonable(self.after),
            "containments": [c.to_dict() for c in self.containments],
        }


@dataclass(frozen=True)
class RefinedGraph:
    """The result of a refinement operator.

    ``retrain`` lists the edges of ``graph`` whose edge task (target, safety or start region)
    changed and which must be (re)learned, in an order where each edge's source is either a
    vertex of the original graph (the refined edge's source, explored by the search, or
    another one the search learns when it gets there) or the target of an earlier edge of the
    list (every vertex the refinement creates or shrinks comes before the edges leaving it).
    The refined edge itself, or the first edge replacing it, is always first — except in
    PastRefine, where the edges into the shrunk source come first. ``local_path``
    is the path of ``graph`` from the refined edge's source to its target that replaces it: the
    search compares the product of their success probabilities with the threshold. Where the
    refinement offers several such paths (OrRefine with several parents) they are all in
    ``alternatives`` (``alternatives[0] == local_path``) and the best one counts.
    """

    graph: AbstractGraph | None
    """the refined graph; ``None`` when the operator declined"""
    record: RefinementRecord
    """what was done and why"""
    retrain: tuple[EdgeKey, ...] = ()
    """edges to (re)learn, in a learnable order"""
    local_path: tuple[EdgeKey, ...] = ()
    """edges replacing the refined edge between its source and target"""
    alternatives: tuple[tuple[EdgeKey, ...], ...] = ()
    """every replacement path (defaults to ``(local_path,)``)"""

    def __post_init__(self) -> None:
        if (self.graph is None) != self.record.declined:
            raise ValueError("RefinedGraph: graph must be None exactly when the record is "
                             "declined")
        object.__setattr__(self, "retrain", tuple(tuple(e) for e in self.retrain))
        object.__setattr__(self, "local_path", tuple(tuple(e) for e in self.local_path))
        alts = tuple(tuple(tuple(e) for e in p) for p in self.alternatives)
        if not alts and self.local_path:
            alts = (self.local_path,)
        object.__setattr__(self, "alternatives", alts)

    @property
    def declined(self) -> bool:
        return self.record.declined

    @property
    def operator(self) -> str:
        return self.record.operator

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: the record, the edge lists and the graph (``None`` if declined)."""
        return {
            "record": self.record.to_dict(),
            "retrain": [list(e) for e in self.retrain],
            "local_path": [list(e) for e in self.local_path],
            "alternatives": [[list(e) for e in p] for p in self.alternatives],
            "graph": None if self.graph is None else self.graph.to_dict(),
        }


def _jsonable(value: Any) -> Any:
    """Tuples to lists, regions to dicts, numpy/torch scalars to Python numbers."""
    if isinstance(value, Region):
        return value.to_dict()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    if hasattr(value, "tolist"):  # numpy / torch scalars and arrays
        return _jsonable(value.tolist())
    if hasattr(value, "to_dict"):
        return _jsonable(value.to_dict())
    raise TypeError(f"refinement record holds a value that is not JSON-ready: {value!r}")
