"""DiRL's Dijkstra search over the abstract graph, with AutoSpec's refinement loop.

Popping vertex ``u`` (most probable first, cost ``-log p``), every edge ``u -> v`` to an
unexplored ``v`` is learned from the arrival states of the best path into ``u`` (for the
source: the world's start distribution) and evaluated; ``v`` gets the successful arrival
states. Edges with no success are recorded as bad, with the reason. The search stops at the
first final vertex popped; among vertices of equal cost (exact ties: edges with p = 1.000) a
final one is popped first, which finds a path as probable without learning the other ties'
out-edges. With ``warm_start``, the learner of ``u -> v`` starts from the
policy of the last edge of the best path into ``u`` (following the task features is a skill
edges share; fresh weights for the source's edges); a refinement candidate's tightened copy
of the refined edge (SeqRefine's, PastRefine's) starts from that edge's own policy.

With refinement on, an edge whose success probability is below ``threshold`` is handed to
the operators (SeqRefine, AddRefine, PastRefine, OrRefine, in that order). Each candidate's
changed edges are learned and the product of the probabilities along the candidate's local
path is its score; the first candidate whose score reaches the threshold is accepted (else
the best one that beats the unrefined edge, else none — and the record says so). After an
accepted refinement the search starts again on the refined graph; the edge cache makes every
unchanged edge free (one edge task, one outcome: a warm start is not part of its key). When
the last pass ran on a refined graph, DiRL's pass on the original graph is finished too
(``keep_dirl_path``; its learned edges are free) and both paths are offered as candidates, so
the answer judged end to end is never below DiRL's. ``refine=False`` is exactly DiRL.

By default (``dirl_first``) DiRL's pass comes first, and the refining passes follow only when
its path's estimate is below ``threshold`` (or it finds none): a failing edge is not refined
while an unrefined path already does the task. The refining passes learn nothing DiRL's pass
learned again, and DiRL's pass learns no edge the refining passes' ``keep_dirl_path`` pass
would not, so on a task DiRL cannot do this order costs nothing.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, ClassVar

import torch

from autospec.edges import EdgeCache, EdgeOutcome, EdgeTask, WarmStart, edge_generator
from autospec.envs.samplers import RegionSampler, StartSampler, StateSetSampler, free_part
from autospec.refine.operators import OPERATOR_ORDER, RefineOptions, candidates, operator_names
from autospec.settings import ConfigBase, setting
from autospec.specs import SpecError
from autospec.specs.graph import AbstractGraph, Edge, EdgeKey
from autospec.trainers.evaluate import evaluate
from autospec.trainers.protocol import EdgeLearner
from autospec.world import World

__all__ = ["SearchConfig", "EdgeRecord", "RefinementAttempt", "PassResult", "Search",
           "path_estimate"]


@dataclass(frozen=True)
class SearchConfig(ConfigBase):
    """Search settings (the scenario file's ``[search]`` table)."""

    edge_budget: int = setting(200_000, gt=0)
    """env frames a learner may spend on one edge"""
    eval_episodes: int = setting(500, gt=0)
    """evaluation episodes per edge (one batched rollout)"""
    final_episodes: int = setting(500, gt=0)
    """episodes for the end-to-end evaluation of the composed policy"""
    threshold: float = setting(0.9, gt=0, le=1)
    """an edge below this success probability is refined (when ``refine``)"""
    refine: bool = True
    """AutoSpec (true) or plain DiRL (false)"""
    max_refinements: int = setting(6, ge=0)
    """accepted refinements per run, at most"""
    min_improvement: float = setting(0.05, ge=0, le=1)
    """when no candidate reaches the threshold, keep the best only if it beats the unrefined
    edge by this much (smaller gains are evaluation noise)"""
    workers: int = setting(1, ge=1)
    """processes that learn edges ahead of the search, one core each (1: none, everything in
    the main process); results do not depend on it (``autospec/pool.py``)"""
    warm_start: bool = False
    """start each edge's learner from the policy of the edge that led to its source vertex
    (the learner must accept ``train(..., init=weights)``; see ``trainers/protocol.py``)"""
    operators: tuple[str, ...] = OPERATOR_ORDER
    """refinement operators tried on a failing edge, in order: built-in or registered names
    (``autospec.register_operator``; ``"module:name"`` imports the module that registers it);
    checked when the search starts"""
    refinement: RefineOptions = RefineOptions(margin=0.05)
    """the operators' settings (the ``[search.refinement]`` table); hulls grow by
    ``margin`` = 5% of the rollouts' extent here (tight hulls make poor targets)"""
    keep_dirl_path: bool = True
    """with refinement: offer DiRL's path on the original graph beside the refined one (its
    pass runs after the refining passes unless ``dirl_first`` ran it already; learned edges
    are reused), so that the answer, judged end to end, is never below DiRL's"""
    dirl_first: bool = True
    """with refinement: run DiRL's pass on the original graph first, and refine only when its
    path's estimate (the product of its edges' success probabilities) is below ``threshold``
    or it finds no path; the refining passes then reuse its edges. Off: refine each edge
    below ``threshold`` as soon as it is learned, even where an unrefined path would do"""

    RENAMED: ClassVar[dict[str, str]] = {"avoid_k": "[search.refinement].k",
                                         "hull_margin": "[search.refinement].margin"}


@dataclass
class EdgeRecord:
    """One learned edge, as reported in result.json."""

    source: str
    target: str
    success_probability: float
    success_ci95: tuple[float, float]
    env_steps: int
    train_steps: int
    wall_time_s: float
    status: str
    """"learned", "bad" (no successful evaluation episode) or "evidence" (learned from all of
    the source region, only for the refinement operators' rollouts)"""
    reason: str = ""
    key: str = ""
    curve: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "target": self.target,
                "success_probability": self.success_probability,
                "success_ci95": list(self.success_ci95), "env_steps": self.env_steps,
                "train_steps": self.train_steps, "wall_time_s": self.wall_time_s,
                "status": self.status, "reason": self.reason, "key": self.key}


