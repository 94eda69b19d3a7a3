"""Cohort tables from manifests, filename patterns and the Moore et al. database layout."""

import pytest

from carpalspec.io import save_mesh
from carpalspec.phantoms import bone_phantom
from carpalspec.study.cohort import (
    CohortError,
    canonical_bone,
    canonical_side,
    cohort_from_manifest,
    cohort_from_moore,
    cohort_from_pattern,
)

MESH = bone_phantom(0, level=1)


def touch(path):
    save_mesh(path, MESH)
    return path


def test_names_are_canonical():
    assert canonical_bone("Cap") == canonical_bone("CAPITATE") == "capitate"
    assert canonical_bone("1mc") == canonical_bone("mc1") == "metacarpal1"
    assert canonical_bone("tpm") == "trapezium" and canonical_bone("tpd") == "trapezoid"
    assert canonical_side("R") == canonical_side("right") == "right"
    assert canonical_side("l") == "left"
    with pytest.raises(CohortError, match="unknown bone 'femur'"):
        canonical_bone("femur")
    with pytest.raises(CohortError, match="unknown side 'up'"):
        canonical_side("up")


def test_manifest(tmp_path):
    touch(tmp_path / "a.stl")
    touch(tmp_path / "b.stl")
    (tmp_path / "m.csv").write_text("path,subject,group,side,bone,age\na.stl,s1,F,R,Cap,24\nb.stl,s1,F,L,capitate,24\n")
    cohort = cohort_from_manifest(tmp_path / "m.csv")
    assert [r["side"] for r in cohort.rows] == ["right", "left"]
    assert cohort.rows[0]["path"] == str(tmp_path / "a.stl") and cohort.rows[0]["age"] == "24"
    assert cohort.summary() == {("capitate", "left", "F"): 1, ("capitate", "right", "F"): 1}


@pytest.mark.parametrize(
    "text, message",
    [
        ("path,subject,side,bone\na.stl,s1,R,cap\n", "missing columns group"),
        ("path,subject,group,side,bone\nmissing.stl,s1,F,R,cap\n", "does not exist"),
        ("path,subject,group,side,bone\na.stl,s1,F,R,femur\n", "row 1: unknown bone"),
        ("path,subject,group,side,bone\na.stl,s1,F,R,cap\na.stl,s1,F,R,capitate\n", "two right capitate"),
    ],
)
def test_manifest_rejections(tmp_path, text, message):
    touch(tmp_path / "a.stl")
    (tmp_path / "m.csv").write_text(text)
    with pytest.raises(CohortError, match=message):
        cohort_from_manifest(tmp_path / "m.csv")


def test_pattern_with_demographics(tmp_path):
    for subject in ("s1", "s2"):
        for side in ("R", "L"):
            touch(tmp_path / f"{subject}_{side}_lunate_Mesh.vtk")
    (tmp_path / "other.txt").write_text("not a mesh")
    (tmp_path / "demo.csv").write_text("subject,sex,age\ns1,F,22\ns2,M,27\n")
    cohort = cohort_from_pattern(tmp_path, "{subject}_{side}_{bone}_Mesh.vtk", demographics=tmp_path / "demo.csv")
    assert len(cohort.rows) == 4 and {r["group"] for r in cohort.rows} == {"F", "M"}
    assert cohort.select(subject="s2", side="left")[0]["age"] == "27"
    (tmp_path / "demo.csv").write_text("subject,sex\ns1,F\n")
    with pytest.raises(CohortError, match="without demographics.*s2"):
        cohort_from_pattern(tmp_path, "{subject}_{side}_{bone}_Mesh.vtk", demographics=tmp_path / "demo.csv")
    with pytest.raises(CohortError, match="no {bone} field"):
        cohort_from_pattern(tmp_path, "{subject}_{side}.vtk")
    with pytest.raises(CohortError, match="no mesh file matches"):
        cohort_from_pattern(tmp_path, "{subject}-{side}-{bone}.stl")


def test_moore_layout(tmp_path):
    for subject in ("1001", "1002"):
        for side, folder in (("R", "RightIV"), ("L", "LeftIV")):
            for code in ("sca", "lun", "mc1"):
                touch(tmp_path / subject / folder / f"{subject}_{code}_{side}.iv")
    (tmp_path / "demo.csv").write_text("subject,sex,age\n1001,F,24\n1002,M,25\n")
    cohort = cohort_from_moore(tmp_path, tmp_path / "demo.csv")
    assert len(cohort.rows) == 12 and not cohort.mirror_left
    assert {r["bone"] for r in cohort.rows} == {"scaphoid", "lunate", "metacarpal1"}
    assert set(cohort.rows[0]) == {"path", "subject", "group", "side", "bone", "sex", "age"}
    touch(tmp_path / "1001" / "LeftIV" / "1001_cap_R.iv")  # a right bone in the left folder
    with pytest.raises(CohortError, match="outside the Moore layout"):
        cohort_from_moore(tmp_path, tmp_path / "demo.csv")


def test_restricted_to_some_bones(tmp_path):
    touch(tmp_path / "a.stl")
    touch(tmp_path / "b.stl")
    (tmp_path / "m.csv").write_text("path,subject,group,side,bone\na.stl,s1,F,R,cap\nb.stl,s1,F,R,lun\n")
    cohort = cohort_from_manifest(tmp_path / "m.csv")
    assert [r["bone"] for r in cohort.restricted(bones=("lunate",)).rows] == ["lunate"]
    with pytest.raises(CohortError, match="no meshes of hamate"):
        cohort.restricted(bones=("hamate",))
