"""The population study, in stages: cohort -> spectra -> tables -> figures -> report.

:mod:`~.cohort` reads who is who (a manifest, a file-name pattern, the wrist database);
:mod:`~.batch` computes every mesh's spectrum (joblib or Dask, cached); :mod:`~.table1` the
group tests per bone and side, :mod:`~.analysis` the other statistics tables; :mod:`~.report_md`
and :mod:`~.report_html` write the report; :mod:`~.local` the per-vertex maps; :mod:`~.run` holds :func:`run_study`,
which runs the stages and writes the folder that :func:`read_study` reads back.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .analysis import StudyOptions, association, atlas_tables, cells, effect_sizes, group_names
    from .batch import CACHE_VERSION, GpsParameters, MeshGps, iter_gps, mesh_gps
    from .cohort import (
        BONES,
        Cohort,
        CohortError,
        canonical_bone,
        canonical_side,
        cohort_from_manifest,
        cohort_from_moore,
        cohort_from_pattern,
    )
    from .folder import FILES, StudyFile, StudyTables, read_study
    from .left_right import left_right
    from .noise import auto_coordinates, read_noise, segmentation_noise
    from .run import StudyBusyError, StudyResult, run_study
    from .statistics import StudyStatistics, compute_statistics
    from .table1 import group_comparison, group_tests

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "BONES",
    "CACHE_VERSION",
    "Cohort",
    "CohortError",
    "GpsParameters",
    "MeshGps",
    "StudyBusyError",
    "StudyOptions",
    "StudyResult",
    "StudyTables",
    "association",
    "atlas_tables",
    "auto_coordinates",
    "canonical_bone",
    "canonical_side",
    "cells",
    "cohort_from_manifest",
    "cohort_from_moore",
    "cohort_from_pattern",
    "effect_sizes",
    "group_comparison",
    "group_names",
    "group_tests",
    "iter_gps",
    "left_right",
    "mesh_gps",
    "read_noise",
    "read_study",
    "run_study",
    "segmentation_noise",
    "compute_statistics",
    "StudyStatistics",
    "FILES",
    "StudyFile",
]
