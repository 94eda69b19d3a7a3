"""Power and sample size of the group tests, by simulation from an observed GPS table.

Two groups are modelled as multivariate normals with the pooled within-group covariance of the
observed cell (the first ``n_coordinates`` GPS coordinates of one bone and side) and means
apart by a stated effect. Under that normal model the standardised test's power comes from draws
of its statistic alone (:func:`standardized_power`: what Table 1 reports and ``carpalspec power``
gives by default); :func:`power_curve` instead draws whole studies and runs each test on them (permutation
tests on ``n_permutations`` seeded relabellings, the classifier with its own permutations), the
rejection rate at ``alpha`` being the power, with its binomial standard error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .. import stats
from .._repr import summarised

TESTS = ("permutation", "shrinkage_hotelling", "classifier")  # "standardized" too (see _p_value)
TARGET = 0.8


@summarised
@dataclass(frozen=True)
class PowerCurve:
    """Power per test and subjects per group: ``power[test][i]`` at ``sizes[i]``, ``stderr`` its
    binomial standard error; ``needed[test]``: the fewest subjects per group with power >= ``TARGET``
    (among ``sizes`` for simulated studies, any n under the normal model; None when none reaches it);
    ``distance``: the Mahalanobis distance simulated."""

    sizes: tuple
    power: dict
    stderr: dict
    needed: dict
    distance: float
    n_coordinates: int
    simulations: int


def cell_model(X: np.ndarray, Y: np.ndarray):
    """``(delta, covariance)``: the observed mean difference and pooled within-group covariance."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    centred = np.vstack([X - X.mean(axis=0), Y - Y.mean(axis=0)])
    return X.mean(axis=0) - Y.mean(axis=0), centred.T @ centred / (len(centred) - 2)


def mahalanobis(delta: np.ndarray, covariance: np.ndarray) -> float:
    return float(np.sqrt(delta @ np.linalg.lstsq(covariance, delta, rcond=None)[0]))


def power_curve(
    delta: np.ndarray,
    covariance: np.ndarray,
    sizes,
    *,
    tests=TESTS,
    simulations: int = 200,
    n_permutations: int = 199,
    classifier_permutations: int = 19,
    alpha: float = 0.05,
    seed: int = 0,
    on_size=None,
) -> PowerCurve:
    """Simulated power of ``tests`` at each number of subjects per group in ``sizes`` (seeded:
    the same draws for every test). ``on_size(n)`` is called before each size (progress)."""
    delta, covariance = np.asarray(delta, float), np.asarray(covariance, float)
    p = len(delta)
    root = _root(covariance)  # a covariance of rank < p (more coordinates than subjects) still draws
    rng = np.random.default_rng(seed)
    power, stderr = {t: [] for t in tests}, {t: [] for t in tests}
    for n in sizes:
        if on_size is not None:
            on_size(n)
        hits = dict.fromkeys(tests, 0)
        for s in range(simulations):
            X = rng.standard_normal((n, p)) @ root.T + delta
            Y = rng.standard_normal((n, p)) @ root.T
            for test in tests:
                hits[test] += _p_value(test, X, Y, n_permutations, classifier_permutations, seed + s) <= alpha
        for test in tests:
            rate = hits[test] / simulations
            power[test].append(rate)
            stderr[test].append(float(np.sqrt(rate * (1 - rate) / simulations)))
    needed = {t: next((n for n, pw in zip(sizes, power[t]) if pw >= TARGET), None) for t in tests}
    return PowerCurve(tuple(sizes), power, stderr, needed, mahalanobis(delta, covariance), p, simulations)


def _root(covariance: np.ndarray) -> np.ndarray:
    """A square root of a covariance (of any rank: through eigh)."""
    w, V = np.linalg.eigh(0.5 * (covariance + covariance.T))
    return V * np.sqrt(np.maximum(w, 0.0))


def attainable_level(n1: int, n2: int, alpha: float, max_exact: int = stats.MAX_EXACT) -> float:
    """The largest level <= ``alpha`` the exact permutation test of two groups of ``n1`` and ``n2``
    can have: with ``M = C(n1 + n2, n1)`` relabellings enumerated its p takes multiples of ``1/M``,
    of ``2/M`` when ``n1 == n2`` (swapping the groups leaves a symmetric statistic, such as the
    standardised one, as it was). Beyond ``max_exact`` relabellings (drawn at random): ``alpha``."""
    M = math.comb(n1 + n2, n1)
    if M > max_exact:
        return alpha
    step = (2.0 if n1 == n2 else 1.0) / M
    return math.floor(alpha / step + 1e-9) * step


