"""Label volumes to meshes: the readers' physical geometry, the surfaces' accuracy against the
shapes the masks were made from, and hostile volumes and options."""

from __future__ import annotations

import gzip
import re

import igl
import nrrd
import numpy as np
import pytest
from conftest import oblique_affine, read_until, write_mha, write_nifti, write_nrrd, write_volume

from carpalspec import check_mesh, load_mesh, spectrum
from carpalspec.cli import main
from carpalspec.errors import VolumeReadError
from carpalspec.mesh import enclosed_volume, surface_area
from carpalspec.volumes.meshing import (
    DEFAULT_TARGET_VERTICES,
    MeshingError,
    label_surfaces,
    parse_label_map,
    read_label_table,
)
from carpalspec.volumes.read import RAS_TO_LPS, LabelVolume, read_label_volume, volume_stem


def sphere_mask(radius: float, voxel: float, label: int = 2):
    """A ball of ``radius`` mm at ``voxel`` mm, centred in its grid; returns (labels, LPS affine)."""
    n = int(np.ceil(2 * radius / voxel)) + 6
    centre = (n - 1) / 2
    i, j, k = np.meshgrid(*(np.arange(n),) * 3, indexing="ij")
    inside = ((i - centre) ** 2 + (j - centre) ** 2 + (k - centre) ** 2) * voxel**2 <= radius**2
    affine = oblique_affine(voxel, origin=(-centre * voxel, centre * voxel, -centre * voxel))
    return inside.astype(np.int16) * label, affine


def voxelised(mesh_mm, voxel: float):
    """Inside of a closed mesh (winding number > 1/2) at ``voxel`` mm; (labels, LPS affine) so
    that the mask lies where the mesh lies."""
    V, F = mesh_mm.vertices, mesh_mm.faces
    lo, hi = V.min(axis=0) - 2 * voxel, V.max(axis=0) + 2 * voxel
    shape = np.ceil((hi - lo) / voxel).astype(int)
    # The j axis runs backwards (a flipped axis): index j sits at hi_y - j * voxel.
    affine = oblique_affine(voxel, origin=(lo[0], lo[1] + (shape[1] - 1) * voxel, lo[2]))
    index = np.stack(np.meshgrid(*(np.arange(s) for s in shape), indexing="ij"), axis=-1).reshape(-1, 3)
    points = index @ affine[:3, :3].T + affine[:3, 3]
    inside = igl.fast_winding_number(V, F, points).reshape(shape) > 0.5
    return inside.astype(np.uint8) * 3, affine


@pytest.fixture(scope="module")
def ball():
    return sphere_mask(10.0, 0.5)


# -- readers ------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", ["nii", "nii.gz", "nrrd", "nhdr", "mha", "mha-zlib", "mhd"])
def test_readers_put_voxels_where_the_file_says(tmp_path, ball, fmt):
    labels, affine = ball
    path = tmp_path / f"ball.{fmt.split('-')[0]}"
    write_volume(path, labels, affine, compressed=fmt == "mha-zlib")
    volume = read_label_volume(path)
    assert (volume.data_file != "") == (fmt in ("nhdr", "mhd"))  # a detached data file is named
    np.testing.assert_array_equal(volume.labels, labels)
    # float32 in the NIfTI header: the affine comes back to single precision.
    np.testing.assert_allclose(volume.affine, affine, rtol=0, atol=1e-5 if fmt.startswith("nii") else 0)
    assert volume.voxel_volume == pytest.approx(0.125, rel=1e-6)


def test_nrrd_in_ras_and_nifti_in_metres_come_back_as_lps_mm(tmp_path, ball):
    labels, affine = ball
    ras = RAS_TO_LPS @ affine
    nrrd.write(
        str(tmp_path / "ras.nrrd"),
        labels,
        {"space": "right-anterior-superior", "space directions": ras[:3, :3].T, "space origin": ras[:3, 3]},
        index_order="F",
    )
    np.testing.assert_allclose(read_label_volume(tmp_path / "ras.nrrd").affine, affine, atol=1e-12)
    metres = np.diag([1e-3, 1e-3, 1e-3, 1.0]) @ affine
    write_nifti(tmp_path / "m.nii", labels, metres, unit="meter")
    np.testing.assert_allclose(read_label_volume(tmp_path / "m.nii").affine, affine, atol=1e-5)


