"""Sections of ``report.md`` beside the paper's: the reviewer's tests, associations, segmentation
noise, where on the bone; and the Markdown cells they share.
"""

from __future__ import annotations

import re

from ..tables import present, records
from .analysis import StudyOptions


def _p(value, spec: str = ".4f") -> str:
    """A table cell: the number formatted, or ``n/a`` for an untestable (NaN) cell."""
    return format(float(value), spec) if present(value) else "n/a"


def permutation_p(value, smallest, alpha: float) -> str:
    """A permutation p's cell, marked when the relabellings allow no p below ``alpha`` (``smallest``:
    the smallest p they can give; 2 vs 2 gives 1/3 at best): such a p could not have been small."""
    text = _p(value)
    if present(value) and present(smallest) and float(smallest) >= alpha:
        return f"{text} (unattainable: p >= {float(smallest):.2g})"
    return text


# What would make a name markup: a line break (handled apart), a table pipe, a code span, emphasis,
# a link or image, an HTML tag. (``>`` and ``#`` act only at a line's start, ``_`` not inside a word.)
_MARKDOWN = re.compile(r"([\\`*\[\]!<|])")


def md(value) -> str:
    """``value`` as Markdown text that stays text: every character Markdown (or the report's HTML)
    would read as markup escaped with a backslash, line breaks shown as ``\\n``. Every name that
    comes from the data (groups, subjects, files, reasons) goes into the report through here, so a
    name cannot start a line, a table cell or an image of its own."""
    text = str(value).replace("\r\n", "\n").replace("\r", "\n")
    return _MARKDOWN.sub(r"\\\1", text).replace("\n", "\\n")


def _md_table(rows, columns, headers) -> list[str]:
    out = ["| " + " | ".join(md(h) for h in headers) + " |", "|" + " --- |" * len(headers)]
    for r in rows:
        out.append("| " + " | ".join(md(r.get(c, "")) for c in columns) + " |")
    return out


_LOCAL_TEST_WORDS = {"tfce": "TFCE", "max-t": "the maximum |t| (max-t)"}


def _local_section(local, options: StudyOptions) -> list[str]:
    """``study --local``: mean bones, the per-vertex maps' regions, matched modes."""
    if local is None:
        return []
    lines = [
        "## Where on the bone",
        "",
        "Per bone and side, every mesh was mapped onto one template (the subject nearest the atlas mean; "
        "correspondences pre-aligned by "
        f"{'principal axes' if options.prealign == 'axes' else 'centroid and size only'}, "
        "then resistant ICP with scale, each template vertex taken along its normal to the subject's surface, "
        "so a local feature is measured at its height, not slid off), superimposed by resistant generalised "
        "Procrustes, and mapped once more from that mean bone. Each subject's normal displacement from the "
        "mean (size removed, "
        "mm at the mean size) is tested at every vertex between the first two groups: Welch t (with a floor on "
        f"the standard error), TFCE on the mesh, and Hotelling's T^2 of the 3-D displacement, with "
        f"family-wise error control by the maximum over the vertices under {options.local_permutations} "
        "relabellings. `local/<bone>_<side>.vtp` holds the maps on the mean bone (ParaView, Slicer). The "
        f"regions below are those of both family-wise tests, TFCE's and the maximum |t|'s (max-t), at p_FWE < "
        f"{options.alpha:g}; the conclusion rests on {_LOCAL_TEST_WORDS[options.local_test]} (`--local-test`). "
        "TFCE gains where a difference is broad, max-t where it is narrow and high. "
        "The pipeline's resolution is the 95th percentile "
        "of the displacement that remeshed copies of the mean bone get from it through the same steps: "
        "a difference that small may be the pipeline's own change, not the bones'.",
        "",
    ]
    lines += _mean_shapes_lines(records(local.mean_shapes))
    regions = records(local.regions)
    shown = {r["method"] for r in regions}
    for method in (m for m in _LOCAL_TEST_WORDS if m not in shown):
        lines.append(f"No region is significant by {_LOCAL_TEST_WORDS[method]}.")
    if len(shown) < len(_LOCAL_TEST_WORDS):
        lines.append("")
    if regions:
        lines += _md_table(
            [
                {
                    **r,
                    "a": f"{float(r['area']):.1f}",
                    "t": f"{float(r['peak_t']):.1f}",
                    "m": f"{float(r['peak_difference']):.3g}",
                    "at": f"({float(r['peak_x']):.1f}, {float(r['peak_y']):.1f}, {float(r['peak_z']):.1f})",
                }
                for r in regions
            ],
            ["bone", "side", "method", "region", "vertices", "a", "t", "m", "at"],
            [
                "bone",
                "side",
                "test",
                "region",
                "vertices",
                "area (mm^2)",
                "peak t",
                "difference there (mm)",
                "peak at (mean bone)",
            ],
        ) + [""]
    lines += _matched_modes_lines(records(local.subjects), options.n_coordinates)
    lines += _shape_model_lines(local, options)
    lines += _difference_lines(local, options)
    for r in records(local.failures):
        lines.append(f"- not mapped: {md(r['bone'])} {md(r['side'])}: {md(r['reason'])}")
    return lines + [""]


