"""Figures: the study's plots (:mod:`~.plots`), one mesh's curves (:mod:`~.curves`), on the canvas of
:mod:`~.figure`, and pyvista renders on the bone (:mod:`~.render`).

Every function draws on the Axes or Figure it is given (or a new one), returns the Figure, and
writes a file only when given a path. matplotlib and pyvista are imported inside the functions.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .curves import (
        fewest_eigenfunctions,
        plot_perturbations,
        plot_power,
        plot_reconstruction_curves,
        plot_robustness,
    )
    from .figure import mark_synthetic, save_figure
    from .operators import plot_operators
    from .plots import (
        plot_atlas_scores,
        plot_cohort_sheet,
        plot_distance_matrices,
        plot_effect_sizes,
        plot_embedding,
        plot_min_coordinates,
        plot_p_curves,
        plot_weyl,
    )
    from .render import render_bone, render_map, render_shape_modes
    from .shape_model import plot_model_quality

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "fewest_eigenfunctions",
    "mark_synthetic",
    "plot_atlas_scores",
    "plot_cohort_sheet",
    "plot_distance_matrices",
    "plot_effect_sizes",
    "plot_embedding",
    "plot_min_coordinates",
    "plot_model_quality",
    "plot_operators",
    "plot_p_curves",
    "plot_perturbations",
    "plot_power",
    "plot_reconstruction_curves",
    "plot_robustness",
    "plot_weyl",
    "render_bone",
    "render_map",
    "render_shape_modes",
    "save_figure",
]