def test_slicer_segment_names_name_the_surfaces(tmp_path):
    labels = np.zeros((14, 14, 14), np.uint8)
    labels[3:7, 3:10, 3:10] = 1
    labels[8:12, 3:10, 3:10] = 4
    write_nrrd(
        tmp_path / "wrist.seg.nrrd",
        labels,
        oblique_affine(1.0),
        Segment0_Name="Scaphoid bone",
        Segment0_LabelValue="1",
        Segment0_Layer="0",
        Segment1_Name="lunate",
        Segment1_LabelValue="4",
        Segment1_Layer="0",
    )
    volume = read_label_volume(tmp_path / "wrist.seg.nrrd")
    assert volume.names == {1: "Scaphoid bone", 4: "lunate"}
    assert volume_stem(tmp_path / "wrist.seg.nrrd") == "wrist"
    surfaces = label_surfaces(volume, target_vertices=300)
    assert [(s.label, s.bone) for s in surfaces] == [(1, "Scaphoid_bone"), (4, "lunate")]


# -- surfaces -----------------------------------------------------------------------------------


def test_sphere_mask_gives_the_sphere(ball):
    labels, affine = ball
    [surface] = label_surfaces(LabelVolume(labels, affine, {}, "ball"), target_vertices=3000)
    mesh, R = surface.mesh, 10.0
    report = check_mesh(mesh)
    assert report.ok and report.closed and report.genus == 0 and report.n_components == 1
    assert report.min_angle_degrees > 10.0 and report.n_sliver_faces == 0  # measured 21.8 degrees
    centre = affine[:3, :3] @ (np.full(3, (labels.shape[0] - 1) / 2)) + affine[:3, 3]
    radii = np.linalg.norm(mesh.vertices - centre, axis=1)
    # Within half a voxel everywhere (a 0.5 mm voxel: 0.25 mm), and on average far closer.
    # Measured: largest 0.11 mm, mean +0.007 mm.
    assert np.abs(radii - R).max() < 0.25 and abs(radii.mean() - R) < 0.05
    assert surface_area(mesh) == pytest.approx(4 * np.pi * R**2, rel=0.01)  # measured +0.2%
    assert enclosed_volume(mesh) == pytest.approx(surface.row["label_volume"], rel=0.005)  # -0.19%
    # l = 1, 2: l(l+1)/R^2, three and five times; measured within 0.2% at 3000 vertices (the
    # voxel shape and the FEM error of a 3k-vertex sphere, ~0.1%, together).
    values = spectrum(mesh, 8).values * R**2
    np.testing.assert_allclose(values[:3], 2.0, rtol=0.005)
    np.testing.assert_allclose(values[3:8], 6.0, rtol=0.005)


def test_specks_cavities_and_the_image_border(tmp_path):
    labels = np.zeros((20, 20, 20), np.uint8)
    labels[:12, 2:18, 2:18] = 7  # touches the border i = 0: padded, not left open
    labels[4:8, 8:12, 8:12] = 0  # a cavity inside: filled
    labels[16:18, 16:18, 16:18] = 7  # a speck: dropped
    [surface] = label_surfaces(LabelVolume(labels, np.eye(4), {}, "box"), target_vertices=500)
    report = check_mesh(surface.mesh)
    assert report.ok and report.closed and report.n_components == 1
    assert any("1 specks dropped (8 voxels" in n for n in surface.notes), surface.notes
    assert any("64 voxels of cavities filled" in n for n in surface.notes), surface.notes
    assert surface.row["voxels"] == 12 * 16 * 16 and surface.row["components_dropped"] == 1
    assert surface.mesh.vertices[:, 0].min() < 0  # the surface closes beyond the image's first slice


