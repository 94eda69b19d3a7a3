"""carpalspec reads PLY, legacy VTK and VTP itself (VTK's readers crash the interpreter on
damaged files): on every layout VTK writes, the result equals VTK's own reading bit for bit."""

import itertools

import numpy as np
import pytest
import pyvista as pv
from hypothesis import given, settings
from hypothesis import strategies as st

from carpalspec import load_mesh
from carpalspec.phantoms import bone_phantom

MESH = bone_phantom(0, level=3)


def vtk_reading(path):
    """What VTK reads, as (points, triangles), strips triangulated."""
    data = pv.read(path)
    if data.n_strips:
        data = data.triangulate()
    return np.asarray(data.points, dtype=np.float64), data.faces.reshape(-1, 4)[:, 1:]


@pytest.fixture(scope="module")
def poly():
    p = pv.PolyData.from_regular_faces(MESH.vertices, MESH.faces)
    p.point_data["curvature"] = np.arange(MESH.n_vertices, dtype=float)  # data that must be skipped
    p.strips = np.array([5, 0, 1, 2, 3, 4])  # 3 more triangles, as a strip
    return p


def assert_same(path):
    ours = load_mesh(path)
    V, F = vtk_reading(path)
    np.testing.assert_array_equal(ours.vertices, V)
    np.testing.assert_array_equal(np.sort(ours.faces, axis=1), np.sort(F, axis=1))  # strips: same triangles
    assert ours.n_faces == MESH.n_faces + 3


@pytest.mark.parametrize("binary", [True, False])
def test_legacy_vtk_as_vtk_reads_it(poly, binary, tmp_path):
    poly.save(tmp_path / "m.vtk", binary=binary)
    assert_same(tmp_path / "m.vtk")


def test_legacy_vtk_version_4_layout(tmp_path):
    """Files of VTK <= 8 store cells as 'count id id id' (no OFFSETS): also read."""
    F = MESH.faces
    body = (
        f"# vtk DataFile Version 4.2\nvtk output\nASCII\nDATASET POLYDATA\nPOINTS {MESH.n_vertices} double\n"
        + "\n".join(" ".join(repr(float(x)) for x in v) for v in MESH.vertices)
        + f"\nPOLYGONS {len(F)} {4 * len(F)}\n"
        + "\n".join(f"3 {a} {b} {c}" for a, b, c in F)
        + "\nPOINT_DATA 3\nSCALARS s float\nLOOKUP_TABLE default\n1 2 3\n"
    )
    (tmp_path / "v4.vtk").write_text(body)
    mesh = load_mesh(tmp_path / "v4.vtk")
    np.testing.assert_array_equal(mesh.faces, F)
    np.testing.assert_array_equal(mesh.vertices, MESH.vertices)


@pytest.mark.parametrize("binary", [True, False])
def test_ply_as_vtk_reads_it(binary, tmp_path):
    pv.PolyData.from_regular_faces(MESH.vertices, MESH.faces).save(tmp_path / "m.ply", binary=binary)
    ours = load_mesh(tmp_path / "m.ply")
    V, F = vtk_reading(tmp_path / "m.ply")
    np.testing.assert_array_equal(ours.vertices, V)
    np.testing.assert_array_equal(ours.faces, F)


def test_ply_big_endian_and_quads(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], dtype=">f4")
    header = (
        b"ply\nformat binary_big_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
        b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
    )
    (tmp_path / "q.ply").write_bytes(header + V.tobytes() + b"\x04" + np.arange(4, dtype=">i4").tobytes())
    mesh = load_mesh(tmp_path / "q.ply")
    np.testing.assert_array_equal(mesh.vertices, V.astype(float))
    np.testing.assert_array_equal(mesh.faces, [[0, 1, 2], [0, 2, 3]])  # the quad, fan-triangulated


LAYOUTS = list(
    itertools.product(
        ["ascii", "binary", "appended raw", "appended base64"],
        ["none", "zlib", "lzma"],
        ["UInt32", "UInt64"],
        ["little", "big"],
    )
)


