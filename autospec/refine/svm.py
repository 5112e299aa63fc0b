"""A soft-margin linear SVM written as a cvxpy problem (PastRefine's separator).

Problem (on standardised features ``z = (x - mean) / std``; labels ``y = +1`` for ``X_pos``,
``-1`` for ``X_neg``)::

    minimise    ½‖w‖² + C Σ_i c_i ξ_i
    subject to  y_i (w·z_i + b) >= 1 - ξ_i,   ξ_i >= 0

``c_i`` is the class weight of sample ``i``. ``class_weight="balanced"`` uses scikit-learn's
convention ``n / (2 n_class)``, so each class carries the same total weight whatever the
imbalance (PastRefine typically has a few successes among many failures, or the reverse);
``None`` weighs every sample 1; a pair ``(w_pos, w_neg)`` is used as given. ``C`` has
scikit-learn's ``SVC(kernel="linear")`` meaning.

Solver: Clarabel first — an interior-point conic solver shipped with cvxpy that solves this QP
to high accuracy, deterministically, with no tuning; if it is missing or fails, OSQP (ADMM for
QPs), then SCS (first-order conic). The solver that produced the answer, its status and every
failed attempt are recorded in the :class:`Hyperplane`. Standardisation makes the problem well
conditioned whatever the units of the state; the hyperplane is mapped back to the original
coordinates, where ``w · x + b > 0`` is the positive side.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch

from autospec.specs.errors import SpecError
from autospec.specs.regions import Polytope

__all__ = ["Hyperplane", "SVMError", "fit_linear_svm", "DEFAULT_SOLVERS"]

DEFAULT_SOLVERS: tuple[str, ...] = ("CLARABEL", "OSQP", "SCS")
"""Solvers tried in order (names as in ``cvxpy.installed_solvers()``)."""

_OK = ("optimal", "optimal_inaccurate")


class SVMError(SpecError):
    """The SVM cannot be fitted: one class only, bad input, or every solver failed."""


@dataclass(frozen=True)
class Hyperplane:
    """A separating hyperplane ``w · x + b = 0`` in the ORIGINAL feature coordinates.

    ``w · x + b > 0`` is the positive class's side. ``w`` has unit length (the scale of the SVM
    solution is kept in ``margin``), so ``w · x + b`` is the signed Euclidean distance to the
    plane — except when the SVM found no direction at all (both classes alike): then ``w`` is
    all zeros, and callers must not build a half-space from it.
    """

    w: tuple[float, ...]
    """unit normal pointing to the positive side"""
    b: float
    """offset: the decision value is ``w · x + b``"""
    solver: str
    """the cvxpy solver that produced the answer (e.g. ``"CLARABEL"``)"""
    status: str
    """its status (``"optimal"`` or ``"optimal_inaccurate"``)"""
    margin: float
    """geometric margin ``1 / ‖w_std‖`` in standardised units (half the gap between the
    margin hyperplanes ``w·z + b = ±1``)"""
    n_pos: int
    """positive samples"""
    n_neg: int
    """negative samples"""
    C: float
    """regularisation constant"""
    class_weights: tuple[float, float]
    """``(weight of a positive sample, weight of a negative sample)``"""
    train_accuracy: float
    """fraction of training samples on their own side (strictly)"""
    balanced_accuracy: float
    """mean of the per-class accuracies (robust to imbalance)"""
    pos_recall: float
    """fraction of positive samples on the positive side"""
    neg_recall: float
    """fraction of negative samples on the negative side"""
    n_support: int
    """samples on or inside the margin (``y (w·z + b) <= 1 + 1e-6``)"""
    objective: float
    """optimal objective value"""
    attempts: tuple[str, ...] = field(default=())
    """``"SOLVER: outcome"`` for every solver tried before the one that answered"""

    def decision(self, x: np.ndarray | torch.Tensor) -> np.ndarray:
        """``w · x + b`` for points ``x [m, d]`` (signed distance; > 0 on the positive side)."""
        arr = np.asarray(x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else x,
                         dtype=np.float64)
        return arr @ np.asarray(self.w) + self.b

    def predict(self, x: np.ndarray | torch.Tensor) -> np.ndarray:
        """``True`` where a point is strictly on the positive side."""
        return self.decision(x) > 0

    def positive_side(self, dims: Sequence[int] | None = None) -> Polytope:
        """The open half-space ``{w · x + b > 0}`` over state ``dims`` as a :class:`Polytope`
        (``-w · x <= b``; robustness = distance to the plane, > 0 on the positive side)."""
        return Polytope((tuple(-v for v in self.w),), (self.b,),
                        None if dims is None else tuple(dims),
                        note=f"linear SVM ({self.solver}) positive side")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary."""
        return {"w": list(self.w), "b": self.b, "solver": self.solver, "status": self.status,
                "margin": self.margin, "n_pos": self.n_pos, "n_neg": self.n_neg, "C": self.C,
                "class_weights": list(self.class_weights),
                "train_accuracy": self.train_accuracy,
                "balanced_accuracy": self.balanced_accuracy, "pos_recall": self.pos_recall,
                "neg_recall": self.neg_recall, "n_support": self.n_support,
                "objective": self.objective, "attempts": list(self.attempts)}


