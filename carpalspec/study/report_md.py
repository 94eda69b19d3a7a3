"""The study's report stage: ``report.md`` (and ``report.html`` from the same lines), and Table 1 in the
paper's layout.

This module only arranges what the earlier stages computed and wrote; it computes no statistic.
"""

from __future__ import annotations

import functools
import math
import re
from pathlib import Path

from .._files import atomic_write
from ..provenance import package_versions
from ..tables import KINDS, present, records
from .analysis import StudyOptions, group_names
from .batch import GpsParameters
from .report_sections import (
    _association_section,
    _local_section,
    _md_table,
    _noise_section,
    _p,
    _reviewer_section,
    md,
    permutation_p,
)

# A file name shown as code (and linked in the HTML); any other is escaped text.
_SAFE_NAME = re.compile(r"(?!\.)[\w.-]+(/(?!\.)[\w.-]+)*/?", re.ASCII)


def _mirroring(params) -> str:
    """What mirroring does to the spectra of this study's operator."""
    a = params.anisotropy
    if a is not None and a.curvature == "principal" and a.theta % (math.pi / 2) != 0:
        return (
            f"(with the principal frame turned by theta = {a.theta:g}, a mirrored bone's operator is the "
            "original's at -theta: mirroring changes its eigenvalues)"
        )
    return "(mirroring changes no eigenvalue, so no GPS value; it matters only for point-wise use)"


def table1_markdown(t1, options: StudyOptions) -> str:
    """Table 1 in the paper's layout: MANOVA and permutation p per bone, right and left wrist."""
    t1 = records(t1)
    bones = list(dict.fromkeys(r["bone"] for r in t1))
    get = {(r["bone"], r["side"]): r for r in t1}
    groups = t1[0]["groups"] if t1 else ""
    statistic = {"mean_distance": "distance between the group means", "hotelling": "Hotelling's T^2"}[options.statistic]
    intro = (
        f"p-values comparing {md(groups)} per bone on the first {options.n_coordinates} normalised GPS "
        f"coordinates: MANOVA (Hotelling T^2, exact F) and permutation test ({statistic})."
    )
    if " vs " not in groups:
        intro = (
            "No group comparison: the cohort has one group (a demographics table with a group "
            "column, `--demographics` and `--group-column`, gives the groups)."
        )
    lines = [
        intro,
        "",
        "| Bone | Right MANOVA | Right permutation | Left MANOVA | Left permutation |",
        "| --- | --- | --- | --- | --- |",
    ]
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
                notes.append(f"- {md(bone)}, {md(side)}: {md(row['reason'])}")
        lines.append(f"| {md(bone)} | " + " | ".join(cellsx) + " |")
    return "\n".join(lines + ([""] + ["n/a: the test cannot be computed:"] + notes if notes else [])) + "\n"


def _versions() -> str:
    return ", ".join(f"{name} {v}" for name, v in package_versions().items())


def _backends(table) -> str:
    counts = {}
    for row in table:
        counts[row.get("backend") or "unknown"] = counts.get(row.get("backend") or "unknown", 0) + 1
    return ", ".join(f"{name} ({n} meshes)" for name, n in counts.items()) or "none (no mesh computed)"