@dataclass
class RefinementAttempt:
    """One operator tried on one edge."""

    operator: str
    edge: EdgeKey
    accepted: bool
    score: float | None
    baseline: float
    record: dict[str, Any]
    graph: AbstractGraph | None = None
    raw: Any = None
    """the operator's RefinementRecord (regions and containments, for the soundness check)"""

    def to_dict(self) -> dict[str, Any]:
        rec = dict(self.record)
        return {"operator": self.operator, "edge": list(self.edge),
                "before": rec.get("before", {}), "after": rec.get("after", {}),
                "accepted": self.accepted, "score": self.score, "baseline": self.baseline,
                "declined": rec.get("declined", False), "reason": rec.get("reason", ""),
                "evidence": rec.get("evidence", {})}


@dataclass(frozen=True, eq=False)
class HandOff:
    """Start states handed from one edge to the next: ``train`` (the previous edge's evaluation
    arrivals) for the learner, ``held_out`` (those of an independent second evaluation) for the
    evaluation. Judged on the states it was trained from, an edge looks better than it does
    from the fresh arrivals of the composed run (``docs/results.md``)."""

    train: StateSetSampler
    held_out: StateSetSampler

    def __call__(self, n: int, generator: torch.Generator) -> torch.Tensor:
        return self.train(n, generator)


@dataclass
class PassResult:
    """The outcome of one Dijkstra pass over one graph."""

    graph: AbstractGraph
    path: tuple[str, ...] | None
    outcomes: dict[EdgeKey, EdgeOutcome]
    restart_with: AbstractGraph | None = None




def path_estimate(path: tuple[str, ...] | None, outcomes: dict[EdgeKey, EdgeOutcome]) -> float:
    """Product of a path's edge success estimates (0 without a path)."""
    if path is None:
        return 0.0
    return math.prod(outcomes[(u, v)].p for u, v in zip(path, path[1:]))


