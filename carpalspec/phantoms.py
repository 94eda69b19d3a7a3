"""Generated (synthetic) shapes: spheres for analytic tests, seeded bone-like phantoms.

Everything here is synthetic and named so (``synthetic-...``) wherever it
appears in results.
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh


def icosphere(level: int = 4, *, radius: float = 1.0) -> Mesh:
    """Unit icosphere: an icosahedron split ``level`` times, projected to the sphere.

    ``10 * 4**level + 2`` vertices (level 5: 10242).
    """
    import igl

    if not (isinstance(level, (int, np.integer)) and 0 <= level <= 8):
        raise ValueError(f"level must be an integer in [0, 8], got {level!r}")
    V, F = igl.icosahedron()
    for _ in range(level):
        V, F = igl.upsample(V, F, 1)
        V /= np.linalg.norm(V, axis=1, keepdims=True)
    return Mesh(radius * V, F, f"synthetic-icosphere-{level}")


def bone_phantom(
    seed: int = 0,
    *,
    level: int = 4,
    axes=(1.4, 1.0, 0.8),
    roughness: float = 0.12,
    n_bumps: int = 6,
    size: float = 10.0,
) -> Mesh:
    """A seeded bone-like closed surface without symmetries.

    An ellipsoid with semi-axes ``size * axes`` [mm], its radius modulated by
    ``n_bumps`` smooth Gaussian bumps of relative height up to ``roughness``
    at random directions. Genus 0, a few thousand vertices at ``level`` 4.
    """
    rng = np.random.default_rng(seed)
    sphere = icosphere(level)
    U = np.array(sphere.vertices)
    centres = rng.standard_normal((n_bumps, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    heights = roughness * rng.uniform(-1.0, 1.0, n_bumps)
    widths = rng.uniform(0.3, 0.7, n_bumps)
    cosines = U @ centres.T
    radius = 1.0 + (heights * np.exp(-(1.0 - cosines) / widths**2)).sum(axis=1)
    V = size * U * radius[:, None] * np.asarray(axes, dtype=float)
    return Mesh(V, sphere.faces, f"synthetic-bone-{seed}")
