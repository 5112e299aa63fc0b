"""Hypothesis strategies for regions, specifications and trajectories (shared by tests)."""

from __future__ import annotations

import torch
from hypothesis import strategies as st

from autospec.specs.regions import Ball, Box, Named, Region
from autospec.specs.spec import Achieve, Choose, Ensuring, Seq, Spec

SIZE = 4.0


@st.composite
def boxes(draw, dim: int = 2) -> Box:
    lo = [draw(st.floats(0, SIZE - 0.5)) for _ in range(dim)]
    hi = [l + draw(st.floats(0.3, SIZE)) for l in lo]
    return Box(lo, hi)


def named_pool(draw) -> list[Named]:
    n = draw(st.integers(2, 4))
    regs: list[Region] = []
    for i in range(n):
        if draw(st.booleans()):
            regs.append(draw(boxes()))
        else:
            c = [draw(st.floats(0, SIZE)) for _ in range(2)]
            regs.append(Ball(c, draw(st.floats(0.3, 2.0))))
    return [r.named(f"P{i}") for i, r in enumerate(regs)]


def predicates(pool: list[Named]) -> st.SearchStrategy[Region]:
    leaf = st.sampled_from(pool)
    return st.recursive(leaf, lambda sub: st.one_of(
        st.tuples(sub, sub).map(lambda ab: ab[0] & ab[1]),
        st.tuples(sub, sub).map(lambda ab: ab[0] | ab[1]),
        sub.map(lambda a: ~a)), max_leaves=3)


def specs_over(pool: list[Named], max_leaves: int = 5) -> st.SearchStrategy[Spec]:
    preds = predicates(pool)
    leaf = preds.map(Achieve)
    return st.recursive(leaf, lambda sub: st.one_of(
        st.tuples(sub, preds).map(lambda a: Ensuring(*a)),
        st.tuples(sub, sub).map(lambda a: Seq(*a)),
        st.tuples(sub, sub).map(lambda a: Choose(*a))), max_leaves=max_leaves)


@st.composite
def spec_and_trajectories(draw, max_t: int = 6, batch: int = 6):
    pool = named_pool(draw)
    spec = draw(specs_over(pool))
    T = draw(st.integers(1, max_t))
    seed = draw(st.integers(0, 2**31 - 1))
    g = torch.Generator().manual_seed(seed)
    # random walks through the pool's area, so that regions are entered and left
    start = torch.rand(batch, 1, 2, generator=g) * SIZE
    steps = (torch.rand(batch, T, 2, generator=g) - 0.5) * 2.0
    states = (start + steps.cumsum(1)).clamp(-0.5, SIZE + 0.5)
    lengths = torch.randint(1, T + 1, (batch,), generator=g)
    mask = torch.arange(T)[None, :] < lengths[:, None]
    return spec, states, mask, lengths
