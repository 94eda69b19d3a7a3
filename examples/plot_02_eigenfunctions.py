"""
Eigenfunctions on a bone
========================

The first eigenfunctions of a bone-like phantom and its surface rebuilt from the first 5, 20 and
50 of them (the paper's figure 2). :func:`carpalspec.viz.render_bone` renders off screen with
pyvista and returns the picture as an array; here it is shown on a matplotlib Figure.
"""

from matplotlib.figure import Figure

import carpalspec as cs
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import eigenbasis
from carpalspec.viz import render_bone

bone = bone_phantom(seed=3)
basis = eigenbasis(bone, K=50)
image = render_bone(basis, modes=(1, 2, 3, 4), recon=(5, 20, 50))
print(cs.check_mesh(bone).ok, bone.n_vertices, "vertices; picture", image.shape)

fig = Figure(figsize=(10, 5), layout="constrained")
ax = fig.subplots()
ax.imshow(image)
ax.set_axis_off()
