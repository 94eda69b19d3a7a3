"""Anisotropic Laplace-Beltrami stiffness: diffusion slowed by the surface's curvature.

Linear FEM with hat functions ``phi_i`` and, per face ``f`` of area ``A_f``, a symmetric positive
definite tensor ``D_f`` in the face's plane::

    K_ij = sum_f A_f <D_f grad phi_i, grad phi_j>        (D = identity: the cotangent stiffness)

Two forms of ``D`` (:class:`Anisotropy`):

- ``"principal"`` (Andreux, Rodola, Aubry, Cremers 2014): ``psi(c |k_max|) e_max e_max^T +
  psi(c |k_min|) e_min e_min^T``, the frame optionally rotated by ``theta`` about the normal
  (``theta = pi/2`` swaps the roles): diffusion along a direction is slowed by the curvature in it,
  so heat crosses a ridge slowly. The diffusivity along each direction depends on that direction's
  curvature only, so the operator does not depend on the orientation of the normals.
- ``"mean"``: ``psi(c |H|) P`` with ``H`` the mean curvature and ``P`` the face's tangent
  projector, a heterogeneous isotropic conductivity. The paper's question names mean curvature as
  the anisotropy term; Joshi et al. 2012 pose their operator on curves. This surface form is
  carpalspec's.

``psi`` is ``1 / (1 + alpha |x|)`` (``"inverse"``, the default) or ``exp(-alpha |x|)`` (``"exp"``,
as in LaPy and the released MATLAB code). The inverse form is the default because it keeps the
operator's conditioning bounded: on the MyoSim carpal bones ``c |k|`` has a median of 1.1-1.5 and a
99th percentile of 3.2-6.2, but reaches 14.6 on the hamate's hook and the pisiform, where ``exp`` at
``alpha = 1`` slows diffusion by a factor of 5e-7 (at ``alpha = 3``, 1e-19: those faces then
insulate) and the inverse form by 1/15.6.

``c`` makes the curvature dimensionless: by default the radius of the sphere of equal area,
``sqrt(A / 4 pi)``, and the curvature's smoothing length is a multiple of it too, so that
``lambda * A`` and the GPS stay exactly scale-invariant. A ``scale`` in the mesh's own units (as
LaPy has it) makes the GPS depend on the bone's size; :attr:`Anisotropy.size_dependent` says so.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass

import numpy as np
import scipy.sparse as sp

from .._repr import summarised
from ..errors import SolverError
from ..mesh.curvature import ESTIMATORS, curvature_tensors, face_frames, rotate_between, tensors_from_principal

CURVATURES = ("principal", "mean")
PSI = ("inverse", "exp")
# The smoothing length, in units of c: 0.05 c is 0.3-0.45 mm on a carpal bone (c = 6-9 mm).
DEFAULT_SMOOTHING = 0.05
DEFAULT_RINGS = 5  # libigl's own default
# A frame direction must be a unit vector in its face's plane to this tolerance (rounding of the
# caller's projections; a direction off the plane by more is a different operator).
FRAME_ATOL = 1e-6
GIVEN = "given"  # the estimator recorded when the caller passes the curvature


@summarised
@dataclass(frozen=True)
class Anisotropy:
    """The settings that define an anisotropic operator; all of them go into its provenance.

    Parameters
    ----------
    alpha : float
        Strength, ``>= 0``; 0 gives the cotangent stiffness exactly.
    curvature : {"principal", "mean"}
        Which tensor ``D`` (see the module).
    theta : float
        Rotation of the principal frame about the normal, in radians (``"principal"`` only).
    psi : {"inverse", "exp"}
        ``1 / (1 + alpha |x|)`` or ``exp(-alpha |x|)``.
    scale : "area" or float
        ``c``: ``"area"``, the radius ``sqrt(A / 4 pi)`` of the sphere of the mesh's area
        (scale-invariant), or a length in the mesh's units (the GPS then depends on size).
    estimator : {"libigl", "tensor"}
        The curvature estimator (:mod:`carpalspec.mesh.curvature`); an operator built from the
        caller's curvature records ``"given"``. ``"libigl"``, the default, was the more accurate on
        an ellipsoid with noise of 0.1 edge lengths along the normals (relative RMS error of the
        principal curvatures 7.8% at 2.6k vertices and 8.7% at 10k, smoothed over 0.05 c, against
        14-17% for ``"tensor"`` at its best smoothing); ``"tensor"`` builds the operator in half
        the time.
    smoothing : float
        The length over which the estimated tensors are smoothed, in units of ``c``, ``>= 0``:
        the RMS distance of the smoothing kernel (:func:`smooth_tensors`); 0 leaves them as
        estimated. Being a length on the surface, not a number of rings, it does not change with
        the resolution.
    rings : int
        ``"libigl"``: the k-ring of its fitted quadric, ``>= 2``.
    """

    alpha: float = 1.0
    curvature: str = "principal"
    theta: float = 0.0
    psi: str = "inverse"
    scale: str | float = "area"
    estimator: str = "libigl"
    smoothing: float = DEFAULT_SMOOTHING
    rings: int = DEFAULT_RINGS

    def __post_init__(self):
        def number(name, value, low, closed=True):
            ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and (value >= low if closed else value > low)):
                sign = ">=" if closed else ">"
                raise ValueError(f"Anisotropy: {name} must be a finite number {sign} {low:g}, got {value!r}")

        number("alpha", self.alpha, 0)
        number("theta", self.theta, -math.inf, closed=False)
        number("smoothing", self.smoothing, 0)
        if self.curvature not in CURVATURES:
            raise ValueError(f"Anisotropy: curvature must be one of {CURVATURES}, got {self.curvature!r}")
        if self.psi not in PSI:
            raise ValueError(f"Anisotropy: psi must be one of {PSI}, got {self.psi!r}")
        if self.estimator not in (*ESTIMATORS, GIVEN):
            raise ValueError(f"Anisotropy: estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.scale != "area":
            number("scale", self.scale, 0, closed=False)
        if not (isinstance(self.rings, (int, np.integer)) and not isinstance(self.rings, bool) and self.rings >= 2):
            raise ValueError(f"Anisotropy: rings must be an integer >= 2, got {self.rings!r}")
        if self.size_dependent:
            warnings.warn(
                f"a curvature scale of {self.scale:g} in the meshes' units: lambda * A and the GPS of this "
                "operator depend on each bone's size (scale='area' keeps them scale-invariant)",
                UserWarning,
                stacklevel=3,
            )

    @property
    def size_dependent(self) -> bool:
        """Whether ``lambda * A`` (and the GPS) then depend on the mesh's size: a scale in its units."""
        return self.scale != "area" and self.alpha > 0

    def settings(self) -> dict:
        """The settings as plain values, for tables and provenance (the other estimator's omitted)."""
        out = asdict(self)
        for unused in {"tensor": ("rings",), "libigl": (), GIVEN: ("smoothing", "rings")}[self.estimator]:
            out.pop(unused)
        return out

    @property
    def label(self) -> str:
        """One line that names the operator, e.g. ``principal alpha=1 theta=0 psi=inverse ...``."""
        rest = " ".join(
            f"{k}={v}" if isinstance(v, str) else f"{k}={v:g}" for k, v in self.settings().items() if k != "curvature"
        )
        return f"{self.curvature} {rest}"


