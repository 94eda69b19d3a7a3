"""carpalspec: spectral shape analysis of bones (Laplace-Beltrami spectra, Global Point Signatures)."""

import logging
from typing import TYPE_CHECKING

from ._lazy import attach
from ._version import __version__
from .errors import CarpalspecError, MeshDefectError, MeshReadError, OutputError, RepairError, SolverError

if TYPE_CHECKING:  # imported at first use
    from .correspondence.dense import correspond
    from .io import load_mesh, save_mesh
    from .mesh import Mesh, MeshReport, RepairResult, as_mesh, boundary_vertices, check_mesh, repair, surface_area
    from .spectral.eigen import Spectrum, eigensolve
    from .spectral.gps import Signature, gps_embedding, gps_signature, nmse, shape_distance
    from .spectral.operators import Operators, laplace_beltrami
    from .spectral.signature_files import load_signatures, save_signatures
    from .spectral.solid import solid_spectrum
    from .spectral.surface import spectrum
    from .study.folder import read_study
    from .study.run import run_study

# A library logs and the application decides what is shown: nothing, unless configured
# (the command line's -v / -q set the level of the "carpalspec" logger).
logging.getLogger(__name__).addHandler(logging.NullHandler())

# Every name is imported on first use (carpalspec._lazy), so that `import carpalspec` costs nothing:
# the spectra's modules bring numpy and scipy.sparse (0.5 s), which `carpalspec --version` and a
# worker process that needs part of the package would otherwise pay.
__getattr__, __dir__ = attach(__name__, __file__)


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
    "solid_spectrum",
    "spectrum",
    "surface_area",
]
