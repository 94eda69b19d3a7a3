"""A cross-validated classifier's accuracy as a test statistic, with its permutation p-value."""

from __future__ import annotations

import numpy as np

from .result import TestResult, _not_computable


def classifier_test(
    X: np.ndarray, labels, *, n_splits: int = 5, n_permutations: int = 100, seed: int = 0
) -> TestResult:
    """Cross-validated accuracy of a classifier of ``labels`` from ``X``, with a permutation p-value.

    Logistic regression (for two groups liblinear's L2-penalised objective, every fold of every
    relabelling fitted at once by Newton's method; for more, scikit-learn's lbfgs multinomial) on
    coordinates standardised with the training fold's mean and SD, stratified ``n_splits``-fold
    cross-validation (fewer folds when a group is smaller); the same is repeated on
    ``n_permutations`` seeded relabellings, and ``p = (b + 1) / (m + 1)`` with ``b`` the
    relabellings scoring at least the observed accuracy (scikit-learn's
    ``permutation_test_score``). ``statistic`` is the mean accuracy over the folds.
    """
    import sklearn
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold

    X, labels = np.asarray(X, float), np.asarray(labels)
    names, sizes = np.unique(labels, return_counts=True)
    folds = int(min(n_splits, sizes.min())) if len(names) else 0
    method = f"logistic regression, {folds}-fold CV, {n_permutations} permutations"
    if len(names) < 2 or folds < 2:
        return _not_computable(method, "needs >= 2 groups of >= 2 subjects")
    rng = np.random.default_rng(seed)
    relabelled = [labels] + [rng.permutation(labels) for _ in range(n_permutations)]
    cv = StratifiedKFold(folds, shuffle=True, random_state=seed)
    splits = [list(cv.split(X, y)) for y in relabelled]  # as scikit-learn's permutation_test_score draws them
    if len(names) == 2:
        scores = _two_group_accuracies(X, relabelled, splits, names)
    else:  # lbfgs multinomial, one fit at a time

        def accuracy(y, folds_of_y):
            scores = []
            for train, test in folds_of_y:
                centre, spread = _standardiser(X[train])
                model = LogisticRegression(solver="lbfgs").fit((X[train] - centre) / spread, y[train])
                scores.append(np.mean(model.predict((X[test] - centre) / spread) == y[test]))
            return float(np.mean(scores))

        with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
            scores = np.array([accuracy(y, f) for y, f in zip(relabelled, splits)])
    observed = float(scores[0])
    hits = int(np.sum(scores[1:] >= observed))
    return TestResult(observed, (hits + 1) / (n_permutations + 1), (folds,), method)


def _standardiser(X: np.ndarray):
    """The training fold's mean and SD per column (a constant column's SD taken as 1, StandardScaler's rule)."""
    centre, spread = X.mean(axis=0), X.std(axis=0)
    spread[spread == 0] = 1.0
    return centre, spread


def _two_group_accuracies(X, relabelled, splits, names) -> np.ndarray:
    """Each labelling's mean accuracy over its folds, every fold of every labelling fitted at once
    (:func:`_logistic_fits`), predicting the second name where the decision value is positive."""
    problems = [(y == names[1], train, test) for y, folds in zip(relabelled, splits) for train, test in folds]
    width = max(len(train) for _, train, _ in problems)
    q = X.shape[1] + 1
    design, target, mask = (
        np.zeros((len(problems), width, q)),
        np.zeros((len(problems), width)),
        np.zeros((len(problems), width)),
    )
    standardisers = []
    for b, (positive, train, _) in enumerate(problems):
        centre, spread = _standardiser(X[train])
        standardisers.append((centre, spread))
        design[b, : len(train), :-1] = (X[train] - centre) / spread
        design[b, : len(train), -1] = 1.0  # the intercept, a column of ones as liblinear has it
        target[b, : len(train)] = np.where(positive[train], 1.0, -1.0)
        mask[b, : len(train)] = 1.0
    w = _logistic_fits(design, target, mask)
    correct = []
    for b, ((positive, _, test), (centre, spread)) in enumerate(zip(problems, standardisers)):
        decision = (X[test] - centre) / spread @ w[b, :-1] + w[b, -1]
        correct.append(np.mean((decision > 0) == positive[test]))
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
        hessian = eye + C * np.einsum("bnq,bn,bnr->bqr", X, mask * s * (1 - s), X)
        step = np.linalg.solve(hessian, gradient[..., None])[..., 0]
        w -= step
        if np.max(np.abs(step)) <= 1e-12 * max(1.0, float(np.max(np.abs(w)))):
            break
    return w


NEWTON_STEPS = 50  # from w = 0 the fits of these small problems settle in 6-10