@summarised
@dataclass(frozen=True, eq=False)
class FaceDiffusion:
    """The diffusion tensor of each face, and the curvature it came from.

    Parameters
    ----------
    direction : (m, 3) float64
        Unit ``e1`` in each face's plane.
    along, across : (m,) float64
        Diffusivities along ``e1`` and along ``n x e1``.
    k_max, k_min : (m,) float64, [length units]**-1
        The face's principal curvatures (of the averaged tensor).
    scale : float, [length units]
        ``c``.
    smoothing : float, [length units]
        The smoothing length (``Anisotropy.smoothing * c``).
    """

    direction: np.ndarray
    along: np.ndarray
    across: np.ndarray
    k_max: np.ndarray
    k_min: np.ndarray
    scale: float
    smoothing: float


def psi_values(kind: str, alpha: float, x: np.ndarray) -> np.ndarray:
    """``psi(x)``: ``1 / (1 + alpha |x|)`` (``"inverse"``) or ``exp(-alpha |x|)`` (``"exp"``)."""
    x = np.abs(x)
    return 1.0 / (1.0 + alpha * x) if kind == "inverse" else np.exp(-alpha * x)


def face_principal(V: np.ndarray, F: np.ndarray, tensors: np.ndarray, normals: np.ndarray):
    """Each face's principal curvatures and maximal direction, from per-vertex tensors.

    The three vertex tensors are rotated from their own plane (normal ``normals``) into the face's
    and averaged; the 2x2 result's eigenpairs are written in closed form. A sphere's exact tensors
    ``P / R`` give ``P_f / R`` on every face, to rounding.

    Returns
    -------
    e_max : (m, 3) float64, unit, in the face's plane
    k_max, k_min : (m,) float64
    """
    u, v, n = face_frames(V, F)
    T = sum(rotate_between(tensors[F[:, i]], normals[F[:, i]], n) for i in range(3)) / 3.0
    Tu, Tv = (T * u[:, None, :]).sum(2), (T * v[:, None, :]).sum(2)
    a, b, d = (u * Tu).sum(1), (u * Tv).sum(1), (v * Tv).sum(1)
    mean, half = 0.5 * (a + d), np.hypot(0.5 * (a - d), b)
    phi = 0.5 * np.arctan2(2.0 * b, a - d)
    return np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v, mean + half, mean - half


