"""
How many subjects: the power of the group test
==============================================

For one bone of a pilot cohort, the simulated power of the permutation test and of the shrinkage
Hotelling test at several group sizes, from the pilot's mean difference and covariance
(:func:`carpalspec.stats.power.power_curve`).
"""

import tempfile
from pathlib import Path

import pandas as pd

from carpalspec.phantoms import write_phantom_cohort
from carpalspec.stats.power import cell_model, power_curve
from carpalspec.study.batch import GpsParameters, iter_gps
from carpalspec.study.cohort import cohort_from_manifest
from carpalspec.tables import gps_matrix
from carpalspec.viz import mark_synthetic, plot_power

work = Path(tempfile.mkdtemp(prefix="carpalspec-gallery-"))
manifest = write_phantom_cohort(work, n_per_group=6, bones=("capitate",), sides=("right",))
table = pd.DataFrame([r.table_row() for r in iter_gps(cohort_from_manifest(manifest).rows, GpsParameters(k=20))])
women, men = (gps_matrix(table[table["group"] == g].to_dict("records"), "gps", 10) for g in ("female", "male"))
delta, covariance = cell_model(women, men)
curve = power_curve(delta, covariance, (6, 10, 20), tests=("permutation", "shrinkage_hotelling"), simulations=60)
fig = plot_power(curve, current=6, title="capitate, right: simulated power")
mark_synthetic(fig)
