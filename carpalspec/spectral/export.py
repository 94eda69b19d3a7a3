"""Eigenfunctions on the surface (``.vtp``) or in the solid (``.vtu``), written for ParaView and 3D Slicer.

Point arrays ``phi_1 .. phi_k`` (M-orthonormal eigenvectors, ``vectors[:, i - 1]``)
and ``gps_embedding_1 .. gps_embedding_k`` (``phi_i / sqrt(lambda_i)``, paper eq. 2);
field data ``eigenvalues`` (``lambda_1 .. lambda_k``), ``area``, ``zero_value`` (when
there is a zero mode), and the parameters and versions that produced them
(:mod:`carpalspec.provenance`), so that a file says how it was made. A solid's spectrum
(:func:`~carpalspec.solid_spectrum`) is written on its tetrahedra, with its ``volume`` too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._files import readable, save_polydata
from ..mesh import as_mesh, to_polydata
from ..provenance import package_versions, spectrum_parameters
from .gps import gps_embedding


def spectrum_polydata(mesh, spec, points: np.ndarray | None = None, *, signatures: dict | None = None):
    """A ``pyvista.PolyData`` of a mesh carrying its eigenfunctions and GPS embedding as point arrays.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    spec : Spectrum
        With vectors, one entry per vertex.
    points : (n, 3) float array, optional
        Other positions of the same vertices (e.g. a reconstruction).
    signatures : dict of str to (n, T) float array, optional
        Per-vertex signatures to add as point arrays ``<name>_1 .. <name>_T``, e.g.
        ``{"hks": heat_kernel_signature(spec, times)}`` (:mod:`carpalspec.spectral.kernels`).

    Returns
    -------
    pyvista.PolyData
        Point arrays ``phi_1..phi_k`` and ``gps_embedding_1..k`` (and the signatures'), field data
        ``eigenvalues``, ``area``, ``zero_value`` and the provenance fields.
    """
    mesh = as_mesh(mesh)
    if spec.vectors is None:
        raise ValueError(f"{spec.name}: the spectrum was computed without eigenvectors (vectors=False)")
    if spec.vectors.shape[0] != mesh.n_vertices:
        raise ValueError(
            f"{spec.name}: {spec.vectors.shape[0]} eigenvector entries for {mesh.n_vertices} vertices of {mesh.name}"
        )
    return _with_arrays(to_polydata(mesh, points), spec, mesh.name, signatures)


def _with_arrays(data, spec, name: str, signatures: dict | None):
    """``data`` (PolyData or UnstructuredGrid, a point per vector entry) with the spectrum's point
    arrays, the signatures' and the field data."""
    embedding = gps_embedding(spec)
    for i in range(spec.k):
        data.point_data[f"phi_{i + 1}"] = np.ascontiguousarray(spec.vectors[:, i])
    for i in range(spec.k):
        data.point_data[f"gps_embedding_{i + 1}"] = np.ascontiguousarray(embedding[:, i])
    n = data.n_points
    for key, values in (signatures or {}).items():
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 2 or values.shape[0] != n or not str(key).isidentifier():
            raise ValueError(
                f"{spec.name}: signature {key!r} must be named like a variable and be an array of "
                f"({n}, T) values, got shape {values.shape}"
            )
        for i in range(values.shape[1]):
            data.point_data[f"{key}_{i + 1}"] = np.ascontiguousarray(values[:, i])
    data.field_data["eigenvalues"] = np.asarray(spec.values, dtype=np.float64)
    data.field_data["area"] = np.array([spec.area])
    if spec.volume is not None:
        data.field_data["volume"] = np.array([spec.volume])
    if spec.zero_value is not None:
        data.field_data["zero_value"] = np.array([spec.zero_value])
    labels = {**spectrum_parameters(spec), **package_versions(), "mesh": name}
    for key, value in labels.items():
        numeric = isinstance(value, (int, float))
        data.field_data[key] = np.array([value]) if numeric else [readable(str(value), ascii=True)]
    return data


def write_vtp(path, mesh, spec, points: np.ndarray | None = None, *, signatures: dict | None = None) -> Path:
    """Write :func:`spectrum_polydata` to a ``.vtp`` file (ParaView, 3D Slicer), atomically.

    Parameters
    ----------
    path : str or Path
        Ending in ``.vtp``.
    mesh : Mesh, pyvista.PolyData or (V, F)
    spec : Spectrum
    points : (n, 3) float array, optional
    signatures : dict of str to (n, T) float array, optional
        Per-vertex signatures, as in :func:`spectrum_polydata`.

    Returns
    -------
    Path
    """
    path = Path(path)
    if path.suffix.lower() != ".vtp":
        raise ValueError(f"{path}: eigenfunctions are written as .vtp (VTK XML PolyData)")
    surface = spectrum_polydata(mesh, spec, points, signatures=signatures)
    save_polydata(surface, path)
    return path


def write_vtu(path, spec, *, signatures: dict | None = None) -> Path:
    """Write a solid's spectrum on its tetrahedra to a ``.vtu`` file (ParaView, 3D Slicer), atomically.

    Parameters
    ----------
    path : str or Path
        Ending in ``.vtu``.
    spec : Spectrum
        Of a solid (:func:`carpalspec.solid_spectrum`), with vectors.
    signatures : dict of str to (n, T) float array, optional
        Per-point signatures (e.g. ``{"hks": heat_kernel_signature(spec)}``), as in
        :func:`spectrum_polydata`.

    Returns
    -------
    Path
    """
    import pyvista as pv

    path = Path(path)
    if path.suffix.lower() != ".vtu":
        raise ValueError(f"{path}: a solid's eigenfunctions are written as .vtu (VTK XML UnstructuredGrid)")
    if getattr(spec, "tetrahedra", None) is None:
        raise ValueError(f"{spec.name}: not a solid's spectrum (write a surface's with write_vtp)")
    if spec.vectors is None:
        raise ValueError(f"{spec.name}: the spectrum was computed without eigenvectors (vectors=False)")
    grid = pv.UnstructuredGrid({pv.CellType.TETRA: np.asarray(spec.tetrahedra)}, np.asarray(spec.points))
    save_polydata(_with_arrays(grid, spec, spec.name, signatures), path)
    return path
