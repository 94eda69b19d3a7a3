"""Open Inventor 2.1, VRML 1.0 and VRML 2.0 files as users hold them: the dialect by content,
Geomagic's VRML 1.0 in ``.iv`` (the wrist database), transforms, DEF/USE, hostile text."""

import numpy as np
import pytest
from conftest import geomagic_vrml1
from hypothesis import given, settings
from hypothesis import strategies as st

from carpalspec import MeshReadError, load_mesh
from carpalspec.io import format_iv
from carpalspec.io.vrml import parse_scene
from carpalspec.phantoms import bone_phantom


def vrml2(shapes: str) -> str:
    return "#VRML V2.0 utf8\n# made by a test\n" + shapes


def _coord_text(V) -> str:
    return ", ".join(" ".join(repr(float(x)) for x in row) for row in V)


def _index_text(F) -> str:
    return " ".join(f"{a} {b} {c} -1" for a, b, c in F)


@pytest.fixture(scope="module")
def bone():
    return bone_phantom(2, level=3)


def test_geomagic_vrml1_in_an_iv_file(tmp_path, bone):
    path = tmp_path / "00001_sca_L.iv"
    path.write_text(geomagic_vrml1(bone.vertices, bone.faces))
    mesh = load_mesh(path)
    np.testing.assert_allclose(mesh.vertices, bone.vertices, atol=5e-7)  # 6 decimals written
    np.testing.assert_array_equal(mesh.faces, bone.faces)


@pytest.mark.parametrize("newline", ["\n", "\r\n"])
@pytest.mark.parametrize("suffix", [".iv", ".wrl", ".vrml"])
def test_the_header_decides_not_the_suffix(tmp_path, bone, suffix, newline):
    vrml = tmp_path / f"v1{suffix}"
    vrml.write_text(geomagic_vrml1(bone.vertices, bone.faces, newline=newline), newline="")
    inventor = tmp_path / f"inv{suffix}"
    inventor.write_text(format_iv(bone.vertices, bone.faces))
    a, b = load_mesh(vrml), load_mesh(inventor)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_allclose(a.vertices, b.vertices, atol=5e-7)


def test_a_vrml_file_named_stl_is_read_as_vrml(tmp_path, bone):
    path = tmp_path / "scaphoid.stl"
    path.write_text(geomagic_vrml1(bone.vertices, bone.faces))
    assert load_mesh(path).n_faces == bone.n_faces


def test_vrml1_transforms_compose_and_separators_restore():
    tri = "Coordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] } IndexedFaceSet { coordIndex [ 0, 1, 2, -1, ] }"
    text = f"""#VRML V1.0 ascii
Separator {{
  Translation {{ translation 10 0 0 }}
  Separator {{
    Scale {{ scaleFactor 2 2 2 }}
    Rotation {{ rotation 0 0 1 1.5707963267948966 }}
    {tri}
  }}
  {tri}
}}
Separator {{
  MatrixTransform {{ matrix 1 0 0 0  0 1 0 0  0 0 1 0  0 0 5 1 }}
  {tri}
}}
{tri}
"""
    V, F = parse_scene(text)
    assert F.shape == (4, 3) and V.shape == (12, 3)
    expected = np.array(
        [
            [10, 0, 0],
            [10, 2, 0],
            [8, 0, 0],  # translate(scale(rotate 90 degrees about z))
            [10, 0, 0],
            [11, 0, 0],
            [10, 1, 0],  # the inner Separator's scale and rotation are gone
            [0, 0, 5],
            [1, 0, 5],
            [0, 1, 5],  # Inventor's row-vector matrix: translation in the last row
            [0, 0, 0],
            [1, 0, 0],
            [0, 1, 0],  # outside every Separator: no transform
        ],
        dtype=float,
    )
    np.testing.assert_allclose(V, expected, atol=1e-12)


