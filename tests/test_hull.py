import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from autospec.specs import SpecError, convex_hull


def test_full_dimensional_hull_contains_interior_and_excludes_outside():
    g = torch.Generator().manual_seed(0)
    pts = torch.rand(200, 2, generator=g)
    h = convex_hull(pts, margin=1e-6)
    assert h.note == ""
    assert h.contains(pts.double()).all()
    assert not h.contains(torch.tensor([[1.5, 0.5], [-0.2, 0.5]])).any()


@given(st.integers(1, 3), st.integers(1, 12), st.integers(0, 10_000),
       st.sampled_from(["generic", "line", "point", "dupes"]))
def test_hull_never_crashes_and_covers_its_points(k, n, seed, shape):
    rng = np.random.default_rng(seed)
    if shape == "generic":
        pts = rng.normal(size=(n, k))
    elif shape == "line":
        pts = rng.normal(size=(n, 1)) * rng.normal(size=(1, k)) + rng.normal(size=(1, k))
    elif shape == "point":
        pts = np.repeat(rng.normal(size=(1, k)), n, axis=0)
    else:
        pts = np.repeat(rng.normal(size=(max(1, n // 3), k)), 3, axis=0)
    h = convex_hull(pts, margin=1e-7)
    assert h.contains(torch.as_tensor(pts)).all()
    assert h.chebyshev_radius() > 0  # never an empty region


def test_degenerate_cases_are_explained():
    line = convex_hull([[0, 0], [1, 1], [2, 2]], thickness=0.01)
    assert "1-dimensional" in line.note and "thickened by 0.01" in line.note
    assert line.contains(torch.tensor([[1.0, 1.0]])).all()
    assert not line.contains(torch.tensor([[1.0, 1.1]])).any()
    point = convex_hull([[3.0, 4.0]])
    assert "one distinct point" in point.note
    plane = convex_hull([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
    assert "2-dimensional" in plane.note


def test_hull_argument_errors():
    with pytest.raises(SpecError, match="at least one point"):
        convex_hull(np.zeros((0, 2)))
    with pytest.raises(SpecError, match="non-finite"):
        convex_hull([[0.0, float("nan")]])
    with pytest.raises(SpecError, match="margin"):
        convex_hull([[0.0, 0.0]], margin=-1)


def test_margin_pushes_facets_out():
    sq = [[0, 0], [1, 0], [0, 1], [1, 1]]
    corner = torch.tensor([[1.0, 1.0]])
    assert not convex_hull(sq).contains(corner).any()
    assert convex_hull(sq, margin=1e-3).contains(corner).all()
