"""Soundness: containment checks, record checks, and Theorem 1 on random graphs."""

import json

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autospec.refine import (OPERATORS, Containment, RefinementRecord, Rollouts,
                             check_containment, check_records, trajectory_soundness)
from autospec.refine.soundness import built_trajectories, check_graphs, refinement_soundness
from autospec.specs import (EVERYTHING, NOTHING, Ball, Box, Halfspace, Intersection,
                            convex_hull)
from autospec.specs.graph import AbstractGraph, Edge, compile_graph
from autospec.specs.semantics import graph_satisfies, spec_satisfies
from autospec.specs.spec import Choose, Ensuring, Seq

from spec_strategies import SIZE, boxes, named_pool, specs_over

UNIT = Box([0, 0], [1, 1])


def holds_on(inner, outer, x):
    """Brute-force check on points ``x``: nothing in inner and outside outer."""
    return not bool((inner.contains(x) & ~outer.contains(x)).any())


# ---------------------------------------------------------------------- structural
@pytest.mark.parametrize("inner, outer", [
    (UNIT, UNIT),
    (UNIT & Ball([0, 0], 1.0), UNIT),
    (UNIT.named("U") & Ball([0, 0], 1.0), UNIT),  # Named is transparent
    (UNIT & Ball([0, 0], 1.0) & ~Box([0, 0], [0.1, 0.1]), UNIT & Ball([0, 0], 1.0)),
    (Ball([5, 5], 1.0), EVERYTHING),
    (NOTHING, Ball([5, 5], 1.0)),
    (UNIT & Ball([0, 0], 1.0), UNIT | Box([3, 3], [4, 4])),
    (Ball([0, 0], 1) | (UNIT & Ball([2, 2], 1)), Ball([0, 0], 1) | UNIT),
])
def test_structural_containment(inner, outer):
    v = check_containment(inner, outer)
    assert v.holds and v.method == "structural", v


# ---------------------------------------------------------------------- linear programs
def test_lp_box_in_box_and_counterexample():
    v = check_containment(Box([0.2, 0.2], [0.8, 0.8]), UNIT)
    assert v.holds and v.method == "lp"
    v = check_containment(Box([0.2, 0.2], [1.3, 0.8]), UNIT)
    assert not v.holds and v.method == "lp"
    x = torch.tensor([v.counterexample], dtype=torch.float64)
    assert not UNIT.contains(x).any() and v.counterexample[0] == pytest.approx(1.3)


def test_lp_hull_and_halfspaces():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(50, 2, generator=g, dtype=torch.float64) * 0.5 + 0.25
    hull = convex_hull(pts, margin=1e-3)
    assert check_containment(hull, UNIT).method == "lp"
    assert check_containment(hull, UNIT).holds
    assert check_containment(hull, Halfspace([1.0, 1.0], 1.6)).holds
    assert not check_containment(hull, Halfspace([1.0, 1.0], 1.0)).holds
    # an intersection (polytope & box) inside an intersection (box & half-space)
    inner = Intersection.of(hull, Box([0, 0], [0.5, 2.0]))
    v = check_containment(inner, Intersection.of(Box([0, 0], [0.6, 1]), Halfspace([0, 1], 0.9)))
    assert v.holds and v.method == "lp"


def test_lp_unbounded_and_empty_inner():
    v = check_containment(Halfspace([1.0, 0.0], 0.5), UNIT)
    assert not v.holds and "unbounded" in v.detail
    empty = Intersection.of(Box([0, 0], [1, 1]), Box([2, 2], [3, 3]))
    v = check_containment(empty, Box([10, 10], [11, 11]))
    assert v.holds and v.method == "lp" and "empty" in v.detail
    flat = Box([0, 0], [0, 1])  # zero width: the open set is empty
    assert check_containment(flat, Box([5, 5], [6, 6])).holds


def test_lp_respects_dims():
    # a box over dim 1 only is unbounded in dim 0
    assert not check_containment(Box([0], [1], [1]), UNIT).holds
    assert check_containment(Box([0.2, 0.2], [0.8, 0.8], [0, 2]), Box([0], [1], [2])).holds


