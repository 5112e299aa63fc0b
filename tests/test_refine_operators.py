"""Refinement operators on synthetic rollouts (no training)."""

import json

import pytest
import torch
from tensordict import TensorDict

from autospec.refine import (OPERATOR_ORDER, OPERATORS, RefineOptions, RolloutError, Rollouts,
                             add_refine, avoid_refine, candidates, check_records, or_refine,
                             past_refine, reach_refine, seq_refine)
from autospec.specs import EVERYTHING, Box, Intersection, SpecError
from autospec.specs.graph import AbstractGraph, Edge, Vertex, compile_graph
from autospec.specs.semantics import graph_satisfies
from autospec.specs.spec import alw, choose, ev, seq

A = Box([0, 0], [2, 2]).named("A")
B = Box([0, 6], [2, 8]).named("B")
GOAL = Box([6, 0], [8, 8]).named("GOAL")
LAVA = Box([3, 3], [5, 5]).named("LAVA")
MID = Box([0, 0], [8, 2]).named("MID")


def diamond() -> AbstractGraph:
    """start -> {A, B} -> GOAL"""
    return compile_graph(seq(choose(ev(A), ev(B)), ev(GOAL)))


def chain() -> AbstractGraph:
    """start -> MID -> GOAL, everything ensuring !LAVA"""
    return compile_graph(alw(seq(ev(MID), ev(GOAL)), ~LAVA))


def lines(starts, ends, T: int = 10) -> torch.Tensor:
    """Straight-line episodes ``[n, T+1, 2]`` from ``starts`` to ``ends``."""
    starts, ends = torch.as_tensor(starts, dtype=torch.float64), torch.as_tensor(ends, dtype=torch.float64)
    t = torch.linspace(0, 1, T + 1, dtype=torch.float64)[None, :, None]
    return starts[:, None] + (ends - starts)[:, None] * t


def gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def uniform(n, lo, hi, g):
    lo, hi = torch.tensor(lo, dtype=torch.float64), torch.tensor(hi, dtype=torch.float64)
    return lo + torch.rand(n, len(lo), generator=g, dtype=torch.float64) * (hi - lo)


def a_to_goal_rollouts(n: int = 40, seed: int = 0) -> Rollouts:
    """Episodes of A -> GOAL: successes arrive in the lower part of GOAL (y in [1, 3]);
    failures stall at x = 5 in the upper half."""
    g = gen(seed)
    starts = uniform(n, [0.5, 0.5], [1.5, 1.5], g)
    success = torch.arange(n) % 2 == 0
    good_end = uniform(n, [6.5, 1.0], [7.5, 3.0], g)
    bad_end = uniform(n, [4.5, 6.0], [5.0, 7.0], g)
    ends = torch.where(success[:, None], good_end, bad_end)
    return Rollouts.synthetic(lines(starts, ends), success)


# ---------------------------------------------------------------------- Rollouts
def test_rollouts_from_episodes_layout():
    n, T, D = 3, 4, 2
    state = torch.arange(n * T * D, dtype=torch.float32).reshape(n, T, D)
    nxt = state + 100
    step_mask = torch.tensor([[True, True, False, False], [True] * 4, [True, False, False, False]])
    success = torch.tensor([True, False, True])[:, None].expand(n, T)
    violated = torch.tensor([False, True, False])[:, None].expand(n, T)
    td = TensorDict({"state": state, ("next", "state"): nxt, "mask": step_mask,
                     "success": success, "violated": violated}, batch_size=[n, T])
    r = Rollouts.from_episodes(td)
    assert r.states.shape == (n, T + 1, D) and r.states.dtype == torch.float64
    assert torch.equal(r.states[:, 0], state[:, 0].double())
    assert torch.equal(r.states[:, 1:], nxt.double())
    assert r.mask[:, 0].all() and torch.equal(r.mask[:, 1:], step_mask)
    assert r.lengths.tolist() == [2, 4, 1]
    assert torch.equal(r.end_states, nxt[torch.arange(n), torch.tensor([1, 3, 0])].double())
    assert r.success.tolist() == [True, False, True] and r.violated.tolist() == [False, True, False]
    assert r.summary() == {"episodes": 3, "successes": 2, "violations": 1, "valid_states": 10}