def _shape_model_lines(local, options: StudyOptions) -> list[str]:
    """The shape modes of each cell: how many carry 90% of the variance in each space, and the
    model's generalisation and specificity at that many."""
    shapes = [r for r in records(local.mean_shapes) if present(r.get("shape_modes_90"))]
    if not shapes:
        return []
    quality = records(local.model_quality)

    def at(r, column):
        m = int(r["shape_modes_90"])
        q = [x for x in quality if (x["bone"], x["side"], x["space"]) == (r["bone"], r["side"], "shape")]
        q = [x for x in q if int(x["n_modes"]) == min(m, len(q))]
        return f"{float(q[0][column]):.3g} +- {float(q[0][column.replace('_mm', '_sd')]):.2g}" if q else ""

    rows = [{**r, "g": at(r, "generalisation_mm"), "s": at(r, "specificity_mm"), "n": r["n_subjects"]} for r in shapes]
    drawn = f"the first {options.shape_modes} as meshes" if options.shape_modes else "no mode drawn (--shape-modes 0)"
    return [
        "### Shape modes",
        "",
        "PCA of the superimposed vertex positions with size removed (shape) and kept (form), and of the GPS "
        "vectors (the same subjects), per bone and side. Generalisation is the RMS distance per vertex of a "
        "left-out subject to its reconstruction by the others' modes, specificity that of a random model shape "
        "to its nearest subject (mean +- SD), both with as many shape modes as carry 90% of the variance "
        f"(`local/shape_modes.csv`, `shape_scores.csv`, `model_quality.csv`, `model_quality.png`; {drawn} at "
        "-2..+2 SD, `local/<bone>_<side>_mode<i>_<s>sd.vtp`, and the strip `<bone>_<side>_modes.png`).",
        "",
        *_md_table(
            rows,
            ["bone", "side", "n", "shape_modes_90", "form_modes_90", "gps_modes_90", "g", "s"],
            [
                "bone",
                "side",
                "subjects",
                "shape modes for 90%",
                "form modes",
                "GPS modes",
                "generalisation (mm)",
                "specificity (mm)",
            ],
        ),
        "",
        "![Shape model quality: compactness, generalisation and specificity](local/model_quality.png)",
        "",
    ]