def standardized_power(
    delta: np.ndarray, covariance: np.ndarray, sizes, *, simulations: int = 4000, alpha: float = 0.05, seed: int = 0
) -> np.ndarray:
    """Power of the standardised permutation test (the sum over the coordinates of the squared
    pooled two-sample t) for two groups of ``n`` subjects each, for every ``n`` in ``sizes``, under
    the normal model (:func:`_standardized_draws`), at the level the exact test attains
    (:func:`attainable_level`): the statistic's null quantile comes from draws of its own, so its
    rejection rate at ``delta = 0`` is that level to Monte-Carlo error. No data are drawn and no
    relabellings run, so the cost does not grow with ``n``. Measured against the exact permutation
    test run on 400 simulated studies each (5 correlated coordinates shifted by 0.8 SD): 0.177 /
    0.17, 0.42 / 0.39, 0.55 / 0.57 at 4, 5, 6 per group.
    ``simulations`` = 4000: a standard error of 0.6% at 80%."""
    draws = _shared_draws(covariance, simulations, seed)
    g = np.asarray(delta, float) / np.sqrt(np.maximum(np.diag(covariance), 1e-300))
    return np.array([draws(int(n), g, alpha) for n in sizes])


def _shared_draws(covariance, simulations: int, seed: int):
    """:func:`_standardized_draws`, made once for the calls on one covariance (Table 1 asks the
    power and the subjects needed at two effects of each cell: six calls, one set of draws)."""
    covariance = np.ascontiguousarray(covariance, dtype=float)
    return _cached_draws(covariance.tobytes(), covariance.shape, simulations, seed)


@lru_cache(maxsize=2)
def _cached_draws(data: bytes, shape: tuple, simulations: int, seed: int):
    return _standardized_draws(np.frombuffer(data).reshape(shape), simulations, seed)


def _standardized_draws(covariance: np.ndarray, simulations: int, seed: int):
    """``power(n, g, alpha)`` of the standardised statistic for ``n`` per group and effect ``g`` (in
    within-group SDs), from one set of draws shared by every ``n`` and effect. The statistic does
    not depend on the coordinates' scales: with ``R`` the correlation, ``r`` a root of it, the
    mean difference in SDs is ``g + sqrt(2/n) u``, ``u ~ N(0, R)``, and the pooled variances in
    SDs are ``q_i = |r_i A|^2 / df``, ``A A^T ~ Wishart(df, I)`` (Bartlett: chi roots on the
    diagonal, normals below it), ``df = 2n - 2``, independent of ``u``; the null's draws have
    their own ``u``."""
    covariance = np.asarray(covariance, float)
    sd = np.sqrt(np.maximum(np.diag(covariance), 1e-300))
    r = _root(covariance / np.outer(sd, sd))
    p = len(r)
    rng = np.random.default_rng([seed, 0])
    u0, u = (rng.standard_normal((simulations, p)) @ r.T for _ in range(2))
    rL = r @ np.tril(rng.standard_normal((simulations, p, p)), -1)  # r times Bartlett's normals
    below = np.sum(rL**2, axis=2)
    cross = rL * r[None]  # the (i, k) terms of 2 r_ik D_k (r L)_ik

    # Once per n: the pooled variances (they depend on n alone) and, per level, the null's critical value.
    variances_at: dict = {}
    critical_at: dict = {}

    def variances(n: int) -> np.ndarray:
        if n not in variances_at:
            df, draws = 2 * n - 2, np.random.default_rng([seed, n])
            if df < p:  # a singular Wishart: from its df normal rows
                G = draws.standard_normal((simulations, df, p)) @ r.T
                q = np.sum(G**2, axis=1) / df
            else:
                D = np.sqrt(draws.chisquare(df - np.arange(p), (simulations, p)))
                q = (below + 2 * np.einsum("sik,sk->si", cross, D) + D**2 @ (r**2).T) / df
            variances_at[n] = np.maximum(q, 1e-300)
        return variances_at[n]

    def power(n: int, g: np.ndarray, alpha: float) -> float:
        df, level = 2 * n - 2, attainable_level(n, n, alpha)
        if df < 1:
            return float("nan")
        if level == 0:  # no relabelling gives p <= alpha (3 + 3: p >= 2/20): the test never rejects
            return 0.0
        q = variances(n)
        if (n, alpha) not in critical_at:
            critical_at[n, alpha] = np.quantile(np.sum(u0**2 / q, axis=1), 1.0 - level)
        effect = np.sum((g * np.sqrt(n / 2.0) + u) ** 2 / q, axis=1)
        return float(np.mean(effect > critical_at[n, alpha]))

    return power


