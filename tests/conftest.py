"""Shared fixtures. Real meshes come from ../shared/meshes (never copied here)."""

from pathlib import Path

import numpy as np
import pytest

from carpalspec import Mesh
from carpalspec.phantoms import bone_phantom, icosphere

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"
BONES = ("capitate", "hamate", "lunate", "pisiform", "scaphoid", "trapezium",
         "trapezoid", "triquetrum", "1mc")
CLEAN_BONES = tuple(b for b in BONES if b != "pisiform")


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """The folder of real MyoSim carpal meshes; skips when this checkout has none beside it."""
    if not SHARED.is_dir():
        pytest.skip(f"real meshes not available: {SHARED} is absent (they are not part of the repo)")
    return SHARED


@pytest.fixture(scope="session")
def sphere4() -> Mesh:
    return icosphere(4)


@pytest.fixture(scope="session")
def phantom() -> Mesh:
    return bone_phantom(3)


def tetrahedron(name="tet") -> Mesh:
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Mesh(V, F, name)
