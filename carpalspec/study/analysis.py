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

import re
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from .. import stats
from ..stats.atlas import distance_matrix, shape_atlas
from ..stats.power import cell_model, power_curve
from ..tables import coordinate_count, gps_matrix, records, typed
from .cohort import BONES


@dataclass(frozen=True)
class StudyOptions:
    """Parameters of the statistics (the paper's choices are the defaults)."""

    n_coordinates: int = 17  # coordinates of Table 1 (paper section 3.3); "auto": see auto_coordinates
    coordinates_reason: str = ""  # why n_coordinates is what it is, when it was chosen
    # Of the left/right equivalence tests, in between-subject SDs; None: the bone's segmentation
    # noise when it is given (a difference re-segmenting makes is no difference), else 0.5.
    equivalence_margin: float | None = None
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


def _frame(rows):
    """A DataFrame of ``rows``, every key a column, ``reason`` last."""
    import pandas as pd

    columns = list(dict.fromkeys(k for r in rows for k in r))
    columns = [c for c in columns if c != "reason"] + (["reason"] if "reason" in columns else [])
    return typed(pd.DataFrame(rows, columns=columns))


def _bone_order(bone: str):
    return (BONES.index(bone) if bone in BONES else len(BONES), bone)


def cells(rows) -> dict:
    """Rows grouped by ``(bone, side)``, bones in the vocabulary's order, right before left."""
    out = defaultdict(list)
    for r in rows:
        out[(r["bone"], r["side"])].append(r)
    return dict(sorted(out.items(), key=lambda kv: (_bone_order(kv[0][0]), kv[0][1] != "right")))


def group_names(rows) -> list[str]:
    return sorted({r["group"] for r in rows})


def _num(x) -> float:
    """A statistic as a float; NaN where there is none."""
    return np.nan if x is None else float(x)


def _by_group(cell_rows, names):
    return [[r for r in cell_rows if r["group"] == g] for g in names]


def group_comparison(rows, options: StudyOptions = StudyOptions()):
    """Table 1 (and Figure 4), a DataFrame: one row per bone and side comparing the groups
    (see :func:`group_tests`, which also gives the p-value of every prefix)."""
    return group_tests(rows, options)[0]