def test_rollouts_from_a_real_episode_view():
    """The exact format of trainers.evaluate (the tests may import trainers; operators don't)."""
    from autospec.trainers.evaluate import episode_view

    n, T = 2, 3
    state = torch.zeros(n, T, 2)
    nxt = torch.arange(1, T + 1, dtype=torch.float32)[None, :, None].expand(n, T, 2).clone()
    done = torch.tensor([[False, True, False], [False, False, False]])[..., None]
    succ = torch.tensor([[False, True, False], [False, False, False]])[..., None]
    td = TensorDict({"state": state, "next": TensorDict(
        {"state": nxt, "done": done, "success": succ, "violated": torch.zeros_like(succ)},
        batch_size=[n, T])}, batch_size=[n, T])
    r = Rollouts.from_episodes(episode_view(td))
    assert r.lengths.tolist() == [2, 3]
    assert r.success.tolist() == [True, False]
    assert r.end_states.tolist() == [[2.0, 2.0], [3.0, 3.0]]


def test_rollouts_views():
    t = torch.arange(11.0)[:, None]
    states = torch.stack([t * torch.tensor([1.0, 0.0]), t * torch.tensor([1.0, 1.0])])
    r = Rollouts.synthetic(states, [True, False], lengths=[10, 4], violated=[False, True])
    assert r.last_k(2).shape == (4, 2)
    assert r.last_k(2, torch.tensor([False, True])).tolist() == [[3, 3], [4, 4]]
    assert r.last_k(100, torch.tensor([False, True])).shape == (5, 2)  # shorter than k: all
    assert r.midpoints().tolist() == [[5, 0], [2, 2]]  # index len // 2 of 11 and 5 states
    inside = r.states_where(region=Box([-0.5, -0.5], [1.5, 1.5]))
    assert inside.shape == (4, 2)  # (0,0) and (1,0); (0,0) and (1,1)
    assert r.states_where(r.success).shape == (11, 2)
    sub = r.select(torch.tensor([False, True]))
    assert sub.n == 1 and sub.lengths.tolist() == [4]


@pytest.mark.parametrize("make, match", [
    (lambda: Rollouts(torch.zeros(2, 3), torch.ones(2, 3), torch.ones(2), torch.ones(2)),
     "states must have shape"),
    (lambda: Rollouts(torch.zeros(2, 3, 1), torch.ones(2, 4), torch.ones(2), torch.ones(2)),
     r"mask must have shape \[2, 3\]"),
    (lambda: Rollouts(torch.zeros(2, 3, 1), torch.tensor([[1, 0, 1], [1, 1, 1]]),
                      torch.ones(2), torch.ones(2)), "prefix"),
    (lambda: Rollouts(torch.zeros(2, 3, 1), torch.tensor([[0, 0, 0], [1, 1, 1]]),
                      torch.ones(2), torch.ones(2)), r"mask\[:, 0\] must be True"),
    (lambda: Rollouts(torch.full((1, 2, 1), float("nan")), torch.ones(1, 2), torch.ones(1),
                      torch.ones(1)), "non-finite"),
    (lambda: Rollouts(torch.zeros(2, 3, 1), torch.ones(2, 3), torch.ones(3), torch.ones(2)),
     r"success must have shape \[2\]"),
    (lambda: Rollouts(torch.zeros(1, 2, 1), torch.ones(1, 2), torch.tensor([0.5]),
                      torch.ones(1)), "boolean"),
    (lambda: Rollouts.from_episodes(TensorDict({"state": torch.zeros(1, 2, 1)}, [1, 2])),
     "lack key"),
    (lambda: Rollouts.synthetic(torch.zeros(2, 3, 1), [True, True], lengths=[1, 3]),
     "lengths"),
])
def test_rollouts_validation(make, match):
    with pytest.raises(RolloutError, match=match):
        make()


def test_nan_after_the_episode_is_fine():
    states = torch.zeros(1, 3, 2)
    states[0, 2] = float("nan")
    r = Rollouts.synthetic(states, [True], lengths=[1])
    assert r.end_states.tolist() == [[0.0, 0.0]]