def _difference_lines(local, options: StudyOptions) -> list[str]:
    """The groups' difference as a shape (the discriminant), the distance maps, the covariates' maps
    and the joint spaces."""
    shapes = [r for r in records(local.mean_shapes) if present(r.get("discriminant_p"))]
    if not shapes:
        return []
    lines = [
        "### Group differences as shapes",
        "",
        "Fisher's discriminant of the superimposed shapes (size removed) on all their principal scores, the "
        "within-group covariance shrunk by the Ledoit-Wolf intensity; each subject projected on the direction "
        "fitted without it (`local/discriminant.csv`), the separation Welch's t of those projections and its "
        f"p one-sided over {options.local_permutations} relabellings of the whole cross-validation. The "
        "distance map is each subject's signed distance to the mean bone (`local/<bone>_<side>_distances.vtp`), "
        "tested per vertex as the displacement. The mean bone's `.vtp` holds the groups' mean "
        "difference (`group_difference`), the direction (`discriminant`) and the distance maps.",
        "",
        *_md_table(
            [
                {
                    **r,
                    "t": f"{float(r['discriminant_separation']):.2f}",
                    "p": f"{float(r['discriminant_p']):.3g}",
                    "s": f"{float(r['discriminant_shrinkage']):.2f}",
                    "d": f"{float(r['mean_difference_max_mm']):.3g}",
                    "a": f"{float(r['distance_significant_area']):.1f}",
                }
                for r in shapes
            ],  # fmt: skip
            ["bone", "side", "t", "p", "s", "d", "a"],
            [
                "bone",
                "side",
                "separation t",
                "p",
                "shrinkage",
                "largest mean difference (mm)",
                f"distance map: area at p_FWE < {options.alpha:g}, {options.local_test} (mm^2)",
            ],  # fmt: skip
        ),
        "",
    ]
    for r in records(local.covariate_maps):
        if present(r.get("reason")):
            lines.append(f"- {md(r['bone'])} {md(r['side'])}: {md(r['variable'])} not mapped: {md(r['reason'])}")
            continue
        lines.append(
            f"- {md(r['bone'])} {md(r['side'])}: {md(r['variable'])} (within the groups): smallest p_FWE "
            f"{float(r['min_p_fwe']):.3g}, {float(r['significant_area']):.1f} mm^2 at p_FWE < {options.alpha:g}, "
            f"{float(r['peak_slope']):.3g} mm per unit at its largest |t| (`local/covariate_maps.csv`)"
        )
    for r in records(local.joint_space_tests):
        if int(r["overlapping"]):
            lines.append(
                f"- joint space {md(r['bone'])} to {md(r['to_bone'])}, {md(r['side'])}: in {int(r['overlapping'])} of "
                f"{int(r['n_subjects'])} subjects the two bones overlap (`overlap_area` in `local/joint_space.csv`): "
                "look at those segmentations (or their frames) before reading the map"
            )
        lines.append(
            f"- joint space {md(r['bone'])} to {md(r['to_bone'])}, {md(r['side'])}, {int(r['n_subjects'])} "
            f"subjects ({int(r['left_out'])} without a readable {md(r['to_bone'])} left out): smallest p_FWE "
            f"{float(r['min_p_fwe']):.3g} (TFCE {float(r['min_p_tfce']):.3g}), largest "
            f"mean difference {float(r['max_abs_difference_mm']):.3g} mm (`local/joint_space.csv`, "
            f"`local/{md(r['bone'])}_{md(r['side'])}_joint_{md(r['to_bone'])}.vtp`)"
        )
    return lines + ([""] if lines[-1] else [])


def _mean_shapes_lines(shapes) -> list[str]:
    """The table of the cells' mean bones, and the cells whose subjects vary as copies of one bone."""
    if not shapes:
        return []
    return (
        _md_table(
            [
                {
                    **r,
                    "d": f"{float(r['correspondence_distance_mean']):.2%}",
                    "g": f"{float(r['mean_shape_gps_distance']):.3g} "
                    f"({float(r['mean_shape_gps_distance']) / float(r['atlas_sd']):.2f} SD)",
                    "a": f"{float(r['significant_area']):.1f}",
                    "w": f"{float(r['significant_area_within_resolution']):.1f}",
                    "r": f"{float(r['pipeline_resolution']):.3g}",
                    "s": f"{float(r['subject_sd']):.3g}",
                }
                for r in shapes
            ],
            ["bone", "side", "template", "n_subjects", "d", "g", "r", "s", "a", "w"],
            [
                "bone",
                "side",
                "template",
                "subjects",
                "mean correspondence distance / sqrt(area)",
                "mean bone's GPS to the atlas mean",
                "pipeline resolution (mm)",
                "subjects' SD (mm)",
                "significant area (mm^2)",
                "of it within the resolution (mm^2)",
            ],
        )
        + [""]
        + _one_base_lines(shapes)
    )


# Subjects varying less than the pipeline reproduces a bone: copies of one bone (measured SD / resolution
# 0.15-0.23 on such copies, 1.2-1.5 with 1% variation, 2.2 with 3%).
ONE_BASE_RATIO = 1.0