def test_vrml2_transform_def_use_and_several_shapes(bone):
    V, F = np.asarray(bone.vertices), np.asarray(bone.faces)
    tri = np.array([[0, 1, 2]])
    text = vrml2(f"""
DEF Bone Shape {{
  appearance Appearance {{ material Material {{ diffuseColor 0.9 0.9 0.8 }} }}
  geometry IndexedFaceSet {{
    solid FALSE
    coord DEF BonePoints Coordinate {{ point [ {_coord_text(V)} ] }}
    coordIndex [ {_index_text(F)} ]
  }}
}}
Transform {{
  translation 100 0 0
  rotation 0 1 0 3.141592653589793
  scale 2 2 2
  children [
    USE Bone
    Group {{ children [ Shape {{ geometry IndexedFaceSet {{
      coord Coordinate {{ point [ 0 0 0, 1 0 0, 0 1 0 ] }}
      coordIndex [ 0 1 2 -1 ] }} }} ] }}
  ]
}}
ROUTE a.b TO c.d
""")
    points, faces = parse_scene(text)
    n = len(V)
    assert points.shape == (2 * n + 3, 3) and faces.shape == (2 * len(F) + 1, 3)
    np.testing.assert_array_equal(points[:n], V)
    # The USEd bone under the Transform: T R S p, R a half-turn about y.
    R = np.diag([-1.0, 1.0, -1.0])
    np.testing.assert_allclose(points[n : 2 * n], 2 * V @ R.T + [100, 0, 0], atol=1e-9)
    np.testing.assert_allclose(
        points[2 * n :], 2 * np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]]) @ R.T + [100, 0, 0], atol=1e-9
    )
    np.testing.assert_array_equal(faces[: len(F)], F)
    np.testing.assert_array_equal(faces[len(F) : 2 * len(F)], F + n)
    np.testing.assert_array_equal(faces[-1], tri[0] + 2 * n)


