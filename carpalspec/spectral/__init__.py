"""The spectrum of a surface or a solid: FEM operators, the eigensolver, GPS, kernels, files.

``laplace_beltrami`` (:mod:`~.operators`) builds ``(L, M)``, the anisotropic stiffness by
:mod:`~.anisotropy`, a solid's tetrahedral ones :mod:`~.solid`; :func:`eigensolve` solves
``L phi = lambda M phi`` (:mod:`~.eigen`, on the private :mod:`~._factor` and :mod:`~._lanczos`);
:func:`spectrum` does both for a surface mesh (:mod:`~.surface`), :func:`solid_spectrum` for a
solid; :mod:`~.gps` turns eigenvalues into Global Point Signatures (:func:`gps_values`, the one
place the formula is written), :mod:`~.kernels` into heat and wave kernel signatures and
ShapeDNA; :mod:`~.reconstruct` projects the surface onto the eigenbasis; :mod:`~.signature_files`
and :mod:`~.export` write signature tables and ``.vtp`` files.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from ._lanczos import one_blas_thread
    from .anisotropy import CURVATURES, PSI, Anisotropy, FaceDiffusion, anisotropic_stiffness, face_diffusion
    from .domain import DOMAINS, domain_spectrum
    from .eigen import BOUNDARY_CONDITIONS, DEFAULT_TOL, DENSE_MAX, MAX_TOL, MIN_TOL, Spectrum, eigensolve
    from .export import spectrum_polydata, write_vtp, write_vtu
    from .gps import Signature, gps_embedding, gps_signature, gps_values, nmse, shape_distance
    from .kernels import (
        NORMALIZATIONS,
        heat_kernel_signature,
        hks_times,
        scale_invariant_hks,
        shapedna,
        shapedna_distance,
        wave_kernel_signature,
        wks_energies,
    )
    from .operators import MASS_KINDS, STIFFNESS_KINDS, Operators, check_operators, laplace_beltrami
    from .reconstruct import EigenBasis, eigenbasis, fewest_eigenfunctions
    from .signature_files import load_signatures, read_provenance, save_signatures, signature_row
    from .solid import as_tetmesh, solid_spectrum, tetrahedral_operators
    from .surface import mesh_spectrum, spectrum

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "BOUNDARY_CONDITIONS",
    "CURVATURES",
    "PSI",
    "Anisotropy",
    "FaceDiffusion",
    "anisotropic_stiffness",
    "face_diffusion",
    "fewest_eigenfunctions",
    "NORMALIZATIONS",
    "heat_kernel_signature",
    "hks_times",
    "scale_invariant_hks",
    "shapedna",
    "shapedna_distance",
    "wave_kernel_signature",
    "wks_energies",
    "DEFAULT_TOL",
    "DENSE_MAX",
    "MASS_KINDS",
    "MAX_TOL",
    "MIN_TOL",
    "STIFFNESS_KINDS",
    "EigenBasis",
    "Operators",
    "Signature",
    "Spectrum",
    "check_operators",
    "eigenbasis",
    "eigensolve",
    "gps_embedding",
    "gps_signature",
    "gps_values",
    "laplace_beltrami",
    "load_signatures",
    "mesh_spectrum",
    "nmse",
    "one_blas_thread",
    "read_provenance",
    "save_signatures",
    "shape_distance",
    "signature_row",
    "spectrum",
    "spectrum_polydata",
    "DOMAINS",
    "domain_spectrum",
    "as_tetmesh",
    "solid_spectrum",
    "tetrahedral_operators",
    "write_vtp",
    "write_vtu",
]
