"""The interval beside the max-T coordinate covers although the coordinate was picked for its largest
|t| (issue #25, 4): intervals simultaneous over the coordinates (the max-T null's 95th percentile as
the level, each inverted through the noncentral t). Once a fixed-coordinate 95% interval stood there:
72.5% coverage under the null, 77% under a uniform effect."""

import numpy as np
import pytest

from carpalspec import stats

REPLICATES = 1000  # the coverage's standard error at 95%: 0.69%; 94% is 1.45 SE below nominal
N, P = 8, 6  # 8 + 8: all 12,870 relabellings, exact and fast (10 + 10 enumerates 184,756)
CORRELATION = 0.6 ** np.abs(np.subtract.outer(np.arange(P), np.arange(P)))  # correlated, as GPS are


def coverage(g_true: float, simultaneous: bool, replicates: int = REPLICATES) -> float:
    rng = np.random.default_rng(4)
    root = np.linalg.cholesky(CORRELATION)
    covered = 0
    for r in range(replicates):
        X = rng.standard_normal((N, P)) @ root.T + g_true  # every coordinate shifted by g SDs
        Y = rng.standard_normal((N, P)) @ root.T
        sel = stats.selection_adjusted(X, Y, seed=r, prefixes=False)  # exact: every relabelling
        j = int(np.nanargmin(sel.max_t_p))  # the coordinate Table 1 reports
        if simultaneous:
            _, low, high = stats.simultaneous_hedges_g_intervals(X[:, [j]], Y[:, [j]], sel.max_abs_g_null95)
        else:
            _, low, high = stats.hedges_g_interval(X[:, [j]], Y[:, [j]])
        covered += low[0] <= g_true <= high[0]
    return covered / replicates


@pytest.mark.parametrize("g_true", [0.0, 0.8])
def test_the_selected_coordinates_interval_covers(g_true):
    covered = coverage(g_true, simultaneous=True)
    assert covered >= 0.94, covered  # measured 0.954 (null) and 0.967 (g = 0.8)


def test_a_fixed_coordinate_interval_beside_the_max_does_not():
    """What the simultaneous interval replaces: under the null it misses far more than 5%."""
    assert coverage(0.0, simultaneous=False, replicates=300) < 0.85  # measured 0.78: 300 suffice