def group_tests(rows, options: StudyOptions = StudyOptions()):
    """``(table1, curves)``. ``table1``: one row per bone and side comparing the groups.
    ``curves``: the permutation p-value of every number of leading coordinates, per bone
    and side (columns ``bone, side, coordinates, permutation_p, raw_permutation_p``), from
    the same relabellings as Table 1 and Figure 4.

    For both the normalised and (prefix ``raw_``) the unnormalised GPS: the
    parametric test on the first ``n_coordinates`` (Hotelling T^2 for two
    groups, whose exact F p-value equals Wilks' MANOVA; Wilks' lambda for
    more), the permutation test on the same coordinates (``options.statistic``:
    the distance between the group means, or Hotelling's T^2; the
    between-group sum of squares for more than two groups), and
    the fewest leading coordinates reaching ``p < alpha`` by each. Then Holm
    and Benjamini-Hochberg adjusted p-values across the bones of each side,
    the largest Hedges' g, and a cross-validated classifier's accuracy.
    """
    rows = records(rows)
    names = group_names(rows)
    k_all = coordinate_count(rows)
    n = min(options.n_coordinates, k_all)
    out, curves = [], {}
    for (bone, side), cell_rows in cells(rows).items():
        members = _by_group(cell_rows, names)
        present = [m for m in members if m]
        row = {"bone": bone, "side": side, "groups": " vs ".join(names), "n": len(cell_rows),
               **{f"n_{g}": len(m) for g, m in zip(names, members)}, "n_coordinates": n}
        reasons = []
        for kind, prefix in (("gps", ""), ("gps_raw", "raw_")):
            groups = [gps_matrix(m, kind, k_all) for m in present]
            if len(groups) < 2:
                if kind == "gps":
                    reasons.append(f"only one group ({present[0][0]['group']}) present" if present else "no meshes")
                row.update({f"{prefix}{c}": np.nan for c in ("manova_statistic", "manova_df1", "manova_df2",
                                                             "manova_p", "permutation_statistic", "permutation_p",
                                                             "min_coordinates", "smallest_possible_p",
                                                             "min_coordinates_manova")})
                continue
            parametric = _parametric(*[g[:, :n] for g in groups])
            statistic = options.statistic if len(groups) == 2 else "between_groups"
            curve = stats.permutation_curve(groups, statistic=statistic, seed=options.seed,
                                            n_permutations=options.n_permutations)
            for j, p in enumerate(curve.p_values, 1):
                curves.setdefault((bone, side, j), {"bone": bone, "side": side, "coordinates": j})[
                    f"{prefix}permutation_p"] = float(p)
            perm = curve.result(n)
            row.update({
                f"{prefix}manova_method": parametric.method, f"{prefix}manova_statistic": _num(parametric.statistic),
                f"{prefix}manova_df1": _num(parametric.df[0]) if parametric.df else np.nan,
                f"{prefix}manova_df2": _num(parametric.df[1]) if parametric.df else np.nan,
                f"{prefix}manova_p": _num(parametric.p_value), f"{prefix}permutation_method": perm.method,
                f"{prefix}permutation_statistic": _num(perm.statistic), f"{prefix}permutation_p": _num(perm.p_value),
                f"{prefix}min_coordinates": _num(curve.min_coordinates(options.alpha)),
                f"{prefix}smallest_possible_p": curve.smallest_p,
                f"{prefix}min_coordinates_manova": _num(stats.min_coordinates(*groups, test=_parametric,
                                                                              alpha=options.alpha)),
            })
            if kind == "gps":
                for reason in (parametric.reason, perm.reason):
                    if reason and reason not in reasons:
                        reasons.append(reason)
        if len(present) == 2 and min(len(m) for m in present) >= 2:
            g = stats.hedges_g(*(gps_matrix(m, "gps", n) for m in present))
            j = int(np.nanargmax(np.abs(g))) if np.any(np.isfinite(g)) else None
            row["max_abs_hedges_g"] = _num(abs(g[j])) if j is not None else np.nan
            row["max_abs_hedges_g_coordinate"] = j + 1 if j is not None else np.nan
            row.update(_defensible(*(gps_matrix(m, "gps", k_all) for m in present), n, options))
            if options.covariates:
                row.update(_adjusted(present, n, options, reasons))
        if len(present) >= 2:
            labels = [r["group"] for m in present for r in m]
            clf = stats.classifier_test(np.vstack([gps_matrix(m, "gps", n) for m in present]), labels,
                                        n_permutations=options.classifier_permutations, seed=options.seed)
            row.update({"classifier_accuracy": _num(clf.statistic), "classifier_p": _num(clf.p_value),
                        "classifier_method": clf.method})
            if clf.reason:
                reasons.append(f"classifier: {clf.reason}")
        row["reason"] = "; ".join(reasons)
        out.append(row)
    _adjust(out, ("manova_p", "permutation_p", "raw_manova_p", "raw_permutation_p"))
    return _frame(out), _frame(list(curves.values()))


def _defensible(X, Y, n: int, options: StudyOptions) -> dict:
    """Table 1's columns beside the paper's tests (two groups, the relabellings of the paper's
    permutation test): the standardised and the shrinkage-Hotelling permutation tests on the first
    ``n`` coordinates, the smallest max-T adjusted coordinate p, figure 4's selection-adjusted p
    (over every prefix up to all coordinates), and the null of the largest |g|."""
    out = {}
    for name in ("standardized", "shrinkage_hotelling"):
        curve = stats.permutation_curve([X[:, :n], Y[:, :n]], statistic=name, seed=options.seed,
                                        n_permutations=options.n_permutations, prefixes=False)
        out[f"{name}_p"] = _num(curve.result(n).p_value)
    sel = stats.selection_adjusted(X, Y, statistic=options.statistic, family=n, seed=options.seed,
                                   n_permutations=options.n_permutations)
    j = int(np.nanargmin(sel.max_t_p)) if np.any(np.isfinite(sel.max_t_p)) else None
    out.update({"max_t_min_p": _num(sel.max_t_p[j]) if j is not None else np.nan,
                "max_t_coordinate": j + 1 if j is not None else np.nan,
                "min_coordinates_selection_p": _num(sel.prefix_p),
                "max_abs_hedges_g_p": _num(sel.max_abs_g_p), "max_abs_hedges_g_null95": _num(sel.max_abs_g_null95)})
    if j is not None:
        _, low, high = stats.hedges_g_interval(X[:, j:j + 1], Y[:, j:j + 1])
        out.update(max_t_hedges_g_ci_low=_num(low[0]), max_t_hedges_g_ci_high=_num(high[0]))
    # Power at this n and the observed effect (optimistic: an observed effect is inflated by chance).
    delta, covariance = cell_model(X[:, :n], Y[:, :n])
    curve = power_curve(delta, covariance, (min(len(X), len(Y)),), tests=("permutation", "standardized"),
                        simulations=POWER_SIMULATIONS, n_permutations=99, seed=options.seed)
    out.update(power_permutation=curve.power["permutation"][0], power_standardized=curve.power["standardized"][0])
    return out