def test_a_mask_too_coarse_for_the_target_is_noted():
    """A 1 mm mask of a small bone cannot give the 8000 vertices asked: the surface says how many it
    has and why (once: ~1,100 vertices under the "8000" default, without a word)."""
    labels = np.zeros((16, 16, 16), np.uint8)
    labels[3:13, 4:12, 4:11] = 2
    [surface] = label_surfaces(LabelVolume(labels, np.eye(4), {}, "coarse"))
    assert surface.mesh.n_vertices < 0.9 * DEFAULT_TARGET_VERTICES
    assert any(f"fewer than the {DEFAULT_TARGET_VERTICES} asked: voxels of 1 x 1 x 1 mm" in n for n in surface.notes)
    [fine] = label_surfaces(LabelVolume(labels, np.eye(4), {}, "coarse"), target_vertices=300)
    assert not any("fewer than" in n for n in fine.notes)  # reached: no note


def test_real_bone_mask_lands_on_the_bone(tmp_path, shared_meshes):
    """The MyoSim scaphoid voxelised at 0.25 mm (flipped axis, offset), written as NIfTI and
    meshed by the command line: the surface lies on the bone the mask was made from."""
    source = load_mesh(shared_meshes / "scaphoid.stl")
    bone = source.with_vertices(source.vertices * 1000.0)  # metres to mm
    labels, affine = voxelised(bone, 0.25)
    write_nifti(tmp_path / "case 7é.nii.gz", labels, affine)
    code = main(
        [
            "labels-to-mesh",
            str(tmp_path / "case 7é.nii.gz"),
            "--labels",
            "3=scaphoid",
            "-o",
            str(tmp_path / "out"),
            "-q",
        ]
    )
    assert code == 0
    mesh = load_mesh(tmp_path / "out" / "case 7é_scaphoid.vtp")
    # In the NIfTI's own world, RAS: the bone voxelised in LPS lies at (-x, -y, z) there.
    assert mesh.space == "RAS"
    bone = bone.with_vertices(bone.vertices * [-1.0, -1.0, 1.0])
    d2, _, _ = igl.point_mesh_squared_distance(mesh.vertices, bone.vertices, bone.faces)
    # Measured: mean 0.017 mm, largest 0.17 mm; half a voxel is 0.125 mm.
    assert np.sqrt(d2).mean() < 0.125 / 2
    assert surface_area(mesh) == pytest.approx(surface_area(bone), rel=0.02)  # measured -0.7%
    import pandas as pd

    row = pd.read_csv(tmp_path / "out" / "meshing.csv").iloc[0]
    # Quadric decimation stops within a few vertices of its target (here 8001 for 8000).
    assert row["vertices"] == mesh.n_vertices and abs(mesh.n_vertices - DEFAULT_TARGET_VERTICES) <= 8
    assert row["label"] == 3 and row["bone"] == "scaphoid"
    # The mask's volume against the bone's: partial volume, 0.03% here; the mesh's within 2%.
    assert row["label_volume"] == pytest.approx(enclosed_volume(bone), rel=0.01)
    assert row["mesh_volume"] == pytest.approx(row["label_volume"], rel=0.005)  # measured -0.1%
    assert row["smallest_angle"] > 2.0  # 3.8-11.6 degrees over the MyoSim bones; slivers are < 0.1
    spectrum(mesh, 30)  # solves at the default settings


def test_edge_length_sets_the_resolution(ball):
    labels, affine = ball
    [surface] = label_surfaces(LabelVolume(labels, affine, {}, "ball"), edge_length=1.5)
    edges = np.concatenate([surface.mesh.faces[:, [0, 1]], surface.mesh.faces[:, [1, 2]]])
    lengths = np.linalg.norm(np.diff(surface.mesh.vertices[edges], axis=1)[:, 0], axis=1)
    assert lengths.mean() == pytest.approx(1.5, rel=0.15)  # decimation keeps the count, not each edge


# -- hostile volumes and options ------------------------------------------------------------------


def test_label_maps():
    assert parse_label_map("2=trapezium, 3=scaphoid") == {2: "trapezium", 3: "scaphoid"}
    for bad, why in [
        ("2", "not LABEL=BONE"),
        ("x=lunate", "not LABEL=BONE"),
        ("0=lunate", "background"),
        ("2=a,2=b", "twice"),
        ("2=a,3=a", "two labels"),
        ("2=../x", "names files"),
        ("2=", "LABEL=BONE"),
    ]:
        with pytest.raises(ValueError, match=why):
            parse_label_map(bad)