def _one_base_lines(shapes) -> list[str]:
    """The cells whose subjects vary about as little as the pipeline reproduces a bone: there the
    pipeline's own systematic changes (which follow the groups when one group's bones carry a
    difference) are as large as the subjects' spread, and become significant."""
    out = []
    for r in shapes:
        sd, resolution = float(r["subject_sd"]), float(r["pipeline_resolution"])
        if sd < ONE_BASE_RATIO * resolution:
            out.append(
                f"- {md(r['bone'])} {md(r['side'])}: the subjects vary by {sd:.3g} mm (median SD), within "
                f"{ONE_BASE_RATIO:g} x the pipeline's resolution ({resolution:.3g} mm), as copies of one bone do: "
                "its map marks the pipeline's own systematic changes as well as the bones' differences "
                f"({float(r['significant_area_within_resolution']):.1f} mm^2 of the significant area is within "
                "the resolution). Read only the regions whose difference exceeds it (`beyond_resolution` in the "
                ".vtp)."
            )
    return out + ([""] if out else [])


def _matched_modes_lines(modes, n: int) -> list[str]:
    """How many subjects have modes out of the mean bone's order within the first ``n`` coordinates."""
    if not modes:
        return []
    lines, firsts = [], {}
    for r in modes:
        firsts.setdefault((r["bone"], r["side"]), []).append(int(r["first_swapped"]))
    lines += [
        "Modes matched to the mean bone's (`local/subjects.csv`: each subject's mode for each of the mean "
        "bone's, by an assignment on the functional map); `local/table1_matched.csv` is Table 1 on the "
        "GPS of the matched modes (`local/gps_matched.csv`).",
        "",
    ]
    for (bone, side), first in firsts.items():
        inside = [f for f in first if 0 < f <= n]
        lines.append(
            f"- {bone} {side}: {len(inside)} of {len(first)} subjects have modes out of the mean bone's "
            f"order within the first {n} coordinates" + (f" (the earliest at {min(inside)})" if inside else "")
        )
    lines.append("")
    return lines


def _reviewer_section(t1, options: StudyOptions) -> list[str]:
    """Beside the paper's tests: which are well-posed at this n, and the tests that do not
    depend on choices made after seeing the data (two-group cells only)."""
    rows = [r for r in t1 if present(r.get("standardized_p"))]
    if not rows:
        return []
    n = options.n_coordinates
    # Every number here is this study's: the error degrees of freedom of its own cells.
    df = sorted({int(float(r["n"])) - n - 1 for r in rows if present(r.get("n"))})
    span = (f"{df[0]}" if df[0] == df[-1] else f"{df[0]} to {df[-1]}") if df else "no"
    lines = [
        "## Methods a reviewer will ask about",
        "",
        "The tables above are the paper's tests. Beside them, on the same relabellings: ",
        f"- **Hotelling / MANOVA on {n} coordinates** has `n - {n} - 1` error degrees of freedom, {span} in "
        "this study's cells. Its F test is exact under normality at any number of them, but with fewer error "
        "degrees of freedom than coordinates it has little power: a large p there says little.",
        f"- **standardised**: the permutation test of the sum of the {n} coordinates' squared t values (each "
        "on the scale of its own within-group SD; the paper's mean distance weighs each coordinate by its "
        "variance, so the coordinates of largest variance dominate it); "
        "**shrinkage Hotelling**: Hotelling's statistic with the Ledoit-Wolf shrunk correlation, "
        "well-posed at any n; both by permutation.",
        f"- **max-T**: the smallest per-coordinate p adjusted for the maximum over the {n} coordinates "
        "(Westfall-Young; `effect_sizes.csv` has every coordinate's, with the 95% interval of Hedges' g). "
        f"The interval beside it is simultaneous over the {n} coordinates (the max-T null's 95% point as "
        "its level), so it covers although the coordinate was picked for its largest |t|.",
        "- **figure 4, adjusted**: the p of 'the fewest coordinates with p < "
        f"{options.alpha:g}' that accounts for choosing the prefix (the permutation distribution of the "
        "smallest prefix p); the raw count is a selected statistic.",
        f"- **largest |g|**: the largest |Hedges' g| over the {n} coordinates is inflated by the choice; its "
        "95% point under relabelling is given beside it, and its p equals the smallest max-T p.",
        "- **power**: of the standardised test at this n against every coordinate shifted by g = 0.5 and "
        "by g = 0.8 within-group SDs (stated effects: power at the observed effect would only restate the "
        "p), from the cell's pooled covariance under the normal model (4,000 simulated studies, at the level "
        "the exact test attains), and the subjects per group that reach 80% (`carpalspec power` for other "
        "tests and effects).",
        "",
    ]
    table = [_reviewer_row(r, n, options.alpha) for r in rows]
    keys = ["bone", "side", "n", "hot", "paper", "std", "shr", "maxt", "sel", "g", "pow"]
    heads = [
        "bone",
        "side",
        "n",
        "Hotelling",
        "paper's permutation p",
        "standardised p",
        "shrinkage Hotelling p",
        "smallest max-T p (simultaneous 95% interval of its g)",
        "figure 4 selection p",
        "largest abs g",
        "power at g = 0.5 / 0.8",
    ]
    if options.covariates:
        what = ", ".join(options.covariates)
        lines[-1:-1] = [
            f"- **adjusted for {what}**: the standardised statistic's group test with the covariates "
            "in the model, by permutation of the residuals of the model without the group "
            "(Freedman-Lane), and MANCOVA (Wilks) as its parametric peer."
        ]
        for t, r in zip(table, rows):
            t["adj"] = f"{_p(r.get('adjusted_p'))} (MANCOVA {_mancova(r, n)})"
        keys.append("adj")
        heads.append(f"adjusted for {what}")
    return lines + _md_table(table, keys, heads) + [""]