# Simulated studies behind Table 1's power columns: +-0.05 (one SE at 50%); `carpalspec power`
# simulates more, and at other sizes.
POWER_SIMULATIONS = 100


def _adjusted(present, n: int, options: StudyOptions, reasons: list) -> dict:
    """Table 1's group test adjusted for ``options.covariates``: Freedman-Lane by permutation,
    MANCOVA as its parametric peer, on the first ``n`` coordinates."""
    members = present[0] + present[1]
    Y = np.vstack([gps_matrix(m, "gps", n) for m in present])
    group = np.repeat([0.0, 1.0], [len(present[0]), len(present[1])])
    out = {"covariates": ",".join(options.covariates), "adjusted_p": np.nan, "mancova_p": np.nan}
    try:
        C = stats.covariate_matrix([[r.get(c) for r in members] for c in options.covariates])
    except ValueError as exc:
        reasons.append(f"covariates: {exc}")
        return out
    fl = stats.freedman_lane(Y, group, C, n_permutations=options.n_permutations, seed=options.seed)
    mc = stats.mancova(Y, group, C)
    reasons += [f"covariates: {r}" for r in (fl.reason, mc.reason) if r]
    out.update(adjusted_p=_num(fl.p_value), mancova_p=_num(mc.p_value))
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


def effect_sizes(rows, options: StudyOptions = StudyOptions()):
    """Hedges' g of the first two groups per bone, side and coordinate (normalised and raw GPS),
    with the exact 95% interval of the standardised difference (noncentral t) and, for the first
    ``options.n_coordinates``, the Westfall-Young max-T adjusted p of the coordinate (on the
    relabellings of Table 1); an empty DataFrame when there are fewer than two groups."""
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
            adjusted = np.r_[stats.selection_adjusted(A, B, family=n, prefixes=False, seed=options.seed,
                                                      n_permutations=options.n_permutations).max_t_p,
                             np.full(k - n, np.nan)]
        for i in range(k):
            out.append({"bone": bone, "side": side, "groups": f"{names[0]} vs {names[1]}", "coordinate": i + 1,
                        "hedges_g": _num(g[i]), "ci_low": _num(low[i]), "ci_high": _num(high[i]),
                        "max_t_p": _num(adjusted[i]), "raw_hedges_g": _num(raw[i])})
    return _frame(out)


DEFAULT_EQUIVALENCE_MARGIN = 0.5  # between-subject SDs, when neither a margin nor the noise is given


