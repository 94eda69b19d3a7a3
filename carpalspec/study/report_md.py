"""The study's report stage: ``report.md`` (and ``report.html`` from the same lines), and Table 1 in the
paper's layout.

This module only arranges what the earlier stages computed and wrote; it computes no statistic.
"""

from __future__ import annotations

import functools
from pathlib import Path

from .._files import atomic_write
from ..provenance import package_versions
from ..tables import KINDS, present, records
from .analysis import StudyOptions, group_names
from .batch import GpsParameters


def _p(value, spec: str = ".4f") -> str:
    """A table cell: the number formatted, or ``n/a`` for an untestable (NaN) cell."""
    return format(float(value), spec) if present(value) else "n/a"


def table1_markdown(t1, options: StudyOptions) -> str:
    """Table 1 in the paper's layout: MANOVA and permutation p per bone, right and left wrist."""
    t1 = records(t1)
    bones = list(dict.fromkeys(r["bone"] for r in t1))
    get = {(r["bone"], r["side"]): r for r in t1}
    groups = t1[0]["groups"] if t1 else ""
    statistic = {"mean_distance": "distance between the group means",
                 "hotelling": "Hotelling's T^2"}[options.statistic]
    intro = (f"p-values comparing {groups} per bone on the first {options.n_coordinates} normalised GPS "
             f"coordinates: MANOVA (Hotelling T^2, exact F) and permutation test ({statistic}).")
    if " vs " not in groups:
        intro = ("No group comparison: the cohort has one group (a demographics table with a group "
                 "column, `--demographics` and `--group-column`, gives the groups).")
    lines = [intro, "",
             "| Bone | Right MANOVA | Right permutation | Left MANOVA | Left permutation |",
             "| --- | --- | --- | --- | --- |"]
    notes = []
    for bone in bones:
        cellsx = []
        for side in ("right", "left"):
            row = get.get((bone, side))
            if row is None:
                cellsx += ["no meshes", "no meshes"]
                continue
            cellsx += [_p(row.get("manova_p")), _p(row.get("permutation_p"))]
            if row.get("reason"):
                notes.append(f"- {bone}, {side}: {row['reason']}")
        lines.append(f"| {bone} | " + " | ".join(cellsx) + " |")
    return "\n".join(lines + ([""] + ["n/a: the test cannot be computed:"] + notes if notes else [])) + "\n"


def _versions() -> str:
    return ", ".join(f"{name} {v}" for name, v in package_versions().items())


def _backends(table) -> str:
    counts = {}
    for row in table:
        counts[row.get("backend") or "unknown"] = counts.get(row.get("backend") or "unknown", 0) + 1
    return ", ".join(f"{name} ({n} meshes)" for name, n in counts.items()) or "none (no mesh computed)"


def _md_table(rows, columns, headers) -> list[str]:
    out = ["| " + " | ".join(headers) + " |", "|" + " --- |" * len(headers)]
    for r in rows:
        out.append("| " + " | ".join(str(r.get(c, "")) for c in columns) + " |")
    return out


