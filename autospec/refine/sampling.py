"""Sampling for the inclusions no exact method decides (see
:mod:`autospec.refine.containment`).

Half of the points are uniform in a box around ``inner``; the other half come in rounds of
shrinking Gaussian steps from the points of ``inner`` nearest the boundary of ``outer``, where
counter-examples hide (a box's corners outside a ball, a thin shell between two spheres).
A pass is evidence, not proof; a counter-example is a real state and refutes the inclusion.
"""

from __future__ import annotations

import numpy as np
import torch

from autospec.specs.regions import Region

from .records import ContainmentVerdict

__all__ = ["sample_containment"]


def _sampling_box(inner: Region, outer: Region, dims: list[int],
                  extent: float) -> tuple[np.ndarray, np.ndarray]:
    pos = {d: i for i, d in enumerate(dims)}
    lo, hi = np.full(len(dims), -np.inf), np.full(len(dims), np.inf)
    for region, fill in ((inner, True), (outer, False)):
        rlo, rhi = region.bounding_box()
        for j, d in enumerate(region.dims):
            i = pos[d]
            if fill:
                lo[i], hi[i] = rlo[j], rhi[j]
            else:  # close unbounded sides of inner with outer's box, slightly enlarged
                pad = 0.1 * (rhi[j] - rlo[j]) + 1.0 if np.isfinite(rhi[j] - rlo[j]) else 0.0
                if not np.isfinite(lo[i]) and np.isfinite(rlo[j]):
                    lo[i] = rlo[j] - pad
                if not np.isfinite(hi[i]) and np.isfinite(rhi[j]):
                    hi[i] = rhi[j] + pad
    return np.where(np.isfinite(lo), lo, -extent), np.where(np.isfinite(hi), hi, extent)


def sample_containment(inner: Region, outer: Region, samples: int,
                       generator: torch.Generator | None, extent: float) -> ContainmentVerdict:
    """Look for a state of ``inner`` outside ``outer`` among ``samples`` points (default
    generator: seeded with 0); ``extent`` closes the sides of the box neither region bounds."""
    dims = sorted(set(inner.dims) | set(outer.dims))
    if not dims:  # both constant regions, e.g. EVERYTHING vs NOTHING
        x = torch.zeros(1, 1, dtype=torch.float64)
        ok = bool(outer.contains(x).all()) or not bool(inner.contains(x).any())
        return ContainmentVerdict(ok, "sampling", "constant regions compared on one state",
                                  None if ok else (0.0,), 1)
    lo, hi = _sampling_box(inner, outer, dims, extent)
    if np.any(hi < lo):
        return ContainmentVerdict(True, "sampling", "inner's bounding box is empty, so inner "
                                  "is empty", None, 0)
    gen = generator if generator is not None else torch.Generator().manual_seed(0)
    width = max(dims) + 1
    idx = torch.tensor(dims, dtype=torch.long)
    lo_t, span = torch.as_tensor(lo), torch.as_tensor(hi - lo)

    def full(pts: torch.Tensor) -> torch.Tensor:
        out = torch.zeros(pts.shape[0], width, dtype=torch.float64)
        out[:, idx] = pts
        return out

    def found(x: torch.Tensor, how: str, tested: int) -> ContainmentVerdict:
        return ContainmentVerdict(False, "sampling", f"counter-example found {how} in the box "
                                  f"lo={lo.tolist()} hi={hi.tolist()}",
                                  tuple(float(v) for v in x), tested)

    uniform = max(1, samples // 2)
    tested, drawn = 0, 0
    keep: torch.Tensor | None = None  # inner points closest to outer's boundary
    while drawn < uniform:
        m = min(uniform - drawn, 65536)
        pts = full(lo_t + torch.rand(m, len(dims), generator=gen, dtype=torch.float64) * span)
        inside = inner.contains(pts)
        rob = outer.robustness(pts)
        tested += int(inside.sum())
        drawn += m
        bad = inside & ~(rob > 0)
        if bool(bad.any()):
            return found(pts[bad.nonzero()[0, 0]], f"among {drawn} uniform points", tested)
        cand = pts[inside]
        keep = cand if keep is None else torch.cat([keep, cand])
        if keep.shape[0] > 256:
            keep = keep[outer.robustness(keep).argsort()[:256]]
    # boundary rounds: Gaussian steps of shrinking size from the inner points nearest outer's
    # boundary, keeping the steps that stay in inner and move towards (or past) that boundary
    rounds, per_round = 12, max(1, (samples - uniform) // 12)
    sigma = float(np.max(hi - lo)) * 0.1
    if keep is not None and keep.shape[0]:
        for _ in range(rounds):
            parents = keep[torch.randint(keep.shape[0], (per_round,), generator=gen)]
            steps = torch.randn(per_round, len(dims), generator=gen, dtype=torch.float64)
            pts = parents.clone()
            pts[:, idx] += steps * sigma
            inside = inner.contains(pts)
            drawn += per_round
            tested += int(inside.sum())
            bad = inside & ~outer.contains(pts)
            if bool(bad.any()):
                return found(pts[bad.nonzero()[0, 0]], f"near the boundary of outer after "
                             f"{drawn} points", tested)
            pool = torch.cat([keep, pts[inside]])
            keep = pool[outer.robustness(pool).argsort()[:256]]
            sigma *= 0.5
    note = "" if tested else " (none of them fell inside inner: inconclusive, inner may be " \
                             "empty or very thin)"
    return ContainmentVerdict(True, "sampling", f"no counter-example: {tested} of {drawn} points "
                              f"(uniform in the box lo={lo.tolist()} hi={hi.tolist()}, then "
                              f"{rounds} rounds near outer's boundary) were in inner, all also "
                              f"in outer{note}", None, tested)
