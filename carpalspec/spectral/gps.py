"""Global Point Signatures: the shape signature, the point-wise embedding, distances, files.

The shape signature of the paper's eq. 3 is ``1 / sqrt(lambda_i)``. Scaling a
surface by ``alpha`` multiplies ``lambda_i`` by ``alpha**-2`` and the area
``A`` by ``alpha**2``, so ``lambda_i * A`` is scale-invariant and the
normalised signature is ``1 / sqrt(lambda_i * A)`` (default). The paper's
section 2.2 says the eigenvalues were "multiplied by the square of the surface
area"; ``lambda * A**2`` scales as ``alpha**2`` and is *not* scale-invariant,
so carpalspec does not offer it. ``normalize=False`` gives the size-inclusive
signature ``1 / sqrt(lambda_i)`` [length units] of the paper's section 3.3. A solid's spectrum
(:func:`~carpalspec.spectral.solid_spectrum`) gives the volume signature ``1 / sqrt(lambda_i
V^(2/3))``, scale-invariant in the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .._repr import summarised
from ..tables import OPERATOR_FIELDS

if TYPE_CHECKING:
    from .eigen import Spectrum


@summarised
@dataclass(frozen=True, eq=False)
class Signature:
    """The GPS shape signature of one mesh.

    Parameters
    ----------
    values : (k,) float64
        GPS coordinates: ``1/sqrt(lambda_i * A)`` (dimensionless; a solid's ``1/sqrt(lambda_i *
        V^(2/3))``) if ``normalized``, else ``1/sqrt(lambda_i)`` [length units].
    eigenvalues : (k,) float64, [length units]**-2
    area : float, [length units]**2
        The surface's (a solid's: its bounding surface's).
    normalized : bool
    name : str
    stiffness, mass, boundary : str or None
        The operators and boundary condition of the spectrum (None: not recorded, e.g. a
        table written without them). :func:`shape_distance` refuses to compare signatures
        whose recorded values differ.
    operator : str or None
        ``"isotropic"`` or the anisotropic operator's settings
        (:attr:`carpalspec.spectral.Anisotropy.label`); compared in the same way.
    volume : float or None, [length units]**3
        A solid's volume (its spectrum's ``stiffness`` is ``"tetrahedral"``), else None.
    """

    values: np.ndarray
    eigenvalues: np.ndarray
    area: float
    normalized: bool = True
    name: str = "mesh"
    stiffness: str | None = None
    mass: str | None = None
    boundary: str | None = None
    operator: str | None = None
    volume: float | None = None

    @property
    def k(self) -> int:
        return len(self.values)

    @property
    def size(self) -> float:
        """What the eigenvalues are multiplied by to be scale-invariant: ``A``, a solid's ``V^(2/3)``."""
        return normalising_size(self.area, self.volume)


def normalising_size(area: float, volume: float | None = None) -> float:
    """What eigenvalues are multiplied by to be scale-invariant: the area ``A`` of a surface, or
    ``V^(2/3)`` of a solid (``volume`` given).

    Parameters
    ----------
    area : float, [length units]**2
    volume : float or None, [length units]**3

    Returns
    -------
    float, [length units]**2
    """
    return area if volume is None else volume ** (2.0 / 3.0)


def gps_values(eigenvalues, area: float, normalize: bool = True) -> np.ndarray:
    """The GPS coordinates of eigenvalues (paper eq. 3): ``1 / sqrt(lambda_i * A)``, dimensionless and
    scale-invariant, or with ``normalize=False`` ``1 / sqrt(lambda_i)`` [length units].

    Parameters
    ----------
    eigenvalues : (..., k) float64, [length units]**-2
    area : float or (..., 1) float64, [length units]**2
    normalize : bool

    Returns
    -------
    (..., k) float64
    """
    lam = np.asarray(eigenvalues, dtype=np.float64)
    return 1.0 / np.sqrt(lam * area) if normalize else 1.0 / np.sqrt(lam)


def gps_signature(spec: Spectrum, *, normalize: bool = True) -> Signature:
    """The GPS shape signature (the paper's eq. 3) of a spectrum.

    Parameters
    ----------
    spec : Spectrum
    normalize : bool
        ``1/sqrt(lambda_i * A)`` (a solid's ``1/sqrt(lambda_i * V^(2/3))``), dimensionless and
        scale-invariant (True), or
        ``1/sqrt(lambda_i)`` in [length units], which keeps the size (False).

    Returns
    -------
    Signature
        ``values`` (k,), with the eigenvalues, the area and the operators it came from.
    """
    if not all(hasattr(spec, field) for field in ("values", "area", "stiffness")):  # a Mesh, a path, an array
        raise TypeError(f"gps_signature takes a Spectrum (carpalspec.spectrum(mesh, k)), not a {type(spec).__name__}")
    lam = np.asarray(spec.values, dtype=np.float64)
    volume = getattr(spec, "volume", None)
    return Signature(
        gps_values(lam, normalising_size(spec.area, volume), normalize),
        lam,
        spec.area,
        normalize,
        spec.name,
        spec.stiffness,
        spec.mass,
        spec.boundary,
        spec.operator,
        volume,
    )


def gps_embedding(spec: Spectrum) -> np.ndarray:
    """Point-wise GPS embedding (the paper's eq. 2): ``phi_i(s) / sqrt(lambda_i)``.

    With M-orthonormal ``phi`` this is in [length units]; its squared Euclidean distances sum the
    Green's-function expansion of the paper.

    Parameters
    ----------
    spec : Spectrum
        With vectors.

    Returns
    -------
    (n, k) float64 array
    """
    if spec.vectors is None:
        raise ValueError(f"{spec.name}: the spectrum was computed without eigenvectors")
    return spec.vectors / np.sqrt(spec.values)


def shape_distance(a: Signature, b: Signature, *, n: int | None = None) -> float:
    """The l2 distance between two signatures over their first ``n`` coordinates.

    Parameters
    ----------
    a, b : Signature
    n : int, optional
        Coordinates compared (default all they share).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        For signatures whose recorded operators or boundary conditions differ, saying which.
    """
    if a.normalized != b.normalized:
        raise ValueError("cannot compare a normalised with an unnormalised signature")
    differ = [
        f"{what} {getattr(a, what)} vs {getattr(b, what)}"
        for what in OPERATOR_FIELDS
        if None not in (getattr(a, what), getattr(b, what)) and getattr(a, what) != getattr(b, what)
    ]
    if differ:
        raise ValueError(
            f"cannot compare {a.name} with {b.name}: their spectra were computed with other "
            f"operators or conditions ({'; '.join(differ)})"
        )
    n = min(a.k, b.k) if n is None else n
    if n > min(a.k, b.k):
        raise ValueError(f"n = {n} exceeds the signature lengths {a.k} and {b.k}")
    return float(np.linalg.norm(a.values[:n] - b.values[:n]))


def nmse(reference, other) -> float:
    """Normalised mean squared error ``||ref - other||^2 / ||ref||^2`` (the paper's section 2.4.1).

    Parameters
    ----------
    reference, other : (k,) float array or Signature

    Returns
    -------
    float
    """
    ref = np.asarray(getattr(reference, "values", reference), dtype=np.float64)
    oth = np.asarray(getattr(other, "values", other), dtype=np.float64)
    if ref.shape != oth.shape:
        raise ValueError(f"shapes differ: {ref.shape} vs {oth.shape}")
    return float(np.sum((ref - oth) ** 2) / np.sum(ref**2))
