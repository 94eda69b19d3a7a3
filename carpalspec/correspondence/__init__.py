"""Where on the bone: dense correspondence (:mod:`~.dense`), mean bones and per-vertex group maps
(:mod:`~.local`), eigenmodes matched between bones (:mod:`~.modes`), shape modes with the model's
quality (:mod:`~.shape_model`), the groups' discriminant (:mod:`~.discriminant`), distance maps and joint
spaces (:mod:`~.distance_maps`) and covariates' maps (:mod:`~.covariate_maps`).

The package is ``correspondence`` and its main function :func:`correspond`: a package named like
the function would make ``carpalspec.correspond`` the package or the function by import order.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .covariate_maps import CovariateMap, covariate_map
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
    from .discriminant import Discriminant, fisher_discriminant
    from .distance_maps import JointSpace, distances_to_mean, joint_space, surface_distance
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
    from .shape_model import ModelQuality, ShapeModes, model_quality, shape_modes

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "Alignment",
    "Correspondence",
    "CovariateMap",
    "Discriminant",
    "JointSpace",
    "MeanShape",
    "ModeMatch",
    "ModelQuality",
    "OnTemplate",
    "ShapeModes",
    "VertexTests",
    "align",
    "correspond",
    "covariate_map",
    "cycle_error",
    "distances_to_mean",
    "fisher_discriminant",
    "functional_map",
    "hotelling_vertices",
    "joint_space",
    "match_modes",
    "matched_gps",
    "model_quality",
    "normal_displacement",
    "on_template",
    "procrustes",
    "regions",
    "shape_modes",
    "surface_distance",
    "tfce",
    "unit_area_basis",
    "vertex_tests",
    "welch_t",
    "zoomout",
]
