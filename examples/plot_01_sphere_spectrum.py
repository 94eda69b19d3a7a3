"""
The sphere's spectrum: FEM eigenvalues against l(l+1)
=====================================================

The Laplace–Beltrami eigenvalues of the unit sphere are ``l (l + 1)``, each ``2 l + 1`` times.
The linear FEM eigenvalues of an icosphere lie above them (conforming FEM with the consistent
mass gives upper bounds) and converge as ``h^2``: each subdivision level quarters the error.
"""

import numpy as np
from matplotlib.figure import Figure

import carpalspec as cs
from carpalspec.phantoms import icosphere

exact = np.concatenate([[d * (d + 1)] * (2 * d + 1) for d in range(1, 6)])  # l = 1..5: 35 values
errors = {}
for level in (2, 3, 4, 5):
    sphere = icosphere(level)
    spec = cs.spectrum(sphere, k=len(exact), vectors=False)
    errors[sphere.n_vertices] = spec.values / exact - 1
    print(f"{sphere.n_vertices:>6} vertices: largest relative error {errors[sphere.n_vertices].max():.2e}")

# %%
# The relative error of each of the 35 eigenvalues at four resolutions, and its decay.

fig = Figure(figsize=(9, 3.5), layout="constrained")
left, right = fig.subplots(1, 2)
for n, error in errors.items():
    left.semilogy(np.arange(1, len(exact) + 1), error, "o-", ms=3, label=f"{n} vertices")
left.set(xlabel="eigenvalue index i", ylabel="lambda_i / (l (l+1)) - 1", title="above the exact values")
left.legend()
n = np.array(list(errors))
worst = np.array([e.max() for e in errors.values()])
right.loglog(n, worst, "o-", label="largest relative error")
right.loglog(n, worst[0] * (n[0] / n), "k--", label="h^2 (1 / vertices)")
right.set(xlabel="vertices", title="second-order convergence")
right.legend()
