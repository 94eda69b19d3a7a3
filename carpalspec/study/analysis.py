"""The population study on a GPS table: group tests per bone and side, left vs right, atlas.

The input is a GPS table: a pandas DataFrame (``pandas.read_csv("gps.csv")``)
or the records :mod:`carpalspec.study.batch` produces, one per mesh with the cohort
columns and ``gps_i`` / ``gps_raw_i``. Every function returns DataFrames with
numeric columns (p-values and statistics as floats, counts as integers). A cell
that cannot be tested (too few subjects, too many coordinates for the subjects)
has NaN p-values and its reason in the ``reason`` column: never a crash, never
a p-value from too few samples.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from .. import stats
from .._repr import summarised
from ..stats.atlas import distance_matrix, shape_atlas
from ..stats.power import cell_model, standardized_power, subjects_needed
from ..tables import coordinate_count, gps_matrix, records, typed
from .cohort import BONES


@summarised
@dataclass(frozen=True)
class StudyOptions:
    """Parameters of the statistics (the paper's choices are the defaults).

    Parameters
    ----------
    n_coordinates : int or "auto"
        GPS coordinates of Table 1 (the paper's section 3.3); ``"auto"``: :func:`auto_coordinates`.
    coordinates_reason : str
        Why ``n_coordinates`` is what it is, when it was chosen.
    equivalence_margin : float, optional
        Of the left/right equivalence tests: a share of each coordinate's mean, fixed in advance;
        None: the bone's segmentation noise when it is given, else 1%.
    primary : {"standardized", "permutation", "shrinkage_hotelling", "hotelling"}
        Table 1's primary test, declared before the data are seen: its p, Holm-adjusted across
        every bone and side, is the study's answer; every other p is secondary.
    covariates : tuple of str
        Demographics columns the group tests are adjusted for (two groups).
    dominance : str, optional
        The column naming each subject's dominant hand: left/right adjusted for it.
    continuous : tuple of str
        Numeric columns whose association with the GPS is tested (``association.csv``).
    n_permutations : int
        Monte Carlo relabellings when exact enumeration is too large.
    local : bool
        The per-vertex maps and mean bones (:mod:`carpalspec.study.local`).
    local_permutations : int
        Relabellings of the per-vertex tests (all when there are fewer).
    prealign : {"axes", "none"}
        Of the correspondences: principal axes, or none (the meshes share a frame).
    statistic : {"mean_distance", "hotelling"}
        Of the two-group permutation test.
    classifier_permutations : int
        Relabellings of the classifier's permutation p.
    alpha : float
        The level of the fewest-coordinates counts and of the equivalence tests.
    seed : int
        Of every random relabelling.
    """

    n_coordinates: int = 17  # coordinates of Table 1 (paper section 3.3); "auto": see auto_coordinates
    coordinates_reason: str = ""  # why n_coordinates is what it is, when it was chosen
    # Of the left/right equivalence tests, a share of each coordinate's mean fixed in advance; None: the
    # bone's segmentation noise when it is given (a difference re-segmenting makes is no difference),
    # else carpalspec.study.left_right.DEFAULT_EQUIVALENCE_MARGIN (1%).
    equivalence_margin: float | None = None
    # Table 1's primary test, declared before the data are seen (a key of PRIMARY_TESTS): its p,
    # Holm-adjusted across every bone and side, is the study's answer; every other p is secondary.
    primary: str = "standardized"
    covariates: tuple = ()  # demographics columns the group tests are adjusted for (two groups)
    dominance: str | None = None  # column naming each subject's dominant hand (left/right): left/right adjusted
    continuous: tuple = ()  # numeric columns whose association with the GPS is tested (association.csv)
    n_permutations: int = 1000  # Monte Carlo relabellings when exact enumeration is too large
    local: bool = False  # the per-vertex maps and mean bones (carpalspec.study.local)
    local_permutations: int = 1000  # relabellings of the per-vertex tests (all when there are fewer)
    prealign: str = "axes"  # of the correspondences: principal axes, or "none" (meshes share a frame)
    statistic: str = "mean_distance"  # of the two-group permutation test, or "hotelling"
    classifier_permutations: int = 100
    alpha: float = 0.05
    seed: int = 0


# The tests that may be declared primary, and their Table 1 column.
PRIMARY_TESTS = {
    "standardized": "standardized_p",  # sum of squared t: each coordinate on its own scale
    "permutation": "permutation_p",  # the paper's (--statistic: mean distance or Hotelling)
    "shrinkage_hotelling": "shrinkage_hotelling_p",
    "hotelling": "manova_p",  # parametric: Hotelling's T^2 (two groups), Wilks (more)
}


def _frame(rows):
    """A DataFrame of ``rows``, every key a column, ``reason`` last."""
    import pandas as pd

    columns = list(dict.fromkeys(k for r in rows for k in r))
    columns = [c for c in columns if c != "reason"] + (["reason"] if "reason" in columns else [])
    return typed(pd.DataFrame(rows, columns=columns))


def _bone_order(bone: str):
    return (BONES.index(bone) if bone in BONES else len(BONES), bone)


def cells(rows) -> dict:
    """Rows grouped by ``(bone, side)``, bones in the vocabulary's order, right before left.

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).

    Returns
    -------
    dict
        ``(bone, side)`` to the list of its rows.
    """
    out = defaultdict(list)
    for r in records(rows):
        out[(r["bone"], r["side"])].append(r)
    return dict(sorted(out.items(), key=lambda kv: (_bone_order(kv[0][0]), kv[0][1] != "right")))


def group_names(rows) -> list[str]:
    """The groups of a GPS table, sorted.

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).

    Returns
    -------
    list of str
    """
    return sorted({r["group"] for r in records(rows)})


def _num(x) -> float:
    """A statistic as a float; NaN where there is none."""
    return np.nan if x is None else float(x)


def _by_group(cell_rows, names):
    return [[r for r in cell_rows if r["group"] == g] for g in names]


def group_comparison(rows, options: StudyOptions = StudyOptions()):
    """Table 1 (and Figure 4): one row per bone and side comparing the groups.

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).
    options : StudyOptions

    Returns
    -------
    DataFrame
        See :func:`group_tests`, which also gives the p-value of every prefix.
    """
    return group_tests(rows, options)[0]


def group_tests(rows, options: StudyOptions = StudyOptions(), *, on_cell=None):
    """Table 1 and the permutation p of every number of leading coordinates.

    For both the normalised and (prefix ``raw_``) the unnormalised GPS: the parametric test on the
    first ``n_coordinates`` (Hotelling T^2 for two groups, whose exact F p-value equals Wilks'
    MANOVA; Wilks' lambda for more), the permutation test on the same coordinates
    (``options.statistic``: the distance between the group means, or Hotelling's T^2; the
    between-group sum of squares for more than two groups), and the fewest leading coordinates
    reaching ``p < alpha`` by each. Then Holm and Benjamini-Hochberg adjusted p-values across the
    bones of each side, the largest Hedges' g, and a cross-validated classifier's accuracy.

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).
    options : StudyOptions
    on_cell : callable, optional
        ``on_cell(bone, side, done, total)`` after each cell (progress).

    Returns
    -------
    table1 : DataFrame
        One row per bone and side comparing the groups.
    curves : DataFrame
        ``bone, side, coordinates, permutation_p, raw_permutation_p``: from the same relabellings
        as Table 1 and Figure 4.
    """
    rows = records(rows)
    names = group_names(rows)
    k_all = coordinate_count(rows)
    n = min(options.n_coordinates, k_all)
    out, curves, groups_present = [], {}, []
    by_cell = cells(rows)
    for done, ((bone, side), cell_rows) in enumerate(by_cell.items(), 1):
        members = _by_group(cell_rows, names)
        present = [m for m in members if m]
        groups_present.append(len(present))
        row = {
            "bone": bone,
            "side": side,
            "groups": " vs ".join(names),
            "n": len(cell_rows),
            **{f"n_{g}": len(m) for g, m in zip(names, members)},
            "n_coordinates": n,
        }
        reasons = []
        for kind, prefix in (("gps", ""), ("gps_raw", "raw_")):
            row.update(_paper_tests(present, kind, prefix, k_all, n, options, reasons, curves, (bone, side)))
        if len(present) == 2 and min(len(m) for m in present) >= 2:
            g = stats.hedges_g(*(gps_matrix(m, "gps", n) for m in present))
            j = int(np.nanargmax(np.abs(g))) if np.any(np.isfinite(g)) else None
            row["max_abs_hedges_g"] = _num(abs(g[j])) if j is not None else np.nan
            row["max_abs_hedges_g_coordinate"] = j + 1 if j is not None else np.nan
            row.update(_defensible(*(gps_matrix(m, "gps", k_all) for m in present), n, options))
            if options.covariates:
                row.update(_adjusted(present, n, options, reasons))
        if len(present) >= 2:
            row.update(_classifier(present, n, options, reasons))
        row["reason"] = "; ".join(reasons)
        out.append(row)
        if on_cell is not None:
            on_cell(bone, side, done, len(by_cell))
    _adjust(out, ("manova_p", "permutation_p", "raw_manova_p", "raw_permutation_p"))
    _primary(out, options.primary, groups_present)
    return _frame(out), _frame(list(curves.values()))


def _primary(out, primary: str, groups_present) -> None:
    """The declared test's p per cell, and Holm across every bone and side: one family, the study.
    The two-group tests (standardised, shrinkage Hotelling) are declared for two groups; a cell of
    more groups (``groups_present``, per cell) takes the paper's permutation test (between-group
    statistic) in their place, and ``primary_test`` says so per cell."""
    tests = [primary if g <= 2 or primary in TESTS_OF_GROUPS else "permutation" for g in groups_present]
    p = np.array([r.get(PRIMARY_TESTS[t], np.nan) for r, t in zip(out, tests)], dtype=float)
    for r, test, value, adjusted in zip(out, tests, p, stats.holm(p)):
        r.update(primary_test=test, primary_p=_num(value), primary_p_holm=_num(adjusted))


TESTS_OF_GROUPS = ("permutation", "hotelling")  # the primary tests that take more than two groups


_PAPER_COLUMNS = ("manova_statistic", "manova_df1", "manova_df2", "manova_p", "permutation_statistic",
                  "permutation_p", "min_coordinates", "smallest_possible_p", "min_coordinates_manova")  # fmt: skip


def _paper_tests(present, kind: str, prefix: str, k_all: int, n: int, options, reasons: list, curves: dict, cell):
    """The paper's tests of one cell on ``kind`` (columns with ``prefix``): the parametric and the
    permutation test on the first ``n`` coordinates, the fewest coordinates reaching alpha by each;
    the cell's p-curve added to ``curves``, its reasons (normalised GPS only) to ``reasons``."""
    groups = [gps_matrix(m, kind, k_all) for m in present]
    if len(groups) < 2:
        if kind == "gps":
            reasons.append(f"only one group ({present[0][0]['group']}) present" if present else "no meshes")
        return {f"{prefix}{c}": np.nan for c in _PAPER_COLUMNS}
    parametric = _parametric(*[g[:, :n] for g in groups])
    statistic = options.statistic if len(groups) == 2 else "between_groups"
    curve = stats.permutation_curve(
        groups, statistic=statistic, seed=options.seed, n_permutations=options.n_permutations
    )
    bone, side = cell
    for j, p in enumerate(curve.p_values, 1):
        curves.setdefault((bone, side, j), {"bone": bone, "side": side, "coordinates": j})[f"{prefix}permutation_p"] = (
            float(p)
        )
    perm = curve.result(n)
    if kind == "gps":
        for reason in (parametric.reason, perm.reason):
            if reason and reason not in reasons:
                reasons.append(reason)
    fewest_manova = stats.min_coordinates(*groups, test=_parametric, alpha=options.alpha)
    return {
        f"{prefix}manova_method": parametric.method,
        f"{prefix}manova_statistic": _num(parametric.statistic),
        f"{prefix}manova_df1": _num(parametric.df[0]) if parametric.df else np.nan,
        f"{prefix}manova_df2": _num(parametric.df[1]) if parametric.df else np.nan,
        f"{prefix}manova_p": _num(parametric.p_value),
        f"{prefix}permutation_method": perm.method,
        f"{prefix}permutation_statistic": _num(perm.statistic),
        f"{prefix}permutation_p": _num(perm.p_value),
        f"{prefix}min_coordinates": _num(curve.min_coordinates(options.alpha)),
        f"{prefix}smallest_possible_p": curve.smallest_p,
        f"{prefix}min_coordinates_manova": _num(fewest_manova),
    }


