"""labels-to-mesh on what real folders hold (issue #24): one stem in two folders, a label that is not
there, a second run into the same folder. Each asserts the exit code, the message and what is kept."""

import numpy as np
import pandas as pd
from conftest import oblique_affine, write_volume

from carpalspec._files import folder_lock
from carpalspec.cli import main
from carpalspec.cli.labels_to_mesh import LOCK_NAME


def two_balls(path, radii=(4.0, 3.0)):
    """Labels 2 and 3, balls of these radii [mm], at 0.5 mm in the format ``path``'s suffix names."""
    grid = np.indices((40, 24, 24)).transpose(1, 2, 3, 0) * 0.5
    labels = np.zeros((40, 24, 24), dtype=np.int16)
    labels[np.linalg.norm(grid - (5.5, 5.75, 5.75), axis=-1) < radii[0]] = 2
    labels[np.linalg.norm(grid - (14.0, 5.75, 5.75), axis=-1) < radii[1]] = 3
    path.parent.mkdir(parents=True, exist_ok=True)
    write_volume(path, labels, oblique_affine(0.5))
    return path


def meshed(out):
    return sorted(p.name for p in out.iterdir() if p.suffix == ".ply")


def test_one_stem_in_two_folders_gives_two_files(tmp_path, capsys):
    a, b = two_balls(tmp_path / "a" / "wrist.nii.gz"), two_balls(tmp_path / "b" / "wrist.nii.gz", (3.5, 2.5))
    out = tmp_path / "out"
    argv = [str(a), str(b), "--labels", "2=scaphoid", "--target-vertices", "400", "--format", "ply", "-q"]
    assert main(["labels-to-mesh", *argv, "-o", str(out)]) == 0
    table = pd.read_csv(out / "meshing.csv")
    assert meshed(out) == ["wrist_scaphoid-2.ply", "wrist_scaphoid.ply"]  # once: one file for both
    assert sorted(table["mesh"]) == meshed(out) and len(set(table["image"])) == 2


def test_a_missing_label_costs_only_itself(tmp_path, capsys):
    image = two_balls(tmp_path / "m.nii.gz")
    out = tmp_path / "out"
    argv = [str(image), "--labels", "2=scaphoid,7=lunate", "--target-vertices", "400", "--format", "ply", "-q"]
    assert main(["labels-to-mesh", *argv, "-o", str(out)]) == 1
    assert "label 7 (lunate) is not in the volume (it holds 2, 3)" in capsys.readouterr().err
    assert meshed(out) == ["m_scaphoid.ply"]  # once: the whole image failed, its good bone too
    failures = pd.read_csv(out / "meshing_failures.csv")
    assert len(failures) == 1 and failures["mesh"][0].endswith("[lunate]")


def test_a_second_run_into_the_same_folder_is_refused(tmp_path, capsys):
    image = two_balls(tmp_path / "m.nii.gz")
    out = tmp_path / "out"
    with folder_lock(out, LOCK_NAME, "labels-to-mesh run"):
        code = main(["labels-to-mesh", str(image), "--target-vertices", "400", "-o", str(out), "-q"])
    assert code == 1 and "another carpalspec labels-to-mesh run is writing here" in capsys.readouterr().err
    assert [p.name for p in out.iterdir()] == [LOCK_NAME]  # nothing written


def test_an_image_with_no_label_says_so_and_claims_no_table(tmp_path, capsys):
    """Once: 'wrote ... meshing.csv' and none written."""
    from conftest import write_nifti

    write_nifti(tmp_path / "empty.nii.gz", np.zeros((8, 8, 8), dtype=np.int16), oblique_affine(1.0))
    out = tmp_path / "out"
    assert main(["labels-to-mesh", str(tmp_path / "empty.nii.gz"), "-o", str(out), "-q"]) == 1
    captured = capsys.readouterr()
    assert "the volume holds no label (every voxel is 0)" in captured.err
    assert "wrote no surface" in captured.out and not (out / "meshing.csv").exists()
    assert (out / "meshing_failures.csv").is_file()


def test_a_detached_data_file_is_named_in_the_table(tmp_path, capsys):
    """A .mhd header with its voxels in a .raw beside it: meshed, and meshing.csv names the data file
    (the bytes the surface came from), not only the header."""
    image = two_balls(tmp_path / "m.mhd")
    out = tmp_path / "out"
    argv = [str(image), "--labels", "2=scaphoid", "--target-vertices", "400", "--format", "ply", "-q"]
    assert main(["labels-to-mesh", *argv, "-o", str(out)]) == 0
    table = pd.read_csv(out / "meshing.csv")
    assert list(table["data_file"]) == [str(tmp_path / "m.raw")] and meshed(out) == ["m_scaphoid.ply"]
