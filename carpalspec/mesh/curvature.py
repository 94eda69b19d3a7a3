"""Curvature tensors of a triangle mesh: per vertex, as symmetric 3x3 tangent tensors.

A tensor ``T = k1 d1 d1^T + k2 d2 d2^T`` holds the principal curvatures ``k1, k2`` and directions
``d1, d2`` without their arbitrary signs, so tensors can be averaged where directions cannot.

Estimators:

- ``"tensor"``: the second fundamental form of each face from the change of the vertex
  normals along its edges (Rusinkiewicz 2004, least squares over the three edges), averaged over the
  faces around each vertex by area, each rotated into the vertex's tangent plane first.
- ``"libigl"``: ``igl.principal_curvature`` (a quadric fitted to a k-ring of ``rings`` rings),
  whose neighbourhood grows and shrinks with the resolution.

Both are local; the anisotropic operator smooths them over a length of its own
(:func:`carpalspec.spectral.anisotropy.smooth_tensors`).
"""

from __future__ import annotations

import numpy as np

from .geometry import face_areas, vertex_normals

ESTIMATORS = ("libigl", "tensor")


def face_frames(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An orthonormal frame ``(u, v, n)`` per face: ``u`` along the first edge, ``n`` the unit normal.

    Parameters
    ----------
    V : (n, 3) float64 array
    F : (m, 3) int array

    Returns
    -------
    u, v, n : (m, 3) float64 arrays
        ``v = n x u``; rows of NaN on zero-area faces.
    """
    p0, p1, p2 = (V[F[:, i]] for i in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        u = _unit(p1 - p0)
        n = _unit(np.cross(p1 - p0, p2 - p0))
    return u, np.cross(n, u), n


def _unit(x: np.ndarray) -> np.ndarray:
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def face_second_forms(V: np.ndarray, F: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Each face's second fundamental form as a 3x3 tangent tensor (Rusinkiewicz 2004).

    The 2x2 form ``II`` in the face's frame is the least-squares solution of ``II e = dn`` over the
    three edges ``e`` and the differences ``dn`` of the vertex normals along them: positive where
    the surface bends away from the normals (a sphere of radius ``R`` with outward normals gives
    ``I / R``).

    Parameters
    ----------
    V : (n, 3) float64 array
    F : (m, 3) int array
    normals : (n, 3) float64 array
        Unit vertex normals.

    Returns
    -------
    (m, 3, 3) float64 array
    """
    u, v, n = face_frames(V, F)
    p = [V[F[:, i]] for i in range(3)]
    q = [normals[F[:, i]] for i in range(3)]
    uu = uv = vv = ru = rm = rv = 0.0
    for i, j in ((1, 2), (2, 0), (0, 1)):
        e, dn = p[j] - p[i], q[j] - q[i]
        eu, ev, du, dv = _dot(e, u), _dot(e, v), _dot(dn, u), _dot(dn, v)
        uu, uv, vv = uu + eu * eu, uv + eu * ev, vv + ev * ev
        ru, rm, rv = ru + eu * du, rm + ev * du + eu * dv, rv + ev * dv
    # Normal equations of the rows (eu, ev, 0) . x = du and (0, eu, ev) . x = dv, x = (II_uu, II_uv, II_vv).
    zero = np.zeros_like(uu)
    normal = np.stack([np.stack([uu, uv, zero], 1), np.stack([uv, uu + vv, uv], 1), np.stack([zero, uv, vv], 1)], 1)
    x = np.linalg.solve(normal, np.stack([ru, rm, rv], 1)[..., None])[..., 0]
    U, W = u[:, :, None], v[:, :, None]
    return (
        x[:, 0, None, None] * (U * U.transpose(0, 2, 1))
        + x[:, 1, None, None] * (U * W.transpose(0, 2, 1) + W * U.transpose(0, 2, 1))
        + x[:, 2, None, None] * (W * W.transpose(0, 2, 1))
    )


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def rotate_between(T: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Tensors carried by the rotation that takes each unit ``source`` normal to its ``target``.

    Parameters
    ----------
    T : (p, 3, 3) float64 array
    source, target : (p, 3) float64 arrays
        Unit normals of the planes; a ``source`` on the far side of its ``target`` is taken
        reversed (the same plane), so the rotation is the smallest one between the planes.

    Returns
    -------
    (p, 3, 3) float64 array
        ``R T R^T`` with ``R = I + [w] + [w]^2 / (1 + c)``, ``w = source x target``, ``c`` their dot.
    """
    # Written out on columns: numpy's batched 3x3 products (matmul, einsum) take 20x as long.
    source = source * np.where(np.einsum("ij,ij->i", source, target) < 0, -1.0, 1.0)[:, None]
    s, t = [source[:, i] for i in range(3)], [target[:, i] for i in range(3)]
    w = [s[(i + 1) % 3] * t[(i + 2) % 3] - s[(i + 2) % 3] * t[(i + 1) % 3] for i in range(3)]
    h = 1.0 / (1.0 + np.einsum("ij,ij->i", source, target))
    ww = w[0] ** 2 + w[1] ** 2 + w[2] ** 2
    cross = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    R = [[float(i == j) + cross[i][j] + h * (w[i] * w[j] - (i == j) * ww) for j in range(3)] for i in range(3)]
    Tc = [[np.ascontiguousarray(T[:, i, j]) for j in range(3)] for i in range(3)]
    RT = [[R[i][0] * Tc[0][j] + R[i][1] * Tc[1][j] + R[i][2] * Tc[2][j] for j in range(3)] for i in range(3)]
    out = np.empty_like(T)
    for i in range(3):
        for j in range(i, 3):
            out[:, i, j] = out[:, j, i] = RT[i][0] * R[j][0] + RT[i][1] * R[j][1] + RT[i][2] * R[j][2]
    return out


def curvature_tensors(V: np.ndarray, F: np.ndarray, *, estimator: str = "libigl", rings: int = 5):
    """Per-vertex curvature tensors ``k1 d1 d1^T + k2 d2 d2^T`` (see the module's estimators).

    Parameters
    ----------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
        A valid mesh (:func:`carpalspec.check_mesh`).
    estimator : {"libigl", "tensor"}
    rings : int
        ``"libigl"``: the k-ring of the fitted quadric, at least 2.

    Returns
    -------
    tensors : (n, 3, 3) float64 array
        Symmetric, in each vertex's tangent plane.
    normals : (n, 3) float64 array
        The unit normal of each tensor's plane.
    """
    if estimator == "libigl":
        import igl

        PD1, PD2, PV1, PV2, _ = igl.principal_curvature(V, np.ascontiguousarray(F, dtype=np.int64), int(rings), True)
        return tensors_from_principal(PD1, PD2, PV1, PV2)
    if estimator != "tensor":
        raise ValueError(f"estimator must be one of {ESTIMATORS}, got {estimator!r}")
    with np.errstate(invalid="ignore", divide="ignore"):  # a vertex on no face has no normal
        normals = np.nan_to_num(vertex_normals(V, F))
    _, _, face_n = face_frames(V, F)
    face, vertex = np.repeat(np.arange(len(F)), 3), F.reshape(-1)  # each face with its three vertices
    carried = rotate_between(face_second_forms(V, F, normals)[face], face_n[face], normals[vertex])
    w = face_areas(V, F)[face]
    out = np.empty((len(V), 3, 3))
    for i in range(3):
        for j in range(i, 3):
            out[:, i, j] = out[:, j, i] = np.bincount(vertex, w * carried[:, i, j], len(V))
    return out / np.bincount(vertex, w, len(V))[:, None, None], normals


def tensors_from_principal(PD1, PD2, PV1, PV2) -> tuple[np.ndarray, np.ndarray]:
    """``k1 d1 d1^T + k2 d2 d2^T`` per vertex from principal directions and curvatures.

    Parameters
    ----------
    PD1, PD2 : (n, 3) float arrays
        Principal directions (unit; their signs do not matter).
    PV1, PV2 : (n,) float arrays
        The curvatures along them.

    Returns
    -------
    tensors : (n, 3, 3) float64 array
    normals : (n, 3) float64 array
        ``d1 x d2``, normalised: the plane the tensors lie in.
    """
    d1, d2 = np.asarray(PD1, dtype=np.float64), np.asarray(PD2, dtype=np.float64)
    k1, k2 = np.asarray(PV1, dtype=np.float64), np.asarray(PV2, dtype=np.float64)
    T = k1[:, None, None] * np.einsum("ni,nj->nij", d1, d1) + k2[:, None, None] * np.einsum("ni,nj->nij", d2, d2)
    with np.errstate(invalid="ignore", divide="ignore"):  # no directions (a vertex on no face): no plane
        return T, np.nan_to_num(_unit(np.cross(d1, d2)))