def _classifier(present, n: int, options, reasons: list) -> dict:
    """A cross-validated classifier's accuracy between the groups, with its permutation p-value."""
    labels = [r["group"] for m in present for r in m]
    X = np.vstack([gps_matrix(m, "gps", n) for m in present])
    clf = stats.classifier_test(X, labels, n_permutations=options.classifier_permutations, seed=options.seed)
    if clf.reason:
        reasons.append(f"classifier: {clf.reason}")
    return {
        "classifier_accuracy": _num(clf.statistic),
        "classifier_p": _num(clf.p_value),
        "classifier_method": clf.method,
    }


def _defensible(X, Y, n: int, options: StudyOptions) -> dict:
    """Table 1's columns beside the paper's tests (two groups, the relabellings of the paper's
    permutation test): the standardised and the shrinkage-Hotelling permutation tests on the first
    ``n`` coordinates, the smallest max-T adjusted coordinate p, figure 4's selection-adjusted p
    (over every prefix up to all coordinates), and the null of the largest ``|g|``."""
    out = {}
    for name in ("standardized", "shrinkage_hotelling"):
        curve = stats.permutation_curve(
            [X[:, :n], Y[:, :n]],
            statistic=name,
            seed=options.seed,
            n_permutations=options.n_permutations,
            prefixes=False,
        )
        out[f"{name}_p"] = _num(curve.result(n).p_value)
    sel = stats.selection_adjusted(
        X, Y, statistic=options.statistic, family=n, seed=options.seed, n_permutations=options.n_permutations
    )
    # The max-T coordinate: the largest |t| (it has the smallest adjusted p). Picked by p, every tie
    # (all 17 at 1.0 from a few relabellings) named GPS 1.
    j = int(np.nanargmax(np.abs(sel.t))) if np.any(np.isfinite(sel.t)) else None
    out.update(
        {
            "max_t_min_p": _num(sel.max_t_p[j]) if j is not None else np.nan,
            "max_t_coordinate": j + 1 if j is not None else np.nan,
            "min_coordinates_selection_p": _num(sel.prefix_p),
            "max_abs_hedges_g_p": _num(sel.max_abs_g_p),
            "max_abs_hedges_g_null95": _num(sel.max_abs_g_null95),
        }
    )
    if j is not None:  # simultaneous over the n coordinates: j was picked for its largest |t|
        _, low, high = stats.simultaneous_hedges_g_intervals(X[:, j : j + 1], Y[:, j : j + 1], sel.max_abs_g_null95)
        out.update(max_t_hedges_g_ci_low=_num(low[0]), max_t_hedges_g_ci_high=_num(high[0]))
    # Power at stated effects, never at the observed one: "observed power" only restates the p-value
    # (under the null it averaged 16%, not 5%). Every coordinate shifted by g within-group SDs, at this
    # cell's n and pooled covariance (a nuisance, not the effect), and the subjects per group for 80%.
    _, covariance = cell_model(X[:, :n], Y[:, :n])
    for g in STATED_EFFECTS:
        shift = g * np.sqrt(np.diag(covariance))
        power = standardized_power(shift, covariance, (min(len(X), len(Y)),), alpha=options.alpha, seed=options.seed)
        out[f"power_standardized_g{g:g}"] = float(power[0])
        out[f"n_for_80_g{g:g}"] = subjects_needed(shift, covariance, alpha=options.alpha, seed=options.seed)
    return out


