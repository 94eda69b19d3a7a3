"""Figures: matplotlib plots of the tables (:mod:`~.plots`) and pyvista renders on the bone (:mod:`~.render`).

Every function draws on the Axes or Figure it is given (or a new one), returns the Figure, and
writes a file only when given a path. matplotlib and pyvista are imported inside the functions.
"""

from .plots import (
    fewest_eigenfunctions,
    plot_atlas_scores,
    plot_cohort_sheet,
    plot_distance_matrices,
    plot_effect_sizes,
    plot_embedding,
    plot_min_coordinates,
    plot_p_curves,
    plot_perturbations,
    plot_power,
    plot_reconstruction_curves,
    plot_robustness,
    plot_weyl,
)
from .render import render_bone, render_map

__all__ = [
    "fewest_eigenfunctions",
    "plot_atlas_scores",
    "plot_cohort_sheet",
    "plot_distance_matrices",
    "plot_effect_sizes",
    "plot_embedding",
    "plot_min_coordinates",
    "plot_p_curves",
    "plot_perturbations",
    "plot_power",
    "plot_reconstruction_curves",
    "plot_robustness",
    "plot_weyl",
    "render_bone",
    "render_map",
]