class Search:
    """DiRL search (+ AutoSpec refinement) for one graph in one world."""

    def __init__(self, graph: AbstractGraph, world: World, learner: EdgeLearner,
                 config: SearchConfig = SearchConfig(), *, seed: int = 0,
                 cache_dir: Path | None = None,
                 log: Callable[[str], None] = print,
                 on_edge: Callable[[EdgeRecord], None] | None = None,
                 world_factory: Callable[[], World] | None = None,
                 on_edge_start: Callable[[Edge], None] | None = None,
                 on_refinement: Callable[[list[RefinementAttempt]], None] | None = None) -> None:
        """:param world_factory: a picklable recipe of ``world`` (e.g. ``Scenario.world``);
        needed for ``config.workers > 1``, which otherwise falls back to one process.
        :param on_edge_start: called with each edge before it is learned (or looked up).
        :param on_refinement: called with the attempts of each refinement round, decided."""
        graph.check_state_dim(world.state_dim)
        if config.workers < 1:
            raise ValueError(f"SearchConfig.workers must be >= 1, got {config.workers}")
        self.original = graph
        self.world, self.learner, self.config, self.seed = world, learner, config, seed
        self.log = log
        self.on_edge = on_edge
        self.on_edge_start, self.on_refinement = on_edge_start, on_refinement
        self.world_factory = world_factory
        self.cache = EdgeCache(world, learner, seed=seed, budget=config.edge_budget,
                               eval_episodes=config.eval_episodes, directory=cache_dir)
        self.edge_records: dict[str, EdgeRecord] = {}
        self.refinements: list[RefinementAttempt] = []
        self._tried: set[str] = set()
        self._warm: dict[str, WarmStart] = {}
        """per pass: the weights edges out of each reached vertex start from (warm_start)"""
        self._hand_offs: dict[str, StartSampler] = {}
        """per edge task key: the start states its target vertex hands on (``_hand_off``)"""
        self.candidates: list[PassResult] = []
        """every pass of :meth:`run` that ended with a path: the last pass on the refined
        graph, then DiRL's pass on the original graph (``keep_dirl_path``); the end-to-end
        evaluation picks among them (``autospec.run``)"""

    # ------------------------------------------------------------------ edges
    def _task(self, graph: AbstractGraph, edge: Edge, start: StartSampler,
              warm: WarmStart | None) -> EdgeTask:
        train, held_out = (start.train, start.held_out) if isinstance(start, HandOff) \
            else (start, None)
        return EdgeTask(train, graph.target_region(edge), edge.safety, self.world.edge_horizon,
                        self.world.edge_reward, warm if self.config.warm_start else None,
                        eval_start=held_out)

    def _hand_off(self, graph: AbstractGraph, edge: Edge, start: StartSampler,
                  out: EdgeOutcome) -> StartSampler:
        """The start states of the edges out of ``edge``'s target: its evaluation's arrivals to
        learn from, and the arrivals of a second, independent evaluation to be judged on."""
        if out.key in self._hand_offs:
            return self._hand_offs[out.key]
        arrivals = StateSetSampler(out.evaluation.arrival_states,
                                   out.evaluation.arrival_sim_states)
        make_env = self._task(graph, edge, start, None).env_factory(self.world, evaluation=True)
        again = evaluate(out.actor, make_env, out.evaluation.n,
                         generator=edge_generator(out.key, "hand-off"))
        self.cache.env_steps += again.env_steps
        handed = arrivals if again.successes == 0 else \
            HandOff(arrivals, StateSetSampler(again.arrival_states, again.arrival_sim_states))
        self._hand_offs[out.key] = handed
        return handed

    def _arrived(self, out: EdgeOutcome) -> WarmStart | None:
        """The warm start of the edges out of ``out``'s target (None without warm_start)."""
        return WarmStart.of(out) if self.config.warm_start else None

    def _prefetch(self, graph: AbstractGraph, edges: list[tuple[Edge, StartSampler]],
                  speculative: bool = False, warm: WarmStart | None = None) -> None:
        """Hand ``edges`` to the pool, warm-started from ``warm`` or their source's policy."""
        self.cache.prefetch([self._task(graph, e, s, warm or self._warm.get(e.source))
                             for e, s in edges], speculative=speculative)

    def _prefetch_frontier(self, graph: AbstractGraph, u: str | None, heap: list,
                           explored: set[str], start: dict[str, StartSampler]) -> None:
        """Hand the out-edges of ``u`` (just popped), then speculatively those of the vertices
        next in the queue, to the pool (nothing without one)."""
        if self.cache.pool is None:
            return

        def out(v: str) -> list[tuple[Edge, StartSampler]]:
            return [(e, start[v]) for e in graph.out_edges(v) if e.target not in explored]
        if u is not None:
            self._prefetch(graph, out(u))
        for *_, v in sorted(heap):
            if v not in explored and v not in graph.finals:
                self._prefetch(graph, out(v), speculative=True)

    def _learn(self, graph: AbstractGraph, edge: Edge, start: StartSampler,
               warm: WarmStart | None, *, evidence: bool = False) -> EdgeOutcome:
        """Learn (or look up) the edge task; ``evidence``: learned only for the refinement
        operators' rollouts, recorded with status "evidence" (no path uses it)."""
        task = self._task(graph, edge, start, warm)
        if self.on_edge_start is not None:
            self.on_edge_start(edge)
        before = self.cache.env_steps
        out = self.cache.get(task)
        if out.key not in self.edge_records:
            ev = out.evaluation
            bad = ev.successes == 0
            rec = EdgeRecord(edge.source, edge.target, ev.p, ev.ci,
                             self.cache.env_steps - before, out.train_steps, out.train_wall_s,
                             "evidence" if evidence else "bad" if bad else "learned",
                             out.info.get("unreachable")
                             or (f"learned from all of {edge.source}, as evidence for the "
                                 f"refinement operators" if evidence else "")
                             or (f"no success in {ev.n} evaluation episodes" if bad else ""),
                             out.key, out.curve)
            self.edge_records[out.key] = rec
            how = "reloaded" if out.reloaded else f"{out.train_steps} frames"
            self.log(f"  edge {edge}: p={ev.p:.3f} [{ev.ci[0]:.2f}, {ev.ci[1]:.2f}] ({how})")
            if self.on_edge is not None:
                self.on_edge(rec)
        return out

    # ------------------------------------------------------------------ one pass
    def dijkstra(self, graph: AbstractGraph, *, refine: bool = True) -> PassResult:
        """One pass of DiRL's search; may stop early with a refined graph to restart on (only
        when ``refine`` and the config's ``refine``)."""
        dist: dict[str, float] = {graph.source: 0.0}
        start: dict[str, StartSampler] = {graph.source: self.world.initial}
        parent: dict[str, Edge] = {}
        outcomes: dict[EdgeKey, EdgeOutcome] = {}
        self._warm = {}
        explored: set[str] = set()
        heap: list[tuple[float, bool, int, str]] = [(0.0, graph.source not in graph.finals, 0,
                                                      graph.source)]
        tick = 1
        while heap:
            d, _, _, u = heapq.heappop(heap)
            if u in explored:
                continue
            explored.add(u)
            if u in graph.finals:
                path = [u]
                while path[-1] != graph.source:
                    path.append(parent[path[-1]].source)
                return PassResult(graph, tuple(reversed(path)), outcomes)
            self._prefetch_frontier(graph, u, heap, explored, start)
            for e in graph.out_edges(u):
                if e.target in explored:
                    continue
                out = self._learn(graph, e, start[u], self._warm.get(u))
                outcomes[e.key] = out
                if refine and self.config.refine and out.p < self.config.threshold \
                        and out.key not in self._tried:
                    self._tried.add(out.key)
                    tried = len(self.refinements)
                    refined = self._refine(graph, e, out, start, parent)
                    if self.on_refinement is not None:
                        self.on_refinement(self.refinements[tried:])
                    if refined is not None:
                        return PassResult(graph, None, outcomes, restart_with=refined)
                if out.evaluation.successes == 0:
                    continue
                nd = d - math.log(out.p)
                if nd < dist.get(e.target, math.inf):
                    dist[e.target] = nd
                    parent[e.target] = e
                    start[e.target] = self._hand_off(graph, e, start[u], out)
                    if (warm := self._arrived(out)) is not None:
                        self._warm[e.target] = warm
                    heapq.heappush(heap, (nd, e.target not in graph.finals, tick, e.target))
                    tick += 1
                    self._prefetch_frontier(graph, None, heap, explored, start)
        return PassResult(graph, None, outcomes)

    # ------------------------------------------------------------------ refinement
    def _local_score(self, graph: AbstractGraph, local: list[Edge],
                     start: dict[str, StartSampler],
                     refined: tuple[EdgeKey, WarmStart] | None = None) -> float:
        """Product of the success probabilities along ``local``, learned in order. With
        ``refined = (key, warm)`` the edge of that key — a tightened version of the edge being
        refined — starts from ``warm`` (its own unrefined policy) instead."""
        sampler, warm = start[local[0].source], self._warm.get(local[0].source)
        score = 1.0
        for e in local:
            if refined is not None and e.key == refined[0]:
                warm = refined[1]
            out = self._learn(graph, e, sampler, warm)
            score *= out.p
            if out.evaluation.successes == 0:
                return 0.0
            sampler, warm = self._hand_off(graph, e, sampler, out), self._arrived(out)
        return score

    def _refine(self, graph: AbstractGraph, edge: Edge, out: EdgeOutcome,
                start: dict[str, StartSampler], parent: dict[str, Edge]) -> AbstractGraph | None:
        accepted = sum(a.accepted for a in self.refinements)
        if accepted >= self.config.max_refinements:
            self.log(f"  edge {edge}: p={out.p:.3f} < {self.config.threshold}, but the "
                     f"refinement budget ({self.config.max_refinements}) is spent")
            return None
        self.log(f"  refining {edge} (p={out.p:.3f} < {self.config.threshold})")
        best: RefinementAttempt | None = None
        options = self.config.refinement
        cands = list(candidates(graph, edge.key, out.evaluation.buffer, options,
                                operators=self.config.operators))
        if all(c.graph is None for c in cands) and out.evaluation.successes == 0:
            cands = self._wider_evidence(graph, edge, cands)
        own = self._arrived(out)             # the refined edge's tightened copies start from it
        refined = None if own is None else (edge.key, own)
        self._prefetch_candidates(graph, cands, start, parent, refined)
        for cand in cands:
            rec = cand.record.to_dict()
            if cand.graph is None:
                self.refinements.append(RefinementAttempt(rec["operator"], edge.key, False, None,
                                                          out.p, rec, raw=cand.record))
                self.log(f"    {rec['operator']}: declined ({rec['reason']})")
                continue
            score, baseline = -1.0, out.p
            for alternative in cand.alternatives or (cand.local_path,):
                local = self._local_edges(graph, cand.graph, alternative, start, parent)
                if local is None:
                    continue
                extra = len(local) - len(alternative)  # edges prepended (PastRefine)
                if extra:
                    baseline = self._local_score(graph, [graph.edge(*e.key) for e in
                                                         local[:extra]] + [edge], start)
                score = max(score, self._local_score(cand.graph, local, start, refined))
            if score < 0:
                rec["reason"] = "its local path starts at a vertex with no known start states"
                self.refinements.append(RefinementAttempt(rec["operator"], edge.key, False, None,
                                                          out.p, rec, raw=cand.record))
                continue
            attempt = RefinementAttempt(rec["operator"], edge.key, False, score, baseline, rec,
                                        cand.graph, cand.record)
            self.refinements.append(attempt)
            self.log(f"    {rec['operator']}: local success {score:.3f} (was {baseline:.3f})")
            if score >= self.config.threshold:
                attempt.accepted = True
                return cand.graph
            if score >= baseline + self.config.min_improvement and \
                    (best is None or (best.score or 0) < score):
                best = attempt
        if best is not None:
            best.accepted = True
            best.record["reason"] = (f"no candidate reached {self.config.threshold}; kept the "
                                     f"best ({best.score:.3f} > {best.baseline:.3f})")
            self.log(f"    kept the best candidate: {best.operator} ({best.score:.3f})")
            return best.graph
        self.log(f"    no refinement of {edge} helped; the edge stays as it is")
        return None

    def _wider_evidence(self, graph: AbstractGraph, edge: Edge, declined: list) -> list:
        """Candidates from rollouts that begin anywhere in the source vertex's region.

        An edge that never succeeds from where the path into its source arrives gives every
        operator nothing to work from (PastRefine needs successful and failed starts, the
        hull operators successful rollouts). Learned again from uniform starts over the free
        part of ``β(u)``, its rollouts may show which part of ``β(u)`` can reach the target.
        What the operators then propose is scored from the real arrivals, as always, and is
        sound whatever the evidence (each operator only shrinks regions or adds paths). The
        declined candidates stay when there is no such region (the graph's source, a world
        without a map) or the wider rollouts never succeed either."""
        if edge.source == graph.source or self.world.free_boxes is None:
            return declined
        region = free_part(graph.vertex(edge.source).region, self.world.free_boxes)
        try:
            wide = self._learn(graph, edge, RegionSampler(region, self.world.state_dim), None,
                               evidence=True)
        except SpecError as e:                        # an unbounded or too thin region
            self.log(f"    no wider evidence for {edge}: {e}")
            return declined
        if wide.evaluation.successes == 0:
            self.log(f"    {edge} never succeeds from anywhere in {edge.source} either")
            return declined
        self.log(f"    every operator declined; {edge} learned again from all of "
                 f"{edge.source} succeeds from {wide.p:.0%} of it: its rollouts are the evidence")
        cands = list(candidates(graph, edge.key, wide.evaluation.buffer, self.config.refinement,
                                operators=self.config.operators))
        for cand in cands:
            cand.record.evidence["rollouts_from"] = f"uniform over {edge.source}"
        return [c for c in declined if c.record.operator not in
                {k.record.operator for k in cands if k.graph is not None}] + \
            [c for c in cands if c.graph is not None]

    def _prefetch_candidates(self, graph: AbstractGraph, cands: list,
                             start: dict[str, StartSampler], parent: dict[str, Edge],
                             refined: tuple[EdgeKey, WarmStart] | None) -> None:
        """Hand the first edge of each candidate's local path to the pool (the first
        candidate's surely, the others on free workers)."""
        if self.cache.pool is None:
            return
        first = True
        for cand in cands:
            if cand.graph is None:
                continue
            for alternative in cand.alternatives or (cand.local_path,):
                local = self._local_edges(graph, cand.graph, alternative, start, parent)
                if local:
                    warm = refined[1] if refined and local[0].key == refined[0] else None
                    self._prefetch(cand.graph, [(local[0], start[local[0].source])],
                                   speculative=not first, warm=warm)
                    first = False

    @staticmethod
    def _local_edges(old: AbstractGraph, new: AbstractGraph, local_path: tuple[EdgeKey, ...],
                     start: dict[str, StartSampler],
                     parent: dict[str, Edge]) -> list[Edge] | None:
        """The candidate's local path, extended backwards over vertices whose region changed
        (their old arrival states may lie outside the new region: PastRefine)."""
        edges = [new.edge(*k) for k in local_path]
        names = {v.name for v in old.vertices}
        while True:
            u = edges[0].source
            changed = u in names and new.vertex(u).region != old.vertex(u).region
            if u in start and not changed:
                return edges
            if u not in parent:
                return None
            p = parent[u]
            edges.insert(0, new.edge(p.source, p.target))

    # ------------------------------------------------------------------ whole run
    def run(self) -> PassResult:
        """Search (and refine) until a path is found or no pass can make progress."""
        if self.config.refine:
            operator_names(self.config.operators)   # registered by now, or a clear error
        if self.config.workers > 1 and self.world_factory is not None:
            from autospec.pool import EdgePool

            self.cache.pool = EdgePool(self.world_factory, self.learner, self.config.workers)
        try:
            return self._run()
        finally:
            if self.cache.pool is not None:
                self.cache.pool.close()
                self.cache.pool = None

    def _run(self) -> PassResult:
        graph = self.original
        passes = 0
        self.candidates = []
        dirl = None
        if self.config.refine and self.config.dirl_first:
            self.log("DiRL's pass on the original graph first: refinement only if it falls short")
            dirl = self.dijkstra(self.original, refine=False)
            estimate = path_estimate(dirl.path, dirl.outcomes)
            if dirl.path is not None and estimate >= self.config.threshold:
                self.log(f"DiRL's path {' -> '.join(dirl.path)} is estimated at {estimate:.3f} "
                         f">= {self.config.threshold}: no refinement needed")
                self.candidates.append(dirl)
                return dirl
            self.log("DiRL's pass found no path" if dirl.path is None else
                     f"DiRL's path is estimated at {estimate:.3f} < {self.config.threshold}: "
                     f"refining")
        while True:
            passes += 1
            self.log(f"search pass {passes}: {len(graph.vertices)} vertices, "
                     f"{len(graph.edges)} edges")
            result = self.dijkstra(graph)
            if result.path is not None:
                self.candidates.append(result)
            if result.restart_with is None:
                break
            graph = result.restart_with
        if self.config.refine and self.config.keep_dirl_path and graph is not self.original:
            if dirl is None:
                self.log("DiRL's pass on the original graph (learned edges are reused)")
                dirl = self.dijkstra(self.original, refine=False)
            if dirl.path is not None:
                self.candidates.append(dirl)
        if not self.candidates:
            return result
        return max(self.candidates, key=lambda c: path_estimate(c.path, c.outcomes))
