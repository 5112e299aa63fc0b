"""Theorem 1 from the two graphs alone: every refined path stands for an original path.

:func:`check_graphs` ignores what a refinement record claims. For each source-to-final path of
the refined graph it searches a path of the original graph and a split of the refined path
into consecutive *blocks*, one block per original edge ``o -> o'``, such that

* every refined edge of the block has a safety region inside ``β(o -> o')``, and
* the refined vertex ending the block has a region inside ``β(o')``,

with the refined source inside the original source and the path ending at an original final.
Then any trajectory satisfying the refined path satisfies the original one at the block ends'
times: the safeties of the block's edges cover the whole interval between them. This is the
inclusion set Theorem 1 rests on, and each inclusion is decided by
:func:`~autospec.refine.containment.check_containment` (exact where geometry allows).

What each refined element stands for is read off the blocks: a *copy* (same region), a
*tightened* vertex or safety (a strictly checked inclusion), the *legs* of a split edge
(a block of several edges) and the *waypoints* between them (AddRefine's new vertex,
OrRefine's copy of another parent: their regions need no inclusion, the legs' safeties carry
the original edge). Refined elements on a path that maps to nothing are reported as unmapped,
with the inclusions that failed where the search got furthest.

The search tries name-consistent mappings first (names are a hint, never trusted: every
inclusion is still checked) and caches every verdict, so a sound refinement costs one pass.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from autospec.specs.graph import AbstractGraph, Edge
from autospec.specs.regions import Region

from .containment import ContainmentVerdict, check_containment

__all__ = ["GraphCheck", "check_graphs", "combined_status"]


def combined_status(statuses: list[str]) -> str:
    """``"violated"`` if any verdict is refuted, else ``"sampled, no counterexample"`` if
    any was only sampled, else ``"proved"``."""
    if "refuted" in statuses or "violated" in statuses:
        return "violated"
    if any(s.startswith("sampled") for s in statuses):
        return "sampled, no counterexample"
    return "proved"


@dataclass(frozen=True)
class GraphCheck:
    """The outcome of :func:`check_graphs` (JSON through :meth:`to_dict`)."""

    ok: bool
    """every refined path maps onto an original path through inclusions that hold"""
    status: str
    """``"proved"``, ``"sampled, no counterexample"`` or ``"violated"``"""
    paths: tuple[dict[str, Any], ...]
    """per refined path: its vertices and blocks, or where its mapping failed"""
    inclusions: tuple[dict[str, Any], ...]
    """the distinct inclusions the accepted mappings use, each with its verdict"""
    unmapped: tuple[dict[str, Any], ...]
    """refined elements on some path that no accepted mapping covers"""
    truncated: bool = False
    """more than ``max_paths`` refined paths: the rest were not checked (then ``ok`` is False)"""

    def to_dict(self, paths: bool = True) -> dict[str, Any]:
        """JSON-ready; ``paths=False`` leaves out the per-path mappings (the summary only)."""
        out = {"ok": self.ok, "status": self.status, "paths_checked": len(self.paths),
               "paths_mapped": sum(p["mapped"] for p in self.paths),
               "truncated": self.truncated, "unmapped": list(self.unmapped),
               "inclusions": list(self.inclusions)}
        if paths:
            out["paths"] = list(self.paths)
        return out


class _Mapper:
    """One search over the paths of ``refined`` (verdicts cached across paths)."""

    def __init__(self, original: AbstractGraph, refined: AbstractGraph, samples: int,
                 generator: torch.Generator | None) -> None:
        self.g, self.r = original, refined
        self.samples, self.generator = samples, generator
        self.verdicts: dict[tuple[Region, Region], ContainmentVerdict] = {}

    def includes(self, inner: Region, outer: Region) -> ContainmentVerdict:
        key = (inner, outer)
        if key not in self.verdicts:
            self.verdicts[key] = check_containment(inner, outer, samples=self.samples,
                                                   generator=self.generator)
        return self.verdicts[key]

    def map_path(self, path: tuple[str, ...]) -> dict[str, Any]:
        """Blocks for ``path``, or the furthest point reached and the failed inclusions."""
        g, r = self.g, self.r
        n = len(path) - 1
        edges = [r.edge(a, b) for a, b in zip(path, path[1:])]
        dead: set[tuple[int, str]] = set()
        fails: dict[int, list[str]] = {}
        deepest = [0]

        def fail(i: int, what: str, v: ContainmentVerdict) -> None:
            if len(fails.setdefault(i, [])) < 6:
                fails[i].append(f"{what}: {v.status} ({v.detail})")

        def extend(i: int, o: str) -> list[tuple[Edge, int, int]] | None:
            if i == n:
                if o in g.finals:
                    return []
                fails.setdefault(i, []).append(f"{path[i]} ends the refined path but {o} is "
                                               f"not final in the original graph")
                return None
            if (i, o) in dead:
                return None
            deepest[0] = max(deepest[0], i)
            later = {name: k for k, name in enumerate(path) if k > i}
            outs = sorted(g.out_edges(o), key=lambda e: (e.target not in later,
                                                         later.get(e.target, 0)))
            for e in outs:
                ends = sorted(range(i + 1, n + 1), key=lambda j: (path[j] != e.target, j))
                for j in ends:
                    ok = True
                    for k in range(i, j):
                        v = self.includes(edges[k].safety, e.safety)
                        if not v.holds:
                            fail(i, f"safety of {edges[k]} ⊄ safety of {e}", v)
                            ok = False
                            break
                    if not ok:
                        continue
                    v = self.includes(r.vertex(path[j]).region, g.vertex(e.target).region)
                    if not v.holds:
                        fail(i, f"region of {path[j]} ⊄ region of {e.target}", v)
                        continue
                    rest = extend(j, e.target)
                    if rest is not None:
                        return [(e, i, j)] + rest
            dead.add((i, o))
            return None

        v = self.includes(r.vertex(path[0]).region, g.vertex(g.source).region)
        blocks = extend(0, g.source) if v.holds else None
        if blocks is None:
            if not v.holds:
                fail(0, f"region of {path[0]} ⊄ region of the source {g.source}", v)
            at = deepest[0]
            return {"vertices": list(path), "mapped": False,
                    "unmapped_edges": [[a, b] for a, b in zip(path[at:], path[at + 1:])],
                    "unmapped_vertices": list(path[at + 1:]) or [path[0]],
                    "failed_inclusions": fails.get(at, []) + fails.get(n, [])}
        return {"vertices": list(path), "mapped": True,
                "original_path": [g.source] + [e.target for e, _, _ in blocks],
                "blocks": [self._block(path, edges, e, i, j) for e, i, j in blocks]}

    def _block(self, path: tuple[str, ...], edges: list[Edge], e: Edge, i: int,
               j: int) -> dict[str, Any]:
        g, r = self.g, self.r
        legs = edges[i:j]
        end, target = r.vertex(path[j]).region, g.vertex(e.target).region
        if len(legs) == 1:
            edge_roles = ["copy" if legs[0].safety == e.safety else "tightened safety"]
        else:
            edge_roles = ["leg of a split edge"] * len(legs)
        return {"original_edge": [e.source, e.target],
                "refined_edges": [[x.source, x.target] for x in legs], "edge_roles": edge_roles,
                "waypoints": list(path[i + 1:j]),
                "end": path[j], "end_role": "copy" if end == target else "tightened target",
                "inclusions": [self._inclusion(f"safety of {x}", f"safety of {e}", x.safety,
                                               e.safety) for x in legs]
                + [self._inclusion(f"region of {path[j]}", f"region of {e.target}", end,
                                   target)]}

    def _inclusion(self, inner_name: str, outer_name: str, inner: Region,
                   outer: Region) -> dict[str, Any]:
        return {"refined": inner_name, "original": outer_name,
                "verdict": self.includes(inner, outer)}


def check_graphs(original: AbstractGraph, refined: AbstractGraph, *, samples: int = 20000,
                 generator: torch.Generator | None = None, max_paths: int = 4096) -> GraphCheck:
    """Check ``ζ ⊨ refined ⇒ ζ ⊨ original`` through path mappings (see the module docstring).

    :param samples: points for the inclusions no exact method decides.
    :param max_paths: refined paths checked at most; beyond, the check is not ``ok``.
    """
    if not isinstance(original, AbstractGraph) or not isinstance(refined, AbstractGraph):
        raise TypeError(f"check_graphs needs two AbstractGraphs, got {type(original).__name__} "
                        f"and {type(refined).__name__}")
    mapper = _Mapper(original, refined, samples, generator)
    results: list[dict[str, Any]] = []
    truncated = False
    for path in refined.paths():
        if len(results) >= max_paths:
            truncated = True
            break
        results.append(mapper.map_path(path))
    covered_v: set[str] = set()
    covered_e: set[tuple[str, str]] = set()
    used: dict[tuple[str, str], dict[str, Any]] = {}
    for res in (p for p in results if p["mapped"]):
        covered_v.update(res["vertices"])
        covered_e.update(zip(res["vertices"], res["vertices"][1:]))
        for block in res["blocks"]:  # full verdicts once in `inclusions`, statuses per block
            for inc in block["inclusions"]:
                used.setdefault((inc["refined"], inc["original"]),
                                dict(inc, verdict=inc["verdict"].to_dict()))
                inc["status"] = inc.pop("verdict").status
    unmapped: dict[str, dict[str, Any]] = {}
    for res in (p for p in results if not p["mapped"]):
        for a, b in res["unmapped_edges"]:
            if (a, b) not in covered_e:
                unmapped.setdefault(f"edge {a}->{b}", {"element": f"edge {a}->{b}",
                                                       "why": res["failed_inclusions"]})
        for name in res["unmapped_vertices"]:
            if name not in covered_v:
                unmapped.setdefault(f"vertex {name}", {"element": f"vertex {name}",
                                                       "why": res["failed_inclusions"]})
    ok = bool(results) and all(p["mapped"] for p in results) and not truncated
    statuses = [inc["verdict"]["status"] for inc in used.values()]
    status = combined_status(statuses) if ok else "violated"
    return GraphCheck(ok, status, tuple(results), tuple(used.values()),
                      tuple(unmapped.values()), truncated)
