"""The cvxpy soft-margin linear SVM behind PastRefine."""

import json

import numpy as np
import pytest
import torch

from autospec.refine import SVMError, fit_linear_svm


def blobs(n_pos, n_neg, sep=3.0, seed=0, d=2):
    rng = np.random.default_rng(seed)
    centre = np.zeros(d)
    centre[0] = sep / 2
    return rng.normal(size=(n_pos, d)) + centre, rng.normal(size=(n_neg, d)) - centre


def test_separable_data_is_separated_and_solver_recorded():
    pos, neg = blobs(40, 40, sep=10.0)
    h = fit_linear_svm(pos, neg)
    assert h.solver == "CLARABEL" and h.status == "optimal" and h.attempts == ()
    assert h.train_accuracy == 1.0 and h.balanced_accuracy == 1.0
    assert h.predict(pos).all() and not h.predict(neg).any()
    assert np.linalg.norm(h.w) == pytest.approx(1.0)
    assert h.w[0] > 0.95  # the separating direction is the first axis
    assert h.margin > 0 and 0 < h.n_support < 80
    assert h.class_weights == (1.0, 1.0)  # balanced classes: weight n / (2 n_class) = 1
    json.dumps(h.to_dict())


def test_decision_is_a_signed_distance_and_matches_the_half_space():
    pos, neg = blobs(30, 30, sep=6.0, seed=1)
    h = fit_linear_svm(pos, neg)
    x = np.random.default_rng(2).normal(size=(200, 2)) * 4
    side = h.positive_side([0, 1])
    assert np.array_equal(side.contains(torch.as_tensor(x)).numpy(), h.predict(x))
    rob = side.robustness(torch.as_tensor(x)).numpy()
    assert np.allclose(rob, h.decision(x))


def test_imbalance_is_handled_by_balanced_weights():
    pos, neg = blobs(8, 192, sep=2.0, seed=3)
    balanced = fit_linear_svm(pos, neg, class_weight="balanced")
    plain = fit_linear_svm(pos, neg, class_weight=None)
    assert balanced.class_weights == pytest.approx((200 / 16, 200 / 384))
    assert balanced.pos_recall > plain.pos_recall
    assert balanced.balanced_accuracy >= plain.balanced_accuracy
    assert balanced.pos_recall >= 0.75
    explicit = fit_linear_svm(pos, neg, class_weight=(5.0, 1.0))
    assert explicit.class_weights == (5.0, 1.0)


def test_standardisation_copes_with_different_units():
    pos, neg = blobs(30, 30, sep=8.0, seed=4)
    scale = np.array([1000.0, 0.001])
    h = fit_linear_svm(pos * scale, neg * scale)
    assert h.train_accuracy == 1.0
    assert h.predict(pos * scale).all() and not h.predict(neg * scale).any()


def test_torch_input_and_constant_features():
    pos, neg = blobs(10, 10, sep=8.0, seed=5, d=3)
    pos[:, 2] = neg[:, 2] = 7.0  # a constant feature: no variance, no crash
    h = fit_linear_svm(torch.as_tensor(pos), torch.as_tensor(neg))
    assert h.train_accuracy == 1.0 and abs(h.w[2]) < 1e-6


@pytest.mark.parametrize("solver", ["OSQP", "SCS"])
def test_fallback_solvers(solver):
    pos, neg = blobs(20, 20, sep=8.0, seed=6)
    h = fit_linear_svm(pos, neg, solvers=("NO_SUCH_SOLVER", solver))
    assert h.solver == solver and h.attempts == ("NO_SUCH_SOLVER: not installed",)
    assert h.train_accuracy == 1.0


def test_every_solver_failing_is_an_error():
    pos, neg = blobs(5, 5)
    with pytest.raises(SVMError, match="no solver returned a solution.*NOPE: not installed"):
        fit_linear_svm(pos, neg, solvers=("NOPE",))


@pytest.mark.parametrize("pos, neg, kwargs, match", [
    (np.zeros((0, 2)), np.ones((3, 2)), {}, "both classes"),
    (np.ones((3, 2)), np.zeros((0, 2)), {}, "both classes"),
    (np.ones((3, 2)), np.ones((3, 3)), {}, "features"),
    (np.full((3, 2), np.nan), np.ones((3, 2)), {}, "non-finite"),
    (np.ones((3, 2, 2)), np.ones((3, 2)), {}, "matrix"),
    (np.ones((3, 2)), np.zeros((3, 2)), {"C": 0.0}, "C must be positive"),
    (np.ones((3, 2)), np.zeros((3, 2)), {"class_weight": "weird"}, "class_weight"),
    (np.ones((3, 2)), np.zeros((3, 2)), {"class_weight": (1.0, -1.0)}, "positive"),
])
def test_input_errors(pos, neg, kwargs, match):
    with pytest.raises(SVMError, match=match):
        fit_linear_svm(pos, neg, **kwargs)


def test_overlapping_classes_give_a_soft_margin():
    pos, neg = blobs(50, 50, sep=1.0, seed=7)
    h = fit_linear_svm(pos, neg, C=0.1)
    assert 0.5 < h.train_accuracy < 1.0
    assert h.n_support > 20
    # deterministic: the same data gives the same plane
    h2 = fit_linear_svm(pos, neg, C=0.1)
    assert h2.w == h.w and h2.b == h.b
