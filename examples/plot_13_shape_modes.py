"""
Shape modes, the model's quality and the groups' discriminant
=============================================================

Eight phantom hamates per group, the men's with a bump planted on the surface, put on one template
and superimposed as ``study --local`` does. PCA of the superimposed vertices gives the shape modes
(drawn at -2..+2 SD), the model's compactness, generalisation and specificity say how many of them
a cohort needs, and Fisher's discriminant, cross-validated, says whether the groups separate and in
which direction.
"""

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from carpalspec.correspondence import fisher_discriminant, model_quality, shape_modes
from carpalspec.phantoms import write_phantom_cohort
from carpalspec.study.batch import GpsParameters, iter_gps
from carpalspec.study.cohort import cohort_from_manifest
from carpalspec.study.local import local_cell
from carpalspec.viz import mark_synthetic, plot_model_quality, render_shape_modes

folder = Path(tempfile.mkdtemp(prefix="carpalspec-gallery-"))
manifest = write_phantom_cohort(
    folder, n_per_group=8, bones=("hamate",), sides=("right",), shape_effect=0.0, local_effect=0.2
)
params = GpsParameters(k=20)
rows = [r.table_row() for r in iter_gps(cohort_from_manifest(manifest).rows, params)]
cell = local_cell(rows, params, groups=("female", "male"), n_coordinates=10, prealign="none", n_permutations=99)

model = shape_modes(cell.shape.aligned, subjects=cell.subjects)
print(f"{model.modes_for(0.9)} of {len(model.variances)} modes carry 90% of the shape variance")
quality = model_quality(cell.shape.aligned, max_modes=8).to_frame().assign(bone="hamate", side="right", space="shape")
print(quality[["n_modes", "compactness", "generalisation_mm", "specificity_mm"]].round(3).to_string(index=False))

groups = np.array([g == "male" for g in cell.subject_groups], dtype=int)
found = fisher_discriminant(cell.shape.aligned, groups, n_permutations=199)
print(f"discriminant: separation t {found.separation:.1f}, p {found.p_value:.3f}, shrinkage {found.shrinkage:.2f}")

# %%
# The first three modes at -2, -1, 0, +1 and +2 standard deviations, coloured by the displacement
# along the mean bone's normal.

image = render_shape_modes(model, cell.faces, modes=3)
fig = Figure(figsize=(10, 6), layout="constrained")
ax = fig.subplots()
ax.imshow(image)
ax.set_axis_off()
mark_synthetic(fig)
fig

# %%
# The model's quality: compactness rises, generalisation (a left-out subject) falls, specificity (a
# random model shape against its nearest subject) rises with the number of modes.

fig = plot_model_quality(pd.DataFrame(quality), title="Phantom hamates")
mark_synthetic(fig)
fig
