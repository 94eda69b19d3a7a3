"""
Anisotropic operators: fewer eigenfunctions, better separation?
===============================================================

The paper's open question on eight phantom bones of two shapes (SYNTHETIC): the isotropic
Laplace-Beltrami operator against diffusion slowed by the principal curvatures
(``curvature="principal"``) and by the mean curvature (``"mean"``) at two strengths. Per
operator: the fewest eigenfunctions that rebuild each surface below 1% NMSE, how well the GPS
separates the two shapes, and how far the curvature estimator's own settings move the spectrum
beside the spread between phantoms of one shape (:mod:`carpalspec.sensitivity.operators`; the
command is ``carpalspec operators``).

The numbers of the real MyoSim wrist are in the guide's page on anisotropic operators: there they
come from ``carpalspec operators`` on the nine bones of ``myo_sim`` (the pisiform repaired) with
two decimated copies of each.
"""

import pandas as pd

from carpalspec.phantoms import bone_phantom
from carpalspec.sensitivity import mesh_operators, operator_grid, summarise, verdict
from carpalspec.viz import plot_operators

shapes = {"round": (1.3, 1.0, 0.9), "flat": (1.5, 1.1, 0.6)}
meshes, labels = [], []
for label, axes in shapes.items():
    for seed in range(4):
        meshes.append(bone_phantom(seed, level=3, axes=axes))  # 642 vertices
        labels.append(label)

grid = operator_grid(alphas=(0.5, 2.0))
results = [mesh_operators(mesh, grid, k=15, eigenfunctions=40) for mesh in meshes]
summary = summarise(results, labels, grid, k=15)
print(summary[["operator", "eigenfunctions_for_1pct_median", "separation_ratio", "estimator_shift"]])
print(verdict(summary, n_meshes=len(meshes), label_kind="two phantom shapes (SYNTHETIC)"))

# %%
# The four panels: median NMSE curves, eigenfunctions for 1%, separation, estimator shift.
nmse = pd.DataFrame(
    [{"mesh": m.name, "operator": op, "eigenfunctions": i, "nmse": x}
     for m, r in zip(meshes, results) for op, curve in r.nmse.items() for i, x in enumerate(curve, 1)]
)  # fmt: skip
fig = plot_operators(summary, nmse, title="SYNTHETIC phantoms: isotropic and anisotropic operators")