N_NEEDED_MAX = 2000  # subjects per group searched for the target power


def subjects_needed(
    delta: np.ndarray,
    covariance: np.ndarray,
    *,
    target: float = TARGET,
    simulations: int = 4000,
    alpha: float = 0.05,
    seed: int = 0,
) -> float:
    """The fewest subjects per group at which :func:`standardized_power` reaches ``target``: doubling
    from 2, then bisection (the power grows with n; the draws are shared by every n); NaN when not
    even ``N_NEEDED_MAX`` does."""
    draws = _shared_draws(covariance, simulations, seed)
    g = np.asarray(delta, float) / np.sqrt(np.maximum(np.diag(covariance), 1e-300))
    lo, hi = 1, 2
    while draws(hi, g, alpha) < target:
        if hi >= N_NEEDED_MAX:
            return float("nan")
        lo, hi = hi, min(2 * hi, N_NEEDED_MAX)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if draws(mid, g, alpha) >= target else (mid, hi)
    return float(hi)


def _p_value(test, X, Y, n_permutations, classifier_permutations, seed) -> float:
    if test == "classifier":
        labels = np.repeat([0, 1], [len(X), len(Y)])
        result = stats.classifier_test(np.vstack([X, Y]), labels, n_permutations=classifier_permutations, seed=seed)
        return 1.0 if result.p_value is None else result.p_value
    statistic = "mean_distance" if test == "permutation" else test  # or standardized, shrinkage_hotelling
    curve = stats.permutation_curve(
        [X, Y], statistic=statistic, n_permutations=n_permutations, seed=seed, max_exact=0, prefixes=False
    )
    p = curve.p_values[-1]
    return 1.0 if np.isnan(p) else float(p)


SIZES = (5, 10, 15, 20, 30, 40, 60)  # subjects per group simulated by default (the current n is added)


@summarised
@dataclass(frozen=True)
class CellPower:
    """The power of one bone and side of a study (:func:`cell_power`).

    Parameters
    ----------
    bone, side : str
    names : tuple of str
        The two groups, in the table's order.
    counts : tuple of int
        Their subjects.
    current : int
        The subjects per group the study has (the smaller group's).
    curve : PowerCurve
        Power per test and subjects per group.
    """

    bone: str
    side: str
    names: tuple
    counts: tuple
    current: int
    curve: PowerCurve

    def table(self):
        """One row per test and size: power, its standard error, the simulated Mahalanobis distance."""
        import pandas as pd

        c = self.curve
        rows = [{"bone": self.bone, "side": self.side, "test": t, "n_per_group": m, "power": pw, "stderr": se,
                 "mahalanobis": c.distance, "n_coordinates": c.n_coordinates, "simulations": c.simulations}
                for t in c.power for m, pw, se in zip(c.sizes, c.power[t], c.stderr[t])]  # fmt: skip
        return pd.DataFrame(rows)


METHODS = ("normal", "permutation")
SIMULATIONS = {"normal": 4000, "permutation": 200}  # Table 1's draws; studies run by permutation


