"""Segmentation sensitivity: how the GPS moves when the mask changes the way two segmentations
of one bone differ, each perturbed mask meshed by the same pipeline (:mod:`carpalspec.volumes.meshing`).

Perturbations (``level`` in brackets): the boundary moved by whole voxels (``dilate``,
``erode``: voxels, 6-neighbourhood); the boundary smoothed as a segmentation tool's smoothing
does (``smooth``: the mask blurred by a one-voxel Gaussian and cut at this level; a flat boundary
stays where it is, since a binary mask holds no position finer than a voxel, while 0.4 fills
concave corners and grooves and 0.6 cuts convex corners and thin parts);
a coarser acquisition (``voxel``: the mask averaged over blocks of this many voxels per axis,
the partial volume cut at 1/2); ``flip``: this fraction of the boundary voxels (inside or
outside) flipped, seeded; and the fixed-voxel size test (``scale``: the bone's surface scaled by
this factor about its centroid and voxelised again on the same voxel size, as a small and a
large bone are imaged; ``1/sqrt(lambda A)`` is then no longer exactly invariant, and the error
is the error bar on "size removed").
"""

from __future__ import annotations

import numpy as np

from ..spectral.domain import domain_spectrum
from ..spectral.gps import gps_signature
from ..volumes.meshing import cropped, surface_of_label
from ..volumes.read import LabelVolume
from .tessellation import compared_row

PERTURBATIONS = {
    "dilate": (1,),
    "erode": (1,),
    "smooth": (0.4, 0.6),
    "voxel": (2, 4),
    "flip": (0.1, 0.3),
    "scale": (0.8, 1.25),
}
VARIANT = "cotan, consistent mass"
SOLID_VARIANT = "tetrahedral, consistent mass"


COARSER = "voxel"  # the perturbation that is another acquisition, not another segmentation of this one


def voxel_size(affine: np.ndarray) -> float:
    """The largest voxel edge of an image (mm), from its voxel-to-world affine."""
    return float(np.linalg.norm(np.asarray(affine, float)[:3, :3], axis=0).max())


def perturbation_label(perturbation: str, level: float, voxel_mm: float) -> str:
    """A perturbation said with its size in mm (``voxel_mm``: the mask's voxel, a coarser
    acquisition's blocks included), as every table and sentence names it."""
    if not np.isfinite(voxel_mm):
        return f"{perturbation} {level:g}"
    native = voxel_mm / level if perturbation == COARSER else voxel_mm
    if perturbation == COARSER:
        return f"a coarser acquisition at {voxel_mm:.3g} mm voxels (blocks of {level:g} of {native:.3g} mm)"
    if perturbation in ("dilate", "erode"):
        return f"{perturbation} by {level:g} voxel ({level * native:.3g} mm)"
    if perturbation == "smooth":
        return f"smooth, cut at {level:g} ({native:.3g} mm voxels)"
    if perturbation == "flip":
        return f"flip {level:.0%} of the boundary voxels ({native:.3g} mm)"
    return f"{perturbation} {level:g} ({native:.3g} mm voxels)"


