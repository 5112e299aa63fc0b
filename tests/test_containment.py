"""Exact containment where geometry allows, and sampling only where it does not."""

import itertools
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autospec.refine.containment import check_containment
from autospec.refine.sampling import sample_containment
from autospec.specs import Ball, Box, Polytope, convex_hull

from spec_strategies import boxes


def assert_counterexample(v, inner, outer):
    """A refutation's state is really in ``inner`` and not in ``outer``."""
    assert v.counterexample is not None, v
    x = torch.tensor([v.counterexample], dtype=torch.float64)
    assert inner.contains(x).all() and not outer.contains(x).any(), v


# ---------------------------------------------------------------------- the two false claims
def test_the_outside_of_a_small_ball_is_not_inside_the_outside_of_a_larger_one():
    inner, outer = ~Ball([0.0, 0.0], 1.0), ~Ball([0.0, 0.0], 1.5)
    v = check_containment(inner, outer)
    assert not v.holds and v.status == "refuted" and v.method == "geometry", v
    assert "B ⊆ A" in v.detail
    assert_counterexample(v, inner, outer)
    # the reverse holds, and is proved (not sampled)
    v = check_containment(outer, inner)
    assert v.holds and v.status == "proved"


def test_a_box_is_not_inside_a_ball_that_misses_its_corners():
    inner, outer = Box([0.0, 0.0], [10.0, 10.0]), Ball([5.0, 5.0], 7.06)  # corners at 7.071
    v = check_containment(inner, outer)
    assert not v.holds and v.method == "geometry" and "vertex" in v.detail, v
    assert_counterexample(v, inner, outer)
    v = check_containment(inner, Ball([5.0, 5.0], 7.08))
    assert v.holds and v.status == "proved" and "farthest corner" in v.detail


def test_uniform_points_miss_both_counterexamples_that_the_boundary_rounds_find():
    """Why they need exact methods, and why the sampler searches near the boundary: 20000
    uniform points of the sampling box (all the old sampler drew) hold no counter-example."""
    cases = ((~Ball([0.0, 0.0], 1.0), ~Ball([0.0, 0.0], 1.5), -1e3, 1e3),
             (Box([0.0, 0.0], [10.0, 10.0]), Ball([5.0, 5.0], 7.06), 0.0, 10.0))
    for inner, outer, lo, hi in cases:
        gen = torch.Generator().manual_seed(0)
        x = lo + torch.rand(20000, 2, generator=gen, dtype=torch.float64) * (hi - lo)
        assert not (inner.contains(x) & ~outer.contains(x)).any()
        v = sample_containment(inner, outer, 20000, torch.Generator().manual_seed(0), 1e3)
        assert not v.holds and "boundary" in v.detail, v
        assert_counterexample(v, inner, outer)


def test_sampling_searches_near_the_boundary_where_no_exact_method_applies():
    # a box minus a hole (not convex) against a ball that misses the box's corners by 0.011
    inner = Box([0.0, 0.0], [10.0, 10.0]) & ~Ball([5.0, 5.0], 1.0)
    outer = Ball([5.0, 5.0], 7.06)
    v = check_containment(inner, outer)
    assert not v.holds and v.method == "sampling" and "boundary" in v.detail, v
    assert_counterexample(v, inner, outer)


# ---------------------------------------------------------------------- balls and boxes
def test_ball_inside_box_and_ball_inside_ball_are_decided_exactly():
    cases = [
        (Ball([5, 5], 1), Box([0, 0], [10, 10]), True),
        (Ball([5, 5], 5), Box([0, 0], [10, 10]), True),     # tangent: the open ball fits
        (Ball([5, 5], 5.001), Box([0, 0], [10, 10]), False),
        (Ball([0, 0], 1), Ball([0.2, 0], 1.3), True),
        (Ball([0, 0], 1), Ball([0.3, 0], 1.3), True),       # internally tangent
        (Ball([0, 0], 1), Ball([0.31, 0], 1.3), False),
        (Ball([0, 0], 1), ~Ball([3, 0], 2), True),          # externally tangent: disjoint
        (Ball([0, 0], 1), ~Ball([2.9, 0], 2), False),
        (Ball([5, 5], 0.0), Box([0, 0], [1, 1]), True),     # radius 0: empty
    ]
    for inner, outer, expected in cases:
        v = check_containment(inner, outer)
        assert v.holds == expected and v.method == "geometry", (inner, outer, v)
        if not expected:
            assert_counterexample(v, inner, outer)


def test_dims_a_region_leaves_free_are_unbounded():
    # the ball over dims (0, 1) says nothing about dim 2, which the box bounds
    assert not check_containment(Ball([0, 0], 1), Box([-2, -2, -2], [2, 2, 2])).holds
    # a 3-d box projects onto the 2-d ball's dims: its farthest corner there decides
    v = check_containment(Box([0, 0, 50], [1, 1, 60]), Ball([0.5, 0.5], 0.75))
    assert v.holds and v.method == "geometry"
    # a ball over (0, 1) inside a ball over (1,): its projection is an interval
    assert check_containment(Ball([0, 0], 1), Ball([0.0], 1.0, [1])).holds
    assert not check_containment(Ball([0.0], 1.0, [1]), Ball([0, 0], 5)).holds