def write_report(
    output: Path,
    cohort,
    table,
    failures,
    stats,
    params: GpsParameters,
    options: StudyOptions,
    synthetic: bool,
    files,
    notes=(),
    command: str = "",
) -> Path:
    """``report.md`` (and ``report.html`` from the same lines): data, parameters and versions, then each
    result with its figure. ``stats`` is the tables stage's result (None when no mesh was computed);
    ``files`` the names written, so that the report shows only figures that exist."""
    lines = _header(cohort, table, failures, params, options, synthetic, notes, command)
    if not table:
        lines += ["No mesh could be computed, so there are no statistics.", ""]
        return _write_md(output, lines, synthetic, files)
    figure = functools.partial(_figure_lines, files, notes)
    lines += _cohort_section(table, figure, params)
    lines += _table1_section(stats, options, figure)
    lines += _reviewer_section(records(stats.table1), options)
    lines += _size_section(stats, params, options, figure)
    lines += _left_right_section(stats, options)
    lines += _atlas_section(stats, figure)
    lines += _noise_section(stats.segmentation_noise, options)
    lines += _association_section(stats.association, options)
    lines += _local_section(stats.local, options)
    lines += [
        "## Conventions",
        "",
        "- GPS: `1/sqrt(lambda_i A)` (scale-invariant; the paper's text says 'square of the surface "
        "area', which is not), unnormalised `1/sqrt(lambda_i)`.",
        "- Exact permutation p-values: the fraction of all relabellings, the observed one included, "
        "whose statistic is at least the observed; Monte Carlo: (b + 1) / (m + 1).",
        "- A cell that cannot be tested has an empty p-value and its reason in the `reason` column.",
        "",
        "## Files",
        "",
    ] + [f"- `{f}`" if _SAFE_NAME.fullmatch(f) else f"- {md(f)}" for f in files]
    return _write_md(output, lines, synthetic, files)


def _figure_lines(files, notes, name: str, alt: str, intro: str = "") -> list[str]:
    """A figure of the report with its introduction; where the study did not draw it, why (its note)."""
    if name not in files:
        why = [f"*{md(n)}.*" for n in notes if n.startswith(f"{name} not drawn:")]
        return why + [""] if why else []
    return ([intro, ""] if intro else []) + [f"![{alt}]({name})", ""]


def _header(cohort, table, failures, params, options, synthetic, notes, command) -> list[str]:
    lines = ["# carpalspec population study", ""]
    if synthetic:
        lines += [
            "**SYNTHETIC DATA.** Every mesh of this study is a generated phantom "
            "(`carpalspec.phantoms`), not a bone. The numbers show what the method does on "
            "effects of known size; they say nothing about anatomy.",
            "",
        ]
    lines += [
        f"- Data: {md(cohort.source)}",
        f"- Meshes: {len(cohort.rows)} in the cohort, {len(table)} computed, {len(failures)} failed"
        + (" (see `failures.csv`)" if failures else ""),
        f"- Left bones mirrored by carpalspec: {'yes' if cohort.mirror_left else 'no'} " + _mirroring(params),
        (
            f"- Spectra: k = {params.k} non-trivial eigenvalues of the solid bones (each surface filled with "
            f"tetrahedra by gmsh, largest edge {params.edge_fraction:g} of its bounding-box diagonal; linear "
            "tetrahedral FEM, consistent mass), the volume signature 1/sqrt(lambda V^(2/3)), "
            f"tolerance {params.tol:g}, repair {'on' if params.repair else 'off'}"
            if params.domain == "solid"
            else f"- Spectra: k = {params.k} non-trivial eigenvalues, stiffness {params.stiffness}"
            + (f" ({md(params.anisotropy.label)})" if params.anisotropy else "")
            + ", "
            f"mass {params.mass}, tolerance {params.tol:g}, repair {'on' if params.repair else 'off'}"
        ),
        f"- Statistics: first {options.n_coordinates} coordinates"
        + (f" ({options.coordinates_reason})" if options.coordinates_reason else "")
        + f", alpha {options.alpha:g}, "
        f"permutation statistic {options.statistic}, "
        f"{options.n_permutations} random relabellings when exact enumeration exceeds 200,000, "
        f"classifier with {options.classifier_permutations} permutations, seed {options.seed}",
        f"- Versions: {_versions()}",
        f"- Solved by (sparse Cholesky backend): {_backends(table)}",
    ]
    lines += ([f"- Command: {md(command)}"] if command else []) + [""]
    for f in failures:
        lines.append(f"- failed: {md(f.row.get('path'))}: {md(f.reason)}")
    lines += [f"- note: {md(n)}" for n in notes]
    return lines