def _matrix(x: Any, what: str) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().double().numpy()
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise SVMError(f"fit_linear_svm: {what} must be a [samples, features] matrix, got "
                       f"shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise SVMError(f"fit_linear_svm: {what} has non-finite values")
    return arr


def _weights(class_weight: Any, n_pos: int, n_neg: int) -> tuple[float, float]:
    if class_weight is None:
        return 1.0, 1.0
    if isinstance(class_weight, str):
        if class_weight != "balanced":
            raise SVMError(f"fit_linear_svm: class_weight must be 'balanced', None or a pair "
                           f"(w_pos, w_neg), got {class_weight!r}")
        n = n_pos + n_neg
        return n / (2.0 * n_pos), n / (2.0 * n_neg)
    try:
        wp, wn = (float(v) for v in class_weight)
    except (TypeError, ValueError):
        raise SVMError(f"fit_linear_svm: class_weight must be 'balanced', None or a pair "
                       f"(w_pos, w_neg), got {class_weight!r}") from None
    if not (wp > 0 and wn > 0 and math.isfinite(wp) and math.isfinite(wn)):
        raise SVMError(f"fit_linear_svm: class weights must be positive and finite, got "
                       f"{(wp, wn)}")
    return wp, wn


def fit_linear_svm(X_pos: Any, X_neg: Any, C: float = 1.0,
                   class_weight: str | tuple[float, float] | None = "balanced", *,
                   solvers: Sequence[str] = DEFAULT_SOLVERS,
                   standardize: bool = True) -> Hyperplane:
    """Fit a soft-margin linear SVM separating ``X_pos`` (label +1) from ``X_neg`` (label -1).

    :param X_pos: ``[n_pos, d]`` positive samples (PastRefine: start states of successes).
    :param X_neg: ``[n_neg, d]`` negative samples (start states of failures).
    :param C: hinge-loss weight (> 0); larger fits the training data harder.
    :param class_weight: ``"balanced"`` (default), ``None`` or ``(w_pos, w_neg)``.
    :param solvers: cvxpy solver names tried in order until one returns an optimal status.
    :param standardize: fit on features scaled to zero mean / unit variance (constant
        features keep scale 1).
    :raises SVMError: one class is empty, shapes disagree, values are non-finite, or every
        solver failed (the message lists each attempt).
    """
    import cvxpy as cp

    P, N = _matrix(X_pos, "X_pos"), _matrix(X_neg, "X_neg")
    if P.shape[0] == 0 or N.shape[0] == 0:
        raise SVMError(f"fit_linear_svm needs samples of both classes, got {P.shape[0]} "
                       f"positive and {N.shape[0]} negative")
    if P.shape[1] != N.shape[1]:
        raise SVMError(f"fit_linear_svm: X_pos has {P.shape[1]} features but X_neg has "
                       f"{N.shape[1]}")
    if not (C > 0 and math.isfinite(C)):
        raise SVMError(f"fit_linear_svm: C must be positive and finite, got {C}")
    X = np.vstack([P, N])
    y = np.concatenate([np.ones(len(P)), -np.ones(len(N))])
    wp, wn = _weights(class_weight, len(P), len(N))
    cw = np.where(y > 0, wp, wn)
    mu = X.mean(axis=0) if standardize else np.zeros(X.shape[1])
    sd = X.std(axis=0) if standardize else np.ones(X.shape[1])
    sd = np.where(sd > 1e-12 * max(1.0, float(np.abs(X).max())), sd, 1.0)
    Z = (X - mu) / sd

    n, d = Z.shape
    w, b, xi = cp.Variable(d), cp.Variable(), cp.Variable(n, nonneg=True)
    problem = cp.Problem(cp.Minimize(0.5 * cp.sum_squares(w) + C * (cw @ xi)),
                         [cp.multiply(y, Z @ w + b) >= 1 - xi])
    attempts: list[str] = []
    installed = set(cp.installed_solvers())
    for name in solvers:
        if name not in installed:
            attempts.append(f"{name}: not installed")
            continue
        try:
            problem.solve(solver=name)
        except (cp.error.SolverError, ValueError, ArithmeticError) as e:
            attempts.append(f"{name}: {type(e).__name__}: {e}")
            continue
        if problem.status in _OK and w.value is not None and b.value is not None:
            return _result(np.asarray(w.value, dtype=np.float64), float(b.value), mu, sd, Z, y,
                           name, problem, C, (wp, wn), tuple(attempts), len(P), len(N))
        attempts.append(f"{name}: status {problem.status}")
    raise SVMError("fit_linear_svm: no solver returned a solution (" + "; ".join(attempts) + ")")


def _result(w_std: np.ndarray, b_std: float, mu: np.ndarray, sd: np.ndarray, Z: np.ndarray,
            y: np.ndarray, solver: str, problem: Any, C: float, weights: tuple[float, float],
            attempts: tuple[str, ...], n_pos: int, n_neg: int) -> Hyperplane:
    norm_std = float(np.linalg.norm(w_std))
    # back to original coordinates: w_std · (x - mu) / sd + b_std
    w = w_std / sd
    b = b_std - float(w @ mu)
    norm = float(np.linalg.norm(w))
    if norm > 0:
        w, b = w / norm, b / norm
    else:  # no separating direction at all: ``w`` stays 0 (callers must check)
        w = np.zeros_like(w)
    score = y * (Z @ w_std + b_std)
    correct = score > 0
    pos, neg = y > 0, y < 0
    pos_recall, neg_recall = float(correct[pos].mean()), float(correct[neg].mean())
    return Hyperplane(
        w=tuple(float(v) for v in w), b=float(b), solver=solver, status=str(problem.status),
        margin=1.0 / norm_std if norm_std > 0 else math.inf, n_pos=n_pos, n_neg=n_neg,
        C=float(C), class_weights=weights, train_accuracy=float(correct.mean()),
        balanced_accuracy=0.5 * (pos_recall + neg_recall), pos_recall=pos_recall,
        neg_recall=neg_recall, n_support=int((score <= 1 + 1e-6).sum()),
        objective=float(problem.value), attempts=attempts)
