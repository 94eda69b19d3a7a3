"""
Table 1 and Figure 4: a population study
========================================

The paper's population study on a small synthetic cohort: 8 women and 8 men (phantoms whose
male bones are 10% larger and slightly differently shaped), three bones, both sides. The study
writes its tables into a folder, as ``carpalspec study`` does; :func:`carpalspec.read_study` reads
them back as DataFrames, and every plot takes those tables as they are.
"""

import tempfile
from pathlib import Path

import carpalspec as cs
from carpalspec.phantoms import write_phantom_cohort
from carpalspec.study import StudyOptions, cohort_from_manifest
from carpalspec.viz import mark_synthetic, plot_embedding, plot_min_coordinates, plot_p_curves

work = Path(tempfile.mkdtemp(prefix="carpalspec-gallery-"))
manifest = write_phantom_cohort(work / "cohort", n_per_group=8, bones=("capitate", "lunate", "scaphoid"))
options = StudyOptions(n_permutations=500, classifier_permutations=20)
result = cs.run_study(cohort_from_manifest(manifest), work / "results", options=options, synthetic=True, figures=False)
tables = cs.read_study(work / "results")
print(result.n_meshes, "meshes;", len(tables.table1), "rows of Table 1")

# %%
# Table 1: per bone and side, the permutation test on the first 17 normalised GPS coordinates and
# the fewest leading coordinates that separate the groups at p < 0.05.

tables.table1[["bone", "side", "n_female", "n_male", "permutation_p", "min_coordinates", "raw_permutation_p"]]

# %%
# Figure 4: the fewest coordinates for p < 0.05, per bone and side, normalised and unnormalised.

fig = plot_min_coordinates(tables.table1)
mark_synthetic(fig)  # as the study marks its own figures of phantom data

# %%
# The permutation p against the number of leading coordinates.

fig = plot_p_curves(tables.p_curves)
mark_synthetic(fig)

# %%
# The bones in the plane of their GPS's first two principal components.

fig = plot_embedding(tables.gps)
mark_synthetic(fig)
