"""Abstract graphs: DiRL's compilation of a SpectRL specification.

An :class:`AbstractGraph` is a DAG. Each vertex carries a region ``β(v)`` — the states in
which that stage counts as reached (the source carries :data:`EVERYTHING`) — and each edge
``u -> v`` carries a safety region ``β(e)`` that must hold from the state where ``u`` was
reached up to and including the state where ``v`` is reached. A trajectory satisfies a path
``source = u_0 -> u_1 -> ... -> u_k`` (``u_k`` final) iff there are times
``0 = i_0 <= i_1 <= ... <= i_k`` with ``s_{i_j}`` in ``β(u_j)`` and ``s_t`` in ``β(e_j)`` for
``i_{j-1} <= t <= i_j``; it satisfies the graph iff it satisfies some path. With the
semantics of :mod:`autospec.specs.spec` this is exactly satisfaction of the compiled spec.

Compilation rules (DiRL): ``achieve b`` is ``0 -> 1`` with ``β(1) = b`` and no constraint;
``phi ensuring b`` conjoins ``b`` onto every non-source vertex region and every edge's safety;
``phi1; phi2`` adds, for each final ``f`` of ``phi1``, a copy of each first edge of ``phi2``
starting at ``f`` (``phi2``'s other vertices are shared); ``phi1 or phi2`` merges the two
sources. There are no self-loops: final vertices are marked instead.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field, replace
from typing import Any, Iterator, Mapping, Sequence

from .errors import SpecError
from .regions import EVERYTHING, Region, region_from_dict
from .spec import Achieve, Choose, Ensuring, Seq, Spec

__all__ = ["Vertex", "Edge", "AbstractGraph", "compile_graph", "EdgeKey"]

EdgeKey = tuple[str, str]


@dataclass(frozen=True)
class Vertex:
    """A stage of the task: ``region`` is where the stage counts as reached."""

    name: str
    region: Region


@dataclass(frozen=True)
class Edge:
    """A reach-avoid sub-task from ``source`` to ``target`` keeping ``safety``."""

    source: str
    target: str
    safety: Region = EVERYTHING

    @property
    def key(self) -> EdgeKey:
        return (self.source, self.target)

    def __str__(self) -> str:
        return f"{self.source}->{self.target}"


@dataclass(frozen=True)
class AbstractGraph:
    """An immutable abstract graph. Edges are identified by ``(source, target)``."""

    vertices: tuple[Vertex, ...]
    edges: tuple[Edge, ...]
    source: str
    finals: tuple[str, ...]
    _index: dict[str, Vertex] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", tuple(self.vertices))
        object.__setattr__(self, "edges", tuple(self.edges))
        object.__setattr__(self, "finals", tuple(self.finals))
        names = [v.name for v in self.vertices]
        dup = [n for n, c in Counter(names).items() if c > 1]
        if dup:
            raise SpecError(f"abstract graph has duplicate vertex names {dup}")
        object.__setattr__(self, "_index", {v.name: v for v in self.vertices})
        if self.source not in self._index:
            raise SpecError(f"abstract graph source {self.source!r} is not a vertex")
        for f in self.finals:
            if f not in self._index:
                raise SpecError(f"abstract graph final {f!r} is not a vertex")
        if not self.finals:
            raise SpecError("abstract graph has no final vertex")
        seen: set[EdgeKey] = set()
        for e in self.edges:
            for end in (e.source, e.target):
                if end not in self._index:
                    raise SpecError(f"edge {e} refers to unknown vertex {end!r}")
            if e.source == e.target:
                raise SpecError(f"edge {e} is a self-loop; mark final vertices instead")
            if e.key in seen:
                raise SpecError(f"abstract graph has two edges {e}")
            seen.add(e.key)
        self.topological_order()  # raises on cycles

    # ------------------------------------------------------------------ queries
    def vertex(self, name: str) -> Vertex:
        try:
            return self._index[name]
        except KeyError:
            raise SpecError(f"no vertex {name!r} (vertices: {list(self._index)})") from None

    def edge(self, source: str, target: str) -> Edge:
        for e in self.edges:
            if e.source == source and e.target == target:
                return e
        raise SpecError(f"no edge {source}->{target}")

    def out_edges(self, name: str) -> tuple[Edge, ...]:
        return tuple(e for e in self.edges if e.source == name)

    def in_edges(self, name: str) -> tuple[Edge, ...]:
        return tuple(e for e in self.edges if e.target == name)

    def target_region(self, edge: Edge | EdgeKey) -> Region:
        """``β(target)``: where the edge's task is accomplished."""
        target = edge.target if isinstance(edge, Edge) else edge[1]
        return self.vertex(target).region

    def topological_order(self) -> tuple[str, ...]:
        """Vertex names, every edge pointing forward. Raises on a cycle."""
        indeg = {v.name: 0 for v in self.vertices}
        for e in self.edges:
            indeg[e.target] += 1
        ready = [v.name for v in self.vertices if indeg[v.name] == 0]
        order: list[str] = []
        while ready:
            n = ready.pop(0)
            order.append(n)
            for e in self.edges:
                if e.source == n:
                    indeg[e.target] -= 1
                    if indeg[e.target] == 0:
                        ready.append(e.target)
        if len(order) != len(self.vertices):
            cyc = sorted(n for n, d in indeg.items() if d > 0)
            raise SpecError(f"abstract graph has a cycle through {cyc}")
        return tuple(order)

    def paths(self) -> Iterator[tuple[str, ...]]:
        """Every source-to-final path, as vertex-name tuples (exponential: small graphs)."""
        finals = set(self.finals)

        def walk(path: tuple[str, ...]) -> Iterator[tuple[str, ...]]:
            if path[-1] in finals:
                yield path
            for e in self.out_edges(path[-1]):
                yield from walk(path + (e.target,))

        yield from walk((self.source,))

    def regions(self) -> Iterator[Region]:
        for v in self.vertices:
            yield v.region
        for e in self.edges:
            yield e.safety

    def check_state_dim(self, state_dim: int) -> None:
        """Raise :class:`SpecError` naming the vertex/edge whose region is too wide."""
        for v in self.vertices:
            v.region.check_state_dim(state_dim, where=f"vertex {v.name}")
        for e in self.edges:
            e.safety.check_state_dim(state_dim, where=f"safety of edge {e}")

    # ------------------------------------------------------------------ updates
    def with_vertex_region(self, name: str, region: Region) -> "AbstractGraph":
        self.vertex(name)
        return replace(self, vertices=tuple(
            Vertex(v.name, region) if v.name == name else v for v in self.vertices))

    def with_edge(self, edge: Edge) -> "AbstractGraph":
        """Replace the edge with the same key, or add it."""
        if any(e.key == edge.key for e in self.edges):
            return replace(self, edges=tuple(edge if e.key == edge.key else e for e in self.edges))
        return replace(self, edges=self.edges + (edge,))

    def without_edge(self, key: EdgeKey) -> "AbstractGraph":
        self.edge(*key)
        return replace(self, edges=tuple(e for e in self.edges if e.key != key))

    def with_vertex(self, vertex: Vertex) -> "AbstractGraph":
        if vertex.name in self._index:
            raise SpecError(f"vertex {vertex.name!r} already exists")
        return replace(self, vertices=self.vertices + (vertex,))

    def fresh_name(self, base: str) -> str:
        """A vertex name not yet used, derived from ``base``."""
        if base not in self._index:
            return base
        i = 2
        while f"{base}#{i}" in self._index:
            i += 1
        return f"{base}#{i}"

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "finals": list(self.finals),
            "vertices": [{"name": v.name, "region": v.region.to_dict()} for v in self.vertices],
            "edges": [{"source": e.source, "target": e.target, "safety": e.safety.to_dict()}
                      for e in self.edges],
        }

    @staticmethod
    def from_dict(d: Mapping[str, Any], path: str = "graph") -> "AbstractGraph":
        try:
            vertices = [Vertex(v["name"], region_from_dict(v["region"], f"{path}.vertices[{i}]"))
                        for i, v in enumerate(d["vertices"])]
            edges = [Edge(e["source"], e["target"],
                          region_from_dict(e["safety"], f"{path}.edges[{i}].safety"))
                     for i, e in enumerate(d["edges"])]
            return AbstractGraph(tuple(vertices), tuple(edges), d["source"], tuple(d["finals"]))
        except KeyError as e:
            raise SpecError(f"{path}: missing key {e.args[0]!r}") from None

    def to_json(self, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @staticmethod
    def from_json(text: str) -> "AbstractGraph":
        return AbstractGraph.from_dict(json.loads(text))

    # ------------------------------------------------------------------ pictures
    def to_mermaid(self, probabilities: Mapping[EdgeKey, float] | None = None) -> str:
        """A Mermaid flowchart; edges are labelled with success probabilities if given."""
        ids = {v.name: f"v{i}" for i, v in enumerate(self.vertices)}
        lines = ["flowchart LR"]
        for v in self.vertices:
            label = v.name.replace('"', "'")
            shape = f'(("{label}"))' if v.name in self.finals else f'["{label}"]'
            if v.name == self.source:
                shape = f'(["{label}"])'
            lines.append(f"    {ids[v.name]}{shape}")
        for e in self.edges:
            parts = []
            if e.safety != EVERYTHING:
                parts.append("safe: " + e.safety.describe())
            if probabilities and e.key in probabilities:
                parts.append(f"p={probabilities[e.key]:.2f}")
            label = f'|"{"; ".join(parts)}"|' if parts else ""
            lines.append(f"    {ids[e.source]} -->{label} {ids[e.target]}")
        return "\n".join(lines)

    def draw(self, ax: Any = None, probabilities: Mapping[EdgeKey, float] | None = None,
             highlight: Sequence[str] | None = None, title: str | None = None) -> Any:
        """Draw with matplotlib; see :func:`autospec.specs.drawing.draw_graph`."""
        from .drawing import draw_graph

        return draw_graph(self, ax=ax, probabilities=probabilities, highlight=highlight,
                          title=title)


# ---------------------------------------------------------------------- compilation
@dataclass
class _Build:
    """A partial graph during compilation; vertex regions live in the shared store."""

    edges: list[tuple[int, int, Region]]
    source: int
    finals: list[int]


def _label(region: Region) -> str:
    text = region.describe()
    return text if len(text) <= 24 else "v"


class _Vertices:
    """Vertex store shared by one compilation (ids are creation order)."""

    def __init__(self) -> None:
        self.regions: dict[int, Region] = {}
        self.labels: dict[int, str] = {}
        self._next = 0

    def __call__(self, region: Region, label: str) -> int:
        i, self._next = self._next, self._next + 1
        self.regions[i], self.labels[i] = region, label
        return i

    def drop(self, i: int) -> None:
        self.regions.pop(i), self.labels.pop(i)


def compile_graph(spec: Spec) -> AbstractGraph:
    """DiRL's abstract graph of ``spec`` (see the module docstring for the rules)."""
    if not isinstance(spec, Spec):
        raise SpecError(f"compile_graph needs a Spec, got {type(spec).__name__}")
    store = _Vertices()
    g = _compile_with_store(spec, store)
    ids = [i for i in store.labels if i != g.source]
    names = {g.source: "start"}
    used = Counter({"start": 1})
    for i in ids:
        base = store.labels[i]
        used[base] += 1
        names[i] = base if used[base] == 1 else f"{base}#{used[base]}"
    vertices = [Vertex(names[g.source], EVERYTHING)] + [Vertex(names[i], store.regions[i])
                                                       for i in ids]
    edges = [Edge(names[u], names[v], c) for u, v, c in g.edges]
    return AbstractGraph(tuple(vertices), tuple(edges), "start", tuple(names[f] for f in g.finals))


def _compile_with_store(spec: Spec, store: _Vertices) -> _Build:
    """Compile, applying ``ensuring`` to vertex regions held in the shared store."""
    if isinstance(spec, Ensuring):
        g = _compile_with_store(spec.spec, store)
        b = spec.constraint
        for v in _reachable(g):
            if v != g.source:
                store.regions[v] = store.regions[v] & b
        g.edges = [(u, v, c & b) for u, v, c in g.edges]
        return g
    if isinstance(spec, Achieve):
        s, v = store(EVERYTHING, "start"), store(spec.target, _label(spec.target))
        return _Build([(s, v, EVERYTHING)], s, [v])
    if isinstance(spec, Seq):
        g1 = _compile_with_store(spec.first, store)
        g2 = _compile_with_store(spec.second, store)
        firsts = [(v, c) for u, v, c in g2.edges if u == g2.source]
        rest = [(u, v, c) for u, v, c in g2.edges if u != g2.source]
        glued = [(f, v, c) for f in g1.finals for v, c in firsts]
        store.drop(g2.source)
        return _Build(g1.edges + glued + rest, g1.source, list(g2.finals))
    if isinstance(spec, Choose):
        g1 = _compile_with_store(spec.left, store)
        g2 = _compile_with_store(spec.right, store)
        edges = g1.edges + [(g1.source if u == g2.source else u, v, c) for u, v, c in g2.edges]
        store.drop(g2.source)
        return _Build(edges, g1.source, g1.finals + g2.finals)
    raise SpecError(f"cannot compile {type(spec).__name__}: not a SpectRL specification")


def _reachable(g: _Build) -> set[int]:
    out = {g.source}
    for u, v, _ in g.edges:
        out.add(u)
        out.add(v)
    return out
