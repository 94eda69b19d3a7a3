"""The paper's open question, on the user's bones: does an anisotropic operator need fewer
eigenfunctions, or separate groups better, than the isotropic one?

For the isotropic operator and a grid of ``alpha`` for both anisotropic forms
(:class:`carpalspec.spectral.Anisotropy`), on every mesh: the reconstruction NMSE curve and the
number of eigenfunctions it needs for 1% NMSE; the GPS's separation of the meshes' labels (bone
types, or groups from a table) by the between/within distance ratio, leave-one-out
nearest-neighbour accuracy and a label-permutation p-value of the ratio; the within-label spread of
``lambda * A`` beside how far the curvature estimator's own settings move it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .._repr import summarised
from ..spectral.anisotropy import Anisotropy
from ..spectral.reconstruct import fewest_eigenfunctions

NMSE_TARGET = 0.01  # the paper's "1% NMSE"
DEFAULT_ALPHAS = (0.5, 1.0, 2.0)
PERMUTATIONS = 999
STUDY_COORDINATES = 17  # the study's default n_coordinates (Table 1)
# A separation ratio counts as better than the isotropic one from a tenth higher: no test compares two
# operators' ratios on the same meshes, so smaller differences are not read as anything.
CLEARLY_HIGHER = 1.1
# Variants of the curvature estimator's settings around the defaults: the spread of lambda * A they
# cause is part of what the operator's numbers mean.
ESTIMATOR_VARIANTS = {
    "smoothing x0.5": {"smoothing": Anisotropy().smoothing / 2},
    "smoothing x2": {"smoothing": Anisotropy().smoothing * 2},
    "rings 3": {"rings": 3},
    "rings 7": {"rings": 7},
    "tensor estimator": {"estimator": "tensor"},
}


def operator_grid(alphas=DEFAULT_ALPHAS) -> dict:
    """The operators compared: the isotropic one, then each anisotropic form at each ``alpha``.

    Parameters
    ----------
    alphas : sequence of float
        Strengths, each > 0.

    Returns
    -------
    dict of str to Anisotropy or None
        ``{"isotropic": None, "principal alpha=0.5": Anisotropy(...), ...}``.
    """
    grid = {"isotropic": None}
    for kind in ("principal", "mean"):
        for alpha in alphas:
            grid[f"{kind} alpha={alpha:g}"] = Anisotropy(alpha=float(alpha), curvature=kind)
    return grid


@summarised
@dataclass(frozen=True, eq=False)
class MeshOperators:
    """One mesh under every operator of the grid.

    Parameters
    ----------
    name : str
    scaled : dict of str to (k,) float64
        ``lambda_i * A`` per operator.
    nmse : dict of str to (K,) float64
        The reconstruction NMSE with 1 .. K eigenfunctions (the constant included).
    variants : dict of (str, str) to (k,) float64
        ``lambda_i * A`` per (anisotropic operator, estimator variant).
    """

    name: str
    scaled: dict
    nmse: dict
    variants: dict


def mesh_operators(mesh, grid: dict, *, k: int = 30, eigenfunctions: int = 100) -> MeshOperators:
    """Every operator of ``grid`` on one mesh.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    grid : dict
        :func:`operator_grid`.
    k : int
        ``lambda_i * A`` kept per operator (the GPS coordinates compared).
    eigenfunctions : int
        Of each reconstruction curve, the constant included.

    Returns
    -------
    MeshOperators
    """
    from ..mesh import as_mesh
    from ..spectral import eigenbasis, spectrum

    mesh = as_mesh(mesh)
    scaled, nmse, variants = {}, {}, {}
    for name, anisotropy in grid.items():
        stiffness = "cotan" if anisotropy is None else "anisotropic"
        basis = eigenbasis(mesh, eigenfunctions, stiffness=stiffness, anisotropy=anisotropy)
        spec = basis.spectrum
        scaled[name] = np.asarray(spec.values[:k] * spec.area)
        nmse[name] = basis.reconstruction_error()
    for name in (n for n, a in grid.items() if a is not None):
        for variant, change in ESTIMATOR_VARIANTS.items():
            spec = spectrum(mesh, k, vectors=False, stiffness="anisotropic", anisotropy=replace(grid[name], **change))
            variants[name, variant] = np.asarray(spec.values * spec.area)
    return MeshOperators(mesh.name, scaled, nmse, variants)


def separation(X: np.ndarray, labels, *, permutations: int = PERMUTATIONS, seed: int = 0) -> dict:
    """How well points ``X`` (one row per mesh) separate ``labels``.

    Parameters
    ----------
    X : (n, d) float array
        E.g. each mesh's GPS.
    labels : (n,) sequence
    permutations : int
        Random relabellings of the p-value.
    seed : int

    Returns
    -------
    dict
        ``ratio`` (mean distance between meshes of different labels over that within a label),
        ``nn_accuracy`` (leave-one-out nearest neighbour, over meshes whose label has another mesh),
        ``p`` (the share of label permutations, the observed one included, with a ratio at least as
        large), and ``n_repeated`` (meshes whose label has another); NaNs when no label repeats.
    """
    labels = np.asarray(labels)
    D = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    same = labels[:, None] == labels[None, :]
    off = ~np.eye(len(X), dtype=bool)
    repeated = (same & off).any(axis=1)
    if not repeated.any() or (~same).sum() == 0:
        return {"ratio": math.nan, "nn_accuracy": math.nan, "p": math.nan, "n_repeated": int(repeated.sum())}

    def ratio(s):
        return D[~s].mean() / D[s & off].mean()

    observed = ratio(same)
    rng = np.random.default_rng(seed)
    at_least = 1
    for _ in range(permutations):
        shuffled = rng.permutation(labels)
        at_least += ratio(shuffled[:, None] == shuffled[None, :]) >= observed
    nearest = np.where(off, D, np.inf).argmin(axis=1)
    accuracy = float((labels[nearest] == labels)[repeated].mean())
    return {"ratio": float(observed), "nn_accuracy": accuracy, "p": at_least / (permutations + 1),
            "n_repeated": int(repeated.sum())}  # fmt: skip


def primary_test(X: np.ndarray, labels, *, n_coordinates: int = STUDY_COORDINATES) -> dict:
    """The study's primary group test on these GPS vectors: with two labels Table 1's default
    (the standardised permutation test, the sum of squared t), with more the permutation test of the
    between-groups statistic (what Table 1 runs for more than two groups), on the first
    ``n_coordinates`` coordinates.

    Parameters
    ----------
    X : (n, k) float array
        GPS, a row per mesh.
    labels : (n,) sequence
    n_coordinates : int

    Returns
    -------
    dict
        ``primary_test`` (its name, or why none ran) and ``primary_p`` (NaN when none ran).
    """
    from ..stats.resampling import permutation_curve

    labels = np.asarray(labels)
    groups = [X[labels == g, :n_coordinates] for g in np.unique(labels)]
    if len(groups) < 2 or min(len(g) for g in groups) < 2:
        return {"primary_test": "none: needs two labels of two meshes or more", "primary_p": math.nan}
    statistic = "standardized" if len(groups) == 2 else "between_groups"
    result = permutation_curve(groups, statistic=statistic, n_permutations=PERMUTATIONS, seed=0).result()
    p = math.nan if result.p_value is None else float(result.p_value)
    used = X[:, :n_coordinates].shape[1]
    return {"primary_test": f"{statistic} permutation, {used} coordinates", "primary_p": p}


def within_spread(scaled: np.ndarray, labels) -> float:
    """The median, over labels with two or more meshes and over coordinates, of the coefficient of
    variation of ``lambda_i * A`` within a label; NaN when no label repeats."""
    labels = np.asarray(labels)
    cvs = [
        scaled[labels == label].std(axis=0, ddof=1) / scaled[labels == label].mean(axis=0)
        for label in np.unique(labels)
        if (labels == label).sum() >= 2
    ]
    return float(np.median(np.concatenate(cvs))) if cvs else math.nan


def summarise(results, labels, grid: dict, *, k: int):
    """The table ``carpalspec operators`` writes: one row per operator (see the module).

    Parameters
    ----------
    results : sequence of MeshOperators
    labels : sequence of str
        One per result: what the GPS should separate.
    grid : dict
        :func:`operator_grid`.
    k : int
        GPS coordinates compared.

    Returns
    -------
    pandas.DataFrame
        ``operator``, its settings, ``eigenfunctions_for_1pct_median``, ``meshes_needing_fewer`` /
        ``_more`` than the isotropic operator with ``fewer_sign_test_p``, ``separation_*``
        (:func:`separation` of the GPS), ``primary_test`` and ``primary_p`` (:func:`primary_test`),
        ``within_label_spread``, ``estimator_shift`` and their ratio.
    """
    import pandas as pd

    rows = []
    needed = {name: np.array([_needed(r.nmse[name]) for r in results]) for name in grid}
    for name, anisotropy in grid.items():
        scaled = np.array([r.scaled[name][:k] for r in results])
        shifts = [
            np.median(np.abs(r.variants[name, v][:k] / r.scaled[name][:k] - 1))
            for r in results
            for v in ESTIMATOR_VARIANTS
            if (name, v) in r.variants
        ]
        spread = within_spread(scaled, labels)
        shift = float(np.median(shifts)) if shifts else math.nan
        mine, iso = needed[name], needed["isotropic"]
        rows.append(
            {
                "operator": name,
                "curvature": "none" if anisotropy is None else anisotropy.curvature,
                "alpha": 0.0 if anisotropy is None else anisotropy.alpha,
                "settings": "isotropic" if anisotropy is None else anisotropy.label,
                "eigenfunctions_for_1pct_median": float(np.nanmedian(mine)) if np.isfinite(mine).any() else math.nan,
                "meshes_needing_fewer": int(np.sum(mine < iso)),
                "meshes_needing_more": int(np.sum(mine > iso)),
                "fewer_sign_test_p": _sign_test(int(np.sum(mine < iso)), int(np.sum(mine > iso))),
                **{f"separation_{key}": value for key, value in separation(1 / np.sqrt(scaled), labels).items()},
                **primary_test(1 / np.sqrt(scaled), labels),
                "within_label_spread": spread,
                "estimator_shift": shift,
                "estimator_shift_over_spread": shift / spread if spread and np.isfinite(spread) else math.nan,
            }
        )
    return pd.DataFrame(rows)


def _needed(curve) -> float:
    """The fewest eigenfunctions below NMSE_TARGET, NaN when none."""
    k = fewest_eigenfunctions(curve, NMSE_TARGET)
    return math.nan if k is None else float(k)


def _sign_test(fewer: int, more: int) -> float:
    """Two-sided sign test of fewer against more (ties dropped); 1 when nothing differs."""
    from scipy.stats import binomtest

    return float(binomtest(fewer, fewer + more).pvalue) if fewer + more else 1.0


def verdict(summary, *, n_meshes: int, label_kind: str) -> str:
    """What the numbers support and what they do not, in plain words.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`summarise`, the isotropic operator first.
    n_meshes : int
    label_kind : str
        What the labels are, in words.

    Returns
    -------
    str
        Markdown.
    """
    iso = summary.iloc[0]
    lines = [
        f"# Does an anisotropic operator help? ({n_meshes} meshes, labels: {label_kind})",
        "",
        f"The isotropic operator needs a median of {_count(iso['eigenfunctions_for_1pct_median'])} eigenfunctions "
        f"for {NMSE_TARGET:.0%} NMSE and separates the labels with a between/within distance ratio of "
        f"{_number(iso['separation_ratio'])} (nearest-neighbour accuracy {_number(iso['separation_nn_accuracy'])}, "
        f"permutation p = {_number(iso['separation_p'])}; the study's primary test, {iso['primary_test']}: "
        f"p = {_number(iso['primary_p'])}).",
        "",
    ]
    fewer, better = [], []
    for _, row in summary.iloc[1:].iterrows():
        less = (
            row["meshes_needing_fewer"] > row["meshes_needing_more"]
            and row["fewer_sign_test_p"] <= 0.05
            and row["eigenfunctions_for_1pct_median"] < iso["eigenfunctions_for_1pct_median"]
        )
        if less:
            fewer.append(row["operator"])
        sharper = row["separation_ratio"] >= CLEARLY_HIGHER * iso["separation_ratio"] and row["separation_p"] <= 0.05
        trusted = bool(row["estimator_shift_over_spread"] < 1)
        if sharper and trusted:
            better.append(row["operator"])
        lines.append(
            f"- **{row['operator']}**: {_count(row['eigenfunctions_for_1pct_median'])} eigenfunctions "
            f"(fewer on {row['meshes_needing_fewer']}, more on {row['meshes_needing_more']} of {n_meshes} meshes, "
            f"sign test p = {row['fewer_sign_test_p']:.2g}); "
            f"ratio {_number(row['separation_ratio'])}, accuracy {_number(row['separation_nn_accuracy'])}, "
            f"p = {_number(row['separation_p'])}, the study's primary test p = {_number(row['primary_p'])}; "
            + (
                f"the estimator's settings move lambda*A by {_percent(row['estimator_shift'])} against a "
                f"within-label spread of {_percent(row['within_label_spread'])}"
            )
            + _shift_note(row["estimator_shift_over_spread"])
        )
    lines += [
        "",
        "## What the numbers support",
        "",
        "- Fewer eigenfunctions: "
        + (
            f"supported for {', '.join(fewer)} (a lower median, and fewer on more meshes than more, sign test "
            "p <= 0.05)."
            if fewer
            else "not supported by any operator of the grid (a lower median with a sign test p <= 0.05)."
        ),
        "- Better separation: "
        + (
            f"supported for {', '.join(better)} (a ratio a tenth or more above the isotropic one, p <= 0.05, "
            "and an estimator shift below the within-label spread; descriptive: no test compares two operators)."
            if better
            else "not supported: no operator has a ratio a tenth or more above the isotropic one, with p <= 0.05 "
            "and an estimator shift below the within-label spread."
        ),
        "",
        "What they do not support: a claim about other bones, other resolutions or other estimator settings "
        "than these; with few meshes per label the ratio and the accuracy are coarse; the sign test counts "
        "meshes as independent (copies of one bone are not), and the permutation p-values test the labels, "
        "not the operators against each other.",
    ]
    return "\n".join(lines) + "\n"


def _shift_note(ratio) -> str:
    if ratio >= 1:
        return " (more than the spread: its numbers rest on the estimator)"
    return "" if ratio < 1 else " (no within-label spread to compare it with)"


def _count(x) -> str:
    return "none reached" if not np.isfinite(x) else f"{x:g}"


def _number(x) -> str:
    return "n/a (no label has two meshes)" if not np.isfinite(x) else f"{x:.3g}"


def _percent(x) -> str:
    return "n/a" if not np.isfinite(x) else f"{100 * x:.2g}%"