def _reviewer_row(r, n: int, alpha: float) -> dict:
    """One Table 1 row of the reviewer's section, its cells formatted."""
    df2 = r.get("manova_df2")
    hotelling = (
        f"weak ({int(df2)} error df)"
        if present(df2) and df2 < n
        else f"{int(df2)} error df"
        if present(df2)
        else "not computable"
    )
    return {
        "bone": r["bone"],
        "side": r["side"],
        "n": r["n"],
        "hot": hotelling,
        "paper": permutation_p(r.get("permutation_p"), r.get("smallest_possible_p"), alpha),
        "std": permutation_p(r.get("standardized_p"), r.get("smallest_possible_p"), alpha),
        "shr": permutation_p(r.get("shrinkage_hotelling_p"), r.get("smallest_possible_p"), alpha),
        "maxt": (
            f"{_p(r.get('max_t_min_p'))} (GPS {int(r['max_t_coordinate'])}, g in "
            f"[{float(r['max_t_hedges_g_ci_low']):.2f}, {float(r['max_t_hedges_g_ci_high']):.2f}])"
            if present(r.get("max_t_coordinate"))
            else "n/a"
        ),
        "pow": (
            f"{float(r['power_standardized_g0.5']):.2f} / {float(r['power_standardized_g0.8']):.2f} "
            f"(80% at {_subjects(r.get('n_for_80_g0.5'))} / {_subjects(r.get('n_for_80_g0.8'))} per group)"
            if present(r.get("power_standardized_g0.5"))
            else "n/a"
        ),
        "sel": _p(r.get("min_coordinates_selection_p")),
        "g": (
            f"{float(r['max_abs_hedges_g']):.2f} (null 95%: {float(r['max_abs_hedges_g_null95']):.2f})"
            if present(r.get("max_abs_hedges_g"))
            else "n/a"
        ),
    }


def _mancova(r, n: int) -> str:
    """MANCOVA's p, flagged where it has fewer error degrees of freedom than coordinates: valid (its
    F is exact) but weak, as Hotelling's is there."""
    df2 = r.get("mancova_df2")
    if present(df2) and float(df2) < n:
        return f"{_p(r.get('mancova_p'))}, at {int(float(df2))} error df: valid but weak"
    return _p(r.get("mancova_p"))


def _subjects(n) -> str:
    """Subjects per group for 80% power, or that not even the most searched reach it."""
    from ..stats.power import N_NEEDED_MAX

    return f"{int(float(n))}" if present(n) else f"> {N_NEEDED_MAX}"


def _association_section(table, options: StudyOptions) -> list[str]:
    if table is None:
        return []
    rows = [r for r in records(table) if r["coordinate"] == 0]
    adjusted = ", ".join(list(options.covariates) + ["the group"]) if options.covariates else "the group (two groups)"
    lines = [
        "## Association with " + ", ".join(options.continuous),
        "",
        f"Per bone and side, all subjects: the multivariate test of the first {options.n_coordinates} "
        f"coordinates (sum of squared t by Freedman-Lane permutation, adjusted for {adjusted}; MANCOVA "
        "as its peer); every coordinate's t and p in `association.csv`.",
        "",
    ]
    return (
        lines
        + _md_table(
            [{**r, "pp": _p(r.get("p")), "mp": _mancova(r, options.n_coordinates)} for r in rows],
            ["bone", "side", "variable", "n", "pp", "mp", "reason"],
            ["bone", "side", "variable", "n", "permutation p", "MANCOVA p", "reason"],
        )
        + [""]
    )


