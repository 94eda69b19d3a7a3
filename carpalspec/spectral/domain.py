"""The spectrum of a bone's surface or of the solid it bounds, by name: what the command line, the
sensitivity studies and the study use, so that each offers both domains the same way."""

from __future__ import annotations

DOMAINS = ("surface", "solid")


def domain_spectrum(mesh, k: int = 30, *, domain: str = "surface", **options):
    """:func:`carpalspec.spectrum` of the surface, or :func:`carpalspec.solid_spectrum` of its solid.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    k : int
        Non-trivial pairs.
    domain : {"surface", "solid"}
    **options
        Of the function chosen (``tol``, ``vectors`` for both; ``stiffness``, ``mass``, ``boundary``,
        ``anisotropy`` for the surface; ``edge_fraction`` for the solid).

    Returns
    -------
    Spectrum
    """
    if domain == "surface":
        from .surface import spectrum

        return spectrum(mesh, k, **options)
    if domain == "solid":
        from .solid import solid_spectrum

        return solid_spectrum(mesh, k, **options)
    raise ValueError(f"domain must be one of {DOMAINS}, got {domain!r}")
