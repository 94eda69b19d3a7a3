"""The triangle mesh: the :class:`Mesh` value, its geometry and topology, its validation and repair;
the tetrahedral mesh of a solid (:mod:`~.tetrahedra`).

Conventions: ``vertices`` is ``(n, 3) float64``, ``faces`` is ``(m, 3) int64`` (indices into
``vertices``), both C-contiguous and read-only once inside a :class:`Mesh`. Nothing here touches
libigl's numerics: the checks are plain numpy/scipy, so that they cannot crash on the defective
input they exist to detect.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .check import (
        COORDINATE_LIMITS,
        SLIVER_DEGREES,
        MeshReport,
        check_mesh,
        guess_units,
        require_valid,
        scale_problem,
        valid_edges,
    )
    from .core import FRAMES, Mesh, as_mesh, to_polydata
    from .curvature import ESTIMATORS, curvature_tensors, tensors_from_principal
    from .geometry import (
        ZERO_AREA_RATIO,
        coordinate_range,
        corners,
        enclosed_volume,
        face_areas,
        surface_area,
        vertex_areas,
        vertex_normals,
    )
    from .repair import REPAIR_NOTABLE, REPAIR_REFUSED, RepairResult, repair, simplify
    from .tetrahedra import (
        FLAT_QUALITY,
        SLIVER_QUALITY,
        TetMesh,
        boundary_faces,
        cell_quality,
        cell_volumes,
        check_tetrahedra,
        tetrahedralize,
    )
    from .topology import Edges, boundary_vertices, stable_sort, undirected_edges, unique_rows

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "ESTIMATORS",
    "curvature_tensors",
    "tensors_from_principal",
    "FRAMES",
    "COORDINATE_LIMITS",
    "REPAIR_NOTABLE",
    "REPAIR_REFUSED",
    "SLIVER_DEGREES",
    "ZERO_AREA_RATIO",
    "FLAT_QUALITY",
    "SLIVER_QUALITY",
    "TetMesh",
    "boundary_faces",
    "cell_quality",
    "cell_volumes",
    "check_tetrahedra",
    "tetrahedralize",
    "Edges",
    "Mesh",
    "MeshReport",
    "RepairResult",
    "as_mesh",
    "boundary_vertices",
    "check_mesh",
    "coordinate_range",
    "corners",
    "enclosed_volume",
    "face_areas",
    "guess_units",
    "repair",
    "require_valid",
    "scale_problem",
    "simplify",
    "stable_sort",
    "surface_area",
    "to_polydata",
    "undirected_edges",
    "unique_rows",
    "valid_edges",
    "vertex_areas",
    "vertex_normals",
]