# Table 1's power: the standardised test against every coordinate shifted by g SDs (medium, large).
STATED_EFFECTS = (0.5, 0.8)


def _adjusted(present, n: int, options: StudyOptions, reasons: list) -> dict:
    """Table 1's group test adjusted for ``options.covariates``: Freedman-Lane by permutation,
    MANCOVA as its parametric peer, on the first ``n`` coordinates."""
    members = present[0] + present[1]
    Y = np.vstack([gps_matrix(m, "gps", n) for m in present])
    group = np.repeat([0.0, 1.0], [len(present[0]), len(present[1])])
    out = {"covariates": ",".join(options.covariates), "adjusted_p": np.nan, "mancova_p": np.nan, "mancova_df2": np.nan}
    try:
        C = stats.covariate_matrix([[r.get(c) for r in members] for c in options.covariates])
    except ValueError as exc:
        reasons.append(f"covariates: {exc}")
        return out
    fl = stats.freedman_lane(Y, group, C, n_permutations=options.n_permutations, seed=options.seed)
    mc = stats.mancova(Y, group, C)
    reasons += [f"covariates: {r}" for r in (fl.reason, mc.reason) if r]
    out.update(adjusted_p=_num(fl.p_value), mancova_p=_num(mc.p_value), mancova_df2=_df2(mc))
    return out


