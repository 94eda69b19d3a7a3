"""How far the GPS can be trusted: exact invariances (:mod:`~.invariance`), the tessellation
(:mod:`~.tessellation`) and the segmentation (:mod:`~.segmentation`), each against the population's spread;
and what the anisotropic operators change (:mod:`~.operators`)."""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .invariance import InvarianceRow, invariance_experiment, rotation_matrix, transformed_copies
    from .operators import MeshOperators, mesh_operators, operator_grid, separation, summarise, verdict
    from .segmentation import PERTURBATIONS, perturbed, segmentation_study
    from .tessellation import (
        RELIABLE_RATIO,
        RobustnessRow,
        jitter,
        leading_within,
        mean_edge_length,
        noise_to_population,
        population_spread,
        robustness_study,
        simplify,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "PERTURBATIONS",
    "MeshOperators",
    "mesh_operators",
    "operator_grid",
    "separation",
    "summarise",
    "verdict",
    "RELIABLE_RATIO",
    "InvarianceRow",
    "RobustnessRow",
    "invariance_experiment",
    "jitter",
    "leading_within",
    "mean_edge_length",
    "noise_to_population",
    "perturbed",
    "population_spread",
    "robustness_study",
    "rotation_matrix",
    "segmentation_study",
    "simplify",
    "transformed_copies",
]
