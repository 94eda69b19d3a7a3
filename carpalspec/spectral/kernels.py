"""Kernel signatures and ShapeDNA from any spectrum (isotropic or anisotropic).

- Heat kernel signature (Sun, Ovsjanikov, Guibas 2009): ``HKS(x, t) = sum_i exp(-lambda_i t)
  phi_i(x)^2``, the sum over the constant mode (``lambda_0 = 0``, ``phi_0^2 = 1 / A``) and the
  spectrum's pairs; ``scaled=True`` divides by the heat trace ``sum_i exp(-lambda_i t)``. Times by
  default log-spaced from ``4 ln 10 / lambda_k`` to ``4 ln 10 / lambda_1``.
- Scale-invariant HKS (Bronstein and Kokkinos 2010): on times ``t_j`` log-spaced between the same
  limits (so the grid follows the spectrum when the shape is scaled), ``log HKS``, its difference
  in log time (which removes the factor ``1 / s^2`` that scaling by ``s`` multiplies the HKS by),
  and the magnitude of its discrete Fourier transform. On that grid it is invariant under uniform
  scaling to rounding.
- Wave kernel signature (Aubry, Schlickewei, Cremers 2011): ``WKS(x, e) = C_e sum_i phi_i(x)^2
  exp(-(e - log lambda_i)^2 / (2 sigma^2))`` over the non-constant pairs, ``C_e`` the inverse of the
  sum of the weights; energies by default as in the functional-maps toolkits (``pyFM``): ``n``
  values between ``log lambda_1 + 2 sigma`` and ``log lambda_k - 2 sigma``, ``sigma = 7 (log
  lambda_k - log lambda_1) / n``.
- ShapeDNA (Reuter, Wolter, Peinecke 2006): ``lambda_i A`` (``"area"``), ``lambda_i V^(2/3)``
  (``"volume"``, the enclosed volume of a closed surface) or the raw values, optionally reweighted
  ``lambda_i / i``; :func:`shapedna_distance` is their Euclidean distance.
"""

from __future__ import annotations

import math

import numpy as np

NORMALIZATIONS = ("area", "volume", None)
LN10_4 = 4.0 * math.log(10.0)  # the HKS's usual time limits are 4 ln 10 over an eigenvalue


def _pairs(spectrum, what: str):
    """``(values, vectors)`` of a spectrum with eigenvectors, refused by name otherwise."""
    if not all(hasattr(spectrum, f) for f in ("values", "vectors", "area")):
        raise TypeError(f"{what} takes a Spectrum (carpalspec.spectrum(mesh, k)), not a {type(spectrum).__name__}")
    if spectrum.vectors is None:
        raise ValueError(f"{spectrum.name}: {what} needs the eigenvectors (spectrum(..., vectors=True))")
    return np.asarray(spectrum.values, dtype=np.float64), np.asarray(spectrum.vectors, dtype=np.float64)


def hks_times(spectrum, n: int = 100) -> np.ndarray:
    """``n`` times log-spaced from ``4 ln 10 / lambda_k`` to ``4 ln 10 / lambda_1``.

    Parameters
    ----------
    spectrum : Spectrum
    n : int
        At least 2.

    Returns
    -------
    (n,) float64 array, [length units]**2
    """
    _check_count("n", n)
    values = np.asarray(spectrum.values, dtype=np.float64)
    return np.geomspace(LN10_4 / values[-1], LN10_4 / values[0], n)


def heat_kernel_signature(spectrum, times=None, *, n_times: int = 100, scaled: bool = False) -> np.ndarray:
    """The heat kernel's diagonal at each vertex and time (see the module).

    Parameters
    ----------
    spectrum : Spectrum
        With eigenvectors; a Neumann spectrum adds its constant mode.
    times : (T,) float array, optional
        Positive times [length units]**2; default :func:`hks_times` (``n_times`` of them).
    n_times : int
    scaled : bool
        Divide each column by the heat trace at its time.

    Returns
    -------
    (n, T) float64 array
    """
    values, vectors = _pairs(spectrum, "heat_kernel_signature")
    t = hks_times(spectrum, n_times) if times is None else _positive("times", times)
    weights = np.exp(-np.outer(t, values))  # (T, k)
    out = np.square(vectors) @ weights.T
    trace = weights.sum(axis=1)
    if spectrum.zero_value is not None:  # the constant mode: exp(0) / A (a solid: / V) at every vertex
        out += 1.0 / getattr(spectrum, "measure", spectrum.area)
        trace = trace + 1.0
    return out / trace if scaled else out


