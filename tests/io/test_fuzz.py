"""Property-based fuzzing of every mesh reader: about 10^4 generated files per run.

Each case starts from a valid file of the format (binary and ASCII where both exist) and
damages it as files are damaged: cut short, bytes flipped, runs deleted, inserted or
repeated, numbers replaced by hostile ones (-1, 0, nan, 1e308, huge counts); or it is
arbitrary bytes under the format's name. The property: ``load_mesh`` returns a mesh whose
faces index its vertices, or raises MeshReadError. Never another exception, never a
crash of the interpreter (VTK's PLY and legacy VTK readers did crash on such files:
carpalspec reads those formats itself). The runs are derandomised, so CI replays the
same cases.
"""

import functools
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import damaged
from hypothesis import HealthCheck, given, settings

from carpalspec import MeshReadError, load_mesh, save_mesh
from carpalspec.phantoms import icosphere

MESH = icosphere(1)
HOSTILE_NUMBERS = [
    b"-1",
    b"0",
    b"nan",
    b"inf",
    b"1e308",
    b"-1e308",
    b"4294967295",
    b"99999999999999999999",
    b"3.5",
    b"",
]


@functools.lru_cache
def valid(kind: str) -> bytes:
    """A valid file of ``kind`` (its suffix, with ``-ascii`` for the text variant)."""
    import pyvista as pv

    suffix, _, variant = kind.partition("-")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"mesh{suffix}"
        if suffix in (".ply", ".vtk", ".vtp", ".stl"):
            poly = pv.PolyData.from_regular_faces(MESH.vertices, MESH.faces)
            poly.save(path, binary=variant != "ascii")
        elif suffix == ".obj":
            lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in MESH.vertices]
            lines += ["vt 0.5 0.5", "vn 0 0 1", "g bone", "usemtl bone"]
            lines += [f"f {a + 1}/1/1 {b + 1}/1/1 {c + 1}/1/1" for a, b, c in MESH.faces]
            path.write_text("\n".join(lines) + "\n")
        else:  # .off, .iv
            save_mesh(path.with_suffix(".ply") if suffix == ".off" else path, MESH)
            if suffix == ".off":
                path.write_text(
                    f"OFF\n{MESH.n_vertices} {MESH.n_faces} 0\n"
                    + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in MESH.vertices.tolist())
                    + "".join(f"3 {a} {b} {c}\n" for a, b, c in MESH.faces.tolist())
                )
        return path.read_bytes()


def _check(kind: str, data: bytes) -> None:
    suffix = kind.partition("-")[0]
    try:
        mesh = load_mesh(Path(f"fuzzed{suffix}"), content=data)
    except MeshReadError:
        return
    F = np.asarray(mesh.faces)
    assert F.ndim == 2 and F.shape[1] == 3 and len(F) >= 1
    assert F.min() >= 0 and F.max() < mesh.n_vertices
    assert mesh.vertices.shape == (mesh.n_vertices, 3)


# Examples per format: 11,300 in all, ~15 s.
CASES = {
    ".stl": 1500,
    ".stl-ascii": 1200,
    ".off": 1200,
    ".obj": 1500,
    ".ply": 1200,
    ".ply-ascii": 800,
    ".vtk": 1000,
    ".vtk-ascii": 700,
    ".iv": 700,
    ".vtp": 1000,
    ".vtp-ascii": 500,
}


@pytest.mark.parametrize("kind", CASES)
def test_reader_survives_damaged_files(kind):
    @settings(
        max_examples=CASES[kind],
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(damaged(valid(kind), HOSTILE_NUMBERS))
    def case(data):
        _check(kind, data)

    case()


def test_the_undamaged_files_read_back():
    """The starting points are valid: every damaged case is a damaged *mesh*."""
    for kind in CASES:
        mesh = load_mesh(Path("x" + kind.partition("-")[0]), content=valid(kind))
        assert mesh.n_faces == MESH.n_faces, kind
        np.testing.assert_allclose(mesh.vertices[np.unique(mesh.faces)].mean(axis=0), 0, atol=1e-6)
