"""Tessellation sensitivity: how the GPS moves when a mesh is simplified or its vertices jittered.

For each simplification level (fast-simplification's quadric decimation to a
target reduction of the face count) and each operator variant, the GPS is
compared with that of the full-resolution mesh under the same variant.
With a population (a GPS table of the same bone across subjects), each
coordinate's tessellation error is divided by the between-subject standard
deviation of that coordinate: a coordinate is *reliable* at a resolution
when that ratio is below ``RELIABLE_RATIO``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..errors import CarpalspecError
from ..mesh import Mesh, as_mesh, simplify, surface_area
from ..spectral.domain import domain_spectrum
from ..spectral.gps import gps_signature, nmse

REDUCTIONS = (0.5, 0.8, 0.9, 0.95, 0.98, 0.99)
VARIANTS = {
    "cotan, consistent mass": {"stiffness": "cotan", "mass": "full"},
    "cotan, lumped mass": {"stiffness": "cotan", "mass": "voronoi"},
    "intrinsic Delaunay": {"stiffness": "intrinsic_delaunay", "mass": "full"},
}
# A leading coordinate "stays within tolerance" while its relative error is
# below this: 0.1%, a population-free yardstick (the population-based count
# uses RELIABLE_RATIO).
COORDINATE_RTOL = 1e-3
# Tessellation error above this fraction of the population's spread makes a
# coordinate unreliable: at 0.1 the noise adds at most 1% (0.1^2) to the
# coordinate's variance, too little to move group statistics.
RELIABLE_RATIO = 0.1


def variance_share(ratio):
    """The share of a coordinate's observed variance that noise of ``ratio`` population SDs takes
    when it adds independently: ``ratio^2 / (1 + ratio^2)`` (1% at 0.1, 50% at 1)."""
    ratio = np.asarray(ratio, dtype=float)
    return ratio**2 / (1.0 + ratio**2)


@summarised
@dataclass(frozen=True)
class RobustnessRow:
    """One (mesh, variant, perturbation, level) of a tessellation or segmentation study.

    Parameters
    ----------
    mesh : str
    variant : str
        The operators (e.g. ``"cotan, consistent mass"``).
    reduction : float
        The share of the faces removed (0 for a segmentation perturbation).
    jitter : float
        The vertex noise, in mean edge lengths.
    n_vertices : int
    nmse : float
        Of the normalised GPS against the reference.
    max_relative_error : float
        The largest relative change of a GPS coordinate.
    area_change : float
        Relative change of the surface area.
    eigenvalue_drift : float
        The largest relative change of an eigenvalue.
    leading_within_tolerance : int
        Leading coordinates whose relative error stays below 0.1%.
    relative_errors : tuple of float
        Per GPS coordinate.
    gps : tuple of float
        The normalised GPS at this level.
    perturbation : str
        ``"decimate"`` (``level`` is ``reduction``), ``"none"`` (the unperturbed mask) or one of
        :data:`PERTURBATIONS`.
    level : float
        0 is the reference (the full-resolution mesh, or the unperturbed mask).
    voxel_mm : float
        Of a segmentation perturbation: the largest voxel edge of the mask its surface was meshed from
        (a coarser acquisition's blocks included), in mm; NaN for a mesh's own perturbations.
    """

    mesh: str
    variant: str
    reduction: float
    jitter: float
    n_vertices: int
    nmse: float
    max_relative_error: float
    area_change: float
    eigenvalue_drift: float
    leading_within_tolerance: int
    relative_errors: tuple  # per GPS coordinate
    gps: tuple  # the normalised GPS at this level
    perturbation: str = "decimate"
    level: float = 0.0
    voxel_mm: float = float("nan")

    def as_row(self) -> dict:
        row = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("relative_errors", "gps")}
        row.update({f"rel_err_{i}": e for i, e in enumerate(self.relative_errors, 1)})
        return row


def mean_edge_length(mesh) -> float:
    """The mean length of the faces' edges (interior edges counted twice, as each face has them).

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)

    Returns
    -------
    float
        ``[length units]``.
    """
    mesh = as_mesh(mesh)
    V, F = mesh.vertices, mesh.faces
    return float(np.mean([np.linalg.norm(V[F[:, i]] - V[F[:, (i + 1) % 3]], axis=1) for i in range(3)]))


def jitter(mesh, fraction: float, *, seed: int = 0) -> Mesh:
    """Move every vertex by Gaussian noise of RMS length ``fraction`` of the mean edge length.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    fraction : float
        In [0, 1).
    seed : int

    Returns
    -------
    Mesh
    """
    mesh = as_mesh(mesh)
    rng = np.random.default_rng(seed)
    sigma = fraction * mean_edge_length(mesh) / np.sqrt(3.0)
    return mesh.with_vertices(mesh.vertices + rng.normal(0.0, sigma, mesh.vertices.shape))


def leading_within(errors: np.ndarray, tol: float) -> int:
    """How many leading entries are below ``tol`` before the first that is not.

    Parameters
    ----------
    errors : (k,) float array
    tol : float

    Returns
    -------
    int
    """
    bad = np.flatnonzero(~(np.asarray(errors) < tol))
    return int(bad[0]) if bad.size else len(errors)


def robustness_study(
    mesh, k: int = 30, *, reductions=REDUCTIONS, variants=None, jitter_fraction: float = 0.0, seed: int = 0
):
    """The tessellation study of one mesh: its GPS at fewer vertices, under each operator variant.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    k : int
        Eigenpairs per level.
    reductions : sequence of float
        Shares of the faces removed by quadric decimation, each in (0, 1).
    variants : dict of str to dict, optional
        Label to :func:`carpalspec.spectral.domain_spectrum` options (default: consistent and lumped
        mass, and intrinsic Delaunay, of the surface; ``{"domain": "solid"}`` for the solid's).
    jitter_fraction : float
        Vertex noise added after decimation, in mean edge lengths.
    seed : int
        Of the jitter; the study is deterministic for a given seed.

    Returns
    -------
    rows : list of RobustnessRow
        Per variant and level, the full-resolution mesh first (level 0).
    failures : list of (str, float, str)
        ``(variant, reduction, reason)`` for levels that could not be computed (e.g. too few
        vertices left for ``k`` eigenpairs).
    """
    variants = VARIANTS if variants is None else variants
    mesh = as_mesh(mesh)
    levels = [(0.0, mesh)]
    for r in reductions:
        coarse = simplify(mesh, r)
        if jitter_fraction:
            coarse = jitter(coarse, jitter_fraction, seed=seed)
        levels.append((r, coarse))
    area = surface_area(mesh)
    rows, failures = [], []
    for label, options in variants.items():
        reference = None
        for r, m in levels:
            try:
                sig = gps_signature(domain_spectrum(m, k, vectors=False, **options))
            except (CarpalspecError, ValueError) as exc:
                if reference is None:  # the full-resolution mesh itself fails: nothing to compare
                    raise
                failures.append((label, r, str(exc)))
                continue
            reference = sig if reference is None else reference  # level 0 comes first
            rows.append(
                compared_row(
                    mesh.name,
                    m.n_vertices,
                    sig,
                    reference,
                    area,
                    variant=label,
                    perturbation="decimate",
                    level=r,
                    reduction=r,
                    jitter=jitter_fraction if r else 0.0,
                )
            )
    return rows, failures


def compared_row(
    name: str,
    n_vertices: int,
    sig,
    reference,
    reference_area: float,
    *,
    variant: str,
    perturbation: str,
    level: float,
    reduction: float = 0.0,
    jitter: float = 0.0,
    voxel_mm: float = float("nan"),
) -> RobustnessRow:
    """The row of a perturbed signature against the reference one (both normalised GPS);
    ``name`` is the reference's (rows of one reference share it)."""
    rel = np.abs(sig.values - reference.values) / reference.values
    drift = np.abs(sig.eigenvalues - reference.eigenvalues) / reference.eigenvalues
    return RobustnessRow(
        mesh=name,
        variant=variant,
        reduction=reduction,
        jitter=jitter,
        n_vertices=n_vertices,
        nmse=nmse(reference, sig),
        max_relative_error=float(rel.max()),
        area_change=float(sig.area / reference_area - 1.0),
        eigenvalue_drift=float(drift.max()),
        leading_within_tolerance=leading_within(rel, COORDINATE_RTOL),
        relative_errors=tuple(rel.tolist()),
        gps=tuple(sig.values.tolist()),
        perturbation=perturbation,
        level=level,
        voxel_mm=voxel_mm,
    )


def population_spread(signatures) -> np.ndarray:
    """Between-subject standard deviation (ddof=1) of each normalised GPS coordinate.

    Parameters
    ----------
    signatures : sequence of Signature
        One per subject, of one bone.

    Returns
    -------
    (k,) float64 array
    """
    values = np.array([s.values for s in signatures])
    if len(values) < 3:
        raise ValueError(f"a population needs at least 3 meshes for a spread, got {len(values)}")
    return values.std(axis=0, ddof=1)


def noise_to_population(rows, spread: np.ndarray) -> list[dict]:
    """A study's GPS changes in units of the population's spread, per row.

    A coordinate is reliable when its ratio is below :data:`RELIABLE_RATIO`; ``reliable_leading``
    counts the leading reliable coordinates (the ones a study can use at that resolution).

    Parameters
    ----------
    rows : sequence of RobustnessRow
        Of :func:`robustness_study` or :func:`segmentation_study`, their references at level 0.
    spread : (k,) float array
        The between-subject SD per coordinate (:func:`population_spread`).

    Returns
    -------
    list of dict
        Per row: ``mesh, variant, perturbation, level, reduction, voxel_mm, n_vertices``, ``worst_ratio``
        (the largest ``|GPS - GPS_full|`` / SD), ``worst_coordinate``, ``worst_variance_share``
        (:func:`variance_share` of it), ``reliable_leading``, ``reliable_total`` and the ratio per
        coordinate.
    """
    full = {(r.mesh, r.variant): np.array(r.gps) for r in rows if r.level == 0.0}
    out = []
    for r in rows:
        ref = full[(r.mesh, r.variant)]
        n = min(len(ref), len(spread))
        ratio = np.abs(np.array(r.gps)[:n] - ref[:n]) / spread[:n]
        worst = int(np.argmax(ratio))
        row = {
            "mesh": r.mesh,
            "variant": r.variant,
            "perturbation": r.perturbation,
            "level": r.level,
            "reduction": r.reduction,
            "voxel_mm": r.voxel_mm,
            "n_vertices": r.n_vertices,
            "worst_ratio": float(ratio[worst]),
            "worst_coordinate": worst + 1,
            "worst_variance_share": float(variance_share(ratio[worst])),
            "reliable_leading": leading_within(ratio, RELIABLE_RATIO),
            "reliable_total": int(np.sum(ratio < RELIABLE_RATIO)),
        }
        row.update({f"ratio_{i}": x for i, x in enumerate(ratio, 1)})
        out.append(row)
    return out