def smooth_tensors(tensors, normals, L, M, length: float) -> np.ndarray:
    """Tensors smoothed over ``length`` by one implicit heat step, then projected on their planes.

    Solves ``(M + t L) X = M T`` for each of the six components, ``t = length**2 / 2``: the kernel
    of ``(1 - t Laplacian)^-1`` has an RMS distance of ``length`` along each direction of the
    plane. It follows the surface (no bridging across a thin wall), does not depend on the
    resolution, and scales with the mesh: with ``length`` a multiple of ``c`` the result is exactly
    scale-invariant. The smoothed ambient tensor is projected onto each vertex's tangent plane.

    Parameters
    ----------
    tensors : (n, 3, 3) float64 array
    normals : (n, 3) float64 array
    L, M : (n, n) sparse
        The cotangent stiffness (positive semi-definite) and the consistent mass.
    length : float
        ``> 0``, [length units].

    Returns
    -------
    (n, 3, 3) float64 array
    """
    upper = [(i, j) for i in range(3) for j in range(i, 3)]
    A = sp.csc_matrix(M + (0.5 * length**2) * L)
    A = A + sp.diags((A.diagonal() == 0).astype(np.float64))  # a vertex on no face keeps its (zero) tensor
    X = _smoothing_solver(sp.csc_matrix(A))(M @ np.stack([tensors[:, i, j] for i, j in upper], 1))
    out = np.empty_like(tensors)
    for c, (i, j) in enumerate(upper):
        out[:, i, j] = out[:, j, i] = X[:, c]
    P = np.eye(3) - np.einsum("ni,nj->nij", normals, normals)
    return P @ out @ P


def _smoothing_solver(A: sp.csc_matrix):
    """A solver of ``A X = B`` for the smoothing's one solve: CHOLMOD's supernodal factor (the
    simplicial one the eigensolver keeps pays off over many solves, not one), else the eigensolver's
    fallbacks. Conjugate gradients were measured too: ``M + t L`` of real CT surfaces reaches a
    condition number of 1e3, and the iteration took 10x as long as the factor."""
    from ._factor import _cholmod_solver, _factorize

    A.sort_indices()
    solve = _cholmod_solver(A, simplicial=False)
    return solve if solve is not None else _factorize(A, "auto", "the curvature smoothing")[0]


