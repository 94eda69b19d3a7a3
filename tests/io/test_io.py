"""Mesh files: every reader, the .iv writer round trip, and every rejection path."""

import struct

import numpy as np
import pytest
from conftest import tetrahedron
from hypothesis import given, settings
from hypothesis import strategies as st

from carpalspec import Mesh, MeshReadError, load_mesh, save_mesh
from carpalspec.io import format_iv
from carpalspec.io.vrml import parse_scene
from carpalspec.phantoms import icosphere


def same_surface(a: Mesh, b: Mesh):
    """Equal as sets of oriented triangles (readers may renumber vertices).

    Coordinates are rounded to 1e-5 first: STL stores float32 (~1e-7 relative).
    """

    def triangles(m):
        T = np.round(m.vertices[m.faces], 5) + 0.0  # + 0.0 turns -0.0 into 0.0
        start = [min(range(3), key=lambda i: tuple(t[i])) for t in T]
        return sorted(tuple(map(tuple, np.roll(t, -s, axis=0))) for t, s in zip(T, start))

    assert a.n_faces == b.n_faces
    np.testing.assert_allclose(
        np.array(triangles(a)), np.array(triangles(b)), rtol=0, atol=2e-5, err_msg="triangles differ"
    )


def write_binary_stl(path, mesh: Mesh):
    tri = mesh.vertices[mesh.faces].astype("<f4")
    with open(path, "wb") as f:
        f.write(b"\0" * 80 + struct.pack("<I", len(tri)))
        for t in tri:
            f.write(np.zeros(3, "<f4").tobytes() + t.tobytes() + b"\0\0")


def test_binary_stl_merges_corners(tmp_path):
    mesh = icosphere(2)
    write_binary_stl(tmp_path / "s.stl", mesh)
    back = load_mesh(tmp_path / "s.stl")
    # STL stores three corners per triangle; identical corners are merged back.
    assert back.n_vertices == mesh.n_vertices
    same_surface(back, mesh)
    assert back.name == str(tmp_path / "s.stl")


def test_ascii_stl(tmp_path):
    mesh = tetrahedron()
    lines = ["solid t"]
    for t in mesh.vertices[mesh.faces]:
        lines += ["facet normal 0 0 0", "outer loop"] + [f"vertex {x} {y} {z}" for x, y, z in t]
        lines += ["endloop", "endfacet"]
    (tmp_path / "t.stl").write_text("\n".join(lines + ["endsolid t"]))
    back = load_mesh(tmp_path / "t.stl")
    assert (back.n_vertices, back.n_faces) == (4, 4)
    same_surface(back, mesh)


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".vtk", ".vtp", ".stl"])
def test_pyvista_formats_round_trip(tmp_path, suffix):
    mesh = icosphere(2)
    save_mesh(tmp_path / f"s{suffix}", mesh)
    back = load_mesh(tmp_path / f"s{suffix}")
    same_surface(back, mesh)


def test_off_and_quads_are_triangulated(tmp_path):
    # A unit cube as 6 quads in OFF.
    V = "\n".join(f"{x} {y} {z}" for x in (0, 1) for y in (0, 1) for z in (0, 1))
    quads = ["4 0 1 3 2", "4 4 6 7 5", "4 0 4 5 1", "4 2 3 7 6", "4 0 2 6 4", "4 1 5 7 3"]
    (tmp_path / "cube.off").write_text(f"OFF\n8 6 0\n{V}\n" + "\n".join(quads) + "\n")
    cube = load_mesh(tmp_path / "cube.off")
    assert (cube.n_vertices, cube.n_faces) == (8, 12)
    (tmp_path / "cube.obj").write_text(
        "\n".join(f"v {line}" for line in V.splitlines())
        + "\n"
        + "\n".join("f " + " ".join(str(int(i) + 1) for i in q.split()[1:]) for q in quads)
        + "\n"
    )
    assert load_mesh(tmp_path / "cube.obj").n_faces == 12


IV_TWO_SHAPES = """#Inventor V2.1 ascii
# a comment line
Separator {
  Coordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }  # trailing comment
  IndexedFaceSet { coordIndex [ 0, 1, 2, -1 ] }
}
Separator {
  Coordinate3 { point [ 0 0 1
                        1 0 1
                        1 1 1
                        0 1 1 ] }
  IndexedFaceSet { coordIndex [ 0 1 2 3 -1 ] }
}
"""


def test_iv_several_shapes_comments_optional_commas_polygons():
    V, F = parse_scene(IV_TWO_SHAPES)
    assert V.shape == (7, 3)
    # The quad of the second shape is fanned into two triangles, offset by 3.
    np.testing.assert_array_equal(F, [[0, 1, 2], [3, 4, 5], [3, 5, 6]])


def test_iv_last_polygon_without_terminator():
    V, F = parse_scene(
        "#Inventor V2.1 ascii\nCoordinate3 { point [0 0 0, 1 0 0, 0 1 0] }\nIndexedFaceSet { coordIndex [0, 1, 2] }"
    )
    np.testing.assert_array_equal(F, [[0, 1, 2]])