def _df2(result) -> float:
    """A parametric test's error degrees of freedom (its F's second), NaN when it has none."""
    return float(result.df[1]) if len(result.df) > 1 else np.nan


def _parametric(*groups):
    """Hotelling T^2 for two groups (its exact F p-value equals Wilks'), Wilks' lambda for more."""
    return stats.hotelling_t2(*groups) if len(groups) == 2 else stats.manova(groups, "wilks")


def _adjust(out, columns):
    """Holm and BH adjusted p-values across the bones of each side (one family per side)."""
    for column in columns:
        for side in {r["side"] for r in out}:
            idx = [i for i, r in enumerate(out) if r["side"] == side]
            p = np.array([out[i].get(column, np.nan) for i in idx], dtype=float)
            for name, adjusted in (("holm", stats.holm(p)), ("bh", stats.benjamini_hochberg(p))):
                for i, value in zip(idx, adjusted):
                    out[i][f"{column}_{name}"] = _num(value)


def effect_sizes(rows, options: StudyOptions = StudyOptions()):
    """Hedges' g of the first two groups per bone, side and coordinate (normalised and raw GPS).

    With the exact 95% interval of the standardised difference (noncentral t) and, for the first
    ``options.n_coordinates``, the Westfall-Young max-T adjusted p of the coordinate (on the
    relabellings of Table 1).

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).
    options : StudyOptions

    Returns
    -------
    DataFrame
        Empty when there are fewer than two groups.
    """
    rows = records(rows)
    names = group_names(rows)
    out = []
    if len(names) < 2:
        return _frame(out)
    k = coordinate_count(rows)
    n = min(options.n_coordinates, k)
    for (bone, side), cell_rows in cells(rows).items():
        a, b = _by_group(cell_rows, names[:2])
        nan = np.full(k, np.nan)
        g, low, high, raw, adjusted = nan, nan, nan, nan, nan
        if len(a) >= 2 and len(b) >= 2:
            A, B = gps_matrix(a, "gps"), gps_matrix(b, "gps")
            g, low, high = stats.hedges_g_interval(A, B)
            raw = stats.hedges_g(gps_matrix(a, "gps_raw"), gps_matrix(b, "gps_raw"))
            adjusted = np.r_[
                stats.selection_adjusted(
                    A, B, family=n, prefixes=False, seed=options.seed, n_permutations=options.n_permutations
                ).max_t_p,
                np.full(k - n, np.nan),
            ]
        for i in range(k):
            out.append(
                {
                    "bone": bone,
                    "side": side,
                    "groups": f"{names[0]} vs {names[1]}",
                    "coordinate": i + 1,
                    "hedges_g": _num(g[i]),
                    "ci_low": _num(low[i]),
                    "ci_high": _num(high[i]),
                    "max_t_p": _num(adjusted[i]),
                    "raw_hedges_g": _num(raw[i]),
                }
            )
    return _frame(out)