# ---------------------------------------------------------------------- ReachRefine
def test_reach_refine_tightens_target_and_retrains_every_edge_into_it():
    g, r = diamond(), a_to_goal_rollouts()
    res = reach_refine(g, ("A", "GOAL"), r)
    assert not res.declined and res.operator == "reach"
    new_goal = res.graph.vertex("GOAL").region
    assert isinstance(new_goal, Intersection) and GOAL in new_goal.parts
    arrivals = r.states_where(r.success, GOAL)
    assert new_goal.contains(arrivals).all()
    assert not new_goal.contains(torch.tensor([[7.0, 7.0]])).any()  # never reached: dropped
    assert res.retrain == (("A", "GOAL"), ("B", "GOAL"))
    assert res.local_path == (("A", "GOAL"),) and res.alternatives == (res.local_path,)
    ev_ = res.record.evidence
    assert ev_["successes"] == 20 and ev_["states_in_target"] == arrivals.shape[0]
    assert ev_["hull_note"] == "full-dimensional hull" and ev_["hull_dims"] == [0, 1]
    assert set(res.record.before) == {"target"} == set(res.record.after)
    assert check_records([res.record]).ok
    json.dumps(res.to_dict())
    # the original graph is untouched
    assert g.vertex("GOAL").region == GOAL


def test_reach_refine_without_success_declines():
    r = a_to_goal_rollouts()
    none = Rollouts(r.states, r.mask, torch.zeros(r.n, dtype=torch.bool), r.violated)
    res = reach_refine(diamond(), ("A", "GOAL"), none)
    assert res.declined and res.graph is None and res.retrain == () and res.local_path == ()
    assert "no successful rollout" in res.record.reason
    assert res.record.to_dict()["declined"] is True


def test_reach_refine_degenerate_hull_is_recorded():
    # every successful episode ends on the segment y = 1.5 inside GOAL: a 1-D hull in 2-D
    n = 6
    starts = torch.tensor([[1.0, 1.0]] * n)
    ends = torch.stack([torch.linspace(6.5, 7.5, n), torch.full((n,), 1.5)], dim=1)
    r = Rollouts.synthetic(lines(starts, ends, T=4), torch.ones(n, dtype=torch.bool))
    res = reach_refine(diamond(), ("A", "GOAL"), r)
    note = res.record.evidence["hull_note"]
    assert "degenerate hull" in note and "1-dimensional" in note
    region = res.graph.vertex("GOAL").region
    assert region.contains(ends.double()).all()
    assert not region.contains(torch.tensor([[7.0, 2.5]])).any()
    # one single arrival point: a small cube around it
    one = Rollouts.synthetic(lines(starts[:1], ends[:1], T=4), [True])
    res1 = reach_refine(diamond(), ("A", "GOAL"), one)
    assert "one distinct point" in res1.record.evidence["hull_note"]
    assert res1.graph.vertex("GOAL").region.contains(ends[:1].double()).all()


def test_reach_refine_with_inconsistent_flags_declines():
    starts, ends = torch.tensor([[1.0, 1.0]]), torch.tensor([[3.0, 1.0]])  # never in GOAL
    r = Rollouts.synthetic(lines(starts, ends), [True])
    res = reach_refine(diamond(), ("A", "GOAL"), r)
    assert res.declined and "no state of a successful rollout" in res.record.reason


# ---------------------------------------------------------------------- AvoidRefine
def lava_rollouts(k_extra: bool = False) -> Rollouts:
    """MID -> GOAL: failures run into LAVA (episode ends there, violated); successes go along
    the bottom."""
    g = gen(1)
    n = 30
    starts = uniform(n, [1.0, 0.5], [2.0, 1.5], g)
    success = torch.arange(n) % 3 != 0
    good = uniform(n, [6.5, 0.5], [7.5, 1.5], g)
    bad = uniform(n, [3.5, 3.5], [4.5, 4.5], g)
    ends = torch.where(success[:, None], good, bad)
    return Rollouts.synthetic(lines(starts, ends), success, violated=~success)


def test_avoid_refine_removes_the_hull_of_the_last_k_states():
    g, r = chain(), lava_rollouts()
    res = avoid_refine(g, ("MID", "GOAL"), r, k=2)
    assert not res.declined
    old = g.edge("MID", "GOAL").safety
    new = res.graph.edge("MID", "GOAL").safety
    assert old in new.parts
    bad = ~r.success
    last2 = r.last_k(2, bad)
    assert not new.contains(last2).any()
    assert new.contains(r.start_states).all()
    ev_ = res.record.evidence
    assert ev_["selected"] == 10 and ev_["violated"] == 10 and ev_["states"] == 20
    assert ev_["k"] == 2 and ev_["starts_inside_removed"] == 0
    assert res.retrain == (("MID", "GOAL"),)  # target unchanged: only this edge
    assert res.graph.vertex("GOAL").region == g.vertex("GOAL").region
    assert set(res.record.after) == {"safety"}
    assert check_records([res.record]).ok