def left_right(rows, options: StudyOptions = StudyOptions(), noise=None):
    """Right vs left per bone, in each group and all subjects together.

    Returns ``(per_coordinate, summary)``. Per coordinate: the Wilcoxon
    rank-sum test of the paper (right and left as two samples) and the
    Wilcoxon signed-rank test on the subjects who have both sides. The data
    are paired (one subject, two hands), so the signed-rank test removes the
    between-subject variation that the rank-sum test leaves in its noise.
    The summary has the smallest p per bone (raw and Holm-adjusted across the
    coordinates) and a multivariate paired sign-flip test on the first
    ``n_coordinates``. Equivalence, beside them: per coordinate a paired TOST with the margin
    ``options.equivalence_margin`` between-subject SDs (of the right sides); without one, the
    bone's segmentation noise from ``noise`` (:func:`read_noise`: the largest relative change,
    at the coordinate's mean), else ``DEFAULT_EQUIVALENCE_MARGIN`` SDs; and per bone how many of
    the first ``n_coordinates`` it shows equivalent at ``alpha``.
    """
    rows = records(rows)
    by_bone = defaultdict(list)
    for r in rows:
        by_bone[r["bone"]].append(r)
    k = coordinate_count(rows)
    n = min(options.n_coordinates, k)
    per_coordinate, summary = [], []
    for bone in sorted(by_bone, key=_bone_order):
        for group in dict.fromkeys(group_names(by_bone[bone]) + ["all"]):  # one group: its rows once
            sel = [r for r in by_bone[bone] if group == "all" or r["group"] == group]
            right = {r["subject"]: r for r in sel if r["side"] == "right"}
            left = {r["subject"]: r for r in sel if r["side"] == "left"}
            paired = sorted(set(right) & set(left))
            R, L = gps_matrix(list(right.values()), "gps", k), gps_matrix(list(left.values()), "gps", k)
            PR = gps_matrix([right[s] for s in paired], "gps", k)
            PL = gps_matrix([left[s] for s in paired], "gps", k)
            rank_p, signed_p, equivalent = [], [], []
            margins, margin_from = _equivalence_margins(R, bone, k, options, noise)
            for i in range(k):
                rs = stats.rank_sum_test(R[:, i], L[:, i])
                sr = stats.signed_rank_test(PR[:, i], PL[:, i])
                tost = stats.paired_equivalence_test(PR[:, i], PL[:, i], margins[i])
                equivalent.append(tost.p_value is not None and tost.p_value < options.alpha and i < n)
                rank_p.append(np.nan if rs.p_value is None else rs.p_value)
                signed_p.append(np.nan if sr.p_value is None else sr.p_value)
                per_coordinate.append({
                    "bone": bone, "group": group, "coordinate": i + 1, "n_right": len(R), "n_left": len(L),
                    "n_pairs": len(paired),
                    "rank_sum_p": _num(rs.p_value),
                    "rank_biserial": _num(2 * rs.statistic / (len(R) * len(L)) - 1) if rs.p_value is not None
                    else np.nan,
                    "signed_rank_p": _num(sr.p_value),
                    "paired_rank_biserial": (_num(2 * sr.statistic / (len(paired) * (len(paired) + 1) / 2) - 1)
                                             if sr.p_value is not None else np.nan),
                    "mean_right_minus_left": _num(np.mean(PR[:, i] - PL[:, i])) if paired else np.nan,
                    "equivalence_margin": _num(margins[i]), "equivalence_margin_from": margin_from,
                    "equivalence_p": _num(tost.p_value),
                    "reason": "; ".join(x for x in (rs.reason, sr.reason) if x),
                })
            flip = stats.paired_sign_flip_test(PR[:, :n], PL[:, :n], n_permutations=options.n_permutations,
                                               seed=options.seed)
            row = {"bone": bone, "group": group, "n_right": len(R), "n_left": len(L), "n_pairs": len(paired)}
            for name, p in (("rank_sum", np.array(rank_p)), ("signed_rank", np.array(signed_p))):
                ok = np.isfinite(p)
                j = int(np.nanargmin(p)) if ok.any() else None
                row[f"{name}_min_p"] = _num(p[j]) if j is not None else np.nan
                row[f"{name}_min_p_coordinate"] = j + 1 if j is not None else np.nan
                row[f"{name}_min_p_holm"] = _num(np.nanmin(stats.holm(p))) if j is not None else np.nan
            row.update({"paired_permutation_p": _num(flip.p_value), "paired_permutation_method": flip.method,
                        "n_coordinates": n, "equivalent_coordinates": int(sum(equivalent)), "reason": flip.reason})
            if options.dominance:
                row.update(_dominance(PR[:, :n], PL[:, :n], [right[s] for s in paired], options))
            summary.append(row)
    return _frame(per_coordinate), _frame(summary)