def face_diffusion(V, F, anisotropy: Anisotropy, area: float, L, M, curvature=None) -> FaceDiffusion:
    """The per-face diffusion tensors of an anisotropic operator.

    Parameters
    ----------
    V : (n, 3) float64 array
    F : (m, 3) int64 array
    anisotropy : Anisotropy
    area : float
        The surface area (for ``scale="area"``).
    L, M : (n, n) sparse
        The cotangent stiffness and consistent mass (for the smoothing).
    curvature : (PD1, PD2, PV1, PV2), optional
        Per-vertex principal directions (n, 3) and curvatures (n,), in place of the estimator
        (used as given: not smoothed).

    Returns
    -------
    FaceDiffusion
    """
    a = anisotropy
    c = math.sqrt(area / (4.0 * math.pi)) if a.scale == "area" else float(a.scale)
    length = a.smoothing * c if curvature is None else 0.0
    if curvature is not None:
        tensors, normals = tensors_from_principal(*curvature)
    elif a.estimator == GIVEN:
        raise ValueError('Anisotropy(estimator="given") needs the curvature (PD1, PD2, PV1, PV2)')
    else:
        tensors, normals = curvature_tensors(V, F, estimator=a.estimator, rings=a.rings)
        if length > 0:
            tensors = smooth_tensors(tensors, normals, L, M, length)
    e_max, k_max, k_min = face_principal(V, F, tensors, normals)
    if a.curvature == "mean":
        along = across = psi_values(a.psi, a.alpha, c * 0.5 * (k_max + k_min))
        direction = e_max
    else:
        along, across = psi_values(a.psi, a.alpha, c * k_max), psi_values(a.psi, a.alpha, c * k_min)
        _, _, n = face_frames(V, F)
        direction = math.cos(a.theta) * e_max + math.sin(a.theta) * np.cross(n, e_max)
    return FaceDiffusion(direction, along, across, k_max, k_min, c, length)


def anisotropic_stiffness(V, F, e1, d1, d2, *, name: str = "mesh") -> sp.csc_matrix:
    """The FEM stiffness ``K_ij = sum_f A_f <D_f grad phi_i, grad phi_j>``, ``D_f = d1 e1 e1^T + d2 e2 e2^T``.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    e1 : (m, 3) float array
        Per face a unit direction in its plane.
    d1, d2 : (m,) float arrays
        Positive diffusivities along ``e1`` and along ``e2 = n x e1``.
    name : str
        Named in the errors.

    Returns
    -------
    (n, n) scipy.sparse.csc_matrix
        Positive semi-definite (carpalspec's sign), rows summing to zero; with ``d1 = d2 = 1`` the
        cotangent stiffness.

    Raises
    ------
    SolverError
        A face of zero area, a direction that is not a unit vector in its face's plane, or a
        diffusivity that is not finite and positive, naming the first such face.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    e1 = np.asarray(e1, dtype=np.float64)
    d1, d2 = (np.broadcast_to(np.asarray(d, dtype=np.float64), (len(F),)) for d in (d1, d2))
    p = [V[F[:, i]] for i in range(3)]
    cross = np.cross(p[1] - p[0], p[2] - p[0])
    twice_area = np.linalg.norm(cross, axis=1)

    def refuse(bad, what):
        if np.any(bad):
            raise SolverError(f"{name}: face {int(np.flatnonzero(bad)[0])} {what}")

    refuse(~(twice_area > 0), "has zero area: the anisotropic stiffness is undefined on it")
    n = cross / twice_area[:, None]
    refuse(
        ~(np.abs(np.linalg.norm(e1, axis=1) - 1) <= FRAME_ATOL) | ~(np.abs(np.einsum("ij,ij->i", e1, n)) <= FRAME_ATOL),
        "has a direction e1 that is not a unit vector in its plane",
    )
    positive = np.isfinite(d1) & (d1 > 0) & np.isfinite(d2) & (d2 > 0)
    refuse(~positive, "has a diffusivity that is not finite and positive")
    e2 = np.cross(n, e1)
    # Edge i is opposite corner i; grad phi_i = (n x E_i) / (2 A), and (n x E).e1 = -E.e2, (n x E).e2 = E.e1.
    E = [p[(i + 2) % 3] - p[(i + 1) % 3] for i in range(3)]
    along = [np.einsum("ij,ij->i", x, e2) for x in E]  # the components d1 acts on
    across = [np.einsum("ij,ij->i", x, e1) for x in E]
    rows, cols, vals = [], [], []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        value = (d1 * along[i] * along[j] + d2 * across[i] * across[j]) / (2.0 * twice_area)
        rows += [F[:, i], F[:, j]]
        cols += [F[:, j], F[:, i]]
        vals += [value, value]
    i_, j_, off = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    diagonal = -np.bincount(i_, off, len(V))  # rows sum to zero by construction
    K = sp.coo_matrix((np.concatenate([off, diagonal]), (np.concatenate([i_, np.arange(len(V))]),
                       np.concatenate([j_, np.arange(len(V))]))), shape=(len(V), len(V))).tocsc()  # fmt: skip
    K.sum_duplicates()
    K.sort_indices()
    return K
