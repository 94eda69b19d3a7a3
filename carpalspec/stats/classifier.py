"""A cross-validated classifier's accuracy as a test statistic, with its permutation p-value."""

from __future__ import annotations

import numpy as np

from .result import TestResult, _not_computable


def classifier_test(
    X: np.ndarray, labels, *, n_splits: int = 5, n_permutations: int = 100, seed: int = 0
) -> TestResult:
    """Cross-validated accuracy of a classifier of ``labels`` from ``X``, with a permutation p-value.

    Logistic regression (scikit-learn: liblinear for two groups, lbfgs multinomial for more) on coordinates standardised
    with the training fold's mean and SD, stratified
    ``n_splits``-fold cross-validation (fewer folds when a group is smaller);
    the same is repeated on ``n_permutations`` seeded relabellings, and
    ``p = (b + 1) / (m + 1)`` with ``b`` the relabellings scoring at least the
    observed accuracy (scikit-learn's ``permutation_test_score``, without its
    per-call overhead). ``statistic`` is the mean accuracy over the folds.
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
    solver = "liblinear" if len(names) == 2 else "lbfgs"  # liblinear takes two classes only

    def accuracy(y):
        cv = StratifiedKFold(folds, shuffle=True, random_state=seed)
        scores = []
        for train, test in cv.split(X, y):
            centre, spread = X[train].mean(axis=0), X[train].std(axis=0)
            spread[spread == 0] = 1.0  # StandardScaler's rule for constant columns
            model = LogisticRegression(solver=solver).fit((X[train] - centre) / spread, y[train])
            scores.append(np.mean(model.predict((X[test] - centre) / spread) == y[test]))
        return float(np.mean(scores))

    with sklearn.config_context(assume_finite=True, skip_parameter_validation=True):
        observed = accuracy(labels)
        hits = sum(accuracy(rng.permutation(labels)) >= observed for _ in range(n_permutations))
    return TestResult(observed, (hits + 1) / (n_permutations + 1), (folds,), method)