@pytest.mark.parametrize("mode, compressor, header, order", LAYOUTS, ids=["-".join(x) for x in LAYOUTS])
def test_vtp_in_every_layout_as_vtk_reads_it(poly, mode, compressor, header, order, tmp_path):
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    writer = vtkXMLPolyDataWriter()
    writer.SetInputData(poly)
    writer.SetFileName(str(tmp_path / "m.vtp"))
    {"ascii": writer.SetDataModeToAscii, "binary": writer.SetDataModeToBinary}.get(mode, writer.SetDataModeToAppended)()
    writer.SetEncodeAppendedData(mode == "appended base64")
    {
        "none": writer.SetCompressorTypeToNone,
        "zlib": writer.SetCompressorTypeToZLib,
        "lzma": writer.SetCompressorTypeToLZMA,
    }[compressor]()
    writer.SetBlockSize(4096)  # several compressed blocks per array
    writer.SetHeaderType(writer.UInt32 if header == "UInt32" else writer.UInt64)
    (writer.SetByteOrderToLittleEndian if order == "little" else writer.SetByteOrderToBigEndian)()
    assert writer.Write() == 1
    assert_same(tmp_path / "m.vtp")


@pytest.mark.parametrize("binary", [True, False])
@pytest.mark.parametrize("section", ["POINTS", "POLYGONS"])
@pytest.mark.parametrize("delta", [-100, -7, -1, 1, 3, 10**6])
def test_a_lying_legacy_vtk_count_is_a_sentence_in_plain_words(poly, binary, section, delta, tmp_path):
    """A POINTS or POLYGONS count off by any amount, in binary and ASCII files: a sentence that names
    the section and says the count is wrong (or the file short), in printable characters (once: the
    message quoted the binary bytes after the announced values as a 'keyword')."""
    from carpalspec import MeshReadError

    poly.save(tmp_path / "m.vtk", binary=binary)
    data = (tmp_path / "m.vtk").read_bytes()
    at = data.index(section.encode() + b" ") + len(section) + 1
    end = data.index(b" ", at)
    lie = max(int(data[at:end]) + delta, 1)
    (tmp_path / "lie.vtk").write_bytes(data[:at] + str(lie).encode() + data[end:])
    with pytest.raises(MeshReadError) as caught:
        load_mesh(tmp_path / "lie.vtk")
    message = str(caught.value)
    assert message.isprintable() and section in message
    assert any(s in message for s in ("count is wrong", "truncated?", "wrong count", "do not add up", "do not fit"))


@given(
    corners=st.lists(
        st.tuples(*[st.sampled_from([-1.5, -0.0, 0.0, 0.25, 2.0, 1e300, -np.inf])] * 3), min_size=1, max_size=60
    )
)
@settings(max_examples=200, deadline=None)
def test_merging_stl_corners_equals_numpy_unique_on_rows(corners):
    """The STL reader's corner merging is np.unique(axis=0) by a faster route: the same distinct rows in
    the same order, and every face on the same coordinates (values drawn from a few, so that rows
    repeat; -0.0 and 0.0 merge, as numpy's row comparison has them). NaN rows: numpy merges two or
    not by where its sort leaves them; here a NaN corner merges with none (the mesh is refused for it)."""
    from carpalspec.io import merge_identical_vertices

    V = np.array(corners, dtype=np.float64)
    F = np.arange(len(V) - len(V) % 3).reshape(-1, 3)
    unique, inverse = np.unique(V, axis=0, return_inverse=True)
    merged, faces = merge_identical_vertices(V, F)
    np.testing.assert_array_equal(merged, unique)  # NaN equal NaN here; -0.0 equal 0.0
    np.testing.assert_array_equal(faces, inverse.reshape(-1)[F])


def test_a_nan_corner_merges_with_no_other():
    from carpalspec.io import merge_identical_vertices

    V = np.array([[np.nan, 0, 0], [0, 0, 0], [np.nan, 0, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0]])
    merged, faces = merge_identical_vertices(V, np.arange(6).reshape(2, 3))
    assert len(merged) == 5 and faces[0, 0] != faces[0, 2] and faces[0, 1] == faces[1, 0]