def atlas_tables(rows, options: StudyOptions = StudyOptions()):
    """The atlas (eq. 9) per bone and side, pooled over the groups, on the first ``n_coordinates``.

    Returns ``(atlas, distances, matrices)``: one row per bone and side (n,
    variance, mean and per-coordinate variance); one row per mesh (distance to
    its atlas, robust z-score, outlier flag); and per cell ``(subjects,
    distance matrix)``.
    """
    rows = records(rows)
    n = min(options.n_coordinates, coordinate_count(rows))
    atlas_rows, distance_rows, matrices = [], [], {}
    for (bone, side), cell_rows in cells(rows).items():
        X = gps_matrix(cell_rows, "gps", n)
        atlas = shape_atlas(X)
        row = {"bone": bone, "side": side, "n": len(X), "n_coordinates": n, "variance": _num(atlas.variance),
               "n_outliers": len(atlas.outliers)}
        row.update({f"mean_gps_{i}": _num(x) for i, x in enumerate(atlas.mean, 1)})
        row.update({f"var_gps_{i}": _num(x) for i, x in enumerate(atlas.coordinate_variance, 1)})
        atlas_rows.append(row)
        flagged = set(atlas.outliers.tolist())
        for i, r in enumerate(cell_rows):
            distance_rows.append({"bone": bone, "side": side, "subject": r["subject"], "group": r["group"],
                                  "path": r.get("path", ""), "distance": _num(atlas.distances[i]),
                                  "robust_z": _num(atlas.scores[i]), "outlier": i in flagged})
        matrices[(bone, side)] = ([r["subject"] for r in cell_rows], distance_matrix(X))
    return _frame(atlas_rows), _frame(distance_rows), matrices


DOMINANT = {"right": True, "r": True, "left": False, "l": False}


def _dominance(PR, PL, members, options: StudyOptions) -> dict:
    """The left/right summary's side test adjusted for ``options.dominance``, and the dominance test."""
    values = [str(r.get(options.dominance, "")).strip().lower() for r in members]
    out = {"dominance": options.dominance, "n_dominant_right": values.count("right") + values.count("r"),
           "n_dominant_left": values.count("left") + values.count("l"),
           "side_adjusted_p": np.nan, "dominance_p": np.nan, "dominance_reason": ""}
    odd = sorted(set(v for v in values if v not in DOMINANT))
    if odd:
        out["dominance_reason"] = f"{options.dominance} is not left or right for some subjects: {', '.join(map(repr, odd))}"
        return out
    side, dominance = stats.side_and_dominance(PR, PL, [DOMINANT[v] for v in values],
                                               n_permutations=options.n_permutations, seed=options.seed)
    out.update(side_adjusted_p=_num(side.p_value), dominance_p=_num(dominance.p_value),
               dominance_reason=side.reason)
    return out


def read_noise(path):
    """A ``robustness.csv`` of ``carpalspec robustness --segmentation`` as a DataFrame, with a
    ``bone`` column (canonical names, from the ``[bone]`` at the end of each ``mesh``);
    ValueError naming the file when it is not one."""
    import pandas as pd

    from .cohort import CohortError, canonical_bone

    try:
        frame = pd.read_csv(path, keep_default_na=False, na_values=[""])
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV ({exc})") from None
    if not {"mesh", "perturbation", "rel_err_1"} <= set(frame.columns):
        raise ValueError(f"{path}: not a robustness.csv of 'carpalspec robustness --segmentation' "
                         "(needs columns mesh, perturbation, rel_err_1, ...)")
    frame = frame[~frame["perturbation"].isin(["none", "decimate"])].copy()
    if not len(frame):
        raise ValueError(f"{path}: holds no segmentation perturbation (only decimation?)")

    def bone(mesh):
        match = re.search(r"\[([^\]]+)\]$", str(mesh))
        try:
            return canonical_bone(match[1]) if match else ""
        except CohortError:
            return ""
    frame["bone"] = frame["mesh"].map(bone)
    return frame


def segmentation_noise(rows, noise, n_coordinates: int):
    """Per bone and side of the study and per GPS coordinate (the first ``n_coordinates``): the
    segmentation noise against the population's spread, as a DataFrame.

    ``noise``: :func:`read_noise` rows. The noise of a coordinate is its largest relative error
    over the perturbations of that bone (scale-free, so it carries over to every subject); the
    spread its between-subject SD over the mean (both groups pooled); ``ratio`` the two's
    quotient. ``reliable``: ratio below ``RELIABLE_RATIO`` (the noise then adds at most 1% to the
    coordinate's variance). Bones of the study without noise rows get none.
    """
    from ..sensitivity.tessellation import RELIABLE_RATIO

    out = []
    for (bone, side), members in cells(rows).items():
        mine = noise[noise["bone"] == bone]
        if not len(mine) or len(members) < 3:
            continue
        values = gps_matrix(members, "gps", n_coordinates)
        spread = values.std(axis=0, ddof=1) / values.mean(axis=0)
        for i in range(values.shape[1]):
            column = f"rel_err_{i + 1}"
            if column not in mine:
                break
            worst = mine.loc[mine[column].idxmax()]
            ratio = float(worst[column] / spread[i]) if spread[i] > 0 else float("inf")
            out.append({"bone": bone, "side": side, "coordinate": i + 1, "noise": float(worst[column]),
                        "perturbation": f"{worst['perturbation']} {worst['level']:g}",
                        "spread": float(spread[i]), "ratio": ratio, "reliable": bool(ratio < RELIABLE_RATIO)})
    return _frame(out)