@pytest.mark.parametrize("k", [1, 2, 3])
def test_avoid_refine_k_is_configurable(k):
    res = avoid_refine(chain(), ("MID", "GOAL"), lava_rollouts(), k=k)
    assert res.record.evidence["k"] == k and res.record.evidence["states"] == 10 * k


def test_avoid_refine_selects_rollouts_that_ended_outside_safety():
    r = lava_rollouts()
    unflagged = Rollouts(r.states, r.mask, r.success, torch.zeros(r.n, dtype=torch.bool))
    res = avoid_refine(chain(), ("MID", "GOAL"), unflagged)
    assert not res.declined
    assert res.record.evidence["ended_outside_safety"] == 10


def test_avoid_refine_without_violations_declines():
    r = a_to_goal_rollouts()
    res = avoid_refine(diamond(), ("A", "GOAL"), r)
    assert res.declined and "no rollout violated" in res.record.reason


def test_avoid_refine_declines_when_it_would_remove_the_start():
    # episodes that violate on the first step: the last 2 states include the start
    n = 8
    starts = torch.tensor([[3.0, 2.8]] * n) + torch.linspace(0, 0.1, n)[:, None]
    ends = starts + torch.tensor([0.0, 0.5])
    r = Rollouts.synthetic(lines(starts, ends, T=1), torch.zeros(n, dtype=torch.bool),
                           violated=torch.ones(n, dtype=torch.bool))
    res = avoid_refine(chain(), ("MID", "GOAL"), r)
    assert res.declined and "start unsafe" in res.record.reason
    assert res.record.evidence["starts_inside_removed"] == n


# ---------------------------------------------------------------------- SeqRefine
def test_seq_refine_applies_both_parts():
    g, r = chain(), lava_rollouts()
    res = seq_refine(g, ("MID", "GOAL"), r)
    assert not res.declined
    assert res.record.evidence["reach"]["applied"] and res.record.evidence["avoid"]["applied"]
    assert set(res.record.after) == {"target", "safety"}
    assert len(res.record.containments) == 2
    assert res.graph.vertex("GOAL").region != g.vertex("GOAL").region
    assert res.graph.edge("MID", "GOAL").safety != g.edge("MID", "GOAL").safety
    assert check_records([res.record]).ok


def test_seq_refine_applies_whichever_part_has_evidence():
    res = seq_refine(diamond(), ("A", "GOAL"), a_to_goal_rollouts())  # no violations
    assert not res.declined
    assert res.record.evidence["reach"]["applied"]
    assert not res.record.evidence["avoid"]["applied"]
    assert "no rollout violated" in res.record.evidence["avoid"]["reason"]
    assert set(res.record.after) == {"target"}
    assert res.retrain == (("A", "GOAL"), ("B", "GOAL"))


def test_seq_refine_declines_only_without_any_evidence():
    r = a_to_goal_rollouts()
    none = Rollouts(r.states, r.mask, torch.zeros(r.n, dtype=torch.bool), r.violated)
    res = seq_refine(diamond(), ("A", "GOAL"), none)
    assert res.declined
    assert "reach: no successful rollout" in res.record.reason
    assert "avoid: no rollout violated" in res.record.reason


# ---------------------------------------------------------------------- AddRefine
def test_add_refine_inserts_a_waypoint():
    g, r = chain(), lava_rollouts()
    res = add_refine(g, ("MID", "GOAL"), r)
    assert not res.declined
    w = "MID_add"
    ng = res.graph
    assert w in {v.name for v in ng.vertices}
    keys = [e.key for e in ng.edges]
    assert ("MID", "GOAL") not in keys and ("MID", w) in keys and (w, "GOAL") in keys
    safety = g.edge("MID", "GOAL").safety
    assert ng.edge("MID", w).safety == safety == ng.edge(w, "GOAL").safety
    region = ng.vertex(w).region
    assert region.contains(r.midpoints(r.success)).all()
    assert not region.contains(torch.tensor([[4.0, 4.0]])).any()
    assert res.retrain == (("MID", w), (w, "GOAL")) == res.local_path
    assert res.record.evidence["midpoints"] == int(r.success.sum())
    assert check_records([res.record]).ok
    # a second waypoint on the same source gets a fresh name
    again = add_refine(ng, ("MID", w), r)
    assert again.local_path[0] == ("MID", "MID_add#2")


