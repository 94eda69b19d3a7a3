"""
Invariance to scale, rotation and translation
=============================================

The normalised GPS, ``1 / sqrt(lambda_i A)``, does not change when the bone is scaled, rotated or
moved: :func:`carpalspec.sensitivity.invariance_experiment` transforms a mesh and compares the
signatures. The unnormalised GPS, ``1 / sqrt(lambda_i)``, scales with the bone.
"""

import pandas as pd
from matplotlib.figure import Figure

from carpalspec.phantoms import bone_phantom
from carpalspec.sensitivity import invariance_experiment

rows = invariance_experiment(bone_phantom(seed=1), k=30)
table = pd.DataFrame([vars(row) for row in rows])
table

# %%
# The normalised GPS changes by rounding only (NMSE about 1e-30 to 1e-25), under every transform.

fig = Figure(figsize=(7, 3.2), layout="constrained")
ax = fig.subplots()
labels = [f"{r.transform} {r.axis} {r.amount:g}" for r in rows]
ax.bar(labels, [max(r.nmse, 1e-32) for r in rows])
ax.set_yscale("log")
ax.set_ylabel("NMSE of the normalised GPS")
ax.tick_params(axis="x", rotation=60)
