"""
Heat kernel signature on a bone, and its scale-invariant form
=============================================================

The heat kernel signature (:func:`carpalspec.spectral.heat_kernel_signature`) of a phantom bone at
three times, each shown relative to its mean over the bone: at a small time it follows the local
curvature, at a large one how central a point is. Then the scale-invariant HKS of the same bone and
of a copy scaled by 2.5: the same numbers.
"""

import numpy as np
from matplotlib.figure import Figure

from carpalspec import Mesh, spectrum
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import heat_kernel_signature, hks_times, scale_invariant_hks
from carpalspec.viz import render_map

bone = bone_phantom(seed=5, level=4)
spec = spectrum(bone, 60)
times = hks_times(spec, 100)[[5, 50, 95]]
hks = heat_kernel_signature(spec, times)

fig = Figure(figsize=(12, 4), layout="constrained")
for ax, t, column in zip(fig.subplots(1, 3), times, hks.T):
    relative = column / column.mean() - 1
    ax.imshow(render_map(bone, relative, label="HKS / mean - 1", title=f"t = {t:.3g} mm^2"))
    ax.set_axis_off()

# %%
# Scaled by 2.5: the scale-invariant HKS does not move.
big = spectrum(Mesh(2.5 * bone.vertices, bone.faces, "scaled"), 60)
a, b = scale_invariant_hks(spec), scale_invariant_hks(big)
print("largest difference, relative:", float(np.abs(a - b).max() / np.abs(a).max()))
