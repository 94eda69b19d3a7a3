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
        every bone and side, is the study's answer; every other p is secondary. With
        ``covariates`` the primary test is the adjusted one whatever this says
        (:func:`primary_test`).
    covariates : tuple of str
        Demographics columns the group tests are adjusted for (two groups); they make the
        Freedman-Lane test of the group effect adjusted for them the primary test.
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
    local_test : {"tfce", "max-t"}
        With ``local``: the family-wise test the conclusion rests on (both are reported).
    shape_modes : int
        With ``local``: the shape modes written as meshes and drawn per cell (0: the tables only).
    joint_space : tuple of (str, str)
        With ``local``: bone pairs ``(A, B)`` whose joint space (each vertex of A to the surface of B of
        the same subject and side) is mapped and tested.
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
    # with local: the family-wise test the conclusion rests on (both reported): max-t, which found planted bumps
    # on real bones that TFCE missed (benchmarks/local_power.py)
    local_test: str = "max-t"
    shape_modes: int = 3  # with local: the shape modes written as meshes and drawn per cell (0: tables only)
    joint_space: tuple = ()  # with local: (bone, bone) pairs whose joint space is mapped and tested
    prealign: str = "axes"  # of the correspondences: principal axes, or "none" (meshes share a frame)
    statistic: str = "mean_distance"  # of the two-group permutation test, or "hotelling"
    classifier_permutations: int = 100
    alpha: float = 0.05
    seed: int = 0


# The tests that may be declared primary, and their Table 1 column.
LOCAL_TESTS = ("tfce", "max-t")  # the family-wise tests of study --local's maps: TFCE's, the maximum |t|'s
PRIMARY_TESTS = {
    "standardized": "standardized_p",  # sum of squared t: each coordinate on its own scale
    "permutation": "permutation_p",  # the paper's (--statistic: mean distance or Hotelling)
    "shrinkage_hotelling": "shrinkage_hotelling_p",
    "hotelling": "manova_p",  # parametric: Hotelling's T^2 (two groups), Wilks (more)
    "adjusted": "adjusted_p",  # Freedman-Lane, adjusted for the covariates (two groups): with covariates only
}


def primary_test(options: StudyOptions) -> str:
    """The primary test a study's options declare: with covariates the adjusted one (an unadjusted
    test of confounded groups answers another question), else ``options.primary``.

    Parameters
    ----------
    options : StudyOptions

    Returns
    -------
    str
        A key of :data:`PRIMARY_TESTS`.
    """
    if options.covariates:
        return "adjusted"
    if options.primary == "adjusted":
        raise ValueError("the adjusted primary test needs covariates (--covariates)")
    return options.primary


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


def _df2(result) -> float:
    """A parametric test's error degrees of freedom (its F's second), NaN when it has none."""
    return float(result.df[1]) if len(result.df) > 1 else np.nan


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
    if len(names) < 2:
        return _frame([])
    k = coordinate_count(rows)
    n = min(options.n_coordinates, k)

    def cell(item):
        (bone, side), cell_rows = item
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
        columns = {"hedges_g": g, "ci_low": low, "ci_high": high, "max_t_p": adjusted, "raw_hedges_g": raw}
        return [
            {"bone": bone, "side": side, "groups": f"{names[0]} vs {names[1]}", "coordinate": i + 1}
            | {name: _num(values[i]) for name, values in columns.items()}
            for i in range(k)
        ]

    # One thread: the noncentral-t intervals are root-finding in Python, which threads do not speed up.
    return _frame([row for cell_rows in map(cell, cells(rows).items()) for row in cell_rows])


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