def _cohort_section(table, figure, params) -> list[str]:
    counts = {}
    for r in table:
        counts.setdefault((r["bone"], r["side"]), {}).setdefault(r["group"], 0)
        counts[(r["bone"], r["side"])][r["group"]] += 1
    names = group_names(table)
    lines = ["## Cohort", ""]
    lines += figure(
        "cohort.png",
        "cohort",
        "Every mesh, seen along its smallest principal axis (a row per bone "
        "and side, a column per subject; a failed mesh is a red cell with its reason):",
    )
    lines += _md_table(
        [{"bone": b, "side": s, **c} for (b, s), c in counts.items()],
        ["bone", "side"] + names,
        ["bone", "side"] + names,
    ) + [""]
    lines += ["## Spectra against Weyl's law", ""]
    lines += figure(
        "weyl.png",
        "spectra",
        (
            "`lambda_i V^(2/3)` of every solid against `i`, with Weyl's asymptote `(6 pi^2 i)^(2/3)`"
            if params.domain == "solid"
            else "`lambda_i A` of every mesh against `i`, with Weyl's asymptote `4 pi i`"
        )
        + ": a mesh outside the band of the others (a defect, a mislabelled bone) stands out.",
    )
    if params.anisotropy is not None and params.anisotropy.alpha > 0:
        lines += [
            "Weyl's asymptote is the isotropic operator's. Under this study's anisotropic operator the "
            "eigenvalues are lower by about the bones' mean diffusivity, so the spectra lie below the line; "
            "the band of the meshes, not the line, is what to read.",
            "",
        ]
    return lines


def _table1_section(stats, options, figure) -> list[str]:
    t1 = records(stats.table1)
    primary = [{**r, "p": _p(r.get("primary_p")), "holm": _p(r.get("primary_p_holm"))} for r in t1 if "primary_p" in r]
    lines = [
        "## Primary test",
        "",
        (
            "Declared before the data (`--covariates`): **the group effect "
            f"adjusted for {md(', '.join(options.covariates))}** (Freedman-Lane: the residuals of the model "
            "without the group permuted, the statistic the sum of the group coefficient's squared t) on the "
            f"first {options.n_coordinates} coordinates; the unadjusted tests of Table 1 are secondary. Its p,"
            if options.covariates
            else f"Declared before the data (`--primary`): **{options.primary}** on the first "
            f"{options.n_coordinates} coordinates. Its p,"
        )
        + f" Holm-adjusted across all {len(primary)} bones and sides (one family: the "
        "study), is the study's answer to 'do the groups differ?'; every other p in this report is "
        "secondary (descriptive, or a check of the primary).",
        "",
    ]
    lines += _md_table(primary, ["bone", "side", "p", "holm"], ["bone", "side", "primary p", "Holm across cells"])
    lines += [
        "",
        "## Table 1: group differences per bone and side (secondary)",
        "",
        table1_markdown(records(stats.table1), options),
        "",
        "`table1.csv` adds the statistics, degrees of freedom, Holm and Benjamini-Hochberg "
        "adjusted p-values (one family per side, across its bones), the largest Hedges' g, and "
        "the accuracy of a cross-validated classifier with its permutation p-value.",
        "",
        f"## Figure 4: fewest leading GPS coordinates with p < {options.alpha:g} (permutation test)",
        "",
    ]
    lines += figure("figure4.png", "figure 4")
    lines += figure(
        "p_curves.png",
        "p against coordinates",
        "The permutation p-value for every number of leading coordinates, from the same "
        "relabellings (`p_curves.csv`): Figure 4 reads off where each line first falls below "
        f"{options.alpha:g}.",
    )
    effects = figure(
        "effect_sizes.png",
        "effect sizes",
        "Hedges' g of the normalised GPS per bone, side and coordinate (`effect_sizes.csv`, with its "
        "exact intervals and max-T p; its `raw_hedges_g` is the unnormalised GPS's):",
    )
    return lines + (["## Effect sizes per coordinate", "", *effects] if effects else [])