@given(boxes(), boxes())
def test_lp_agrees_with_exact_box_containment(inner, outer):
    v = check_containment(inner, outer)
    # how far inner sticks out of outer (<= 0: contained); the LP has a 1e-9 relative tolerance
    out = max(max(lo_o - lo_i, hi_i - hi_o) for lo_i, hi_i, lo_o, hi_o in
              zip(inner.lo, inner.hi, outer.lo, outer.hi))
    if out <= 0:
        assert v.holds
    elif out > 1e-8:
        assert not v.holds
    if not v.holds:
        x = torch.tensor([v.counterexample], dtype=torch.float64)
        assert not outer.contains(x).any()


# ---------------------------------------------------------------------- sampling
def test_sampling_fallback():
    # a box against the outside of a ball: no exact method applies
    v = check_containment(UNIT, ~Ball([3.0, 3.0], 1.0), samples=5000)
    assert v.holds and v.method == "sampling" and v.samples > 0 and v.status == "sampled"
    v = check_containment(UNIT, ~Ball([1.0, 1.0], 0.5), samples=5000)
    assert not v.holds and v.method == "sampling" and v.status == "refuted"
    x = torch.tensor([v.counterexample], dtype=torch.float64)
    assert UNIT.contains(x).all() and Ball([1.0, 1.0], 0.5).contains(x).all()
    # unbounded inner: the box is closed with outer's bounding box
    v = check_containment(~Ball([0, 0], 1.0), Box([-5, -5], [5, 5]), samples=5000)
    assert not v.holds
    # deterministic by default, and the generator is used
    a1 = check_containment(UNIT, ~Ball([1.0, 1.0], 0.5), samples=5000)
    a2 = check_containment(UNIT, ~Ball([1.0, 1.0], 0.5), samples=5000)
    assert a1.counterexample == a2.counterexample
    b = check_containment(UNIT, ~Ball([1.0, 1.0], 0.5), samples=5000,
                          generator=torch.Generator().manual_seed(1))
    assert not b.holds


def test_mixed_outer_intersection_uses_the_weakest_method():
    v = check_containment(Box([0.3, 0.3], [0.6, 0.6]), UNIT & ~Ball([0.9, 0.9], 0.05),
                          samples=4000)
    assert v.holds and v.method == "sampling" and v.status == "sampled"
    assert "each part of outer" in v.detail


@given(boxes(), st.integers(0, 1000))
def test_verdicts_never_contradict_brute_force(inner, seed):
    g = torch.Generator().manual_seed(seed)
    outer = Ball([2.0, 2.0], 2.5)
    x = torch.rand(4000, 2, generator=g, dtype=torch.float64) * 10 - 2
    v = check_containment(inner, outer, samples=4000, generator=g)
    if v.holds:
        # sampling may miss a thin sliver, but an obvious counter-example must not slip by
        bad = inner.contains(x) & ~outer.contains(x)
        assert bad.float().mean() < 0.01
    else:
        c = torch.tensor([v.counterexample], dtype=torch.float64)
        assert inner.contains(c).all() and not outer.contains(c).any()


def test_check_containment_type_error():
    with pytest.raises(TypeError):
        check_containment(UNIT, "box")


# ---------------------------------------------------------------------- records
def test_check_records_reports_failures_and_declines():
    good = RefinementRecord("reach", ("a", "b"), containments=(
        Containment(UNIT & Ball([0, 0], 1), UNIT, "new target ⊆ old target"),))
    bad = RefinementRecord("reach", ("a", "b"), containments=(
        Containment(Box([0, 0], [2, 2]), UNIT, "new target ⊆ old target"),))
    declined = RefinementRecord("past", ("a", "b"), declined=True, reason="one class")
    empty = RefinementRecord("or", ("a", "b"))
    rep = check_records([good, declined])
    assert rep.ok and rep.records == 2 and rep.declined == 1 and len(rep.checks) == 1
    rep = check_records([good, bad, declined, empty])
    assert not rep.ok and len(rep.failures) == 2
    d = rep.to_dict()
    json.dumps(d)
    assert d["methods"] == {"structural": 2, "lp": 1}
    assert any("lists no containment" in c["why"] for c in rep.failures)
    with pytest.raises(TypeError, match="RefinementRecord"):
        check_records(["not a record"])


