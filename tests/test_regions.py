import json
import math

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from autospec.specs import (EVERYTHING, NOTHING, Ball, Box, Halfspace, Intersection, Polytope,
                            SpecError, Union, region_from_dict)

from spec_strategies import boxes


def test_box_robustness_is_exact_signed_distance():
    b = Box([0, 0], [2, 2])
    x = torch.tensor([[1.0, 1.0], [0.5, 1.0], [3.0, 3.0], [3.0, 1.0], [-1.0, 1.0]])
    assert torch.allclose(b.robustness(x), torch.tensor([1.0, 0.5, -math.sqrt(2), -1.0, -1.0]))
    assert b.contains(x).tolist() == [True, True, False, False, False]


def test_ball_and_halfspace():
    ball = Ball([0.0, 0.0], 1.0)
    x = torch.tensor([[0.0, 0.0], [2.0, 0.0]])
    assert torch.allclose(ball.robustness(x), torch.tensor([1.0, -1.0]))
    h = Halfspace([0.0, 2.0], 2.0)  # y <= 1, normalised
    assert torch.allclose(h.robustness(torch.tensor([[5.0, 0.0], [0.0, 3.0]])),
                          torch.tensor([1.0, -2.0]))


def test_polytope_inside_exact_outside_lower_bound():
    square = Polytope(((1, 0), (-1, 0), (0, 1), (0, -1)), (1, 1, 1, 1))
    box = Box([-1, -1], [1, 1])
    pts = torch.rand(500, 2, dtype=torch.float64) * 6 - 3
    rp, rb = square.robustness(pts), box.robustness(pts)
    inside = rb > 0
    assert torch.allclose(rp[inside], rb[inside])
    assert torch.all(rp[~inside].abs() <= rb[~inside].abs() + 1e-12)
    assert torch.all((rp > 0) == inside)


def test_boolean_combinations():
    a, b = Box([0, 0], [2, 2]), Box([1, 1], [3, 3])
    x = torch.tensor([[0.5, 0.5], [1.5, 1.5], [2.5, 2.5], [5.0, 5.0]])
    assert (a & b).contains(x).tolist() == [False, True, False, False]
    assert (a | b).contains(x).tolist() == [True, True, True, False]
    assert (a - b).contains(x).tolist() == [True, False, False, False]
    assert (~a).contains(x).tolist() == [False, False, True, True]
    assert torch.equal((a & b).robustness(x), torch.minimum(a.robustness(x), b.robustness(x)))


def test_everything_nothing_simplify():
    a = Box([0], [1])
    assert (a & EVERYTHING) == a and (a | NOTHING) == a
    assert (a & NOTHING) == NOTHING and (a | EVERYTHING) == EVERYTHING
    assert ~~a == a and ~EVERYTHING == NOTHING
    assert torch.isinf(EVERYTHING.robustness(torch.zeros(3, 2))).all()


def test_dims_select_coordinates():
    b = Box([5.0], [6.0], box_dims=(2,))
    x = torch.tensor([[0.0, 0.0, 5.5], [0.0, 0.0, 1.0]])
    assert b.contains(x).tolist() == [True, False]
    with pytest.raises(SpecError, match="only 2 dimension"):
        b.robustness(torch.zeros(4, 2))
    assert (Box([0, 0], [1, 1]) & b).dims == (0, 1, 2)


def test_sample_inside_and_reproducible():
    r = Box([0, 0], [4, 4]) - Ball([2, 2], 1.0)
    s1 = r.sample(300, torch.Generator().manual_seed(3))
    s2 = r.sample(300, torch.Generator().manual_seed(3))
    assert s1.shape == (300, 2) and torch.equal(s1, s2)
    assert r.contains(s1).all()


def test_sample_errors_are_clear():
    with pytest.raises(SpecError, match="unbounded"):
        (~Box([0, 0], [1, 1])).sample(5, torch.Generator())
    thin = Box([0, 0], [1, 1]) & Polytope(((1, -1), (-1, 1)), (1e-7, 1e-7))  # x == y
    with pytest.raises(SpecError, match="too thin"):
        thin.sample(10, torch.Generator(), max_draws=20_000)
    with pytest.raises(SpecError, match="empty"):
        (Box([0, 0], [1, 1]) & Box([2, 2], [3, 3])).sample(3, torch.Generator())


def test_bad_constructor_arguments():
    with pytest.raises(SpecError, match="lo <= hi"):
        Box([1, 0], [0, 1])
    with pytest.raises(SpecError, match="all-zero row"):
        Polytope(((0, 0),), (1,))
    with pytest.raises(SpecError, match="not an identifier"):
        Box([0], [1]).named("2bad")


def test_polytope_bbox_and_chebyshev():
    tri = Polytope(((-1, 0), (0, -1), (1, 1)), (0, 0, 1))
    lo, hi = tri.bounding_box()
    assert np.allclose(lo, [0, 0]) and np.allclose(hi, [1, 1])
    assert 0.2 < tri.chebyshev_radius() < 0.35
    empty = Polytope(((1, 0), (-1, 0)), (0, -1))
    assert empty.chebyshev_radius() < 0


@given(boxes(), boxes(), st.sampled_from(["and", "or", "not", "diff", "named"]))
def test_json_round_trip_is_exact(a, b, op):
    r = {"and": a & b, "or": a | b, "not": ~a, "diff": a - b, "named": a.named("A")}[op]
    back = region_from_dict(json.loads(json.dumps(r.to_dict())))
    assert back == r
    x = torch.rand(50, 2) * 5
    assert torch.equal(back.robustness(x), r.robustness(x))


def test_from_dict_errors_name_the_key():
    with pytest.raises(SpecError, match=r"region.parts\[1\]: missing key 'hi'"):
        region_from_dict({"kind": "and", "parts": [{"kind": "box", "lo": [0], "hi": [1]},
                                                   {"kind": "box", "lo": [0]}]})
    with pytest.raises(SpecError, match="unknown region kind 'blob'"):
        region_from_dict({"kind": "blob"})


def test_union_and_intersection_structure_round_trip():
    a, b, c = Box([0], [1]), Box([2], [3]), Box([4], [5])
    assert isinstance(a & b & c, Intersection) and len((a & b & c).parts) == 3
    assert isinstance(a | b | c, Union) and len((a | b | c).parts) == 3


def test_an_intersection_of_boxes_and_halfspaces_is_one_polytope_and_others_are_not():
    from autospec.specs import Ball, Halfspace
    from autospec.specs.regions import as_polytope

    split = Box([0.0, 0.0], [2.0, 1.0]).named("MID") & Halfspace([1.0], 1.5, dims=[0])
    poly = as_polytope(split)
    assert poly.dims == (0, 1) and len(poly.b) == 5
    x = torch.rand(4000, 2, generator=torch.Generator().manual_seed(0)) * 3 - 0.5
    assert torch.equal(poly.contains(x), split.contains(x))
    assert as_polytope(Box([0.0, 0.0], [1.0, 1.0]) & Ball([0.0, 0.0], 1.0)) is None
    assert as_polytope(EVERYTHING) is None
    outside = split & ~Box([5.0, 5.0], [6.0, 6.0])
    assert as_polytope(outside) is None                      # a complement is not convex
    assert as_polytope(outside, drop_complements=True) == poly    # a superset, for drawings