def _size_section(stats, params, options, figure) -> list[str]:
    t1 = records(stats.table1)
    lines = [
        "## Size: the same tests on unnormalised GPS (paper section 3.3)",
        "",
        f"The {KINDS['gps_raw']} keeps the bone's size; the {KINDS['gps']} removes it. "
        f"'> {params.k}': p < {options.alpha:g} is not reached with all {params.k} coordinates; "
        f"'unattainable': the subjects allow no p below {options.alpha:g} (3 vs 3 relabellings give "
        "0.1 at best), so the test could not have found a difference.",
        "",
    ]

    def fewest(r, prefix):
        from ..viz.plots import fewest_mark

        k = r.get(f"{prefix}min_coordinates")
        return str(int(k)) if present(k) else fewest_mark(r, prefix, params.k, options.alpha)

    size_rows = [
        {
            **r,
            "p": permutation_p(r.get("permutation_p"), r.get("smallest_possible_p"), options.alpha),
            "rp": permutation_p(r.get("raw_permutation_p"), r.get("raw_smallest_possible_p"), options.alpha),
            "k": fewest(r, ""),
            "rk": fewest(r, "raw_"),
            "g": _p(r.get("max_abs_hedges_g"), ".2f"),
            "acc": (
                f"{_p(r.get('classifier_accuracy'), '.2f')} (p {_p(r.get('classifier_p'))})"
                if present(r.get("classifier_accuracy"))
                else "n/a"
            ),
        }
        for r in t1
    ]
    lines += _md_table(
        size_rows,
        ["bone", "side", "p", "k", "rp", "rk", "g", "acc"],
        [
            "bone",
            "side",
            "permutation p",
            "fewest coords",
            "raw permutation p",
            "raw fewest coords",
            "max abs Hedges' g",
            "classifier accuracy",
        ],
    ) + [""]
    return lines


def _margin_in_sds(per_coordinate, n: int) -> str:
    """The equivalence margins of the first ``n`` coordinates in between-subject SDs, this study's range."""
    sds = [
        float(r["equivalence_margin_sd"])
        for r in records(per_coordinate)
        if int(r["coordinate"]) <= n and present(r.get("equivalence_margin_sd"))
    ]
    if not sds:
        return ""
    return (
        f" In this study the margins are {min(sds):.2g}-{max(sds):.2g} between-subject SDs of the right sides "
        "(`equivalence_margin_sd`): a margin of several SDs calls large differences equivalent."
    )