def test_add_refine_without_success_declines_and_single_success_is_a_cube():
    r = lava_rollouts()
    none = Rollouts(r.states, r.mask, torch.zeros(r.n, dtype=torch.bool), r.violated)
    res = add_refine(chain(), ("MID", "GOAL"), none)
    assert res.declined and "no successful rollout" in res.record.reason
    one = r.select(torch.arange(r.n) == 1)
    res1 = add_refine(chain(), ("MID", "GOAL"), one)
    assert "one distinct point" in res1.record.evidence["hull_note"]


def test_add_refine_waypoint_is_sound_on_its_own_successes():
    g, r = chain(), lava_rollouts()
    res = add_refine(g, ("MID", "GOAL"), r)
    # an episode that goes start -> MID -> (midpoint) -> GOAL satisfies both graphs
    path = torch.cat([torch.tensor([[[1.0, 1.0]]], dtype=torch.float64),
                      r.states[r.success][:1]], dim=1)
    assert graph_satisfies(res.graph, path).item()
    assert graph_satisfies(g, path).item()


# ---------------------------------------------------------------------- PastRefine
def mid_rollouts(n_succ: int = 20, n_fail: int = 20, seed: int = 2) -> Rollouts:
    """MID -> GOAL starting in MID: successes start at x < 4, failures at x > 4."""
    g = gen(seed)
    s = uniform(n_succ, [0.2, 0.2], [3.6, 1.8], g)
    f = uniform(n_fail, [4.4, 0.2], [7.8, 1.8], g)
    starts = torch.cat([s, f])
    ends = torch.cat([uniform(n_succ, [6.5, 3], [7.5, 4], g), uniform(n_fail, [4, 6], [5, 7], g)])
    success = torch.arange(n_succ + n_fail) < n_succ
    return Rollouts.synthetic(lines(starts, ends), success)


def test_past_refine_keeps_the_promising_side():
    g = compile_graph(seq(ev(MID), ev(GOAL)))
    r = mid_rollouts()
    res = past_refine(g, ("MID", "GOAL"), r)
    assert not res.declined, res.record.reason
    region = res.graph.vertex("MID").region
    assert MID in region.parts
    assert region.contains(r.start_states[r.success]).all()
    assert not region.contains(r.start_states[~r.success]).any()
    assert res.retrain == (("start", "MID"), ("MID", "GOAL"))
    assert res.local_path == (("MID", "GOAL"),)
    svm = res.record.evidence["svm"]
    assert svm["solver"] == "CLARABEL" and svm["status"] == "optimal"
    assert res.record.evidence["successful_starts_kept"] == 1.0
    assert res.record.evidence["failed_starts_kept"] == 0.0
    assert set(res.record.after) == {"source"}
    assert check_records([res.record]).ok


def test_past_refine_handles_imbalance():
    g = compile_graph(seq(ev(MID), ev(GOAL)))
    r = mid_rollouts(n_succ=4, n_fail=60)
    res = past_refine(g, ("MID", "GOAL"), r)
    assert not res.declined, res.record.reason
    assert res.record.evidence["successful_starts_kept"] == 1.0


def test_past_refine_declines_on_the_source_and_on_one_class():
    g = compile_graph(seq(ev(MID), ev(GOAL)))
    res = past_refine(g, ("start", "MID"), mid_rollouts())
    assert res.declined and "initial distribution" in res.record.reason
    r = mid_rollouts()
    for flags, word in ((torch.ones(r.n, dtype=torch.bool), "no failed"),
                        (torch.zeros(r.n, dtype=torch.bool), "no successful")):
        res = past_refine(g, ("MID", "GOAL"), Rollouts(r.states, r.mask, flags, r.violated))
        assert res.declined and "one class only" in res.record.reason and word in res.record.reason


