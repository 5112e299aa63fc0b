import math

import pytest
import torch
from hypothesis import given

from autospec.specs import Box, SpecError
from autospec.specs.graph import compile_graph
from autospec.specs.semantics import (graph_satisfies, graph_value, path_graph, reference_value,
                                      spec_satisfies, spec_value)
from autospec.specs.spec import Achieve, Choose, Ensuring, Seq, Spec, alw, choose, ev, seq

from spec_strategies import spec_and_trajectories

A = Box([0, 0], [1, 1]).named("A")
B = Box([2, 0], [3, 1]).named("B")
C = Box([-1, -1], [4, 0.5]).named("C")


def traj(*points):
    return torch.tensor([points], dtype=torch.float32)


def test_achieve_and_sequence():
    t = traj((0.5, 0.5), (1.5, 0.5), (2.5, 0.5))
    assert spec_satisfies(seq(ev(A), ev(B)), t).item()
    assert not spec_satisfies(seq(ev(B), ev(A)), t).item()
    assert spec_value(ev(A), t).item() == pytest.approx(0.5)


def test_ensuring_only_constrains_up_to_completion():
    inside = traj((0.5, 0.2), (2.5, 0.2), (2.5, 0.9))
    assert spec_satisfies(alw(ev(B), C), inside).item()  # B reached at t=1 inside C
    leaves = traj((0.5, 0.9), (2.5, 0.2))
    assert not spec_satisfies(alw(ev(B), C), leaves).item()  # s0 outside C


def test_mask_cuts_trajectories():
    t = traj((0.5, 0.5), (2.5, 0.5))
    mask = torch.tensor([[True, False]])
    assert not spec_satisfies(seq(ev(A), ev(B)), t, mask).item()
    assert spec_satisfies(ev(A), t, mask).item()


def boolean_reference(spec: Spec, states: torch.Tensor, length: int) -> bool:
    """Boolean segment semantics, transcribed from the definitions (independent of values)."""
    def holds(region, t):
        return bool(region.contains(states[t]))

    def seg(node, j, k):
        if isinstance(node, Achieve):
            return holds(node.target, k)
        if isinstance(node, Ensuring):
            return seg(node.spec, j, k) and all(holds(node.constraint, t) for t in range(j, k + 1))
        if isinstance(node, Seq):
            return any(seg(node.first, j, i) and seg(node.second, i, k) for i in range(j, k + 1))
        if isinstance(node, Choose):
            return seg(node.left, j, k) or seg(node.right, j, k)
        raise AssertionError(node)

    return any(seg(spec, 0, k) for k in range(length))


@given(spec_and_trajectories())
def test_fast_graph_semantics_equal_slow_reference(case):
    spec, states, mask, lengths = case
    fast = spec_value(spec, states, mask)
    sat = spec_satisfies(spec, states, mask)
    for b in range(states.shape[0]):
        slow = reference_value(spec, states[b], int(lengths[b]))
        assert fast[b].item() == slow or (math.isinf(slow) and fast[b].item() == slow)
        assert bool(sat[b]) == boolean_reference(spec, states[b], int(lengths[b]))


@given(spec_and_trajectories())
def test_graph_satisfaction_is_some_path(case):
    spec, states, mask, _ = case
    g = compile_graph(spec)
    any_path = torch.zeros(states.shape[0], dtype=torch.bool)
    for p in g.paths():
        any_path |= graph_satisfies(g, states, mask, path=p)
    assert torch.equal(any_path, spec_satisfies(spec, states, mask))


def test_path_restriction_and_errors():
    spec = choose(ev(A), ev(B))
    g = compile_graph(spec)
    t = traj((2.5, 0.5))
    assert graph_satisfies(g, t, path=("start", "B")).item()
    assert not graph_satisfies(g, t, path=("start", "A")).item()
    with pytest.raises(SpecError, match="must end at a final"):
        path_graph(g, ("start",))
    with pytest.raises(SpecError, match=r"\[batch, time, dim\]"):
        graph_value(g, torch.zeros(3, 2))
    with pytest.raises(SpecError, match="mask shape"):
        graph_value(g, torch.zeros(1, 3, 2), torch.ones(1, 2, dtype=torch.bool))
