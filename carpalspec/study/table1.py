"""Table 1: the group tests of each bone and side, the p of every number of leading coordinates,
and the adjustments across them.

Two groups get every permutation test of the normalised GPS from one pass over one set of
relabellings (:func:`carpalspec.stats.two_group_tests`); the cells are independent and are
computed on parallel threads (numpy works outside the GIL), each cell's numbers the same as alone.
"""

from __future__ import annotations

import numpy as np

from .. import stats
from ..stats.power import cell_model, standardized_power, subjects_needed
from ..tables import coordinate_count, gps_matrix, records
from .analysis import PRIMARY_TESTS, StudyOptions, _by_group, _df2, _frame, _num, cells, group_names, primary_test
from .threads import ordered_map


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


def group_tests(rows, options: StudyOptions = StudyOptions(), *, on_cell=None, threads: int = 1):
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
    threads : int
        Cells computed at once on parallel threads (each cell's numbers are the same as alone).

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
    by_cell = cells(rows)
    out, curves, groups_present = [], {}, []

    def cell(item):
        (bone, side), cell_rows = item
        return _cell(bone, side, cell_rows, names, k_all, n, options)

    computed = ordered_map(cell, by_cell.items(), threads)
    try:  # a callback that raises (an interrupted progress bar) stops the threads' queue too
        for done, ((bone, side), (row, cell_curves, present)) in enumerate(zip(by_cell, computed), 1):
            out.append(row)
            curves.update(cell_curves)
            groups_present.append(present)
            if on_cell is not None:
                on_cell(bone, side, done, len(by_cell))
    finally:
        computed.close()
    _adjust(out, ("manova_p", "permutation_p", "raw_manova_p", "raw_permutation_p"))
    _primary(out, primary_test(options), groups_present)
    return _frame(out), _frame(list(curves.values()))


def _cell(bone: str, side: str, cell_rows, names, k_all: int, n: int, options: StudyOptions):
    """Table 1's row of one bone and side, its p-curve entries, and how many groups it has."""
    members = _by_group(cell_rows, names)
    present = [m for m in members if m]
    row = {
        "bone": bone,
        "side": side,
        "groups": " vs ".join(names),
        "n": len(cell_rows),
        **{f"n_{g}": len(m) for g, m in zip(names, members)},
        "n_coordinates": n,
    }
    reasons: list = []
    curves: dict = {}
    tests = None  # two groups: every permutation test of the normalised GPS from one pass
    if len(present) == 2 and min(len(m) for m in present) >= 2:
        tests = stats.two_group_tests(
            *(gps_matrix(m, "gps", k_all) for m in present),
            n=n,
            statistic=options.statistic,
            seed=options.seed,
            n_permutations=options.n_permutations,
        )
    for kind, prefix in (("gps", ""), ("gps_raw", "raw_")):
        curve = tests.curve if tests is not None and kind == "gps" else None
        row.update(_paper_tests(present, kind, prefix, k_all, n, options, reasons, curves, (bone, side), curve))
    if tests is not None:
        g = stats.hedges_g(*(gps_matrix(m, "gps", n) for m in present))
        j = int(np.nanargmax(np.abs(g))) if np.any(np.isfinite(g)) else None
        row["max_abs_hedges_g"] = _num(abs(g[j])) if j is not None else np.nan
        row["max_abs_hedges_g_coordinate"] = j + 1 if j is not None else np.nan
        row.update(_defensible(*(gps_matrix(m, "gps", k_all) for m in present), n, options, tests))
        if options.covariates:
            row.update(_adjusted(present, n, options, reasons))
    if len(present) >= 2:
        row.update(_classifier(present, n, options, reasons))
    row["reason"] = "; ".join(reasons)
    return row, curves, len(present)


def _primary(out, primary: str, groups_present) -> None:
    """The declared test's p per cell, and Holm across every bone and side: one family, the study.
    The two-group tests (standardised, shrinkage Hotelling) are declared for two groups; a cell of
    more groups (``groups_present``, per cell) takes the paper's permutation test (between-group
    statistic) in their place, and ``primary_test`` says so per cell; the adjusted test has no
    such stand-in (an unadjusted p would answer another question), so such a cell's primary p is
    missing and its ``reason`` says why."""
    tests = [primary if g <= 2 or primary in TESTS_OF_GROUPS else "permutation" for g in groups_present]
    if primary == "adjusted":
        tests = [primary] * len(out)
        for r, g in zip(out, groups_present):
            if g > 2:
                why = f"the primary test adjusted for the covariates takes two groups, this cell has {g}"
                r["reason"] = "; ".join(filter(None, [r.get("reason", ""), why]))
    p = np.array([r.get(PRIMARY_TESTS[t], np.nan) for r, t in zip(out, tests)], dtype=float)
    for r, test, value, adjusted in zip(out, tests, p, stats.holm(p)):
        r.update(primary_test=test, primary_p=_num(value), primary_p_holm=_num(adjusted))


TESTS_OF_GROUPS = ("permutation", "hotelling")  # the primary tests that take more than two groups


_PAPER_COLUMNS = ("manova_statistic", "manova_df1", "manova_df2", "manova_p", "permutation_statistic",
                  "permutation_p", "min_coordinates", "smallest_possible_p", "min_coordinates_manova")  # fmt: skip


def _paper_tests(
    present, kind: str, prefix: str, k_all: int, n: int, options, reasons: list, curves: dict, cell, curve=None
):
    """The paper's tests of one cell on ``kind`` (columns with ``prefix``): the parametric and the
    permutation test on the first ``n`` coordinates, the fewest coordinates reaching alpha by each;
    the cell's p-curve (``curve`` when the caller has it) added to ``curves``, its reasons
    (normalised GPS only) to ``reasons``."""
    groups = [gps_matrix(m, kind, k_all) for m in present]
    if len(groups) < 2:
        if kind == "gps":
            reasons.append(f"only one group ({present[0][0]['group']}) present" if present else "no meshes")
        return {f"{prefix}{c}": np.nan for c in _PAPER_COLUMNS}
    parametric = _parametric(*[g[:, :n] for g in groups])
    statistic = options.statistic if len(groups) == 2 else "between_groups"
    if curve is None:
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


def _defensible(X, Y, n: int, options: StudyOptions, tests=None) -> dict:
    """Table 1's columns beside the paper's tests (two groups, from ``tests``, the
    :class:`~carpalspec.stats.TwoGroupTests` of the paper's relabellings): the standardised and the
    shrinkage-Hotelling permutation tests on the first ``n`` coordinates, the smallest max-T
    adjusted coordinate p, figure 4's selection-adjusted p (over every prefix up to all
    coordinates), the null of the largest ``|g|``, and the power at stated effects."""
    if tests is None:
        tests = stats.two_group_tests(
            X, Y, n=n, statistic=options.statistic, seed=options.seed, n_permutations=options.n_permutations
        )
    out = {
        "standardized_p": _num(tests.standardized.p_value),
        "shrinkage_hotelling_p": _num(tests.shrinkage_hotelling.p_value),
    }
    sel = tests.selection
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