def _local_section(local, options: StudyOptions) -> list[str]:
    """``study --local``: mean bones, the per-vertex maps' regions, matched modes."""
    if local is None:
        return []
    lines = ["## Where on the bone", "",
             "Per bone and side, every mesh was mapped onto one template (the subject nearest the atlas mean; "
             f"correspondences pre-aligned by {'principal axes' if options.prealign == 'axes' else 'centroid and size only'}, "
             "then ICP with scale and closest points), superimposed by resistant generalised Procrustes, and "
             "mapped once more from that mean bone. Each subject's normal displacement from the mean (size removed, "
             "mm at the mean size) is tested at every vertex between the first two groups: Welch t (with a floor on "
             f"the standard error), TFCE on the mesh, and Hotelling's T^2 of the 3-D displacement, with "
             f"family-wise error control by the maximum over the vertices under {options.local_permutations} "
             "relabellings. `local/<bone>_<side>.vtp` holds the maps on the mean bone (ParaView, Slicer); the "
             f"regions below are TFCE p_FWE < {options.alpha:g}.", ""]
    shapes = records(local.mean_shapes)
    if shapes:
        lines += _md_table([{**r, "d": f"{float(r['correspondence_distance_mean']):.2%}",
                             "g": f"{float(r['mean_shape_gps_distance']):.3g} ({float(r['mean_shape_gps_distance']) / float(r['atlas_sd']):.2f} SD)",
                             "a": f"{float(r['significant_area']):.1f}"} for r in shapes],
                           ["bone", "side", "template", "n_subjects", "d", "g", "a"],
                           ["bone", "side", "template", "subjects", "mean correspondence distance / sqrt(area)",
                            "mean bone's GPS to the atlas mean", "significant area (mm^2)"]) + [""]
    regions = records(local.regions)
    if regions:
        lines += _md_table([{**r, "a": f"{float(r['area']):.1f}", "t": f"{float(r['peak_t']):.1f}",
                             "at": f"({float(r['peak_x']):.1f}, {float(r['peak_y']):.1f}, {float(r['peak_z']):.1f})"}
                            for r in regions],
                           ["bone", "side", "region", "vertices", "a", "t", "at"],
                           ["bone", "side", "region", "vertices", "area (mm^2)", "peak t", "peak at (mean bone)"]) + [""]
    else:
        lines += ["No region is significant.", ""]
    modes = records(local.subjects)
    if modes:
        n = options.n_coordinates
        firsts = {}
        for r in modes:
            firsts.setdefault((r["bone"], r["side"]), []).append(int(r["first_swapped"]))
        lines += ["Modes matched to the mean bone's (`local/subjects.csv`: each subject's mode for each of the mean "
                  "bone's, by an assignment on the functional map); `local/table1_matched.csv` is Table 1 on the "
                  "GPS of the matched modes (`local/gps_matched.csv`).", ""]
        for (bone, side), first in firsts.items():
            inside = [f for f in first if 0 < f <= n]
            lines.append(f"- {bone} {side}: {len(inside)} of {len(first)} subjects have modes out of the mean bone's "
                         f"order within the first {n} coordinates" + (f" (the earliest at {min(inside)})" if inside else ""))
        lines.append("")
    for r in records(local.failures):
        lines.append(f"- not mapped: {r['bone']} {r['side']}: {r['reason']}")
    return lines + [""]


def write_report(output: Path, cohort, table, failures, stats, params: GpsParameters,
                 options: StudyOptions, synthetic: bool, files, notes=(), command: str = "") -> Path:
    """``report.md`` (and ``report.html`` from the same lines): data, parameters and versions, then each
    result with its figure. ``stats`` is the tables stage's result (None when no mesh was computed);
    ``files`` the names written, so that the report shows only figures that exist."""
    lines = _header(cohort, table, failures, params, options, synthetic, notes, command)
    if not table:
        lines += ["No mesh could be computed, so there are no statistics.", ""]
        return _write_md(output, lines, synthetic)
    figure = functools.partial(_figure_lines, files)
    lines += _cohort_section(table, figure)
    lines += _table1_section(stats, options, figure)
    lines += _reviewer_section(records(stats.table1), options)
    lines += _size_section(stats, params, options, figure)
    lines += _left_right_section(stats, options)
    lines += _atlas_section(stats, figure)
    lines += _noise_section(stats.segmentation_noise, options)
    lines += _association_section(stats.association, options)
    lines += _local_section(stats.local, options)
    lines += ["## Conventions", "",
              "- GPS: `1/sqrt(lambda_i A)` (scale-invariant; the paper's text says 'square of the surface "
              "area', which is not), unnormalised `1/sqrt(lambda_i)`.",
              "- Exact permutation p-values: the fraction of all relabellings, the observed one included, "
              "whose statistic is at least the observed; Monte Carlo: (b + 1) / (m + 1).",
              "- A cell that cannot be tested has an empty p-value and its reason in the `reason` column.",
              "", "## Files", ""] + [f"- `{f}`" for f in files]
    return _write_md(output, lines, synthetic)


def _figure_lines(files, name: str, alt: str, intro: str = "") -> list[str]:
    """A figure of the report with its introduction, or nothing when the study did not draw it."""
    if name not in files:
        return []
    return ([intro, ""] if intro else []) + [f"![{alt}]({name})", ""]


