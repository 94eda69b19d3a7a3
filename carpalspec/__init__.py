"""carpalspec: spectral shape analysis of bones (Laplace-Beltrami spectra, Global Point Signatures)."""

import logging
from typing import TYPE_CHECKING

from ._version import __version__
from .errors import CarpalspecError, MeshDefectError, MeshReadError, OutputError, RepairError, SolverError
from .io import load_mesh, save_mesh
from .mesh import Mesh, MeshReport, RepairResult, as_mesh, boundary_vertices, check_mesh, repair, surface_area
from .spectral.eigen import Spectrum, eigensolve, spectrum
from .spectral.gps import Signature, gps_embedding, gps_signature, nmse, shape_distance
from .spectral.operators import Operators, laplace_beltrami
from .spectral.signature_files import load_signatures, save_signatures

if TYPE_CHECKING:  # for type checkers; at run time they come from __getattr__
    from .correspondence.dense import correspond
    from .study.folder import read_study
    from .study.run import run_study

# A library logs and the application decides what is shown: nothing, unless configured
# (the command line's -v / -q set the level of the "carpalspec" logger).
logging.getLogger(__name__).addHandler(logging.NullHandler())

# Imported on first use, so that `import carpalspec` stays light (correspondence brings
# scipy.spatial and scipy.stats: 0.9 s of the 1.1 s it took, here and in every worker process).
_LAZY = {"correspond": "correspondence.dense", "read_study": "study.folder", "run_study": "study.run"}


def __getattr__(name):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'carpalspec' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "__version__",
    "CarpalspecError",
    "Mesh",
    "MeshDefectError",
    "MeshReadError",
    "MeshReport",
    "Operators",
    "OutputError",
    "RepairError",
    "RepairResult",
    "Signature",
    "SolverError",
    "Spectrum",
    "as_mesh",
    "boundary_vertices",
    "check_mesh",
    "correspond",
    "eigensolve",
    "gps_embedding",
    "gps_signature",
    "laplace_beltrami",
    "load_mesh",
    "load_signatures",
    "nmse",
    "read_study",
    "repair",
    "run_study",
    "save_mesh",
    "save_signatures",
    "shape_distance",
    "spectrum",
    "surface_area",
]
