"""
The solid bone's spectrum beside its surface's
==============================================

A phantom bone's surface is filled with tetrahedra (:func:`carpalspec.mesh.tetrahedralize`, gmsh:
``pip install 'carpalspec[solid]'``) and the solid's Neumann spectrum solved
(:func:`carpalspec.solid_spectrum`). Each spectrum is shown scale-free against its own Weyl law:
``lambda_i A`` of the surface against ``4 pi i``, ``lambda_i V^(2/3)`` of the solid against
``(6 pi^2 i)^(2/3)``. The solid's signature ``1/sqrt(lambda_i V^(2/3))`` is what ``--domain solid``
puts in the tables.
"""

import numpy as np
from matplotlib.figure import Figure

from carpalspec import gps_signature, solid_spectrum, spectrum
from carpalspec.mesh import tetrahedralize
from carpalspec.phantoms import bone_phantom

bone = bone_phantom(seed=5, level=3)
solid = tetrahedralize(bone, edge_fraction=1 / 40)
print(f"{bone.n_vertices} surface vertices; {solid.n_points} points and {solid.n_cells} tetrahedra")
surface_spec = spectrum(bone, 30)
solid_spec = solid_spectrum(tetrahedra=solid, k=30)

i = np.arange(1, 31)
fig = Figure(figsize=(10, 4), layout="constrained")
left, right = fig.subplots(1, 2)
left.plot(i, surface_spec.values * surface_spec.area, "o-", ms=3, label="surface")
left.plot(i, 4 * np.pi * i, "k--", label="Weyl: 4 pi i")
left.set(xlabel="i", ylabel="lambda_i A", title="the surface")
right.plot(i, solid_spec.values * solid_spec.volume ** (2 / 3), "o-", ms=3, color="tab:orange", label="solid")
right.plot(i, (6 * np.pi**2 * i) ** (2 / 3), "k--", label="Weyl: (6 pi^2 i)^(2/3)")
right.set(xlabel="i", ylabel="lambda_i V^(2/3)", title="the solid")
for ax in (left, right):
    ax.legend()
    ax.grid(alpha=0.3)
fig

# %%
# The two signatures of the same bone, first five coordinates:
print("surface GPS 1/sqrt(lambda A):     ", np.round(gps_signature(surface_spec).values[:5], 4))
print("volume signature 1/sqrt(lambda V^(2/3)):", np.round(gps_signature(solid_spec).values[:5], 4))