def test_check_records_accepts_refined_graphs():
    from autospec.specs.spec import ev, seq
    A, B = Box([0, 0], [1, 1]).named("A"), Box([2, 0], [3, 1]).named("B")
    g = compile_graph(seq(ev(A), ev(B)))
    states = torch.tensor([[[0.5, 0.5], [2.5, 0.5]], [[0.5, 0.5], [2.2, 0.8]]],
                          dtype=torch.float64)
    res = OPERATORS["reach"](g, ("A", "B"), Rollouts.synthetic(states, [True, True]))
    rep = check_records([res])
    assert rep.ok and rep.records == 1 and len(rep.checks) == 1


def test_trajectory_soundness_counts_violations():
    A, B = Box([0, 0], [1, 1]).named("A"), Box([2, 0], [3, 1]).named("B")
    from autospec.specs.spec import ev, seq
    g = compile_graph(seq(ev(A), ev(B)))
    wrong = g.with_vertex_region("B", Box([5, 5], [6, 6]))  # NOT a refinement
    t = torch.tensor([[[0.5, 0.5], [5.5, 5.5]], [[0.5, 0.5], [2.5, 0.5]]])
    check = trajectory_soundness(g, wrong, t)
    assert check.violations == 1 and check.violating == (0,) and not check.ok
    assert trajectory_soundness(g, g, t).ok
    json.dumps(check.to_dict())


# ---------------------------------------------------------------------- Theorem 1
def _start_states(region, n, g):
    """``n`` states in ``region`` where a cheap rejection sample finds some, else anywhere."""
    pool = torch.rand(4 * n, 2, generator=g, dtype=torch.float64) * (SIZE + 1) - 0.5
    inside = pool[region.contains(pool)]
    if inside.shape[0] == 0:
        return pool[:n]
    return inside[torch.randint(inside.shape[0], (n,), generator=g)]


def edge_rollouts(graph: AbstractGraph, key, n: int, T: int, g: torch.Generator) -> Rollouts:
    """Random-walk episodes of one edge task, ending like the env: at the first state in the
    target (success unless unsafe) or the first unsafe state (violation), else at ``T``."""
    e = graph.edge(*key)
    target = graph.vertex(e.target).region
    starts = _start_states(graph.vertex(e.source).region, n, g)
    drift = (torch.rand(n, 1, 2, generator=g, dtype=torch.float64) - 0.5) * 1.5
    steps = (torch.rand(n, T, 2, generator=g, dtype=torch.float64) - 0.5) + drift
    states = torch.cat([starts[:, None], starts[:, None] + steps.cumsum(1)], dim=1)
    states = states.clamp(-0.5, SIZE + 0.5)
    reached, unsafe = target.contains(states), ~e.safety.contains(states)
    end_event = reached | unsafe
    t = torch.arange(T + 1)
    first = torch.where(end_event.any(1), torch.where(end_event, t, T + 1).amin(1),
                        torch.full((n,), T))
    idx = torch.arange(n)
    violated = unsafe[idx, first.clamp(max=T)] & end_event.any(1)
    success = reached[idx, first.clamp(max=T)] & ~violated & end_event.any(1)
    return Rollouts.synthetic(states, success, lengths=first.clamp(max=T), violated=violated)


@st.composite
def refinement_cases(draw):
    pool = named_pool(draw)
    spec = draw(specs_over(pool, max_leaves=4))
    if draw(st.booleans()):  # (x or y); z: targets with several parents, for OrRefine
        spec = Seq(Choose(spec, draw(specs_over(pool, max_leaves=2))),
                   draw(specs_over(pool, max_leaves=2)))
    if draw(st.booleans()):  # a safety constraint that rollouts can violate, for AvoidRefine
        spec = Ensuring(spec, ~draw(st.sampled_from(pool)))
    graph = compile_graph(spec)
    keys = [e.key for e in graph.edges]
    shared = [k for k in keys if len(graph.in_edges(k[1])) > 1]
    key = draw(st.sampled_from(shared if shared and draw(st.booleans()) else keys))
    seed = draw(st.integers(0, 2**31 - 1))
    return spec, graph, key, seed