def _header(cohort, table, failures, params, options, synthetic, notes, command) -> list[str]:
    lines = ["# carpalspec population study", ""]
    if synthetic:
        lines += ["**SYNTHETIC DATA.** Every mesh of this study is a generated phantom "
                  "(`carpalspec.phantoms`), not a bone. The numbers show what the method does on "
                  "effects of known size; they say nothing about anatomy.", ""]
    lines += [f"- Data: {cohort.source}",
              f"- Meshes: {len(cohort.rows)} in the cohort, {len(table)} computed, {len(failures)} failed"
              + (" (see `failures.csv`)" if failures else ""),
              f"- Left bones mirrored by carpalspec: {'yes' if cohort.mirror_left else 'no'} "
              "(mirroring changes no eigenvalue, so no GPS value; it matters only for point-wise use)",
              f"- Spectra: k = {params.k} non-trivial eigenvalues, stiffness {params.stiffness}, "
              f"mass {params.mass}, tolerance {params.tol:g}, repair {'on' if params.repair else 'off'}",
              f"- Statistics: first {options.n_coordinates} coordinates"
              + (f" ({options.coordinates_reason})" if options.coordinates_reason else "")
              + f", alpha {options.alpha:g}, "
              f"permutation statistic {options.statistic}, "
              f"{options.n_permutations} random relabellings when exact enumeration exceeds 200,000, "
              f"classifier with {options.classifier_permutations} permutations, seed {options.seed}",
              f"- Versions: {_versions()}",
              f"- Solved by (sparse Cholesky backend): {_backends(table)}"]
    lines += ([f"- Command: `{command}`"] if command else []) + [""]
    for f in failures:
        lines.append(f"- failed: `{f.row.get('path')}`: {f.reason}")
    lines += [f"- note: {n}" for n in notes]
    return lines


def _cohort_section(table, figure) -> list[str]:
    counts = {}
    for r in table:
        counts.setdefault((r["bone"], r["side"]), {}).setdefault(r["group"], 0)
        counts[(r["bone"], r["side"])][r["group"]] += 1
    names = group_names(table)
    lines = ["## Cohort", ""]
    lines += figure("cohort.png", "cohort", "Every mesh, seen along its smallest principal axis (a row per bone "
                    "and side, a column per subject; a failed mesh is a red cell with its reason):")
    lines += _md_table(
        [{"bone": b, "side": s, **c} for (b, s), c in counts.items()], ["bone", "side"] + names,
        ["bone", "side"] + names) + [""]
    lines += ["## Spectra against Weyl's law", ""]
    lines += figure("weyl.png", "spectra", "`lambda_i A` of every mesh against `i`, with Weyl's asymptote "
                    "`4 pi i`: a mesh outside the band of the others (a defect, a mislabelled bone) stands out.")
    return lines


def _table1_section(stats, options, figure) -> list[str]:
    lines = ["## Table 1: group differences per bone and side", "",
             table1_markdown(records(stats.table1), options), "",
             "`table1.csv` adds the statistics, degrees of freedom, Holm and Benjamini-Hochberg "
             "adjusted p-values (one family per side, across its bones), the largest Hedges' g, and "
             "the accuracy of a cross-validated classifier with its permutation p-value.", "",
             "## Figure 4: fewest leading GPS coordinates with p < "
             f"{options.alpha:g} (permutation test)", ""]
    lines += figure("figure4.png", "figure 4")
    lines += figure("p_curves.png", "p against coordinates",
                    "The permutation p-value for every number of leading coordinates, from the same "
                    "relabellings (`p_curves.csv`): Figure 4 reads off where each line first falls below "
                    f"{options.alpha:g}.")
    return lines


