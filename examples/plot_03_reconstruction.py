"""
Reconstruction from the first k eigenfunctions: NMSE curves
===========================================================

Projecting the vertex coordinates onto the first ``k`` eigenfunctions rebuilds the surface; the
normalised mean squared error falls with ``k`` and never rises (an orthogonal projection onto a
growing subspace). The paper's figure 3, on four phantom bones; the legend lists the bones by
the fewest eigenfunctions that bring the error below 1%.
"""

from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import eigenbasis
from carpalspec.viz import fewest_eigenfunctions, plot_reconstruction_curves

curves = {}
for seed in range(4):
    basis = eigenbasis(bone_phantom(seed), K=60)
    curves[f"phantom {seed}"] = basis.reconstruction_error()
    print(f"phantom {seed}: NMSE < 1% from k = {fewest_eigenfunctions(curves[f'phantom {seed}'], 0.01)}")

fig = plot_reconstruction_curves(curves)