def atlas_tables(rows, options: StudyOptions = StudyOptions()):
    """The atlas (the paper's eq. 9) per bone and side, pooled over the groups, on the first coordinates.

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).
    options : StudyOptions

    Returns
    -------
    atlas : DataFrame
        One row per bone and side: n, variance, the mean and per-coordinate variance.
    distances : DataFrame
        One row per mesh: its distance to its atlas, robust z-score, outlier flag.
    matrices : dict
        ``(bone, side)`` to ``(subjects, D)``, ``D`` the (n, n) distance matrix.
    """
    rows = records(rows)
    n = min(options.n_coordinates, coordinate_count(rows))
    atlas_rows, distance_rows, matrices = [], [], {}
    for (bone, side), cell_rows in cells(rows).items():
        X = gps_matrix(cell_rows, "gps", n)
        atlas = shape_atlas(X)
        row = {
            "bone": bone,
            "side": side,
            "n": len(X),
            "n_coordinates": n,
            "variance": _num(atlas.variance),
            "n_outliers": len(atlas.outliers),
        }
        row.update({f"mean_gps_{i}": _num(x) for i, x in enumerate(atlas.mean, 1)})
        row.update({f"var_gps_{i}": _num(x) for i, x in enumerate(atlas.coordinate_variance, 1)})
        atlas_rows.append(row)
        flagged = set(atlas.outliers.tolist())
        for i, r in enumerate(cell_rows):
            distance_rows.append(
                {
                    "bone": bone,
                    "side": side,
                    "subject": r["subject"],
                    "group": r["group"],
                    "path": r.get("path", ""),
                    "distance": _num(atlas.distances[i]),
                    "robust_z": _num(atlas.scores[i]),
                    "outlier": i in flagged,
                }
            )
        matrices[(bone, side)] = ([r["subject"] for r in cell_rows], distance_matrix(X))
    return _frame(atlas_rows), _frame(distance_rows), matrices