def _left_right_section(stats, options) -> list[str]:
    lr = records(stats.left_right_summary)
    lines = [
        "## Left vs right",
        "",
        "Per bone and group, the paired tests, which carry the conclusion: the smallest p over the "
        "coordinates of the Wilcoxon signed-rank test (each bone against its own other side), raw and "
        "Holm-adjusted over the coordinates, and a paired sign-flip permutation test on the first "
        f"{options.n_coordinates} coordinates. Each subject contributes both hands, so the data are "
        "paired. The last two p columns are the paper's Wilcoxon rank-sum test, which treats right and "
        "left as two independent samples: on paired sides it rejects far less often than its nominal "
        "level when there is no difference (it is conservative), so it is shown only to compare with the "
        "paper, never as evidence either way. Per-coordinate results: "
        "`left_right.csv`. 'No difference' is not shown by a large p: the `equivalent` column counts the "
        f"coordinates (of the first {options.n_coordinates}) that a paired equivalence test (TOST) shows "
        f"within its margin at p < {options.alpha:g}: "
        + (
            f"+-{options.equivalence_margin:g} of each coordinate's mean."
            if options.equivalence_margin is not None
            else "the bone's segmentation noise where `--segmentation-noise` gives it, else +-1% of each "
            "coordinate's mean (`equivalence_margin_from` in `left_right.csv`)."
        )
        + _margin_in_sds(stats.left_right, options.n_coordinates),
        "",
    ]
    lines += _md_table(
        [
            {
                **r,
                "rs": _p(r.get("rank_sum_min_p")),
                "rsh": _p(r.get("rank_sum_min_p_holm")),
                "sr": _p(r.get("signed_rank_min_p")),
                "srh": _p(r.get("signed_rank_min_p_holm")),
                "pp": _p(r.get("paired_permutation_p")),
                "eq": _p(r.get("equivalent_coordinates"), ".0f"),  # n/a: no pairs to test
            }
            for r in lr
        ],
        ["bone", "group", "n_pairs", "sr", "srh", "pp", "eq", "rs", "rsh"],
        [
            "bone",
            "group",
            "pairs",
            "signed-rank min p",
            "Holm",
            "paired permutation p",
            "equivalent",
            "paper's rank-sum min p (unpaired)",
            "Holm",
        ],
    ) + [""]
    if options.dominance:
        lines += [
            f"Hand dominance (`{options.dominance}`): right minus left is modelled as a side effect plus a "
            "dominance effect (+ where the right hand is dominant, - where the left is), each tested "
            "adjusted for the other by sign flips of the residuals of the model without it, on the first "
            f"{options.n_coordinates} coordinates (`side_adjusted_p`, `dominance_p` in "
            "`left_right_summary.csv`). When every subject has the same dominant hand the two cannot be "
            "told apart.",
            "",
        ]
        lines += _md_table(
            [
                {
                    **r,
                    "sa": _p(r.get("side_adjusted_p")),
                    "dp": _p(r.get("dominance_p")),
                    "why": r.get("dominance_reason", ""),
                }
                for r in lr
            ],
            ["bone", "group", "n_dominant_right", "n_dominant_left", "sa", "dp", "why"],
            ["bone", "group", "right-dominant", "left-dominant", "side adjusted p", "dominance p", "reason"],
        ) + [""]
    return lines


def _atlas_section(stats, figure) -> list[str]:
    atlas = records(stats.atlas)
    outliers = [r for r in records(stats.atlas_distances) if r["outlier"]]
    lines = [
        "## Shape atlas (eq. 9)",
        "",
        "Per bone and side, pooled over the groups: the mean GPS vector and the variance "
        "sigma^2 = 1/N sum |GPS(S_n) - mean|^2 (`atlas.csv`); each mesh's distance to its atlas "
        "and a robust z-score (distance minus median, over 1.4826 MAD), flagged above 3.5 "
        "(`atlas_distances.csv`); all pairwise distances in `distance_matrices/`.",
        "",
    ]
    lines += _md_table(
        [{**r, "v": f"{float(r['variance']):.3g}"} for r in atlas],
        ["bone", "side", "n", "v", "n_outliers"],
        ["bone", "side", "n", "variance", "outliers"],
    )
    lines += [""] + [
        f"- outlier: {md(r['bone'])} {md(r['side'])} subject {md(r['subject'])} (robust z {float(r['robust_z']):.1f})"
        for r in outliers
    ]
    lines += [""] + figure("atlas_scores.png", "atlas scores") + figure("distance_matrices.png", "distance matrices")
    lines += figure("embedding.png", "GPS shape space")
    return lines


def _write_md(output: Path, lines, synthetic: bool, files=()) -> Path:
    """``report.md``, and ``report.html`` made from the same lines."""
    from .report_html import report_html

    path = output / "report.md"
    with atomic_write(path) as handle:
        handle.write("\n".join(lines) + "\n")
    with atomic_write(output / "report.html") as handle:
        handle.write(report_html(lines, output, synthetic=synthetic, files=files))
    return path