def perturbed(mask: np.ndarray, affine: np.ndarray, perturbation: str, level: float, *, seed: int = 0, surface=None):
    """One perturbation of a boolean mask (see the module docstring).

    Parameters
    ----------
    mask : (ni, nj, nk) bool array
    affine : (4, 4) float array
        Voxel index to LPS mm.
    perturbation : str
        One of :data:`PERTURBATIONS`.
    level : float
        Its level (voxels, a cut level, a block size, a fraction or a scale factor).
    seed : int
        For ``flip``.
    surface : Mesh, optional
        The mask's own surface (LPS mm); needed by ``scale`` only.

    Returns
    -------
    mask : (mi, mj, mk) bool array
    affine : (4, 4) float array
        Of the returned grid: padded for ``dilate`` and ``smooth``, coarser for ``voxel``.
    """
    from scipy import ndimage

    if perturbation == "dilate":
        return ndimage.binary_dilation(np.pad(mask, int(level)), iterations=int(level)), _shifted(affine, int(level))
    if perturbation == "erode":
        return ndimage.binary_erosion(mask, iterations=int(level)), affine
    if perturbation == "smooth":
        return ndimage.gaussian_filter(np.pad(mask, 3).astype(np.float64), 1.0) >= level, _shifted(affine, 3)
    if perturbation == "voxel":
        f = int(level)
        padded = np.pad(mask, [(0, -s % f) for s in mask.shape]).astype(np.float64)
        blocks = padded.reshape(padded.shape[0] // f, f, padded.shape[1] // f, f, padded.shape[2] // f, f)
        coarse = affine.copy()
        coarse[:3, :3] = affine[:3, :3] * f
        coarse[:3, 3] = affine[:3, :3] @ np.full(3, (f - 1) / 2) + affine[:3, 3]  # block centres
        return blocks.mean(axis=(1, 3, 5)) >= 0.5, coarse
    if perturbation == "flip":
        rng = np.random.default_rng(seed)
        grown = np.pad(mask, 1)
        boundary = grown ^ ndimage.binary_erosion(grown) | (ndimage.binary_dilation(grown) ^ grown)
        where = np.flatnonzero(boundary)
        chosen = rng.choice(where, size=int(round(level * len(where))), replace=False)
        flipped = grown.copy().reshape(-1)
        flipped[chosen] = ~flipped[chosen]
        return flipped.reshape(grown.shape), _shifted(affine, 1)
    if perturbation == "scale":
        return _revoxelised(surface, affine, level)
    raise ValueError(f"unknown perturbation {perturbation!r} (known: {', '.join(PERTURBATIONS)})")


def _shifted(affine: np.ndarray, pad: int) -> np.ndarray:
    """The affine of a mask padded by ``pad`` voxels on every side."""
    out = affine.copy()
    out[:3, 3] = affine[:3, 3] - affine[:3, :3] @ np.full(3, float(pad))
    return out


def _revoxelised(surface, affine: np.ndarray, factor: float):
    """The surface scaled by ``factor`` about its centroid, voxelised (winding number > 1/2) on a
    grid with the volume's voxel axes and size."""
    import igl

    V = np.asarray(surface.vertices)
    centre = V.mean(axis=0)
    V = centre + factor * (V - centre)
    to_index = np.linalg.inv(affine[:3, :3])
    index = (V - affine[:3, 3]) @ to_index.T
    lo, hi = np.floor(index.min(axis=0)) - 2, np.ceil(index.max(axis=0)) + 3
    shape = (hi - lo).astype(int)
    grid = np.stack(np.meshgrid(*(np.arange(a, b) for a, b in zip(lo, hi)), indexing="ij"), axis=-1).reshape(-1, 3)
    points = grid @ affine[:3, :3].T + affine[:3, 3]
    inside = igl.fast_winding_number(V, np.asarray(surface.faces), points).reshape(shape) > 0.5
    moved = affine.copy()
    moved[:3, 3] = points[0]  # the grid's first voxel, index lo of the volume's grid
    return inside, moved


def _perturbed_signature(mask, affine, perturbation, level, seed, base, source, bone, target_vertices, k, options):
    """``(signature, vertices, "")`` of one perturbed mask's surface, or ``(None, 0, reason)``: a task
    of :func:`segmentation_study`, here or in a worker process."""
    from ..errors import CarpalspecError

    try:
        moved, moved_affine = perturbed(mask, affine, perturbation, level, seed=seed, surface=base)
        other = LabelVolume(moved.astype(np.uint8), moved_affine, {}, source)
        surface = surface_of_label(other, 1, bone, target_vertices=target_vertices)
        return gps_signature(domain_spectrum(surface.mesh, k, vectors=False, **options)), surface.mesh.n_vertices, ""
    except (CarpalspecError, ValueError) as exc:
        return None, 0, str(exc)


def segmentation_study(
    volume: LabelVolume,
    label: int,
    bone: str,
    k: int = 30,
    *,
    perturbations=None,
    target_vertices: int | None = None,
    seed: int = 0,
    base=None,
    on_level=None,
    n_jobs: int = 0,
    domain: str = "surface",
    edge_fraction: float | None = None,
):
    """Each perturbation of one label's mask against the unperturbed mask, meshed by the same pipeline.

    Parameters
    ----------
    volume : LabelVolume
    label : int
    bone : str
    k : int
        Eigenpairs per surface.
    perturbations : dict of str to tuple of float, optional
        Name to levels (default :data:`PERTURBATIONS`).
    target_vertices : int, optional
        Of every surface (default that of :func:`carpalspec.volumes.label_surfaces`).
    seed : int
        Of ``flip``.
    base : Mesh, optional
        The unperturbed surface when the caller has meshed it already.
    on_level : callable, optional
        ``on_level(perturbation, level)`` as each is done (progress).
    n_jobs : int
        Processes for the perturbed masks, this one among them (``0``, the default: one per core).
    domain : {"surface", "solid"}
        The GPS of each surface, or the volume signature of the solid it bounds (each surface
        tetrahedralised by :func:`carpalspec.mesh.tetrahedralize`).
    edge_fraction : float, optional
        Of the tetrahedralisation (``domain="solid"``; default its own).

    Returns
    -------
    rows : list of RobustnessRow
        With ``perturbation`` and ``level``; the unperturbed mask first (``perturbation="none"``).
    failures : list of (str, float, str)
        ``(perturbation, level, reason)`` for those that could not be meshed or solved.
    """
    from .._pool import spread

    perturbations = PERTURBATIONS if perturbations is None else perturbations
    name = f"{volume.source} [{bone}]"
    # The label's box with room for every perturbation (a CT volume is 100x the bone's box), its
    # first voxel a multiple of 4, so the voxel blocks of 2 and 4 fall as on the whole volume.
    mask, offset = cropped(volume.labels == label, 8, multiple=4)
    affine = volume.affine.copy()
    affine[:3, 3] = volume.affine[:3, :3] @ offset + volume.affine[:3, 3]
    base = surface_of_label(volume, label, bone, target_vertices=target_vertices).mesh if base is None else base
    options: dict = {"domain": domain}
    if domain == "solid" and edge_fraction is not None:
        options["edge_fraction"] = edge_fraction
    variant = SOLID_VARIANT if domain == "solid" else VARIANT
    reference = gps_signature(domain_spectrum(base, k, vectors=False, **options))
    native = voxel_size(volume.affine)
    rows = [
        compared_row(
            name,
            base.n_vertices,
            reference,
            reference,
            reference.area,
            variant=variant,
            perturbation="none",
            level=0.0,
            voxel_mm=native,
        )  # fmt: skip
    ]
    failures = []
    tasks = [
        (mask, affine, perturbation, level, seed, base, volume.source, bone, target_vertices, k, options)
        for perturbation, levels in perturbations.items()
        for level in levels
    ]
    for (_, _, perturbation, level, *_), (sig, n_vertices, problem) in zip(
        tasks, spread(_perturbed_signature, tasks, n_jobs)
    ):
        if on_level is not None:
            on_level(perturbation, level)
        if problem:
            failures.append((perturbation, level, problem))
            continue
        row = compared_row(
            name,
            n_vertices,
            sig,
            reference,
            reference.area,
            variant=variant,
            perturbation=perturbation,
            level=float(level),
            voxel_mm=native * level if perturbation == COARSER else native,
        )
        rows.append(row)
    return rows, failures
