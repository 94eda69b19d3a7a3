"""The invariance experiment of the paper's section 2.4.1.

Each mesh is scaled by 0.1, 1 and 100, rotated by 0-180 degrees in 30-degree
steps about each coordinate axis, and translated by -50, -20, 20 and 50 mm
along each axis; the GPS of every transformed copy is compared with the
original's by ``NMSE = ||GPS_o - GPS_w||^2 / ||GPS_o||^2`` (the paper reports
5e-5 on average; exact arithmetic gives 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..mesh import as_mesh, check_mesh
from ..spectral.domain import domain_spectrum
from ..spectral.gps import gps_signature, nmse

SCALES = (0.1, 1.0, 100.0)
ANGLES_DEG = (0, 30, 60, 90, 120, 150, 180)
SHIFTS_MM = (-50.0, -20.0, 20.0, 50.0)
MM_PER_UNIT = {"mm": 1.0, "m": 1000.0}


@summarised
@dataclass(frozen=True)
class InvarianceRow:
    """One transformed copy of the invariance experiment: what was done and how far its GPS moved.

    Parameters
    ----------
    mesh : str
        The mesh's name.
    transform : {"scale", "rotate", "translate"}
    axis : {"x", "y", "z", ""}
        The axis of a rotation or translation ("" for a scale).
    amount : float
        The factor, the degrees, or the millimetres.
    nmse : float
        ``||GPS_o - GPS_w||^2 / ||GPS_o||^2`` of the normalised GPS (a solid's: the volume signature).
    domain : {"surface", "solid"}
    """

    mesh: str
    transform: str  # "scale", "rotate" or "translate"
    axis: str  # "x", "y", "z", or "" for a scale
    amount: float  # factor, degrees, or mm
    nmse: float
    domain: str = "surface"


def rotation_matrix(axis: int, degrees: float) -> np.ndarray:
    """Rotation about a coordinate axis.

    Parameters
    ----------
    axis : {0, 1, 2}
    degrees : float

    Returns
    -------
    (3, 3) float64 array
    """
    t = np.deg2rad(degrees)
    c, s = np.cos(t), np.sin(t)
    i, j = [a for a in range(3) if a != axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def transformed_copies(mesh, *, units: str = "auto"):
    """Every transformed copy of the invariance experiment, one at a time.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    units : {"auto", "mm", "m"}
        Converts the millimetre translations to the mesh's unit (``"auto"``: the unit guess of
        :func:`check_mesh`).

    Yields
    ------
    transform : str
    axis : str
    amount : float
    copy : Mesh
    """
    mesh = as_mesh(mesh)
    if units == "auto":
        units = check_mesh(mesh).unit_guess
        units = units if units in MM_PER_UNIT else "mm"
    if units not in MM_PER_UNIT:
        raise ValueError(f"units must be 'mm', 'm' or 'auto', got {units!r}")
    V = mesh.vertices
    for s in SCALES:
        yield "scale", "", s, mesh.with_vertices(V * s)
    for axis in range(3):
        for deg in ANGLES_DEG:
            yield "rotate", "xyz"[axis], float(deg), mesh.with_vertices(V @ rotation_matrix(axis, deg).T)
    for axis in range(3):
        for mm in SHIFTS_MM:
            shift = np.zeros(3)
            shift[axis] = mm / MM_PER_UNIT[units]
            yield "translate", "xyz"[axis], mm, mesh.with_vertices(V + shift)


def invariance_experiment(
    mesh, k: int = 30, *, units: str = "auto", domain: str = "surface", **spectrum_options
) -> list[InvarianceRow]:
    """The paper's invariance experiment on one mesh: scaled, rotated and translated copies.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    k : int
        GPS coordinates compared.
    units : {"auto", "mm", "m"}
        The mesh's unit, for the millimetre translations (``"auto"``: :func:`check_mesh`'s guess).
    domain : {"surface", "solid"}
        The surface's spectrum, or the solid's (:func:`carpalspec.solid_spectrum`: each copy is
        tetrahedralised anew, so the experiment checks the whole path).
    **spectrum_options
        Passed to :func:`carpalspec.spectrum` (``stiffness``, ``mass``, ``tol``, ...) or
        :func:`carpalspec.solid_spectrum` (``tol``, ``edge_fraction``).

    Returns
    -------
    list of InvarianceRow
        One per copy: 3 scales, 7 angles about each of 3 axes, 4 shifts along each.
    """
    mesh = as_mesh(mesh)
    reference = gps_signature(domain_spectrum(mesh, k, domain=domain, vectors=False, **spectrum_options))
    rows = []
    for transform, axis, amount, copy in transformed_copies(mesh, units=units):
        sig = gps_signature(domain_spectrum(copy, k, domain=domain, vectors=False, **spectrum_options))
        rows.append(InvarianceRow(mesh.name, transform, axis, amount, nmse(reference, sig), domain))
    return rows