@settings(max_examples=40, deadline=None)
@given(refinement_cases())
def test_theorem1_every_operator_refines(case):
    spec, graph, key, seed = case
    g = torch.Generator().manual_seed(seed)
    rollouts = edge_rollouts(graph, key, n=24, T=8, g=g)
    # judge random walks from the start and the rollouts themselves (prefixed by a start state)
    walks = (torch.rand(48, 1, 2, generator=g, dtype=torch.float64) * SIZE
             + ((torch.rand(48, 9, 2, generator=g, dtype=torch.float64) - 0.5) * 2).cumsum(1))
    walks = torch.cat([walks, rollouts.states[:, :9]], dim=0)
    mask = torch.cat([torch.ones(48, 9, dtype=torch.bool), rollouts.mask[:, :9]], dim=0)
    sat_g = graph_satisfies(graph, walks, mask)
    sat_spec = spec_satisfies(spec, walks, mask)
    assert torch.equal(sat_g, sat_spec)
    for name, op in OPERATORS.items():
        res = op(graph, key, rollouts)
        if res.declined:
            assert res.graph is None and res.record.reason
            continue
        sat_r = graph_satisfies(res.graph, walks, mask)
        assert not (sat_r & ~sat_g).any(), f"{name} is not a refinement"
        assert not (sat_r & ~sat_spec).any(), f"{name} does not refine the spec"
        report = check_records([res.record])
        assert report.ok, (name, report.failures)
        # the graphs alone, whatever the record says
        mapped = check_graphs(graph, res.graph, samples=4000, generator=g)
        assert mapped.ok and mapped.status != "violated", (name, mapped.unmapped)
        built = built_trajectories(graph, res.graph, per_path=4, max_paths=2, steps=1,
                                   generator=g, max_draws=1024)
        assert built.ok, (name, built.to_dict())
        # retrain edges exist and each source is the refined edge's source's side or earlier
        edges = {e.key for e in res.graph.edges}
        assert set(res.retrain) <= edges and set(res.local_path) <= edges
        assert res.local_path[0][0] == key[0] and res.local_path[-1][1] == key[1]
        assert all(a[1] == b[0] for a, b in zip(res.local_path, res.local_path[1:]))
        # retrain order: a new vertex is reached by an earlier retrain edge before it is left
        old = {v.name for v in graph.vertices}
        reached: set[str] = set()
        for u, v in res.retrain:
            assert u in old or u in reached, (name, res.retrain)
            reached.add(v)
        json.dumps(res.to_dict())


def test_theorem1_on_the_operators_own_successes():
    """Non-vacuous: trajectories that satisfy the refined graph exist and satisfy the original."""
    from autospec.specs.spec import alw, ev, seq
    A = Box([0, 0], [1, 1]).named("A")
    G = Box([3, 0], [4, 4]).named("G")
    lava = Box([1.8, 1.8], [2.2, 4]).named("LAVA")
    spec = alw(seq(ev(A), ev(G)), ~lava)
    graph = compile_graph(spec)
    g = torch.Generator().manual_seed(0)
    n, T = 40, 6
    start = torch.rand(n, 2, generator=g, dtype=torch.float64) * 0.6 + 0.2
    end = torch.rand(n, 2, generator=g, dtype=torch.float64) * torch.tensor([0.5, 3.5]) \
        + torch.tensor([3.2, 0.2])
    t = torch.linspace(0, 1, T + 1, dtype=torch.float64)[None, :, None]
    states = start[:, None] + (end - start)[:, None] * t
    reached = G.contains(states) & ~lava.contains(states).cumsum(1).bool()
    success = reached.any(1)
    violated = lava.contains(states).any(1)
    r = Rollouts.synthetic(states, success, violated=violated)
    full = torch.cat([start[:, None], states], dim=1)  # start -> (in A) -> ... -> G
    total = 0
    for name, op in OPERATORS.items():
        res = op(graph, ("A", "G"), r)
        if res.declined:
            continue
        sat_r = graph_satisfies(res.graph, full)
        total += int(sat_r.sum())
        assert not (sat_r & ~spec_satisfies(spec, full)).any(), name
    assert total > 0


