"""Where on the bone: dense correspondence (:mod:`~.dense`), mean bones and per-vertex group maps
(:mod:`~.local`), and eigenmodes matched between bones (:mod:`~.modes`).

The package is ``correspondence`` and its main function :func:`correspond`: a package named like
the function would make ``carpalspec.correspond`` the package or the function by import order.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .dense import (
        Alignment,
        Correspondence,
        align,
        correspond,
        cycle_error,
        functional_map,
        unit_area_basis,
        zoomout,
    )
    from .local import (
        MeanShape,
        OnTemplate,
        VertexTests,
        hotelling_vertices,
        normal_displacement,
        on_template,
        procrustes,
        regions,
        tfce,
        vertex_tests,
        welch_t,
    )
    from .modes import ModeMatch, match_modes, matched_gps

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "Alignment",
    "Correspondence",
    "MeanShape",
    "ModeMatch",
    "OnTemplate",
    "VertexTests",
    "align",
    "correspond",
    "cycle_error",
    "unit_area_basis",
    "functional_map",
    "hotelling_vertices",
    "match_modes",
    "matched_gps",
    "normal_displacement",
    "on_template",
    "procrustes",
    "regions",
    "tfce",
    "vertex_tests",
    "welch_t",
    "zoomout",
]