def cell_power(gps, bone: str, side: str, *, n_coordinates: int = 17, effect="pc=0.8", sizes=SIZES,
               method: str = "normal", simulations: int | None = None, alpha: float = 0.05, seed: int = 0,
               on_size=None) -> CellPower:  # fmt: skip
    """The power of the group tests for one bone and side of a study's GPS table, for ``sizes``
    subjects per group and the study's own, at a stated effect.

    The cell's pooled covariance is the nuisance every effect is simulated with.

    Parameters
    ----------
    gps : DataFrame or sequence of dict
        A study's GPS table (``gps.csv``, ``read_study(folder).gps``): columns ``bone``, ``side``,
        ``group``, ``gps_1..``.
    bone, side : str
        The cell (canonical names).
    n_coordinates : int
        The leading GPS coordinates tested (at most those the table has).
    effect : str or float
        ``"pc=X"`` (the default, X = 0.8): X within-group SDs along the cohort's most variable direction
        (the pooled covariance's first eigenvector), a Mahalanobis distance of exactly X; ``"g=X"``:
        every coordinate shifted by X within-group SDs (on correlated coordinates a far larger
        distance: 0.8 on each of the phantom scaphoid's 17 is a distance in the thousands); a number D:
        a Mahalanobis distance D in the observed difference's direction; ``"observed"``: the observed
        difference ("observed power", which chance inflates and which only restates the p; for
        comparison, not for planning). The distance simulated is in the result.
    sizes : sequence of int
        Subjects per group; the study's own is added.
    method : {"normal", "permutation"}
        ``"normal"`` (the default): the standardised test under the normal model, as Table 1's power
        columns (:func:`standardized_power`; the same draws, so the same numbers at the same n,
        effect, ``alpha`` and ``seed``), and the subjects needed for 80% searched beyond ``sizes``
        (:func:`subjects_needed`); milliseconds per size. ``"permutation"``: studies drawn from that
        normal model and each test of :data:`TESTS` run on them by its permutations (minutes).
    simulations : int, optional
        Draws per size: 4000 (normal) and 200 (permutation) by default.
    alpha : float
    seed : int
    on_size : callable, optional
        ``on_size(n)`` before each size (progress of the permutation method).

    Returns
    -------
    CellPower

    Raises
    ------
    ValueError
        For a cell that cannot be simulated (not two groups, fewer than 2 subjects in one, a cell
        that is not a number, a singular pooled covariance), saying why.
    """
    from ..tables import coordinate_count, gps_matrix, records

    rows = [r for r in records(gps) if r["bone"] == bone and r["side"] == side]
    names = tuple(dict.fromkeys(r["group"] for r in rows))
    if len(names) != 2:
        raise ValueError(f"{bone} {side} has {len(names)} groups ({', '.join(names) or 'none'}); power compares two")
    n = min(n_coordinates, coordinate_count(rows))
    try:
        X, Y = (gps_matrix([r for r in rows if r["group"] == g], "gps", n) for g in names)
    except (TypeError, ValueError):
        raise ValueError(f"{bone} {side}: a gps_1..gps_{n} cell is not a number") from None
    if min(len(X), len(Y)) < 2:
        raise ValueError(f"{bone} {side}: each group needs >= 2 subjects, has {len(X)} and {len(Y)}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise ValueError(f"{bone} {side}: a gps_1..gps_{n} cell is empty, NaN or infinite")
    delta, covariance = cell_model(X, Y)
    scale = np.linalg.eigvalsh(covariance)
    if not scale[0] > 1e-12 * max(scale[-1], np.finfo(float).tiny):  # rounding of a rank-deficient covariance
        raise ValueError(
            f"{bone} {side}: the pooled covariance of the {n} coordinates is singular (subjects that repeat one "
            "another, too few of them, or constant coordinates): no power can be simulated from it"
        )
    if isinstance(effect, str) and effect.startswith("g="):
        delta = float(effect[2:]) * np.sqrt(np.diag(covariance))
    elif isinstance(effect, str) and effect.startswith("pc="):
        values, vectors = np.linalg.eigh(covariance)
        delta = float(effect[3:]) * np.sqrt(values[-1]) * vectors[:, -1]
    elif effect != "observed":
        delta = delta * effect / mahalanobis(delta, covariance)
    current = min(len(X), len(Y))
    sizes = tuple(sorted(set(sizes) | {current}))
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    simulations = SIMULATIONS[method] if simulations is None else simulations
    if method == "normal":
        curve = normal_power_curve(delta, covariance, sizes, simulations=simulations, alpha=alpha, seed=seed)
    else:
        curve = power_curve(delta, covariance, sizes, simulations=simulations, alpha=alpha, seed=seed, on_size=on_size)
    return CellPower(bone, side, names, (len(X), len(Y)), current, curve)


def normal_power_curve(delta, covariance, sizes, *, simulations: int = 4000, alpha: float = 0.05, seed: int = 0):
    """The :class:`PowerCurve` of the standardised test under the normal model (the test
    ``"standardized"``): :func:`standardized_power` at each size, and the subjects needed for
    ``TARGET`` by :func:`subjects_needed` (any n, not only those of ``sizes``)."""
    power = standardized_power(delta, covariance, sizes, simulations=simulations, alpha=alpha, seed=seed)
    needed = subjects_needed(delta, covariance, simulations=simulations, alpha=alpha, seed=seed)
    stderr = np.sqrt(power * (1 - power) / simulations)
    return PowerCurve(
        tuple(sizes),
        {"standardized": [float(x) for x in power]},
        {"standardized": [float(x) for x in stderr]},
        {"standardized": None if math.isnan(needed) else int(needed)},
        mahalanobis(delta, covariance),
        len(delta),
        simulations,
    )