def scale_invariant_hks(spectrum, *, n_times: int = 128, n_frequencies: int = 16) -> np.ndarray:
    """The scale-invariant HKS (see the module): ``|FFT(d/dtau log HKS)|``, first ``n_frequencies``.

    Parameters
    ----------
    spectrum : Spectrum
        With eigenvectors.
    n_times : int
        Log-spaced times of :func:`hks_times`.
    n_frequencies : int
        Kept, at most ``n_times // 2``.

    Returns
    -------
    (n, n_frequencies) float64 array
    """
    _check_count("n_times", n_times)
    if not (isinstance(n_frequencies, (int, np.integer)) and 1 <= n_frequencies <= n_times // 2):
        raise ValueError(f"n_frequencies must be an integer in [1, {n_times // 2}], got {n_frequencies!r}")
    h = heat_kernel_signature(spectrum, hks_times(spectrum, n_times))
    slope = np.diff(np.log(h), axis=1)
    return np.abs(np.fft.fft(slope, axis=1))[:, :n_frequencies]


def wks_energies(spectrum, n: int = 100) -> tuple[np.ndarray, float]:
    """The WKS's usual energies and width (see the module).

    Parameters
    ----------
    spectrum : Spectrum
    n : int

    Returns
    -------
    energies : (n,) float64 array
    sigma : float
    """
    _check_count("n", n)
    values = np.asarray(spectrum.values, dtype=np.float64)
    low, high = math.log(values[0]), math.log(values[-1])
    sigma = 7.0 * (high - low) / n
    return np.linspace(low + 2 * sigma, high - 2 * sigma, n), sigma


def wave_kernel_signature(spectrum, energies=None, sigma: float | None = None, *, n_energies: int = 100) -> np.ndarray:
    """The wave kernel signature at each vertex and energy (see the module).

    Parameters
    ----------
    spectrum : Spectrum
        With eigenvectors.
    energies : (E,) float array, optional
        Log-eigenvalue energies; default :func:`wks_energies` (``n_energies`` of them).
    sigma : float, optional
        The width, > 0 (given with ``energies``; the default's otherwise).
    n_energies : int

    Returns
    -------
    (n, E) float64 array
    """
    values, vectors = _pairs(spectrum, "wave_kernel_signature")
    if energies is None:
        energies, default = wks_energies(spectrum, n_energies)
        sigma = default if sigma is None else sigma
    energies = np.asarray(energies, dtype=np.float64).reshape(-1)
    if sigma is None or not (isinstance(sigma, (int, float, np.floating)) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a finite number > 0, got {sigma!r}")
    if not np.all(np.isfinite(energies)):
        raise ValueError("energies must be finite")
    weights = np.exp(-np.square(energies[:, None] - np.log(values)[None, :]) / (2 * sigma**2))
    return (np.square(vectors) @ weights.T) / weights.sum(axis=1)


def shapedna(spectrum, normalization: str | None = "area", *, reweight: bool = False, volume: float | None = None):
    """ShapeDNA: the eigenvalues normalised by the size, optionally reweighted ``lambda_i / i``.

    Parameters
    ----------
    spectrum : Spectrum
    normalization : {"area", "volume", None}
        ``lambda_i A`` (scale-invariant for surfaces), ``lambda_i V^(2/3)`` or the raw values.
    reweight : bool
        Divide the ``i``-th value by ``i`` (1-based, over the non-trivial values).
    volume : float, optional
        The enclosed volume (``"volume"``; :func:`carpalspec.mesh.enclosed_volume` of the mesh);
        default a solid spectrum's own.

    Returns
    -------
    (k,) float64 array
    """
    if normalization not in NORMALIZATIONS:
        raise ValueError(f"normalization must be one of {NORMALIZATIONS}, got {normalization!r}")
    values = np.asarray(spectrum.values, dtype=np.float64)
    if normalization == "area":
        values = values * spectrum.area
    elif normalization == "volume":
        volume = getattr(spectrum, "volume", None) if volume is None else volume
        if volume is None or not (math.isfinite(volume) and volume > 0):
            raise ValueError(f'normalization="volume" needs the enclosed volume (> 0), got volume={volume!r}')
        values = values * volume ** (2.0 / 3.0)
    return values / np.arange(1, len(values) + 1) if reweight else values


def shapedna_distance(a, b) -> float:
    """The Euclidean distance between two ShapeDNA vectors of equal length.

    Parameters
    ----------
    a, b : (k,) float arrays

    Returns
    -------
    float
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"ShapeDNA vectors of different lengths: {a.shape} and {b.shape}")
    return float(np.linalg.norm(a - b))


def _check_count(name: str, n) -> None:
    if not (isinstance(n, (int, np.integer)) and not isinstance(n, bool) and n >= 2):
        raise ValueError(f"{name} must be an integer >= 2, got {n!r}")


def _positive(name: str, x) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    if not (len(x) and np.all(np.isfinite(x)) and np.all(x > 0)):
        raise ValueError(f"{name} must be finite and positive")
    return x