def test_label_table(tmp_path):
    (tmp_path / "t.csv").write_text("label,bone\n2,trapezium\n5,hamate\n")
    assert read_label_table(tmp_path / "t.csv") == {2: "trapezium", 5: "hamate"}
    (tmp_path / "u.csv").write_text("value,name\n2,x\n")
    with pytest.raises(ValueError, match="needs columns 'label' and 'bone'"):
        read_label_table(tmp_path / "u.csv")


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "not a readable"),
        (b"\x00" * 100, "not a readable"),
        (gzip.compress(b"not a nifti", mtime=0), "not a readable"),
    ],
)
def test_damaged_nifti_is_one_sentence(tmp_path, content, message):
    (tmp_path / "bad.nii.gz").write_bytes(content)
    with pytest.raises(VolumeReadError, match=message) as info:
        read_label_volume(tmp_path / "bad.nii.gz")
    assert str(tmp_path / "bad.nii.gz") in str(info.value)


def test_truncated_volumes(tmp_path, ball):
    labels, affine = ball
    write_nifti(tmp_path / "t.nii.gz", labels, affine)
    data = (tmp_path / "t.nii.gz").read_bytes()
    (tmp_path / "t.nii.gz").write_bytes(data[: len(data) // 2])
    with pytest.raises(VolumeReadError, match="t.nii.gz"):
        read_label_volume(tmp_path / "t.nii.gz")
    write_mha(tmp_path / "t.mha", labels, affine)
    data = (tmp_path / "t.mha").read_bytes()
    (tmp_path / "t.mha").write_bytes(data[:-100])
    with pytest.raises(VolumeReadError, match="truncated"):
        read_label_volume(tmp_path / "t.mha")


def test_images_and_odd_geometry_are_refused(tmp_path, ball):
    labels, affine = ball
    write_nifti(tmp_path / "ct.nii", labels.astype(np.float32) * 0.37, affine)
    with pytest.raises(VolumeReadError, match="not integer labels"):
        read_label_volume(tmp_path / "ct.nii")
    write_nifti(tmp_path / "4d.nii", np.stack([labels, labels], axis=-1), affine)
    with pytest.raises(VolumeReadError, match="must be 3-D"):
        read_label_volume(tmp_path / "4d.nii")
    write_nrrd(tmp_path / "flat.nrrd", labels, np.diag([0.5, 0.5, 0.0, 1.0]))
    with pytest.raises(VolumeReadError, match="singular"):
        read_label_volume(tmp_path / "flat.nrrd")


def test_missing_and_tiny_labels(ball):
    labels, affine = ball
    volume = LabelVolume(labels, affine, {}, "ball.nii")
    with pytest.raises(MeshingError, match=r"ball.nii: label 5 not in the volume \(it holds 2\)"):
        label_surfaces(volume, {5: "lunate"})
    tiny = np.zeros((9, 9, 9), np.uint8)
    tiny[4, 4, 4] = 1
    with pytest.raises(MeshingError, match="1 voxels, too few"):
        label_surfaces(LabelVolume(tiny, np.eye(4), {}, "tiny"))
    with pytest.raises(MeshingError, match="holds no labels"):
        label_surfaces(LabelVolume(np.zeros((5, 5, 5), np.uint8), np.eye(4), {}, "empty"), {1: "x"})


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--labels", "2"], "not LABEL=BONE"),
        (["--target-vertices", "5"], "must be in [100, 2000000]"),
        (["--edge-length", "-1"], "must be in (0, 1000]"),
        (["--edge-length", "nan"], "must be in (0, 1000]"),
        (["--labels", "2=a", "--label-table", "t.csv"], "not allowed with argument"),
        (["--target-vertices", "500", "--edge-length", "1"], "not allowed with argument"),
        (["--format", "stl"], "invalid choice"),
    ],
)
def test_options_are_refused_before_any_work(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        main(["labels-to-mesh", str(tmp_path / "x.nii"), "-o", str(tmp_path / "out"), *argv])
    assert info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_usage_errors_of_inputs_and_outputs(tmp_path, capsys, ball):
    labels, affine = ball
    write_nifti(tmp_path / "a.nii", labels, affine)
    (tmp_path / "file").write_text("x")
    (tmp_path / "empty_dir").mkdir()
    for argv, message in [
        ([str(tmp_path / "a.nii"), "-o", str(tmp_path / "file")], "is a file; give a folder"),
        ([str(tmp_path / "empty_dir")], "no label volumes"),
        ([str(tmp_path / "file")], "not a label volume"),
        ([str(tmp_path / "a.nii"), "--label-table", str(tmp_path / "file")], "--label-table"),
    ]:
        with pytest.raises(SystemExit) as info:
            main(["labels-to-mesh", *argv] + ([] if "-o" in argv else ["-o", str(tmp_path / "out")]))
        assert info.value.code == 2 and message in capsys.readouterr().err, argv


def test_one_bad_image_keeps_the_others(tmp_path, capsys, ball):
    labels, affine = ball
    write_nifti(tmp_path / "a.nii", labels, affine)
    (tmp_path / "b.nii").write_bytes(b"garbage" * 50)
    out = tmp_path / "out"
    code = main(
        [
            "labels-to-mesh",
            str(tmp_path / "a.nii"),
            str(tmp_path / "b.nii"),
            "--target-vertices",
            "500",
            "--format",
            "ply",
            "-o",
            str(out),
            "-q",
        ]
    )
    assert code == 1
    err = capsys.readouterr()
    assert "b.nii: not a readable" in err.err and "1 failed (images or labels" in err.out
    assert (out / "a_label2.ply").is_file() and check_mesh(load_mesh(out / "a_label2.ply")).ok
    import pandas as pd

    assert list(pd.read_csv(out / "meshing.csv")["mesh"]) == ["a_label2.ply"]
    assert pd.read_csv(out / "meshing_failures.csv")["mesh"].str.endswith("b.nii").all()
    listed = sorted(p.name for p in out.iterdir() if p.name != ".carpalspec-labels-to-mesh.lock")
    assert listed == ["a_label2.ply", "meshing.csv", "meshing_failures.csv"]


# -- a study from a folder of label volumes ------------------------------------------------------


def write_wrist_volumes(folder, subjects, *, drop_lunate_of=None):
    """One NIfTI per subject and side: label 2 a scaphoid-like and label 5 a lunate-like
    phantom (each subject's own seed; group b 8% larger), 0.5 mm voxels."""
    from carpalspec.phantoms import bone_phantom

    folder.mkdir(parents=True, exist_ok=True)
    rows = ["subject,sex"]
    for i, subject in enumerate(subjects):
        group = "a" if i % 2 == 0 else "b"
        rows.append(f"{subject},{group}")
        scale = 1.0 if group == "a" else 1.08
        scaphoid = bone_phantom(10 + i, level=3, axes=(1.4, 0.7, 0.6), size=6.0 * scale)
        lunate = bone_phantom(20 + i, level=3, axes=(1.0, 0.9, 0.8), size=5.0 * scale)
        lunate = lunate.with_vertices(lunate.vertices + [18.0, 0.0, 0.0])
        both = (
            np.vstack([scaphoid.vertices, lunate.vertices]),
            np.vstack([scaphoid.faces, lunate.faces + scaphoid.n_vertices]),
        )
        from carpalspec import Mesh

        labels, affine = voxelised(Mesh(*both, "wrist"), 0.5)
        index = np.stack(np.meshgrid(*(np.arange(s) for s in labels.shape), indexing="ij"), -1)
        x = (index @ affine[:3, :3].T + affine[:3, 3])[..., 0]
        labels = np.where(labels > 0, np.where(x < 9.0, 2, 5), 0).astype(np.uint8)
        if subject == drop_lunate_of:
            labels[labels == 5] = 0
        write_nifti(folder / f"{subject}_R.nii.gz", labels, affine)
    (folder / "demographics.csv").write_text("\n".join(rows) + "\n")


def test_study_from_label_volumes(tmp_path, capsys):
    import pandas as pd

    data, out = tmp_path / "masks", tmp_path / "results"
    write_wrist_volumes(data, ["s1", "s2", "s3", "s4", "s5", "s6"], drop_lunate_of="s6")
    argv = [
        "study",
        "--folder",
        str(data),
        "--pattern",
        "{subject}_{side}.nii.gz",
        "--labels",
        "2=sca,5=lunate",
        "--demographics",
        str(data / "demographics.csv"),
        "--target-vertices",
        "1500",
        "--permutations",
        "50",
        "--classifier-permutations",
        "5",
        "-o",
        str(out),
    ]
    assert main(argv) == 1  # s6's lunate is missing: a failure, the rest computed
    err = capsys.readouterr().err
    assert "label volumes: meshed at 1500 vertices per bone" in err
    gps = pd.read_csv(out / "gps.csv")
    assert len(gps) == 11 and set(gps["bone"]) == {"scaphoid", "lunate"}
    assert sorted(gps["label"].unique()) == [2, 5]
    # The smallest phantoms' contours have fewer vertices than asked (1412-1432): kept as they are.
    assert gps["n_vertices"].between(1400, 1508).all() and (abs(gps["n_vertices"] - 1500) <= 8).sum() >= 6
    failures = pd.read_csv(out / "failures.csv")
    assert len(failures) == 1 and "label 5 (lunate) is not in the volume (it holds 2)" in failures["reason"][0]
    assert failures["subject"][0] == "s6"
    # Meshing is cached by the volume's bytes and the meshing parameters: a rerun meshes nothing.
    assert main(argv) == 1
    assert "11 from cache, 1 failed" in capsys.readouterr().err
    again = pd.read_csv(out / "gps.csv")
    pd.testing.assert_frame_equal(again, gps)
    # A new resolution is a new cache entry: different numbers.
    argv[argv.index("1500")] = "1200"
    assert main(argv + ["-q"]) == 1
    coarse = pd.read_csv(out / "gps.csv")
    assert (abs(coarse["n_vertices"] - 1200) <= 8).all()  # decimated, all of them
    assert not np.allclose(coarse["gps_1"], gps["gps_1"], rtol=1e-9)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--labels", "2=sca"], "name the bones of label volumes in --folder"),
        (["--folder", ".", "--pattern", "{subject}_{side}.nii.gz"], "has no {bone} field (or give --labels"),
        (["--folder", ".", "--pattern", "{subject}_{side}.nii.gz", "--labels", "2=femur"], "unknown bone 'femur'"),
        (["--folder", ".", "--pattern", "{subject}_{side}_{bone}.nii.gz", "--labels", "2=sca"], "drop {bone}"),
        (["--target-vertices", "50"], "must be in [100, 2000000]"),
    ],
)
def test_study_volume_options_are_refused(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        code = main(["study", *argv, "-o", str(tmp_path / "r")])
        raise SystemExit(code)
    assert info.value.code in (1, 2)
    assert message in capsys.readouterr().err


@pytest.mark.parametrize("suffix", [".nii.gz", ".mhd"])
def test_a_worker_sent_the_bytes_meshes_the_same(tmp_path, ball, suffix):
    """A worker that cannot see the files meshes from their bytes (a .mhd header and its .raw data
    file alike), and every message names the file the user gave, never the worker's private copy."""
    from carpalspec.volumes import volume_files
    from carpalspec.volumes.meshing import label_file_surface

    labels, affine = ball
    write_volume(tmp_path / f"b{suffix}", labels, affine)
    files = {p.name: p.read_bytes() for p in volume_files(tmp_path / f"b{suffix}")}
    assert len(files) == (2 if suffix == ".mhd" else 1)
    here = label_file_surface(tmp_path / f"b{suffix}", "2", "x", target_vertices=800).mesh
    elsewhere = tmp_path / "elsewhere" / f"b{suffix}"
    sent = label_file_surface(elsewhere, "2", "x", target_vertices=800, files=files)
    np.testing.assert_array_equal(sent.mesh.vertices, here.vertices)
    assert sent.row["image"] == str(elsewhere)
    assert sent.row["data_file"] == ("" if suffix == ".nii.gz" else str(tmp_path / "elsewhere" / "b.raw"))
    header = next(iter(files))
    with pytest.raises(VolumeReadError, match=rf"^{re.escape(str(elsewhere))}: ") as info:
        label_file_surface(elsewhere, "2", files={**files, header: files[header][:200]} if suffix == ".nii.gz"
                           else {header: files[header]})  # fmt: skip
    assert "/tmp" not in str(info.value).replace(str(tmp_path), "")  # the private copy is never named
    with pytest.raises(MeshingError, match="label 'two' is not an integer"):
        label_file_surface(tmp_path / f"b{suffix}", "two")


def test_mesh_cache_keys_did_not_change():
    """Label volumes brought meshing parameters into the cache key; a mesh file's key is the one
    earlier versions wrote, so existing caches stay valid."""
    import hashlib
    import json

    from carpalspec.study.batch import CACHE_VERSION, GpsParameters

    params = GpsParameters(k=12, tol=1e-7, repair=True, target_vertices=555)
    before = json.dumps(
        {
            "k": 12,
            "stiffness": "cotan",
            "mass": "full",
            "tol": 1e-7,
            "repair": True,
            "mirror": False,
            "cache_version": CACHE_VERSION,
        },
        sort_keys=True,
    )
    assert params.key(b"mesh bytes") == hashlib.sha256(before.encode() + b"\0" + b"mesh bytes").hexdigest()
    # For a label, the label and the resolution count.
    assert params.key(b"v", "2") != params.key(b"v", "3")
    assert params.key(b"v", "2") != GpsParameters(k=12, tol=1e-7, repair=True, target_vertices=556).key(b"v", "2")


def test_terminated_meshing_keeps_whole_files(tmp_path, ball):
    """SIGTERM in the middle of labels-to-mesh: exit 143, and every surface meshing.csv lists is
    on disk whole (the table is rewritten, atomically, after each surface)."""
    import signal
    import subprocess
    import sys

    labels, affine = ball
    for i in range(6):
        write_nifti(tmp_path / f"m{i}.nii", labels, affine)
    out = tmp_path / "out"
    argv = [
        sys.executable,
        "-m",
        "carpalspec.cli",
        "labels-to-mesh",
        *(str(tmp_path / f"m{i}.nii") for i in range(6)),
        "--target-vertices",
        "3000",
        "-o",
        str(out),
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    read_until(proc.stderr, lambda line: line.startswith("[1/6]"))  # the first image's surfaces are listed
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 143
    assert "carpalspec: terminated; tables written so far are complete" in proc.stderr.read()
    import pandas as pd

    listed = pd.read_csv(out / "meshing.csv")["mesh"].tolist()
    assert 1 <= len(listed) < 6
    for name in listed:
        assert check_mesh(load_mesh(out / name)).closed
    # The folder says its run stopped before its end; a surface written in the instant before its row
    # may be there unlisted, whole; nothing else.
    assert (out / "meshing.incomplete.json").is_file()
    known = listed + ["meshing.csv", "meshing.incomplete.json"]
    extra = [p for p in out.iterdir() if p.name not in known and not p.name.startswith(".")]
    assert len(extra) <= 1 and all(check_mesh(load_mesh(p)).closed for p in extra)


def test_touching_labels_say_how_far_their_surfaces_cross(tmp_path, capsys):
    """Two half-balls whose voxels touch across a flat plane (two bones in one joint) and a third,
    separate ball: each label is blurred and contoured alone, so the touching pair's surfaces cross
    where they meet (measured 0.125 mm each way at 0.5 mm voxels, a quarter voxel); each row of
    meshing.csv says how deep and into which bone, the separate one says none, and labels-to-mesh
    writes the same."""
    n, voxel = 48, 0.5
    i, j, k = np.meshgrid(*(np.arange(n),) * 3, indexing="ij")
    ball = (i - 20) ** 2 + (j - 20) ** 2 + (k - 20) ** 2 <= 12**2
    labels = np.zeros((n, n, n), np.uint8)
    labels[ball & (i < 20)] = 1
    labels[ball & (i >= 20)] = 2
    labels[(i - 40) ** 2 + (j - 40) ** 2 + (k - 40) ** 2 <= 5**2] = 3
    affine = oblique_affine(voxel)
    volume = LabelVolume(labels, affine, {}, "joint")
    surfaces = {s.bone: s for s in label_surfaces(volume, {1: "lunate", 2: "scaphoid", 3: "pisiform"})}
    for bone, other in (("lunate", "scaphoid"), ("scaphoid", "lunate")):
        row = surfaces[bone].row
        # The crossing is real: the vertices inside the other surface, as deep as said.
        V, W, G = surfaces[bone].mesh.vertices, surfaces[other].mesh.vertices, surfaces[other].mesh.faces
        inside = igl.fast_winding_number(W, G, V) > 0.5
        depth = np.sqrt(igl.point_mesh_squared_distance(V[inside], W, G)[0]).max()
        assert row["overlap_depth"] == pytest.approx(depth, rel=1e-12) and 0 < depth < voxel
        assert row["overlap_with"] == f"{other} {depth:.3g} mm" and f"into {other} where" in row["notes"]
    assert surfaces["pisiform"].row["overlap_depth"] == 0.0 and surfaces["pisiform"].row["overlap_with"] == ""
    write_nifti(tmp_path / "joint.nii.gz", labels, affine)
    out = tmp_path / "meshes"
    assert main(["labels-to-mesh", str(tmp_path / "joint.nii.gz"), "--labels", "1=lunate,2=scaphoid,3=pisiform",
                 "-o", str(out), "-q"]) == 0  # fmt: skip
    import pandas as pd

    table = pd.read_csv(out / "meshing.csv", keep_default_na=False).set_index("bone")
    for bone in surfaces:
        # 1e-9: the CSV's printed digits (the same surfaces, meshed again by the command)
        assert table.loc[bone, "overlap_depth"] == pytest.approx(surfaces[bone].row["overlap_depth"], rel=1e-9)
        assert table.loc[bone, "overlap_with"] == surfaces[bone].row["overlap_with"]
    assert "reaches" in capsys.readouterr().err


def test_volumes_in_memory_mesh_as_their_files(tmp_path, ball):
    """``label_surfaces`` takes what a user holds: a nibabel image, ``(labels, affine)`` with
    nibabel's RAS affine, or ``(labels, affine, "LPS")``; each gives the surface its file gives,
    vertex for vertex, in the same frame (NIfTI: RAS; an LPS affine: LPS). Anything else is one
    sentence naming what it got."""
    import nibabel

    from carpalspec.volumes.read import as_label_volume

    labels, affine = ball  # LPS
    write_nifti(tmp_path / "b.nii.gz", labels, affine)
    write_mha(tmp_path / "b.mha", labels, affine)
    from_file = label_surfaces(tmp_path / "b.nii.gz", {2: "ball"}, target_vertices=600)[0]
    image = nibabel.load(str(tmp_path / "b.nii.gz"))
    for held in (image, (np.asarray(image.dataobj), image.affine)):
        surface = label_surfaces(held, {2: "ball"}, target_vertices=600)[0]
        assert surface.space == from_file.space == "RAS"
        np.testing.assert_array_equal(surface.mesh.vertices, from_file.mesh.vertices)
    lps = label_surfaces((labels, affine, "LPS"), {2: "ball"}, target_vertices=600)[0]
    mha = label_surfaces(tmp_path / "b.mha", {2: "ball"}, target_vertices=600)[0]
    assert lps.space == mha.space == "LPS"
    np.testing.assert_array_equal(lps.mesh.vertices, mha.mesh.vertices)
    with pytest.raises(TypeError, match=r"a nibabel image or \(labels, affine\[, frame\]\), not list"):
        label_surfaces([labels, affine])
    with pytest.raises(ValueError, match="must be 'RAS' or 'LPS', got 'xyz'"):
        as_label_volume((labels, affine, "xyz"))
    with pytest.raises(VolumeReadError, match=r"\(labels, affine\): voxel values are not integer labels"):
        as_label_volume((labels + 0.5, affine))
    with pytest.raises(VolumeReadError, match=r"\(labels, affine\): a label volume must be 3-D"):
        as_label_volume((labels[0], affine))