def test_vrml2_shared_coordinates_are_stored_once():
    text = vrml2("""
Shape { geometry IndexedFaceSet { coord DEF P Coordinate { point [ 0 0 0, 1 0 0, 0 1 0, 0 0 1 ] }
                                  coordIndex [ 0 2 1 -1 0 1 3 -1 ] } }
Shape { geometry IndexedFaceSet { coord USE P coordIndex [ 0 3 2 -1 1 2 3 -1 ] } }
""")
    V, F = parse_scene(text)
    assert V.shape == (4, 3)  # one closed tetrahedron, not two halves with duplicate corners
    np.testing.assert_array_equal(F, [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_vrml2_ccw_false_and_mirroring_keep_the_outside_out():
    shape = (
        "Shape {{ geometry IndexedFaceSet {{ {ccw} coord Coordinate {{ point [ 0 0 0, 1 0 0, 0 1 0 ] }} "
        "coordIndex [ 0 1 2 -1 ] }} }}"
    )
    _, F = parse_scene(vrml2(shape.format(ccw="ccw FALSE")))
    np.testing.assert_array_equal(F, [[2, 1, 0]])
    _, F = parse_scene(vrml2("Transform { scale -1 1 1 children [ " + shape.format(ccw="") + " ] }"))
    np.testing.assert_array_equal(F, [[2, 1, 0]])


def test_load_mesh_reads_vrml2_files(tmp_path, bone):
    path = tmp_path / "bone.wrl"
    path.write_text(
        vrml2(
            f"Shape {{ geometry IndexedFaceSet {{ coord Coordinate {{ point [ "
            f"{_coord_text(bone.vertices)} ] }} coordIndex [ {_index_text(bone.faces)} ] }} }}"
        )
    )
    mesh = load_mesh(path)
    np.testing.assert_array_equal(mesh.vertices, bone.vertices)
    np.testing.assert_array_equal(mesh.faces, bone.faces)


@pytest.mark.parametrize(
    "text, message",
    [
        ("#VRML V1.0 ascii\nSeparator { Coordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ", "never closed"),
        ("#VRML V1.0 ascii\nSeparator { Coordinate3 { point [ 0 0 0 ] }", "'}' is missing"),
        ("#VRML V2.0 utf8\nShape { geometry USE Nothing }", "USE Nothing before any DEF Nothing"),
        ('#VRML V2.0 utf8\nInline { url "bone.wrl" }', "Inline includes another file"),
        (
            "#VRML V2.0 utf8\nShape { geometry PointSet { coord Coordinate { point [ 0 0 0 ] } } }",
            "no Shape with an IndexedFaceSet",
        ),
        ("#VRML V2.0 utf8\nShape { geometry IndexedFaceSet { coordIndex [ 0 1 2 -1 ] } }", "without a 'coord"),
        ("#VRML V1.0 ascii\nArray { numElements1 2 Coordinate3 { point [ 0 0 0 ] } }", "Array replicates"),
        ("#VRML V1.0 ascii\nTranslation { translation 1 2 }", "translation needs 3 numbers"),
        (
            "#VRML V1.0 ascii\nCoordinate3 { point [ 0 0 0, 1 0 0, 0 1 0 ] }\n"
            "IndexedFaceSet { coordIndex [ 0, 1, 3, -1 ] }",
            "out of range for 3 points",
        ),
        ("#VRML V3.0 utf8\n", "no '#Inventor' or '#VRML' header"),
    ],
)
def test_vrml_rejections_name_the_file(tmp_path, text, message):
    path = tmp_path / "bad bone.wrl"
    path.write_text(text)
    with pytest.raises(MeshReadError, match=message) as info:
        load_mesh(path)
    assert str(path) in str(info.value)


def test_absurd_nesting_is_a_read_error(tmp_path):
    path = tmp_path / "deep.wrl"
    path.write_text("#VRML V1.0 ascii\n" + "Separator { " * 20000 + "}" * 20000)
    with pytest.raises(MeshReadError, match="nested too deeply"):
        load_mesh(path)


def test_an_error_gives_the_line(tmp_path):
    path = tmp_path / "lunate.iv"
    path.write_text("#VRML V1.0 ascii\n# comment\nSeparator {\n  Coordinate3 { point [ 0 0 zero ] }\n}\n")
    with pytest.raises(MeshReadError, match=r"'zero', which is not a number"):
        load_mesh(path)
    path.write_text("#VRML V1.0 ascii\n# comment\nSeparator {\n  Coordinate3 } point\n}\n")
    with pytest.raises(MeshReadError, match=r"line 4"):
        load_mesh(path)


def test_an_empty_result_from_vtk_is_a_read_error(tmp_path):
    import pyvista as pv

    path = tmp_path / "empty.vtp"
    pv.PolyData().save(path)
    with pytest.raises(MeshReadError, match="no triangles could be read") as info:
        load_mesh(path)
    assert str(path) in str(info.value)


_VOCABULARY = [
    "Separator",
    "Transform",
    "Coordinate3",
    "Coordinate",
    "IndexedFaceSet",
    "Shape",
    "geometry",
    "coord",
    "point",
    "coordIndex",
    "children",
    "translation",
    "scale",
    "rotation",
    "DEF",
    "USE",
    "A",
    "{",
    "}",
    "[",
    "]",
    "0",
    "1",
    "-1",
    "2.5",
    "1e3",
    ",",
    '"s"',
    "#c\n",
    "Group",
    "Switch",
    "whichChoice",
    "whichChild",
    "ccw",
    "FALSE",
    "LOD",
    "level",
    "MatrixTransform",
    "matrix",
]


@settings(max_examples=300, deadline=None)
@given(
    header=st.sampled_from(["#VRML V1.0 ascii", "#VRML V2.0 utf8", "#Inventor V2.1 ascii"]),
    tokens=st.lists(st.sampled_from(_VOCABULARY), max_size=60),
)
def test_scene_reader_never_crashes_on_grammar_soup(header, tokens):
    """Any sequence of the grammar's own words either parses into consistent arrays or is a
    MeshReadError: never another exception, never indices out of range."""
    try:
        V, F = parse_scene(header + "\n" + " ".join(tokens))
    except MeshReadError:
        return
    assert V.ndim == 2 and V.shape[1] == 3 and np.all(np.isfinite(V))
    assert F.ndim == 2 and F.shape[1] == 3 and F.min() >= 0 and F.max() < len(V)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_scene_reader_never_crashes_on_arbitrary_text(text):
    for header in ("#VRML V1.0 ascii\n", "#VRML V2.0 utf8\n"):
        try:
            V, F = parse_scene(header + text)
        except MeshReadError:
            continue
        assert F.min() >= 0 and F.max() < len(V)


def test_every_unclosed_list_is_said_to_be_unclosed():
    """Each ']' of a valid Inventor file taken away in turn (a point list, an index list): the message
    says a '[' is never closed, on the line where it opens (once: a point list that ran into the next
    node said "0 is not followed by '{'")."""
    text = format_iv(bone_phantom(0, level=1).vertices[:30], np.array([[0, 1, 2], [2, 1, 3]]))
    text = text.replace("IndexedFaceSet", "Material { diffuseColor [ 1 0 0 ] }\nIndexedFaceSet")
    closes = [i for i, c in enumerate(text) if c == "]"]
    assert len(closes) == 3
    for at in closes:
        broken = text[:at] + text[at + 1 :]
        opened = text.rfind("[", 0, at)
        with pytest.raises(MeshReadError, match=rf"never closed.*\(line {text.count(chr(10), 0, opened) + 1}\)"):
            parse_scene(broken, source="x.iv")