def _size_section(stats, params, options, figure) -> list[str]:
    t1 = records(stats.table1)
    lines = ["## Size: the same tests on unnormalised GPS (paper section 3.3)", "",
              f"The {KINDS['gps_raw']} keeps the bone's size; the {KINDS['gps']} removes it. "
              f"'> {params.k}': p < {options.alpha:g} is not reached with all {params.k} coordinates; "
              f"'unattainable': the subjects allow no p below {options.alpha:g} (3 vs 3 relabellings give "
              "0.1 at best), so the test could not have found a difference.", ""]
    lines += figure("effect_sizes.png", "effect sizes", "Hedges' g per bone, side and coordinate (`effect_sizes.csv`):")

    def fewest(r, prefix):
        from ..viz.plots import fewest_mark

        k = r.get(f"{prefix}min_coordinates")
        return str(int(k)) if present(k) else fewest_mark(r, prefix, params.k, options.alpha)

    size_rows = [{**r, "p": _p(r.get("permutation_p")), "rp": _p(r.get("raw_permutation_p")),
                  "k": fewest(r, ""), "rk": fewest(r, "raw_"),
                  "g": _p(r.get("max_abs_hedges_g"), ".2f"),
                  "acc": (f"{_p(r.get('classifier_accuracy'), '.2f')} (p {_p(r.get('classifier_p'))})"
                          if present(r.get("classifier_accuracy")) else "n/a")} for r in t1]
    lines += _md_table(size_rows, ["bone", "side", "p", "k", "rp", "rk", "g", "acc"],
                       ["bone", "side", "permutation p", "fewest coords", "raw permutation p",
                        "raw fewest coords", "max abs Hedges' g", "classifier accuracy"]) + [""]
    return lines


def _left_right_section(stats, options) -> list[str]:
    lr = records(stats.left_right_summary)
    lines = ["## Left vs right", "",
              "Per bone and group, the smallest p over the coordinates of the Wilcoxon rank-sum "
              "test (right and left as two samples, the paper's test) and of the Wilcoxon "
              "signed-rank test (paired by subject), raw and Holm-adjusted over the coordinates, and "
              "a paired sign-flip permutation test on the first "
              f"{options.n_coordinates} coordinates. Each subject contributes both hands, so the "
              "data are paired: the signed-rank test compares each bone with its own other side and "
              "is not blurred by the differences between subjects. Per-coordinate results: "
              "`left_right.csv`. 'No difference' is not shown by a large p: the last column counts the "
              f"coordinates (of the first {options.n_coordinates}) that a paired equivalence test (TOST) shows "
              f"within its margin at p < {options.alpha:g}: "
              + (f"+-{options.equivalence_margin:g} between-subject SDs." if options.equivalence_margin is not None
                 else "the bone's segmentation noise where `--segmentation-noise` gives it, else +-0.5 "
                      "between-subject SDs (`equivalence_margin_from` in `left_right.csv`)."), ""]
    lines += _md_table([{**r, "rs": _p(r.get("rank_sum_min_p")), "rsh": _p(r.get("rank_sum_min_p_holm")),
                         "sr": _p(r.get("signed_rank_min_p")), "srh": _p(r.get("signed_rank_min_p_holm")),
                         "pp": _p(r.get("paired_permutation_p")),
                         "eq": r.get("equivalent_coordinates", "")} for r in lr],
                       ["bone", "group", "n_pairs", "rs", "rsh", "sr", "srh", "pp", "eq"],
                       ["bone", "group", "pairs", "rank-sum min p", "Holm", "signed-rank min p", "Holm",
                        "paired permutation p", "equivalent"]) + [""]
    if options.dominance:
        lines += [f"Hand dominance (`{options.dominance}`): right minus left is modelled as a side effect plus a "
                  "dominance effect (+ where the right hand is dominant, - where the left is), each tested "
                  "adjusted for the other by sign flips of the residuals of the model without it, on the first "
                  f"{options.n_coordinates} coordinates (`side_adjusted_p`, `dominance_p` in "
                  "`left_right_summary.csv`). When every subject has the same dominant hand the two cannot be "
                  "told apart.", ""]
        lines += _md_table([{**r, "sa": _p(r.get("side_adjusted_p")), "dp": _p(r.get("dominance_p")),
                             "why": r.get("dominance_reason", "")} for r in lr],
                           ["bone", "group", "n_dominant_right", "n_dominant_left", "sa", "dp", "why"],
                           ["bone", "group", "right-dominant", "left-dominant", "side adjusted p", "dominance p",
                            "reason"]) + [""]
    return lines


