"""Count-based exploration bonus: cell keys, counts across batches, the bonus formula."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from autospec.trainers.novelty import VisitCounts


def test_bonus_is_coef_over_sqrt_of_visits_so_far() -> None:
    counts = VisitCounts(cell=1.0, coef=0.5)
    first = counts.update(torch.tensor([[0.2, 0.3], [0.9, 0.1], [5.5, 5.5]]))
    # the first two share cell (0, 0): 2 visits each; (5, 5) was visited once
    assert first.tolist() == pytest.approx([0.5 / math.sqrt(2)] * 2 + [0.5])
    again = counts.update(torch.tensor([[0.5, 0.5], [-0.5, 0.5]]))
    assert again.tolist() == pytest.approx([0.5 / math.sqrt(3), 0.5])  # (-1, 0) is new
    assert counts.cells_visited == 3 and counts.counts.sum().item() == 5


def test_batches_of_any_shape_and_dimension() -> None:
    counts = VisitCounts(cell=2.0, coef=1.0)
    bonus = counts.update(torch.rand(4, 7, 3) * 10)
    assert bonus.shape == (4, 7) and bonus.dtype == torch.float32
    assert (bonus > 0).all() and (bonus <= 1).all()
    assert counts.update(torch.zeros(0, 3)).shape == (0,)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=1, max_size=40),
       st.floats(0.3, 4.0))
def test_counts_match_a_direct_count_and_do_not_depend_on_batching(points, cell) -> None:
    states = torch.tensor(points, dtype=torch.float32)
    whole = VisitCounts(cell, 1.0)
    whole.update(states)
    split = VisitCounts(cell, 1.0)
    for chunk in states.split(3):
        split.update(chunk)
    assert torch.equal(whole.keys, split.keys) and torch.equal(whole.counts, split.counts)
    cells = [tuple(math.floor(float(v) / cell) for v in p) for p in states]
    direct = sorted(cells.count(c) for c in set(cells))
    assert sorted(whole.counts.long().tolist()) == direct


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="cell must be > 0"):
        VisitCounts(0.0, 1.0)
    with pytest.raises(ValueError, match="coef must be >= 0"):
        VisitCounts(1.0, -1.0)