def association(rows, options: StudyOptions = StudyOptions()):
    """Each continuous variable's association with the GPS, per bone and side.

    Over all subjects of the cell, adjusted for ``options.covariates`` (and for the group when there
    are two). Per coordinate (``coordinate`` 1..n) the t of the variable's coefficient with its
    Freedman-Lane permutation p; then the multivariate test (``coordinate`` 0: the sum of squared t
    by permutation, and MANCOVA's Wilks p as its parametric peer).

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).
    options : StudyOptions
        ``continuous`` names the variables (e.g. age).

    Returns
    -------
    DataFrame
        ``reason`` says why a cell could not be tested.
    """
    rows = records(rows)
    names = group_names(rows)
    n = min(options.n_coordinates, coordinate_count(rows))
    out = []
    for (bone, side), cell_rows in cells(rows).items():
        Y = gps_matrix(cell_rows, "gps", n)
        for variable in options.continuous:
            base = {"bone": bone, "side": side, "variable": variable, "n": len(cell_rows)}
            try:
                x = np.array([float(r.get(variable)) for r in cell_rows])
                if not np.all(np.isfinite(x)):
                    raise ValueError
                adjust = [[r.get(c) for r in cell_rows] for c in options.covariates]
                if len(names) == 2:
                    adjust.append([r["group"] for r in cell_rows])
                C = stats.covariate_matrix(adjust) if adjust else np.zeros((len(x), 0))
            except (TypeError, ValueError):
                out.append({**base, "coordinate": 0, "reason": f"{variable} or a covariate is missing or not a number"})
                continue
            whole = stats.freedman_lane(Y, x, C, n_permutations=options.n_permutations, seed=options.seed)
            mc = stats.mancova(Y, x, C)
            out.append(
                {
                    **base,
                    "coordinate": 0,
                    "statistic": _num(whole.statistic),
                    "p": _num(whole.p_value),
                    "mancova_p": _num(mc.p_value),
                    "mancova_df2": _df2(mc),
                    "reason": "; ".join(r for r in (whole.reason, mc.reason) if r),
                }
            )
            for i in range(n):
                one = stats.freedman_lane(
                    Y[:, i : i + 1], x, C, n_permutations=options.n_permutations, seed=options.seed
                )
                t = np.sqrt(one.statistic) * np.sign(_slope(Y[:, i], x, C)) if one.statistic is not None else np.nan
                out.append(
                    {**base, "coordinate": i + 1, "statistic": _num(t), "p": _num(one.p_value), "reason": one.reason}
                )
    return _frame(out)


def _slope(y, x, C):
    """The coefficient of ``x`` in the OLS fit of ``y`` on ``1, x, C`` (its sign gives t's)."""
    design = np.column_stack([np.ones(len(x)), x, C])
    return float(np.linalg.lstsq(design, y, rcond=None)[0][1])