def test_past_refine_declines_a_useless_separation():
    g = compile_graph(seq(ev(MID), ev(GOAL)))
    r = mid_rollouts(n_succ=30, n_fail=30)
    shuffled = torch.randperm(r.n, generator=gen(5))
    res = past_refine(g, ("MID", "GOAL"), Rollouts(r.states, r.mask, r.success[shuffled],
                                                   r.violated))
    assert res.declined and "separation useless" in res.record.reason
    assert "svm" in res.record.evidence  # the fitted plane is still reported
    # identical start states: no direction at all
    same = Rollouts.synthetic(lines([[1.0, 1.0]] * 6, [[7.0, 1.0]] * 6),
                              [True, False] * 3)
    res2 = past_refine(g, ("MID", "GOAL"), same)
    assert res2.declined


def test_past_refine_reports_solver_failure():
    g = compile_graph(seq(ev(MID), ev(GOAL)))
    res = past_refine(g, ("MID", "GOAL"), mid_rollouts(), svm_solvers=("NO_SUCH_SOLVER",))
    assert res.declined and "could not be fitted" in res.record.reason
    assert "not installed" in res.record.reason


# ---------------------------------------------------------------------- OrRefine
def test_or_refine_adds_a_detour_through_a_copy():
    safe = ~LAVA
    g = compile_graph(alw(seq(choose(ev(A), ev(B)), ev(GOAL)), safe))
    # make the two safeties differ so that the copy's tightening is visible
    g = g.with_edge(Edge("B", "GOAL", g.edge("B", "GOAL").safety & Box([-1, -1], [9, 9])))
    r = a_to_goal_rollouts()
    res = or_refine(g, ("A", "GOAL"), r)
    assert not res.declined
    ng = res.graph
    e, e_b = g.edge("A", "GOAL"), g.edge("B", "GOAL")
    assert ng.vertex("B_or").region == g.vertex("B").region
    assert ng.edge("A", "B_or").safety == e.safety
    assert ng.edge("B_or", "GOAL").safety == e.safety & e_b.safety
    assert ng.edge("B", "GOAL") == e_b  # the original branch keeps its looser constraint
    assert ng.edge("A", "GOAL") == e  # and the refined edge stays an alternative
    assert res.retrain == (("A", "B_or"), ("B_or", "GOAL")) == res.local_path
    assert res.record.evidence["skipped_parents"] == {}
    assert check_records([res.record]).ok


def test_or_refine_needs_no_successes():
    r = a_to_goal_rollouts()
    none = Rollouts(r.states, r.mask, torch.zeros(r.n, dtype=torch.bool), r.violated)
    assert not or_refine(diamond(), ("A", "GOAL"), none).declined


def test_or_refine_without_other_parents_declines():
    res = or_refine(chain(), ("MID", "GOAL"), lava_rollouts())
    assert res.declined and "no other parent" in res.record.reason


def test_or_refine_skips_ancestors_cycles():
    R = Box([0, 0], [1, 1])
    g = AbstractGraph(
        (Vertex("start", EVERYTHING), Vertex("A", R), Vertex("B", R), Vertex("C", R)),
        (Edge("start", "A"), Edge("A", "B"), Edge("B", "C"), Edge("A", "C"), Edge("start", "C")),
        "start", ("C",))
    res = or_refine(g, ("B", "C"), a_to_goal_rollouts())
    assert res.declined
    assert "ancestor" in res.record.reason and set(res.record.evidence["skipped_parents"]) == \
        {"A", "start"}


def test_or_refine_several_parents_and_parent_filter():
    C = Box([3, 6], [4, 7]).named("C")
    g = compile_graph(seq(choose(ev(A), ev(B), ev(C)), ev(GOAL)))
    r = a_to_goal_rollouts()
    res = or_refine(g, ("A", "GOAL"), r)
    assert res.alternatives == ((("A", "B_or"), ("B_or", "GOAL")),
                                (("A", "C_or"), ("C_or", "GOAL")))
    assert res.local_path == res.alternatives[0]
    assert len(res.retrain) == 4
    only = or_refine(g, ("A", "GOAL"), r, or_parents=("C",))
    assert only.alternatives == ((("A", "C_or"), ("C_or", "GOAL")),)
    assert only.record.evidence["skipped_parents"] == {"B": "not in or_parents"}
    with pytest.raises(ValueError, match="not other parents"):
        or_refine(g, ("A", "GOAL"), r, or_parents=("Z",))
    # repeated refinement keeps names fresh
    again = or_refine(res.graph, ("A", "GOAL"), r, or_parents=("B",))
    assert again.local_path[0] == ("A", "B_or#2")


