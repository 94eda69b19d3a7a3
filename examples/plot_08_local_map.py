"""
Where on the bone: a per-vertex map of a group difference
=========================================================

Eight phantom hamates per group, the men's with a bump planted on the surface. Each bone is put
in correspondence with a template, the groups' mean bones are built, and the normal displacement
is tested vertex by vertex (Welch t, TFCE, family-wise error by permutation). The map shows t on
the mean bone, the significant region outlined, and how well it matches the planted bump.
"""

import tempfile
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from carpalspec.mesh import Mesh
from carpalspec.phantoms import icosphere, local_bump, write_phantom_cohort
from carpalspec.study.batch import GpsParameters, iter_gps
from carpalspec.study.cohort import cohort_from_manifest
from carpalspec.study.local import local_cell
from carpalspec.viz import mark_synthetic, render_map

folder = Path(tempfile.mkdtemp(prefix="carpalspec-gallery-"))
manifest = write_phantom_cohort(
    folder, n_per_group=8, bones=("hamate",), sides=("right",), shape_effect=0.0, local_effect=0.2
)
params = GpsParameters(k=20)
rows = [r.table_row() for r in iter_gps(cohort_from_manifest(manifest).rows, params)]
cell = local_cell(rows, params, groups=("female", "male"), n_coordinates=10, prealign="none", n_permutations=200)

significant = cell.tests.p_tfce < 0.05
truth = local_bump("hamate", np.array(icosphere(4).vertices)) > 0.5
dice = 2 * np.sum(significant & truth) / (significant.sum() + truth.sum())
print(f"{significant.sum()} significant vertices; Dice with the planted bump {dice:.2f}")

image = render_map(
    Mesh(cell.shape.mean, cell.faces, "mean"), cell.tests.t, significant=significant, title="t, male - female"
)
fig = Figure(figsize=(9, 4.5), layout="constrained")
ax = fig.subplots()
ax.imshow(image)
ax.set_axis_off()
mark_synthetic(fig)