def _atlas_section(stats, figure) -> list[str]:
    atlas = records(stats.atlas)
    outliers = [r for r in records(stats.atlas_distances) if r["outlier"]]
    lines = ["## Shape atlas (eq. 9)", "",
              "Per bone and side, pooled over the groups: the mean GPS vector and the variance "
              "sigma^2 = 1/N sum |GPS(S_n) - mean|^2 (`atlas.csv`); each mesh's distance to its atlas "
              "and a robust z-score (distance minus median, over 1.4826 MAD), flagged above 3.5 "
              "(`atlas_distances.csv`); all pairwise distances in `distance_matrices/`.", ""]
    lines += _md_table([{**r, "v": f"{float(r['variance']):.3g}"} for r in atlas],
                       ["bone", "side", "n", "v", "n_outliers"], ["bone", "side", "n", "variance", "outliers"])
    lines += [""] + [f"- outlier: {r['bone']} {r['side']} subject {r['subject']} (robust z {float(r['robust_z']):.1f})"
                     for r in outliers]
    lines += [""] + figure("atlas_scores.png", "atlas scores") + figure("distance_matrices.png", "distance matrices")
    lines += figure("embedding.png", "GPS shape space")
    return lines


def _reviewer_section(t1, options: StudyOptions) -> list[str]:
    """Beside the paper's tests: which are well-posed at this n, and the tests that do not
    depend on choices made after seeing the data (two-group cells only)."""
    rows = [r for r in t1 if present(r.get("standardized_p"))]
    if not rows:
        return []
    n = options.n_coordinates
    lines = ["## Methods a reviewer will ask about", "",
             "The tables above are the paper's tests. Beside them, on the same relabellings: ",
             f"- **Hotelling / MANOVA on {n} coordinates** has `n - {n} - 1` error degrees of freedom; below "
             f"{n} of them it is ill-posed here (power ~10% at 2 error df even for a Mahalanobis distance of 2, "
             "and a pooled covariance near singular), so read its p as the paper's, not as evidence.",
             f"- **standardised**: the permutation test of the sum of the {n} coordinates' squared t values (each "
             "on the scale of its own within-group SD; the paper's mean distance is dominated by GPS_1, which "
             "carries most of the variance); **shrinkage Hotelling**: Hotelling's statistic with the "
             "Ledoit-Wolf shrunk correlation, well-posed at any n; both by permutation.",
             f"- **max-T**: the smallest per-coordinate p adjusted for the maximum over the {n} coordinates "
             "(Westfall-Young; `effect_sizes.csv` has every coordinate's, with the 95% interval of Hedges' g).",
             "- **figure 4, adjusted**: the p of 'the fewest coordinates with p < "
             f"{options.alpha:g}' that accounts for choosing the prefix (the permutation distribution of the "
             "smallest prefix p); the raw count is a selected statistic.",
             f"- **largest |g|**: the largest |Hedges' g| over the {n} coordinates is inflated by the choice; its "
             "95% point under relabelling is given beside it, and its p equals the smallest max-T p.",
             "- **power**: of the paper's permutation test and the standardised one at this n, simulated (100 "
             "studies) from the cell's pooled covariance and observed difference, which chance inflates: an "
             "upper estimate (`carpalspec power` for other sizes and effects).", ""]
    table = []
    for r in rows:
        df2 = r.get("manova_df2")
        hotelling = (f"ill-posed ({int(df2)} error df)" if present(df2) and df2 < n
                     else f"{int(df2)} error df" if present(df2) else "not computable")
        table.append({"bone": r["bone"], "side": r["side"], "n": r["n"], "hot": hotelling,
                      "paper": _p(r.get("permutation_p")), "std": _p(r.get("standardized_p")),
                      "shr": _p(r.get("shrinkage_hotelling_p")),
                      "maxt": (f"{_p(r.get('max_t_min_p'))} (GPS {int(r['max_t_coordinate'])}, g in "
                               f"[{float(r['max_t_hedges_g_ci_low']):.2f}, {float(r['max_t_hedges_g_ci_high']):.2f}])"
                               if present(r.get("max_t_coordinate")) else "n/a"),
                      "pow": (f"{float(r['power_permutation']):.2f} / {float(r['power_standardized']):.2f}"
                              if present(r.get("power_permutation")) else "n/a"),
                      "sel": _p(r.get("min_coordinates_selection_p")),
                      "g": (f"{float(r['max_abs_hedges_g']):.2f} (null 95%: {float(r['max_abs_hedges_g_null95']):.2f})"
                            if present(r.get("max_abs_hedges_g")) else "n/a")})
    keys = ["bone", "side", "n", "hot", "paper", "std", "shr", "maxt", "sel", "g", "pow"]
    heads = ["bone", "side", "n", "Hotelling", "paper's permutation p", "standardised p", "shrinkage Hotelling p",
             "smallest max-T p (95% interval of its g)", "figure 4 selection p", "largest abs g",
             "power (paper's / standardised)"]
    if options.covariates:
        what = ", ".join(options.covariates)
        lines[-1:-1] = [f"- **adjusted for {what}**: the standardised statistic's group test with the covariates "
                        "in the model, by permutation of the residuals of the model without the group "
                        "(Freedman-Lane), and MANCOVA (Wilks) as its parametric peer."]
        for t, r in zip(table, rows):
            t["adj"] = f"{_p(r.get('adjusted_p'))} (MANCOVA {_p(r.get('mancova_p'))})"
        keys.append("adj")
        heads.append(f"adjusted for {what}")
    return lines + _md_table(table, keys, heads) + [""]