# ---------------------------------------------------------------------- candidates & errors
def test_candidates_order_and_declines():
    g, r = diamond(), a_to_goal_rollouts()
    got = list(candidates(g, ("A", "GOAL"), r))
    assert [c.operator for c in got] == list(OPERATOR_ORDER) == ["seq", "add", "past", "or"]
    accepted = list(candidates(g, ("A", "GOAL"), r, include_declined=False))
    assert all(not c.declined for c in accepted)
    assert [c.operator for c in accepted] == [c.operator for c in got if not c.declined]
    assert check_records([c.record for c in got]).ok
    with pytest.raises(ValueError, match="unknown refinement operator"):
        list(candidates(g, ("A", "GOAL"), r, operators=("seq", "magic")))
    assert set(OPERATORS) == {"reach", "avoid", "seq", "add", "past", "or"}


def test_operator_argument_errors():
    g, r = diamond(), a_to_goal_rollouts()
    with pytest.raises(SpecError, match="no edge"):
        seq_refine(g, ("GOAL", "A"), r)
    with pytest.raises(TypeError, match="unknown refinement option"):
        seq_refine(g, ("A", "GOAL"), r, kk=3)
    with pytest.raises(ValueError, match="k must be"):
        avoid_refine(g, ("A", "GOAL"), r, k=0)
    with pytest.raises(TypeError, match="Rollouts"):
        seq_refine(g, ("A", "GOAL"), r.states)
    narrow = Rollouts.synthetic(torch.zeros(2, 3, 1), [True, False])
    with pytest.raises(SpecError, match="dimension"):
        seq_refine(g, ("A", "GOAL"), narrow)
    with pytest.raises(ValueError, match="dims"):
        reach_refine(g, ("A", "GOAL"), r, dims=(0, 5))


def test_options_object_and_dims_override():
    g, r = diamond(), a_to_goal_rollouts()
    opts = RefineOptions(margin=0.05, dims=(0,))
    res = reach_refine(g, ("A", "GOAL"), r, opts)
    assert res.record.evidence["hull_dims"] == [0]
    xs = r.states_where()[:, 0]
    scale = float(xs.max() - xs.min())  # margins scale with the span of the rollouts
    assert res.record.evidence["hull_margin"] == pytest.approx(0.05 * scale)
    assert res.record.evidence["hull_thickness"] == pytest.approx(1e-2 * scale)
    # a 1-D hull over x only: any y inside GOAL is kept
    region = res.graph.vertex("GOAL").region
    assert region.contains(torch.tensor([[7.0, 7.5]])).all()
    # the edge can be given as an Edge
    assert not reach_refine(g, g.edge("A", "GOAL"), r).declined


def test_higher_dimensional_states_use_the_region_dims():
    # 4-D state (x, y, angle, distance): hulls stay over the target's dims (0, 1)
    r = a_to_goal_rollouts()
    extra = torch.randn(r.n, r.states.shape[1], 2, generator=gen(3), dtype=torch.float64)
    r4 = Rollouts(torch.cat([r.states, extra], dim=-1), r.mask, r.success, r.violated)
    res = seq_refine(diamond(), ("A", "GOAL"), r4)
    assert res.record.evidence["reach"]["hull_dims"] == [0, 1]


def test_large_samples_are_reduced_to_extreme_points():
    # 3000 successful episodes whose arrivals all lie on one segment: exact, degenerate, fast
    n = 3000
    starts = torch.tensor([[1.0, 1.0]]).expand(n, 2)
    ends = torch.stack([torch.linspace(6.2, 7.8, n), torch.full((n,), 4.0)], dim=1)
    r = Rollouts.synthetic(lines(starts, ends, T=2), torch.ones(n, dtype=torch.bool))
    res = reach_refine(diamond(), ("A", "GOAL"), r)
    assert res.record.evidence["hull_points"] == n
    assert "1-dimensional" in res.record.evidence["hull_note"]
    assert res.graph.vertex("GOAL").region.contains(ends.double()).all()
