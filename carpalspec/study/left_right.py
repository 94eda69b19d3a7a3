"""Left against right per bone and group: rank tests, paired tests, equivalence (TOST) and hand dominance."""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from .. import stats
from ..tables import coordinate_count, gps_matrix, records
from .analysis import StudyOptions, _bone_order, _frame, _num, group_names

# The left/right equivalence margin when neither a margin nor the segmentation noise is given: a share
# of each coordinate's cohort mean, fixed before the data are seen. 1%: the change a one-voxel boundary
# shift makes at 0.25 mm (0.6-1.5%, README). It was 0.5 between-subject SDs of the tested subjects, a
# margin estimated from the data it tests: 22-24% "equivalent" at a true difference on the margin.
DEFAULT_EQUIVALENCE_MARGIN = 0.01


def left_right(rows, options: StudyOptions = StudyOptions(), noise=None):
    """Right vs left per bone, in each group and all subjects together.

    Per coordinate: the Wilcoxon rank-sum test of the paper (right and left as two samples) and the
    Wilcoxon signed-rank test on the subjects who have both sides. The data are paired (one subject,
    two hands), so the signed-rank test removes the between-subject variation that the rank-sum
    test leaves in its noise. The summary has the smallest p per bone (raw and Holm-adjusted across
    the coordinates) and a multivariate paired sign-flip test on the first ``n_coordinates``.
    Equivalence, beside them: per coordinate a paired TOST with a margin that is a share of the
    coordinate's mean (of the right sides), fixed in advance, and per bone how many of the first
    ``n_coordinates`` it shows equivalent at ``alpha``; the test keeps its 5% at the margin (tested).

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table (``gps.csv``'s rows: ``subject, group, side, bone, gps_1..k, gps_raw_1..k``, ...).
    options : StudyOptions
        ``equivalence_margin``: the share; without one, the bone's segmentation noise from
        ``noise`` (the largest relative change), else ``DEFAULT_EQUIVALENCE_MARGIN``.
    noise : DataFrame, optional
        :func:`read_noise`.

    Returns
    -------
    per_coordinate : DataFrame
    summary : DataFrame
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
            margins, margin_from = _equivalence_margins(R, bone, k, options, noise)
            signed = stats.signed_rank_tests(PR, PL)  # every coordinate in one call
            coordinate_rows = [
                _coordinate_row(bone, group, i, R, L, PR, PL, signed[i], margins[i], margin_from) for i in range(k)
            ]
            per_coordinate += coordinate_rows
            rank_p = [r["rank_sum_p"] for r in coordinate_rows]
            signed_p = [r["signed_rank_p"] for r in coordinate_rows]
            equivalent = [i < n and r["equivalence_p"] < options.alpha for i, r in enumerate(coordinate_rows)]
            flip = stats.paired_sign_flip_test(
                PR[:, :n], PL[:, :n], n_permutations=options.n_permutations, seed=options.seed
            )
            row = {"bone": bone, "group": group, "n_right": len(R), "n_left": len(L), "n_pairs": len(paired)}
            for name, p in (("rank_sum", np.array(rank_p)), ("signed_rank", np.array(signed_p))):
                ok = np.isfinite(p)
                j = int(np.nanargmin(p)) if ok.any() else None
                row[f"{name}_min_p"] = _num(p[j]) if j is not None else np.nan
                row[f"{name}_min_p_coordinate"] = j + 1 if j is not None else np.nan
                row[f"{name}_min_p_holm"] = _num(np.nanmin(stats.holm(p))) if j is not None else np.nan
            row.update(
                {
                    "paired_permutation_p": _num(flip.p_value),
                    "paired_permutation_method": flip.method,
                    "n_coordinates": n,
                    # No pairs, no equivalence test: "0 equivalent" would read as a finding.
                    "equivalent_coordinates": int(sum(equivalent)) if len(paired) >= 2 else np.nan,
                    "reason": flip.reason,
                }
            )
            if options.dominance:
                row.update(_dominance(PR[:, :n], PL[:, :n], [right[s] for s in paired], options))
            summary.append(row)
    return _frame(per_coordinate), _frame(summary)


def _coordinate_row(bone, group, i: int, R, L, PR, PL, sr, margin: float, margin_from: str) -> dict:
    """Coordinate ``i`` of a bone and group: the rank-sum test (right and left as two samples), the
    signed-rank test ``sr`` and the paired equivalence test (the subjects with both sides)."""
    rs = stats.rank_sum_test(R[:, i], L[:, i])
    tost = stats.paired_equivalence_test(PR[:, i], PL[:, i], margin)
    n_pairs = len(PR)
    return {
        "bone": bone,
        "group": group,
        "coordinate": i + 1,
        "n_right": len(R),
        "n_left": len(L),
        "n_pairs": n_pairs,
        "rank_sum_p": _num(rs.p_value),
        "rank_biserial": _num(2 * rs.statistic / (len(R) * len(L)) - 1) if rs.p_value is not None else np.nan,
        "signed_rank_p": _num(sr.p_value),
        "paired_rank_biserial": (
            _num(2 * sr.statistic / (n_pairs * (n_pairs + 1) / 2) - 1) if sr.p_value is not None else np.nan
        ),
        "mean_right_minus_left": _num(np.mean(PR[:, i] - PL[:, i])) if n_pairs else np.nan,
        "equivalence_margin": _num(margin),
        # The margin in between-subject SDs of the right sides: what a reader can judge it by.
        "equivalence_margin_sd": _num(margin / np.std(R[:, i], ddof=1))
        if len(R) >= 2 and np.std(R[:, i]) > 0
        else np.nan,
        "equivalence_margin_from": margin_from,
        "equivalence_p": _num(tost.p_value),
        "reason": "; ".join(x for x in (rs.reason, sr.reason) if x),
    }


DOMINANT = {"right": True, "r": True, "left": False, "l": False}


def _dominance(PR, PL, members, options: StudyOptions) -> dict:
    """The left/right summary's side test adjusted for ``options.dominance``, and the dominance test."""
    values = [str(r.get(options.dominance, "")).strip().lower() for r in members]
    out = {
        "dominance": options.dominance,
        "n_dominant_right": values.count("right") + values.count("r"),
        "n_dominant_left": values.count("left") + values.count("l"),
        "side_adjusted_p": np.nan,
        "dominance_p": np.nan,
        "dominance_reason": "",
    }
    odd = sorted(set(v for v in values if v not in DOMINANT))
    if odd:
        out["dominance_reason"] = (
            f"{options.dominance} is not left or right for some subjects: {', '.join(map(repr, odd))}"
        )
        return out
    side, dominance = stats.side_and_dominance(
        PR, PL, [DOMINANT[v] for v in values], n_permutations=options.n_permutations, seed=options.seed
    )
    out.update(side_adjusted_p=_num(side.p_value), dominance_p=_num(dominance.p_value), dominance_reason=side.reason)
    return out


def _equivalence_margins(R: np.ndarray, bone: str, k: int, options: StudyOptions, noise):
    """``(margins, where from)``: the equivalence margin of each coordinate, in its own units."""
    if options.equivalence_margin is None and noise is not None:
        mine = noise[noise["bone"] == bone]
        columns = [f"rel_err_{i}" for i in range(1, k + 1)]
        if len(mine) and all(c in mine for c in columns) and len(R):
            return mine[columns].max().to_numpy(float) * R.mean(axis=0), "segmentation noise"
    share = DEFAULT_EQUIVALENCE_MARGIN if options.equivalence_margin is None else options.equivalence_margin
    mean = R.mean(axis=0) if len(R) else np.full(k, np.nan)
    return share * mean, f"{share:g} of the mean"