def _size_test(members) -> str:
    """The fixed-voxel size test's largest ratio over the coordinates, or why there is none."""
    sized = [m for m in members if present(m["size_test_ratio"])]
    if not sized:
        return "not in the noise table"
    worst = max(sized, key=lambda m: float(m["size_test_ratio"]))
    return f"{float(worst['size_test_ratio']):.2g} (GPS {worst['coordinate']})"


def _coarser(members) -> str:
    """A coarser acquisition's largest ratio over the coordinates, said apart from the verdict."""
    rows = [m for m in members if present(m.get("coarser_ratio"))]
    if not rows:
        return "not in the noise table"
    worst = max(rows, key=lambda m: float(m["coarser_ratio"]))
    return f"{float(worst['coarser_ratio']):.2g} (GPS {worst['coordinate']}, {worst['coarser_acquisition']})"


def _noise_section(noise, options: StudyOptions) -> list[str]:
    """Per bone and side, the coordinates whose segmentation noise is not small against the spread."""
    from ..sensitivity.tessellation import RELIABLE_RATIO

    if noise is None:
        return []
    lines = [
        "## Segmentation noise against the population's spread",
        "",
        f"From `--segmentation-noise` (`carpalspec robustness --segmentation`): per coordinate, the largest "
        "relative GPS change over the re-segmentations of that bone's mask (each named with its size in mm), over "
        "the coordinate's between-subject "
        "relative SD in this study: the noise in population SDs, and the share of the coordinate's variance "
        "noise of that size takes. The fixed-voxel size test (the bone re-voxelised 20-25% smaller and larger) "
        'is the error bar on "size removed". '
        f"At a ratio of {RELIABLE_RATIO:g} or more, re-segmenting the bone moves the "
        f"coordinate by a tenth of the population's spread or more (it adds >= 1% to its variance): such "
        f"coordinates among the first {options.n_coordinates} tested are listed (`segmentation_noise.csv` "
        "has every ratio). A coarser acquisition (the mask averaged over blocks of voxels) is another image, "
        "not a re-segmentation of this one: it is shown apart and is not in the verdict.",
        "",
    ]
    rows = records(noise)
    if not rows:
        return lines + ["No bone of the study has segmentation-noise rows (bone names must match).", ""]
    cells_ = {}
    for r in rows:
        cells_.setdefault((r["bone"], r["side"]), []).append(r)
    table, holds, fails = [], [], []
    for (bone, side), members in cells_.items():
        members = sorted(members, key=lambda m: int(m["coordinate"]))
        noisy = [m for m in members if not m["reliable"]]
        worst = max(members, key=lambda m: float(m["ratio"]))
        leading = next((i for i, m in enumerate(members) if not m["reliable"]), len(members))
        (fails if noisy else holds).append(f"{bone} {side}")
        table.append(
            {
                "bone": bone,
                "side": side,
                "leading": f"{leading} of {len(members)}",
                "noisy": ", ".join(str(m["coordinate"]) for m in noisy) or "none",
                "worst": f"{float(worst['ratio']):.2g} (GPS {worst['coordinate']}, {worst['perturbation']}; "
                f"{float(worst['variance_share']):.0%} of its variance)",
                "size": _size_test(members),
                "coarser": _coarser(members),
            }
        )
    verdict = (
        "**The paper's claim for this cohort** (the GPS is robust to segmentation): it holds for "
        f"{', '.join(holds) or 'no bone and side'} (every tested coordinate below {RELIABLE_RATIO:g} of the "
        f"spread); it does not for {', '.join(fails) or 'none'} (a re-segmentation moves a coordinate by a "
        "tenth of the population's spread or more: differences there may be segmentation)."
    )
    return (
        lines
        + _md_table(
            table,
            ["bone", "side", "worst", "size", "coarser", "leading", "noisy"],
            [
                "bone",
                "side",
                "largest noise in population SDs",
                "fixed-voxel size test (20-25% smaller/larger bone), largest",
                "a coarser acquisition (apart), largest",
                "leading coordinates below the ratio",
                f"coordinates with ratio >= {RELIABLE_RATIO:g}",
            ],
        )  # fmt: skip
        + ["", verdict, ""]
    )