# ---------------------------------------------------------------------- the graphs alone
def two_stage():
    """``start -> A -> B`` with two unit boxes."""
    from autospec.specs.spec import ev, seq
    A, B = Box([0, 0], [1, 1]).named("A"), Box([2, 0], [3, 1]).named("B")
    return compile_graph(seq(ev(A), ev(B))), A, B


def test_a_record_listing_only_old_in_old_passes_the_record_check_but_not_the_graph_check():
    graph, _, B = two_stage()
    larger = Box([2, 0], [4, 2])  # the "tightened" target is larger than the old one
    refined = graph.with_vertex_region("B", larger)
    record = RefinementRecord("reach", ("A", "B"), containments=(
        Containment(B, B, "new target of B ⊆ old target"),))
    assert check_records([record]).ok  # the record check trusts what the record lists
    mapped = check_graphs(graph, refined)
    assert not mapped.ok and mapped.status == "violated"
    assert [u["element"] for u in mapped.unmapped] == ["edge A->B", "vertex B"]
    assert any("region of B ⊄ region of B" in w for w in mapped.unmapped[0]["why"])
    # and trajectories built to satisfy the refined graph break the original
    built = built_trajectories(graph, refined, per_path=64)
    assert built.built == 64 and built.violations > 0
    assert built.counterexample == ("start", "A", "B")
    rep = refinement_soundness(graph, [(refined, record)])
    assert rep["containments_ok"] and not rep["ok"] and rep["status"] == "violated"
    json.dumps(rep)


def test_a_refined_edge_that_skips_a_stage_maps_to_nothing():
    graph, _, _ = two_stage()
    refined = graph.with_edge(Edge("start", "B"))
    mapped = check_graphs(graph, refined)
    assert not mapped.ok
    assert [u["element"] for u in mapped.unmapped] == ["edge start->B"]
    good = [p for p in mapped.paths if p["mapped"]]
    assert [p["vertices"] for p in good] == [["start", "A", "B"]]


def test_the_graph_check_names_what_each_refined_element_stands_for():
    from autospec.specs.spec import alw, ev, seq
    A, C = Box([0, 0], [1, 1]).named("A"), Box([0, 3], [1, 4]).named("C")
    G, lava = Box([3, 0], [4, 4]).named("G"), Box([1.8, 1.8], [2.2, 4]).named("LAVA")
    graph = compile_graph(alw(seq(Choose(ev(A), ev(C)), ev(G)), ~lava))
    g = torch.Generator().manual_seed(0)
    start = torch.rand(40, 2, generator=g, dtype=torch.float64) * 0.6 + 0.2
    end = torch.rand(40, 2, generator=g, dtype=torch.float64) * torch.tensor([0.5, 3.5]) \
        + torch.tensor([3.2, 0.2])
    t = torch.linspace(0, 1, 7, dtype=torch.float64)[None, :, None]
    states = start[:, None] + (end - start)[:, None] * t
    violated = lava.contains(states).any(1)
    success = G.contains(states).any(1) & ~violated
    rollouts = Rollouts.synthetic(states, success, violated=violated)

    def blocks(op):
        res = OPERATORS[op](graph, ("A", "G"), rollouts)
        assert not res.declined, res.record.reason
        mapped = check_graphs(graph, res.graph)
        assert mapped.ok and mapped.status == "proved", mapped.unmapped
        return {tuple(p["vertices"]): p["blocks"] for p in mapped.paths}

    seq_ = blocks("seq")[("start", "A", "G")][1]
    assert seq_["edge_roles"] == ["tightened safety"] and seq_["end_role"] == "tightened target"
    add = blocks("add")[("start", "A", "A_add", "G")][1]
    assert add["original_edge"] == ["A", "G"] and add["waypoints"] == ["A_add"]
    assert add["edge_roles"] == ["leg of a split edge"] * 2 and add["end_role"] == "copy"
    detour = blocks("or")[("start", "A", "C_or", "G")]
    assert [b["original_edge"] for b in detour] == [["start", "A"], ["A", "G"]]
    assert detour[1]["waypoints"] == ["C_or"]


