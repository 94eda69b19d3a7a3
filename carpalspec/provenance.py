"""What produced a result: package versions and solver parameters, for sidecar files and reports."""

from __future__ import annotations

import platform
from importlib.metadata import PackageNotFoundError, version

from ._version import __version__

# The packages whose versions can change a number carpalspec writes.
PACKAGES = ("numpy", "scipy", "libigl", "scikit-learn", "pyvista", "sksparse-minimal", "cholespy")


def package_versions() -> dict:
    """``{"carpalspec": ..., "python": ..., "numpy": ..., ...}``, installed packages only."""
    out = {"carpalspec": __version__, "python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            continue
    return out


def spectrum_parameters(spec) -> dict:
    """The parameters of a :class:`~carpalspec.Spectrum` that decide its numbers."""
    return {
        "k": spec.k,
        "stiffness": spec.stiffness,
        "mass": spec.mass,
        "boundary": spec.boundary,
        "tol": spec.tol,
        "backend": spec.backend,
        "operator": spec.operator,
        **{f"anisotropy_{k}": v for k, v in (spec.anisotropy.settings() if spec.anisotropy else {}).items()},
    }
