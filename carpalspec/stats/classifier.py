"""A cross-validated classifier's accuracy as a test statistic, with its permutation p-value."""

from __future__ import annotations

import numpy as np

from .result import TestResult, _not_computable


def classifier_test(
    X: np.ndarray, labels, *, n_splits: int = 5, n_permutations: int = 100, seed: int = 0
) -> TestResult:
    """Cross-validated accuracy of a classifier of ``labels`` from ``X``, with a permutation p-value.

    Logistic regression (scikit-learn's objectives: for two groups liblinear's, for more lbfgs's
    multinomial; every fold of every relabelling fitted at once by Newton's method, to the exact
    optimum where scikit-learn stops at a tolerance: the same predictions, tested) on coordinates
    standardised with the training fold's mean and SD, stratified ``n_splits``-fold
    cross-validation (fewer folds when a group is smaller); the same is repeated on
    ``n_permutations`` seeded relabellings, and ``p = (b + 1) / (m + 1)`` with ``b`` the
    relabellings scoring at least the observed accuracy (scikit-learn's ``permutation_test_score``).

    Parameters
    ----------
    X : (n, p) float array
    labels : (n,) array
        The group of each subject.
    n_splits : int
        Folds (at most the smallest group's size).
    n_permutations : int
        Random relabellings when they are not all enumerated.
    seed : int
        Of the random relabellings (the same for every test of a cell given the same arguments).

    Returns
    -------
    TestResult
        ``statistic``: the mean accuracy over the folds.
    """
    X, labels = np.asarray(X, float), np.asarray(labels)
    names, sizes = np.unique(labels, return_counts=True)
    folds = int(min(n_splits, sizes.min())) if len(names) else 0
    method = f"logistic regression, {folds}-fold CV, {n_permutations} permutations"
    if len(names) < 2 or folds < 2:
        return _not_computable(method, "needs >= 2 groups of >= 2 subjects")
    rng = np.random.default_rng(seed)
    relabelled = [labels] + [rng.permutation(labels) for _ in range(n_permutations)]
    splits = [stratified_folds(y, folds, seed) for y in relabelled]
    scores = _accuracies(X, relabelled, splits, names)
    observed = float(scores[0])
    hits = int(np.sum(scores[1:] >= observed))
    return TestResult(observed, (hits + 1) / (n_permutations + 1), (folds,), method)


def stratified_folds(labels, n_splits: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(train, test)`` index pairs of scikit-learn's ``StratifiedKFold(n_splits, shuffle=True,
    random_state=seed)`` (its algorithm, tested equal; without its per-call validation, which
    cost more than the fits): each class's members dealt to the folds round robin over the
    sorted labels, the fold numbers of each class shuffled by ``RandomState(seed)``."""
    labels = np.asarray(labels)
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    encoded = np.unique(first, return_inverse=True)[1][inverse]  # classes in order of appearance
    order = np.sort(encoded)
    allocation = np.array([np.bincount(order[i::n_splits], minlength=len(first)) for i in range(n_splits)])
    rng = np.random.RandomState(seed)
    test_folds = np.empty(len(labels), dtype=int)
    for k in range(len(first)):
        folds_of_class = np.arange(n_splits).repeat(allocation[:, k])
        rng.shuffle(folds_of_class)
        test_folds[encoded == k] = folds_of_class
    return [(np.flatnonzero(test_folds != i), np.flatnonzero(test_folds == i)) for i in range(n_splits)]


def _standardiser(X: np.ndarray):
    """The training fold's mean and SD per column (a constant column's SD taken as 1, StandardScaler's rule)."""
    centre, spread = X.mean(axis=0), X.std(axis=0)
    spread[spread == 0] = 1.0
    return centre, spread


def _accuracies(X, relabelled, splits, names) -> np.ndarray:
    """Each labelling's mean accuracy over its folds, every fold of every labelling fitted at once:
    two groups by :func:`_logistic_fits` (the second name where the decision value is positive),
    more by :func:`_multinomial_fits` (the name of the largest score)."""
    problems = [(y, train, test) for y, folds in zip(relabelled, splits) for train, test in folds]
    width = max(len(train) for _, train, _ in problems)
    q = X.shape[1] + 1
    design, mask = np.zeros((len(problems), width, q)), np.zeros((len(problems), width))
    classes = np.zeros((len(problems), width), dtype=int)
    standardisers = []
    for b, (y, train, _) in enumerate(problems):
        centre, spread = _standardiser(X[train])
        standardisers.append((centre, spread))
        design[b, : len(train), :-1] = (X[train] - centre) / spread
        design[b, : len(train), -1] = 1.0  # the intercept, a column of ones
        classes[b, : len(train)] = np.searchsorted(names, y[train])
        mask[b, : len(train)] = 1.0
    if len(names) == 2:
        w = _logistic_fits(design, np.where(classes == 1, 1.0, -1.0), mask)[:, :, None] * [-0.5, 0.5]
    else:
        w = _multinomial_fits(design, classes, mask, len(names))
    correct = []
    for b, ((y, _, test), (centre, spread)) in enumerate(zip(problems, standardisers)):
        scores = (X[test] - centre) / spread @ w[b, :-1] + w[b, -1]
        correct.append(np.mean(names[np.argmax(scores, axis=1)] == y[test]))
    return np.array(correct).reshape(len(relabelled), -1).mean(axis=1)


