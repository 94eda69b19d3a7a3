"""
Tessellation sensitivity: the GPS at fewer vertices
===================================================

The same surface decimated to half, a fifth, a tenth and a twentieth of its vertices: how far
the GPS moves (:func:`carpalspec.sensitivity.robustness_study`), for the consistent and a lumped
mass matrix. Left: the NMSE against the vertex count; right: the relative error of each
coordinate.
"""

from carpalspec.phantoms import bone_phantom
from carpalspec.sensitivity import robustness_study
from carpalspec.viz import plot_robustness

bone = bone_phantom(seed=2, level=5)  # 10,242 vertices
rows, failures = robustness_study(
    bone,
    k=30,
    reductions=(0.5, 0.8, 0.9, 0.95),
    variants={"cotan, consistent mass": {}, "cotan, Voronoi mass": {"mass": "voronoi"}},
)
for row in rows:
    print(f"{row.variant:<24} {row.n_vertices:>6} vertices: GPS NMSE {row.nmse:.1e}")

fig = plot_robustness(rows, title="phantom bone, decimated")