def test_iv_file_round_trip_is_exact(tmp_path, phantom):
    save_mesh(tmp_path / "p.iv", phantom)
    back = load_mesh(tmp_path / "p.iv")
    np.testing.assert_array_equal(back.vertices, phantom.vertices)
    np.testing.assert_array_equal(back.faces, phantom.faces)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e6, max_value=1e6)


@settings(max_examples=60, deadline=None)
@given(points=st.lists(st.tuples(finite, finite, finite), min_size=3, max_size=20), data=st.data())
def test_iv_round_trip_property(points, data):
    V = np.array(points, dtype=float)
    n_faces = data.draw(st.integers(1, 15))
    F = np.array(data.draw(st.lists(st.tuples(*[st.integers(0, len(V) - 1)] * 3), min_size=n_faces, max_size=n_faces)))
    V2, F2 = parse_scene(format_iv(V, F))
    np.testing.assert_array_equal(V2, V)
    np.testing.assert_array_equal(F2, F)


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=300))
def test_iv_reader_never_crashes_on_arbitrary_text(text):
    # Any text either parses into consistent arrays or raises MeshReadError.
    try:
        V, F = parse_scene("#Inventor V2.1 ascii\n" + text)
    except MeshReadError:
        return
    assert V.ndim == 2 and V.shape[1] == 3
    assert F.ndim == 2 and F.shape[1] == 3
    assert F.min() >= 0 and F.max() < len(V)


@pytest.mark.parametrize(
    "text, message",
    [
        ("Coordinate3 { point [0 0 0] }", "no '#Inventor' or '#VRML' header"),
        ("#Inventor V2.1 binary\n", "only ASCII"),
        ("#Inventor V2.1 ascii\nIndexedFaceSet { coordIndex [0, 1, 2, -1] }", "before any Coordinate3"),
        ("#Inventor V2.1 ascii\nCoordinate3 { point [0 0 0, 1 0] }", "not a multiple of 3"),
        ("#Inventor V2.1 ascii\nCoordinate3 { point [0 0 zero] }", "'zero'"),
        (
            "#Inventor V2.1 ascii\nCoordinate3 { point [0 0 0, 1 0 0, 0 1 0] }\n"
            "IndexedFaceSet { coordIndex [0, 1, 7, -1] }",
            "out of range",
        ),
        (
            "#Inventor V2.1 ascii\nCoordinate3 { point [0 0 0, 1 0 0, 0 1 0] }\n"
            "IndexedFaceSet { coordIndex [0, 1, -1] }",
            "fewer than 3",
        ),
        ("#Inventor V2.1 ascii\nCoordinate3 { point [0 0 0, 1 0 0, 0 1 0] }", "no IndexedFaceSet"),
        ("#Inventor V2.1 ascii\nSeparator { }", "no Coordinate3"),
        ("#Inventor V2.1 ascii\nCoordinate3 { }", "without a 'point"),
    ],
)
def test_iv_rejections(tmp_path, text, message):
    (tmp_path / "bad.iv").write_text(text)
    with pytest.raises(MeshReadError, match=message) as info:
        load_mesh(tmp_path / "bad.iv")
    assert "bad.iv" in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(MeshReadError, match="no such file"):
        load_mesh(tmp_path / "absent.stl")


def test_unknown_extension(tmp_path):
    (tmp_path / "bone.xyz").write_text("1 2 3")
    with pytest.raises(MeshReadError, match=r"unknown mesh format '\.xyz'"):
        load_mesh(tmp_path / "bone.xyz")


@pytest.mark.parametrize("suffix", [".stl", ".iv", ".obj", ".ply", ".off", ".vtk", ".vtp"])
def test_empty_file(tmp_path, suffix):
    (tmp_path / f"empty{suffix}").write_bytes(b"")
    with pytest.raises(MeshReadError, match="empty") as info:
        load_mesh(tmp_path / f"empty{suffix}")
    assert f"empty{suffix}" in str(info.value)


@pytest.mark.parametrize("suffix", [".stl", ".iv", ".obj", ".ply", ".off", ".vtk", ".vtp"])
def test_garbage_bytes(tmp_path, suffix):
    garbage = np.random.default_rng(1).integers(0, 256, 3000, dtype=np.uint8).tobytes()
    (tmp_path / f"junk{suffix}").write_bytes(garbage)
    with pytest.raises(MeshReadError) as info:
        load_mesh(tmp_path / f"junk{suffix}")
    assert f"junk{suffix}" in str(info.value)


def test_stl_with_wrong_triangle_count(tmp_path):
    write_binary_stl(tmp_path / "cut.stl", tetrahedron())
    data = (tmp_path / "cut.stl").read_bytes()
    (tmp_path / "cut.stl").write_bytes(data[:-30])  # truncated
    with pytest.raises(MeshReadError, match="neither a binary STL"):
        load_mesh(tmp_path / "cut.stl")


def test_real_iv_and_stl_agree(tmp_path, shared_meshes):
    stl = load_mesh(shared_meshes / "lunate.stl")
    save_mesh(tmp_path / "lunate.iv", stl)
    iv = load_mesh(tmp_path / "lunate.iv")
    np.testing.assert_array_equal(iv.vertices, stl.vertices)
    np.testing.assert_array_equal(iv.faces, stl.faces)