def _equivalence_margins(R: np.ndarray, bone: str, k: int, options: StudyOptions, noise):
    """``(margins, where from)``: the equivalence margin of each coordinate, in its own units."""
    if options.equivalence_margin is None and noise is not None:
        mine = noise[noise["bone"] == bone]
        columns = [f"rel_err_{i}" for i in range(1, k + 1)]
        if len(mine) and all(c in mine for c in columns) and len(R):
            return mine[columns].max().to_numpy(float) * R.mean(axis=0), "segmentation noise"
    spread = R.std(axis=0, ddof=1) if len(R) >= 2 else np.full(k, np.nan)
    sds = DEFAULT_EQUIVALENCE_MARGIN if options.equivalence_margin is None else options.equivalence_margin
    return sds * spread, f"{sds:g} SD"


def auto_coordinates(rows, noise=None) -> tuple[int, str]:
    """``(N, why)``: the coordinates to test, chosen before testing. The largest N at which
    Hotelling's test on N coordinates has at least N error degrees of freedom (``n - N - 1 >= N``,
    ``n`` the subjects of the smallest two-group cell), and, with ``noise``
    (:func:`read_noise`), no more than the leading coordinates whose segmentation noise is below
    a tenth of the population's spread in every bone and side it covers."""
    rows = records(rows)
    k = coordinate_count(rows)
    sizes = [len(c) for c in cells(rows).values() if len({r["group"] for r in c}) >= 2]
    n = min(sizes) if sizes else len(rows)
    well = max(1, min(k, (n - 1) // 2))
    why = (f"auto: {well} of {k}, the most at which Hotelling's test has as many error degrees of freedom "
           f"as coordinates with the {n} subjects of the smallest cell")
    if noise is not None:
        table = segmentation_noise(rows, noise, k)
        leading = []
        for _, cell in table.groupby(["bone", "side"], sort=False):
            bad = np.flatnonzero(~cell.sort_values("coordinate")["reliable"].to_numpy())
            leading.append(int(bad[0]) if len(bad) else len(cell))
        if leading and min(leading) < well:
            well = max(1, min(leading))
            why += (f"; {well}: the leading coordinates whose segmentation noise stays below a tenth of the "
                    "population's spread in every bone and side")
    return well, why


def association(rows, options: StudyOptions = StudyOptions()):
    """Per bone, side and variable of ``options.continuous`` (e.g. age): its association with the
    first ``n_coordinates`` GPS coordinates, over all subjects of the cell, adjusted for
    ``options.covariates`` (and for the group when there are two). Per coordinate (``coordinate``
    1..n) the t of the variable's coefficient with its Freedman-Lane permutation p; then the
    multivariate test (``coordinate`` 0: the sum of squared t by permutation, and MANCOVA's
    Wilks p as its parametric peer). A DataFrame; ``reason`` says why a cell could not be tested."""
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
            out.append({**base, "coordinate": 0, "statistic": _num(whole.statistic), "p": _num(whole.p_value),
                        "mancova_p": _num(mc.p_value), "reason": "; ".join(r for r in (whole.reason, mc.reason) if r)})
            for i in range(n):
                one = stats.freedman_lane(Y[:, i:i + 1], x, C, n_permutations=options.n_permutations,
                                          seed=options.seed)
                t = np.sqrt(one.statistic) * np.sign(_slope(Y[:, i], x, C)) if one.statistic is not None else np.nan
                out.append({**base, "coordinate": i + 1, "statistic": _num(t), "p": _num(one.p_value),
                            "reason": one.reason})
    return _frame(out)


def _slope(y, x, C):
    """The coefficient of ``x`` in the OLS fit of ``y`` on ``1, x, C`` (its sign gives t's)."""
    design = np.column_stack([np.ones(len(x)), x, C])
    return float(np.linalg.lstsq(design, y, rcond=None)[0][1])
