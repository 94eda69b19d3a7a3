"""Group statistics on GPS matrices: arrays in, frozen results out.

``X`` and ``Y`` are ``(n_subjects, n_coordinates)`` GPS matrices of two groups; ``groups`` is a
list of such matrices. Modules: :mod:`~.multivariate` (Hotelling, MANOVA, shrinkage),
:mod:`~.relabelling` (the relabelling engine), :mod:`~.resampling` (permutation and sign-flip tests),
:mod:`~.univariate` (rank tests, equivalence, Hedges' g), :mod:`~.corrections` (Holm, BH),
:mod:`~.regression` (covariates, hand dominance), :mod:`~.classifier`, :mod:`~.power`,
:mod:`~.atlas` (mean shape, outliers, distances).
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .classifier import classifier_test
    from .corrections import benjamini_hochberg, holm
    from .multivariate import hotelling_t2, ledoit_wolf_covariance, manova
    from .power import CellPower, cell_power
    from .regression import covariate_matrix, freedman_lane, mancova, side_and_dominance
    from .relabelling import MAX_EXACT, MAX_EXACT_FLIPS, relabellings
    from .resampling import (
        PermutationCurve,
        SelectionAdjusted,
        TwoGroupTests,
        min_coordinates,
        paired_sign_flip_test,
        permutation_curve,
        permutation_test,
        selection_adjusted,
        two_group_tests,
    )
    from .result import TestResult
    from .univariate import (
        MAX_EXACT_RANKS,
        hedges_g,
        hedges_g_interval,
        paired_equivalence_test,
        rank_sum_test,
        signed_rank_test,
        signed_rank_tests,
        simultaneous_hedges_g_intervals,
    )

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "MAX_EXACT",
    "MAX_EXACT_FLIPS",
    "MAX_EXACT_RANKS",
    "CellPower",
    "PermutationCurve",
    "SelectionAdjusted",
    "TestResult",
    "TwoGroupTests",
    "benjamini_hochberg",
    "cell_power",
    "classifier_test",
    "covariate_matrix",
    "freedman_lane",
    "hedges_g",
    "hedges_g_interval",
    "holm",
    "hotelling_t2",
    "ledoit_wolf_covariance",
    "mancova",
    "manova",
    "min_coordinates",
    "paired_equivalence_test",
    "paired_sign_flip_test",
    "permutation_curve",
    "permutation_test",
    "rank_sum_test",
    "relabellings",
    "selection_adjusted",
    "side_and_dominance",
    "simultaneous_hedges_g_intervals",
    "signed_rank_test",
    "signed_rank_tests",
    "two_group_tests",
]