def _association_section(table, options: StudyOptions) -> list[str]:
    if table is None:
        return []
    rows = [r for r in records(table) if r["coordinate"] == 0]
    adjusted = ", ".join(list(options.covariates) + ["the group"]) if options.covariates else "the group (two groups)"
    lines = ["## Association with " + ", ".join(options.continuous), "",
             f"Per bone and side, all subjects: the multivariate test of the first {options.n_coordinates} "
             f"coordinates (sum of squared t by Freedman-Lane permutation, adjusted for {adjusted}; MANCOVA "
             "as its peer); every coordinate's t and p in `association.csv`.", ""]
    return lines + _md_table([{**r, "pp": _p(r.get("p")), "mp": _p(r.get("mancova_p"))} for r in rows],
                             ["bone", "side", "variable", "n", "pp", "mp", "reason"],
                             ["bone", "side", "variable", "n", "permutation p", "MANCOVA p", "reason"]) + [""]


def _noise_section(noise, options: StudyOptions) -> list[str]:
    """Per bone and side, the coordinates whose segmentation noise is not small against the spread."""
    from ..sensitivity.tessellation import RELIABLE_RATIO

    if noise is None:
        return []
    lines = ["## Segmentation noise against the population's spread", "",
             f"From `--segmentation-noise` (`carpalspec robustness --segmentation`): per coordinate, the largest "
             "relative GPS change over the mask perturbations of that bone, over the coordinate's between-subject "
             f"relative SD in this study. At a ratio of {RELIABLE_RATIO:g} or more, re-segmenting the bone moves the "
             f"coordinate by a tenth of the population's spread or more (it adds >= 1% to its variance): such "
             f"coordinates among the first {options.n_coordinates} tested are listed (`segmentation_noise.csv` "
             "has every ratio).", ""]
    rows = records(noise)
    if not rows:
        return lines + ["No bone of the study has segmentation-noise rows (bone names must match).", ""]
    cells_ = {}
    for r in rows:
        cells_.setdefault((r["bone"], r["side"]), []).append(r)
    table = []
    for (bone, side), members in cells_.items():
        noisy = [m for m in members if not m["reliable"]]
        worst = max(members, key=lambda m: float(m["ratio"]))
        table.append({"bone": bone, "side": side, "noisy": ", ".join(str(m["coordinate"]) for m in noisy) or "none",
                      "worst": f"{float(worst['ratio']):.2g} (GPS {worst['coordinate']}, {worst['perturbation']})"})
    return lines + _md_table(table, ["bone", "side", "noisy", "worst"],
                             ["bone", "side", f"coordinates with ratio >= {RELIABLE_RATIO:g}", "largest ratio"]) + [""]


def _write_md(output: Path, lines, synthetic: bool) -> Path:
    """``report.md``, and ``report.html`` made from the same lines."""
    from .report_html import report_html

    path = output / "report.md"
    with atomic_write(path) as handle:
        handle.write("\n".join(lines) + "\n")
    with atomic_write(output / "report.html") as handle:
        handle.write(report_html(lines, output, synthetic=synthetic))
    return path