def test_refinement_soundness_checks_each_step_and_the_whole_chain():
    graph, A, B = two_stage()
    states = torch.tensor([[[0.5, 0.5], [2.5, 0.5]], [[0.5, 0.5], [2.2, 0.8]]],
                          dtype=torch.float64)
    first = OPERATORS["reach"](graph, ("A", "B"), Rollouts.synthetic(states, [True, True]))
    second = OPERATORS["add"](first.graph, ("A", "B"), Rollouts.synthetic(states, [True, True]))
    rep = refinement_soundness(graph, [(first.graph, first.record),
                                       (second.graph, second.record)], state_dim=2)
    assert rep["ok"] and rep["status"] == "proved", rep
    assert [r["operator"] for r in rep["refinements"]] == ["reach", "add"]
    assert all(r["built_trajectories"]["trajectories_built"] > 0 for r in rep["refinements"])
    assert rep["built_violations"] == 0 and rep["graph_check"]["paths_mapped"] == 1
    json.dumps(rep)
    assert refinement_soundness(graph, [])["status"] == "proved"


def test_a_runs_soundness_reports_each_accepted_refinement_and_a_status():
    """run.py's section of result.json, on a real search object (nothing trained)."""
    from autospec.run import _soundness
    from autospec.scenario import parse_scenario
    from autospec.search import RefinementAttempt, Search
    from autospec.trainers.ppo import PPOLearner

    scenario = parse_scenario("""
name = "two_rooms"
[env]
kind = "rooms"
rows = 1
cols = 2
start = "S"
[regions]
S = { centre = [0, 0] }
G = { centre = [0, 1] }
[spec]
formula = "achieve S; achieve G"
""", "two_rooms.toml")
    graph = scenario.graph
    search = Search(graph, scenario.world(), PPOLearner(scenario.train), log=lambda s: None)
    key = graph.edges[-1].key
    goal = graph.vertex(key[1]).region
    lo, hi = goal.bounding_box()
    # rollouts from S to the middle of G: their midpoints lie between the rooms
    first = torch.as_tensor(graph.vertex(key[0]).region.bounding_box()[0] + 0.5)
    last = torch.as_tensor((lo + hi) / 2, dtype=torch.float64)
    states = torch.stack([first, (first + last) / 2, last])[None].repeat(3, 1, 1)
    add = OPERATORS["add"](graph, key, Rollouts.synthetic(states, [True] * 3))
    assert not add.declined, add.record.reason
    search.refinements.append(RefinementAttempt("add", key, True, 1.0, 0.0,
                                                add.record.to_dict(), add.graph, add.record))
    section = _soundness(search, None)
    assert section["ok"] and section["status"] == "proved", section
    assert section["refinements"][0]["built_trajectories"]["trajectories_built"] > 0
    json.dumps(section)
    # an accepted "refinement" that enlarges the goal is reported, whatever its record says
    wider = Box(lo - 0.5, hi + 0.5)
    bad = add.graph.with_vertex_region(key[1], wider)
    record = RefinementRecord("reach", key, containments=(Containment(goal, goal, "old ⊆ old"),))
    search.refinements.append(RefinementAttempt("reach", key, True, 1.0, 0.0, record.to_dict(),
                                                bad, record))
    section = _soundness(search, None)
    assert section["containments_ok"] and not section["ok"] and section["status"] == "violated"
    assert not section["refinements"][1]["ok"]
    assert section["refinements"][1]["built_trajectories"]["violations"] > 0
    assert section["refinements"][1]["graph_check"]["unmapped"]