def _logistic_fits(X: np.ndarray, y: np.ndarray, mask: np.ndarray, C: float = 1.0) -> np.ndarray:
    """Many L2-penalised logistic regressions at once: for each problem ``b`` the ``w`` minimising
    ``0.5 |w|^2 + C sum_i mask_i log(1 + exp(-y_i x_i w))`` (liblinear's objective, the intercept a
    column of ``X`` and penalised too), ``X`` (B, n, q), ``y`` in {-1, 1}. Newton's method: the
    objective is strongly convex, and its steps shrink quadratically to rounding (scikit-learn's
    liblinear stops at a tolerance of 1e-4 instead)."""
    from scipy.special import expit

    w = np.zeros(X.shape[::2])
    eye = np.eye(X.shape[2])
    for _ in range(NEWTON_STEPS):
        s = expit(-y * np.einsum("bnq,bq->bn", X, w))  # the loss's derivative in the margin, per row
        gradient = w - C * np.einsum("bnq,bn->bq", X, mask * y * s)
        hessian = eye + C * np.matmul(X.transpose(0, 2, 1) * (mask * s * (1 - s))[:, None, :], X)
        step = np.linalg.solve(hessian, gradient[..., None])[..., 0]
        w -= step
        if np.max(np.abs(step)) <= 1e-12 * max(1.0, float(np.max(np.abs(w)))):
            break
    return w


def _multinomial_fits(X: np.ndarray, classes: np.ndarray, mask: np.ndarray, K: int, C: float = 1.0) -> np.ndarray:
    """Many multinomial logistic regressions at once (scikit-learn's lbfgs objective): for each
    problem the ``W`` (q, K) minimising ``0.5 |W without its intercept row|^2 - C sum_i mask_i log
    softmax(x_i W)_{class_i}``, the intercept the last column of ``X``. Newton's method."""
    B, n, q = X.shape
    W = np.zeros((B, q, K))
    onehot = (classes[..., None] == np.arange(K)) * mask[..., None]
    # Parameters class by class; the intercepts unpenalised but for their sum, the one direction no
    # softmax sees: (sum of intercepts)^2 / 2 pins it at 0 and moves no other optimum.
    intercept = np.tile(np.r_[np.zeros(q - 1), 1.0], K)
    penalty = np.kron(np.eye(K), np.diag(np.r_[np.ones(q - 1), 0.0])) + np.outer(intercept, intercept)
    outer = (X[..., :, None] * X[..., None, :]).reshape(B, n, q * q)  # each row's x x^T
    for _ in range(NEWTON_STEPS):
        scores = np.matmul(X, W)
        scores -= scores.max(axis=2, keepdims=True)
        P = np.exp(scores)
        P /= P.sum(axis=2, keepdims=True)
        residual = (P * mask[..., None]) - onehot  # the loss's derivative in the scores
        penalised = W.copy()
        penalised[:, -1] = W[:, -1].sum(axis=1, keepdims=True)
        gradient = (penalised + C * np.matmul(X.transpose(0, 2, 1), residual)).transpose(0, 2, 1).reshape(B, K * q)
        weight = mask[..., None, None] * (np.eye(K) * P[..., None] - P[..., :, None] * P[..., None, :])  # (B, n, K, K)
        blocks = np.matmul(weight.reshape(B, n, K * K).transpose(0, 2, 1), outer).reshape(B, K, K, q, q)
        hessian = C * blocks.transpose(0, 1, 3, 2, 4).reshape(B, K * q, K * q) + penalty
        step = np.linalg.solve(hessian, gradient[..., None])[..., 0].reshape(B, K, q).transpose(0, 2, 1)
        W -= step
        if np.max(np.abs(step)) <= 1e-12 * max(1.0, float(np.max(np.abs(W)))):
            break
    return W


NEWTON_STEPS = 50  # from w = 0 the fits of these small problems settle in 6-10