def test_polytope_inside_ball_by_its_vertices():
    triangle = Polytope(((1, 1), (-1, 0), (0, -1)), (1, 0, 0))  # vertices (0,0) (1,0) (0,1)
    v = check_containment(triangle, Ball([0, 0], 1.0))
    assert v.holds and v.status == "proved" and "3 vertices" in v.detail
    v = check_containment(triangle, Ball([0, 0], 0.99))
    assert not v.holds and v.method == "geometry"
    assert_counterexample(v, triangle, Ball([0, 0], 0.99))
    # unbounded in a dim the ball bounds: refuted with a far state
    half = Polytope(((1, 0),), (0,))
    v = check_containment(half, Ball([0, 0], 3.0))
    assert not v.holds and "unbounded" in v.detail
    assert_counterexample(v, half, Ball([0, 0], 3.0))
    # no interior: vacuous
    flat = Polytope(((1, 0), (-1, 0)), (0, 0))
    assert check_containment(flat & Box([0, 0], [1, 1]), Ball([9, 9], 0.1)).holds


def test_complements_need_convex_operands_with_an_interior():
    a, b = Box([0, 0], [2, 2]), Box([0.5, 0.5], [1, 1])
    assert check_containment(~a, ~b).status == "proved"
    v = check_containment(~b, ~a)
    assert v.status == "refuted" and v.method == "geometry"
    assert_counterexample(v, ~b, ~a)
    # a ball of radius 0 is empty but its robustness is 0 at its centre: no reversal rule
    point = Ball([5, 5], 0.0)
    assert check_containment(~a, ~point).method == "sampling"


def test_box_inside_the_outside_of_a_box_is_an_lp():
    assert check_containment(Box([0, 0], [1, 1]), ~Box([1, 0], [2, 1])).status == "proved"
    v = check_containment(Box([0, 0], [1, 1]), ~Box([0.5, 0.5], [3, 3]))
    assert v.status == "refuted" and v.method == "lp"
    assert_counterexample(v, Box([0, 0], [1, 1]), ~Box([0.5, 0.5], [3, 3]))


def test_verdicts_say_proved_or_sampled_in_json():
    d = check_containment(Box([0, 0], [1, 1]), Ball([0.5, 0.5], 1.0)).to_dict()
    assert d["status"] == "proved" and d["holds"]
    d = check_containment(Box([0, 0], [1, 1]), ~Ball([3, 3], 1.0), samples=2000).to_dict()
    assert d["status"] == "sampled" and d["holds"] and d["samples"] > 0


# ---------------------------------------------------------------------- properties
balls = st.builds(lambda x, y, r: Ball([x, y], r), st.floats(0, 4), st.floats(0, 4),
                  st.floats(0.2, 3))


def _corner_distance(box: Box, ball: Ball) -> float:
    """The largest distance from the ball's centre to any of the box's corners."""
    return max(math.dist(corner, ball.centre)
               for corner in itertools.product(*zip(box.lo, box.hi)))


@given(boxes(), balls)
def test_box_in_ball_agrees_with_every_corner(box, ball):
    v = check_containment(box, ball)
    assert v.method == "geometry"
    far = _corner_distance(box, ball)
    if far < ball.radius - 1e-7:
        assert v.holds
    elif far > ball.radius + 1e-7:
        assert not v.holds
        assert_counterexample(v, box, ball)


@given(balls, boxes())
def test_ball_in_box_agrees_with_its_extremes(ball, box):
    v = check_containment(ball, box)
    assert v.method == "geometry"
    slack = min(min(c - r - lo, hi - c - r) for c, r, lo, hi in
                zip(ball.centre, (ball.radius,) * 2, box.lo, box.hi))
    if abs(slack) > 1e-7:
        assert v.holds == (slack > 0)
    if not v.holds:
        assert_counterexample(v, ball, box)


@given(balls, balls)
def test_complements_of_balls_reverse_the_inclusion(a, b):
    forward, reverse = check_containment(~a, ~b), check_containment(b, a)
    assert forward.exact and forward.holds == reverse.holds
    if not forward.holds and forward.counterexample is not None:
        assert_counterexample(forward, ~a, ~b)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), balls)
def test_hull_in_ball_never_contradicts_its_samples(seed, ball):
    g = torch.Generator().manual_seed(seed)
    pts = torch.rand(12, 2, generator=g, dtype=torch.float64) * 3 + 0.5
    hull = convex_hull(pts, margin=1e-3)
    v = check_containment(hull, ball)
    assert v.method == "geometry"
    inside = hull.sample(2000, g, dtype=torch.float64)
    if v.holds:
        assert ball.contains(inside).all()
    else:
        assert_counterexample(v, hull, ball)
        np.testing.assert_array_less(0, hull.vertices().shape[0])


@pytest.mark.parametrize("inner, outer", [
    (Box([0, 0], [1, 1]), Ball([0.5, 0.5], 0.72)),
    (Ball([0.5, 0.5], 0.5), Box([0, 0], [1, 1])),
    (~Box([0, 0], [2, 2]), ~Ball([1, 1], 1.0)),
])
def test_exact_methods_cost_no_samples(inner, outer):
    v = check_containment(inner, outer)
    assert v.holds and v.samples == 0 and v.method in ("geometry", "lp")


def test_polytope_vertices_refuse_unbounded_or_flat_polytopes():
    from autospec.specs.errors import SpecError

    square = Polytope(((1, 0), (-1, 0), (0, 1), (0, -1)), (1, 0, 1, 0))
    assert sorted(map(tuple, np.round(square.vertices(), 9))) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    with pytest.raises(SpecError, match="unbounded"):
        Polytope(((1, 0),), (0,)).vertices()
    with pytest.raises(SpecError, match="no interior"):
        Polytope(((1, 0), (-1, 0), (0, 1), (0, -1)), (0, 0, 1, 0)).vertices()
    assert Box([0, 0], [2, 4]).farthest_corner([0.5, 3.5]).tolist() == [2.0, 0.0]
