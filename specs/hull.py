"""Convex hulls of state samples as :class:`~autospec.specs.regions.Polytope` regions.

``convex_hull`` never crashes on degenerate input. It removes duplicates, finds the affine
dimension ``r`` of the points (SVD with a relative tolerance) and

* ``r == k`` (full-dimensional): the exact hull from ``scipy.spatial.ConvexHull`` (Qhull);
* ``0 < r < k`` (points on a line/plane): the hull inside that affine subspace, thickened by
  ``thickness`` along each of the ``k - r`` missing directions;
* ``r == 0`` (one distinct point): a cube of half-width ``thickness`` around it.

The fallback taken is written into ``Polytope.note`` so callers (and result files) can say why
a region looks the way it does. ``margin`` pushes every facet outwards, so that the sample points
themselves, which lie on the hull boundary, count as inside (``robustness > 0``).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from .errors import SpecError
from .regions import Polytope, as_dims

__all__ = ["convex_hull"]


def _to_numpy(points: torch.Tensor | np.ndarray | Sequence[Sequence[float]]) -> np.ndarray:
    if isinstance(points, torch.Tensor):
        points = points.detach().cpu().double().numpy()
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise SpecError(f"convex_hull expects points of shape [n, k], got {arr.shape}")
    if arr.shape[0] == 0:
        raise SpecError("convex_hull needs at least one point, got none")
    if not np.all(np.isfinite(arr)):
        raise SpecError("convex_hull got non-finite coordinates")
    return arr


def _full_hull(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Exact H-representation of a full-dimensional point set, or None if Qhull refuses."""
    k = pts.shape[1]
    if k == 1:
        return np.array([[1.0], [-1.0]]), np.array([pts.max(), -pts.min()])
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(pts)
    except (QhullError, ValueError):
        return None
    eq = np.unique(np.round(hull.equations, 12), axis=0)
    return eq[:, :-1], -eq[:, -1]


def convex_hull(points: torch.Tensor | np.ndarray | Sequence[Sequence[float]],
                dims: Sequence[int] | None = None, *, margin: float = 0.0,
                thickness: float = 1e-3, rel_tol: float = 1e-9) -> Polytope:
    """The convex hull of ``points`` ``[n, k]`` as a polytope over ``dims``.

    :param points: the sample, one row per point.
    :param dims: state dims the columns refer to (default ``0..k-1``).
    :param margin: distance by which every facet is pushed outwards (>= 0).
    :param thickness: half-width used along directions the points do not span.
    :param rel_tol: singular values below ``rel_tol * scale`` count as zero.
    """
    if margin < 0 or thickness <= 0:
        raise SpecError(f"convex_hull needs margin >= 0 and thickness > 0, got "
                        f"margin={margin}, thickness={thickness}")
    pts = np.unique(_to_numpy(points), axis=0)
    n, k = pts.shape
    region_dims = as_dims(dims, k)
    centre = pts.mean(axis=0)
    centred = pts - centre
    scale = max(1.0, float(np.abs(pts).max()))
    if n > 1:
        _, s, vt = np.linalg.svd(centred, full_matrices=n < k)
        rank = int(np.sum(s > rel_tol * scale))
    else:
        vt, rank = np.eye(k), 0

    note = ""
    result = _full_hull(pts) if rank == k else None
    if result is not None:
        A, b = result
    else:
        if rank == k:  # Qhull refused a numerically flat set: treat it as one rank lower
            rank = k - 1
        basis, missing = vt[:rank], vt[rank:]
        if rank > 0:
            sub = _full_hull(centred @ basis.T)
            if sub is None:  # still degenerate inside the subspace: fall back to its box
                proj = centred @ basis.T
                sub = (np.vstack([np.eye(rank), -np.eye(rank)]),
                       np.concatenate([proj.max(0), -proj.min(0)]))
            A_sub, b_sub = sub
            A_in = A_sub @ basis
            b_in = b_sub + A_in @ centre
        else:
            A_in, b_in = np.zeros((0, k)), np.zeros(0)
        A_out = np.vstack([missing, -missing])
        b_out = np.concatenate([thickness + missing @ centre, thickness - missing @ centre])
        A, b = np.vstack([A_in, A_out]), np.concatenate([b_in, b_out])
        what = "one distinct point" if rank == 0 else f"a {rank}-dimensional affine set"
        note = (f"degenerate hull: {n} distinct point(s) span {what} in {k}-D; thickened by "
                f"{thickness} along the {k - rank} missing direction(s)")
    norms = np.linalg.norm(A, axis=1)
    A, b = A / norms[:, None], b / norms + margin
    return Polytope(tuple(map(tuple, A)), tuple(b), region_dims, note)
