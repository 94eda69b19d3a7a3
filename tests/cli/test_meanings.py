"""Inputs that mean something else, and names that collide (issue #38): each input table is read by
its schema, each file name is unique across the run. Every case asserts the exit code, the message
and what is kept."""

import shutil

import numpy as np
import pandas as pd
import pytest
from conftest import oblique_affine, write_volume
from conftest import run_cli as run

from carpalspec import CarpalspecError, read_study, save_mesh
from carpalspec.phantoms import bone_phantom
from carpalspec.study.batch import GpsParameters, MeshGps
from carpalspec.study.cache import read_entry, write_entry
from carpalspec.study.gps_table import read_gps_table

STUDY = ["-k", "5", "--coordinates", "3", "--permutations", "50", "--classifier-permutations", "5", "--jobs", "1"]
STUDY += ["--no-figures", "--no-cache", "-q"]


def manifest(folder, **extra):
    """Six small phantoms in two groups, with ``extra`` columns on every row."""
    rows = []
    for i, group in enumerate("aaabbb"):
        path = folder / "m" / f"{group}{i}.stl"
        save_mesh(path, bone_phantom(i + 1, level=1))
        rows.append({"path": str(path), "subject": f"s{i}", "group": group, "side": "right", "bone": "lunate", **extra})
    return rows


def test_a_column_carpalspec_computes_is_never_taken_from_a_manifest(tmp_path, capsys):
    """A manifest's gps_7 (a gps.csv of an earlier run used as a manifest, a column of that name) is
    dropped with a note; the tables hold this run's coordinates only (once: a traceback, and a larger
    k's columns carried into Table 1)."""
    pd.DataFrame(manifest(tmp_path, gps_7=999.0, lambda_2=-1.0, area=5.0)).to_csv(tmp_path / "m.csv", index=False)
    code, _, err = run(["study", "--manifest", tmp_path / "m.csv", *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 0, err
    assert "ignored the columns that carpalspec computes (gps_7, lambda_2, area)" in err
    gps = pd.read_csv(tmp_path / "r" / "gps.csv")
    assert [c for c in gps if c.startswith("gps_") and not c.startswith("gps_raw")] == [f"gps_{i}" for i in range(1, 6)]
    assert (gps["area"] != 5.0).all() and (gps["lambda_2"] > 0).all()


def test_one_column_named_twice_in_another_case_is_refused(tmp_path, capsys):
    rows = manifest(tmp_path)
    table = pd.DataFrame(rows).assign(Group=[r["group"].upper() for r in rows])
    table.to_csv(tmp_path / "m.csv", index=False)
    code, _, err = run(["study", "--manifest", tmp_path / "m.csv", *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 1 and "the columns 'group', 'Group' are one name in another case or spacing; keep one" in err
    assert not (tmp_path / "r" / "gps.csv").exists()  # refused before any spectrum


def test_demographics_never_replace_a_meshs_own_side(tmp_path, capsys):
    for subject in ("S1", "S2"):
        save_mesh(tmp_path / "db" / f"{subject}_R_lunate.stl", bone_phantom(int(subject[1]), level=1))
    pd.DataFrame({"subject": ["S1", "S2"], "sex": ["f", "m"], "side": ["left", "left"]}).to_csv(
        tmp_path / "people.csv", index=False
    )
    argv = ["study", "--folder", tmp_path / "db", "--pattern", "{subject}_{side}_{bone}.stl"]
    code, _, err = run([*argv, "--demographics", tmp_path / "people.csv", *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 1 and "the column side would replace the meshes' own; rename it" in err


@pytest.mark.parametrize(
    "edit, said",
    [
        (lambda t: t.assign(gps_5=t["gps_3"]), "gps_5 without gps_4: the coordinates must be gps_1 .. gps_k"),
        (lambda t: t.assign(side="RIGHT"), None),  # a spelling of right, counted as right
        (lambda t: pd.concat([t, t.iloc[:1]]), "lines 2, 14 are one subject's side and bone twice; keep one"),
        (lambda t: t.assign(bone="femur"), "line 2, column bone: unknown bone 'femur'"),
    ],
    ids=["gap", "RIGHT", "duplicate", "bone"],
)
def test_a_gps_table_is_read_by_its_schema(edit, said, tmp_path):
    rng = np.random.default_rng(0)
    rows = [{"subject": f"{g}{i}", "group": g, "side": "right", "bone": "lunate",
             **{f"gps_{j}": 0.1 + 0.01 * rng.standard_normal() for j in (1, 2, 3)}}
            for g in "fm" for i in range(6)]  # fmt: skip
    edit(pd.DataFrame(rows)).to_csv(tmp_path / "gps.csv", index=False)
    if said is None:
        table, synthetic = read_gps_table(tmp_path / "gps.csv")
        assert set(table["side"]) == {"right"} and len(table) == 12 and not synthetic
        return
    with pytest.raises(ValueError, match=said.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        read_gps_table(tmp_path / "gps.csv")


def test_power_counts_a_side_written_in_capitals(tmp_path, capsys):
    """side RIGHT in the table and R on the command line are the right side (once: every row dropped)."""
    rng = np.random.default_rng(1)
    rows = [{"subject": f"{g}{i}", "group": g, "side": "RIGHT", "bone": "Lunate",
             **{f"gps_{j}": 0.1 + 0.01 * rng.standard_normal() + (0.01 if g == "m" and j == 1 else 0)
                for j in (1, 2, 3)}} for g in "fm" for i in range(6)]  # fmt: skip
    pd.DataFrame(rows).to_csv(tmp_path / "gps.csv", index=False)
    argv = ["power", tmp_path / "gps.csv", "--bone", "lun", "--side", "R", "--coordinates", "3", "--sizes", "5"]
    code, out, err = run([*argv, "--simulations", "20", "-q", "-o", tmp_path / "p"], capsys)
    assert code == 0, err
    assert set(pd.read_csv(tmp_path / "p" / "power.csv")["n_per_group"]) == {5, 6}  # the table's 6 per group


def test_a_noise_table_of_infinities_is_refused(tmp_path, capsys):
    pd.DataFrame({"mesh": ["w [lunate]"], "perturbation": ["dilate"], "level": [1], "rel_err_1": [np.inf]}).to_csv(
        tmp_path / "noise.csv", index=False
    )
    code, _, err = run(["study", "--segmentation-noise", tmp_path / "noise.csv", "-o", tmp_path / "r"], capsys)
    assert code == 2 and "line 2, column rel_err_1: inf is not a relative error (a finite number >= 0)" in err
    assert not (tmp_path / "r").exists()


# -- the cache: an entry is this mesh's, of full precision ---------------------------------------


def _entry(tmp_path, name="a" * 64):
    result = MeshGps(0, {"path": "m.stl"}, np.linspace(0.1, 0.6, 6), 12.5, 642, backend="dense")
    entry = tmp_path / f"{name}.npz"
    write_entry(entry, result, GpsParameters(k=6))
    return entry


def test_a_cache_entry_copied_under_another_name_is_refused(tmp_path):
    entry = _entry(tmp_path)
    assert read_entry(entry, 6)[0] is not None
    copy = tmp_path / f"{'b' * 64}.npz"
    shutil.copyfile(entry, copy)  # another mesh's result, filed under this one's key
    hit, problem = read_entry(copy, 6)
    assert hit is None and "is another entry's, filed under this name; recomputed" in problem


def test_a_cache_entry_of_float16_eigenvalues_is_refused(tmp_path):
    entry = tmp_path / "e.npz"
    np.savez(entry, eigenvalues=np.linspace(0.1, 0.6, 6).astype(np.float16), area=12.5, n_vertices=642, key="e")
    hit, problem = read_entry(entry, 6)
    assert hit is None and "holds no valid result" in problem
    np.savez(entry, eigenvalues=np.linspace(0.1, 0.6, 6), area=12.5, n_vertices=642)  # an older carpalspec's
    hit, problem = read_entry(entry, 6)
    assert hit is None and "records no key (an older carpalspec wrote it)" in problem


# -- names unique across the run --------------------------------------------------------------------


def _labels(path):
    labels = np.zeros((24, 20, 20), dtype=np.int16)
    grid = np.indices(labels.shape).transpose(1, 2, 3, 0) * 0.5
    labels[np.linalg.norm(grid - (5.5, 5.0, 5.0), axis=-1) < 3.5] = 2
    labels[np.linalg.norm(grid - (5.5, 5.0, 5.0), axis=-1) < 1.5] = 3
    path.parent.mkdir(parents=True, exist_ok=True)
    write_volume(path, labels, oblique_affine(0.5))


def test_an_image_and_a_label_that_make_one_name_keep_both_surfaces(tmp_path, capsys):
    """w.nii label a_b and w_a.nii label b are both w_a_b: two files, each row naming its own (once:
    one surface overwrote the other, exit 0)."""
    _labels(tmp_path / "v" / "w.nii.gz")
    _labels(tmp_path / "v" / "w_a.nii.gz")
    (tmp_path / "labels.csv").write_text("label,bone\n2,a_b\n3,b\n")
    argv = ["labels-to-mesh", tmp_path / "v" / "w.nii.gz", tmp_path / "v" / "w_a.nii.gz", "--label-table"]
    code, _, err = run([*argv, tmp_path / "labels.csv", "--target-vertices", "200", "-q", "-o", tmp_path / "o"], capsys)
    assert code == 0, err
    table = pd.read_csv(tmp_path / "o" / "meshing.csv")
    assert len(table) == 4 and table["mesh"].is_unique
    assert sorted(p.name for p in (tmp_path / "o").glob("*.vtp")) == sorted(table["mesh"])
    both = table[table["mesh"].str.startswith("w_a_b")]
    assert sorted(zip(both["image"].map(lambda p: p.split("/")[-1]), both["bone"])) == [
        ("w.nii.gz", "a_b"),
        ("w_a.nii.gz", "b"),
    ]


def test_one_stem_in_two_formats_keeps_both_vtp_files(tmp_path, capsys):
    save_mesh(tmp_path / "sca.stl", bone_phantom(1, level=1))
    save_mesh(tmp_path / "sca.ply", bone_phantom(2, level=1))
    argv = ["gps", tmp_path / "sca.stl", tmp_path / "sca.ply", "-k", "5", "-q", "-o", tmp_path / "g.csv"]
    code, _, err = run([*argv, "--write-vtp", tmp_path / "vtp"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "vtp").iterdir()) == ["sca-2.vtp", "sca.vtp"]


def test_a_mesh_and_a_volume_of_one_name_keep_both_figures(tmp_path, capsys):
    save_mesh(tmp_path / "w_lunate.stl", bone_phantom(1, level=2))
    _labels(tmp_path / "w.nii.gz")
    argv = ["robustness", tmp_path / "w_lunate.stl", "--segmentation", tmp_path / "w.nii.gz", "--labels", "2=lunate"]
    argv += ["--perturbations", "dilate", "--target-vertices", "200", "-k", "5", "--reductions", "0.5", "-q"]
    code, _, err = run([*argv, "-o", tmp_path / "o"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "o").glob("*.png")) == [
        "w_lunate_robustness-2.png",
        "w_lunate_robustness.png",
    ]


# -- what an earlier run left -------------------------------------------------------------------------


def test_a_clean_rerun_leaves_no_failure_table_of_the_last(tmp_path, capsys):
    save_mesh(tmp_path / "good.stl", bone_phantom(1, level=1))
    (tmp_path / "bad.stl").write_bytes(b"not a mesh")
    argv = ["gps", "-k", "5", "-q", "-o", tmp_path / "gps.csv"]
    assert run([*argv, tmp_path / "good.stl", tmp_path / "bad.stl"], capsys)[0] == 1
    assert (tmp_path / "gps_failures.csv").is_file()
    assert run([*argv, tmp_path / "good.stl"], capsys)[0] == 0
    assert not (tmp_path / "gps_failures.csv").exists()  # once: it survived, naming a mesh not in this run


def test_a_study_that_stopped_is_said_by_read_study_and_the_next_run(tmp_path, capsys):
    pd.DataFrame(manifest(tmp_path)).to_csv(tmp_path / "m.csv", index=False)
    argv = ["study", "--manifest", tmp_path / "m.csv", *STUDY, "-o", tmp_path / "r"]
    assert run(argv, capsys)[0] == 0
    assert read_study(tmp_path / "r").record["n_meshes"] == 6
    (tmp_path / "r" / "study.incomplete.json").write_text("{}")  # as a run killed half-way leaves it
    with pytest.raises(CarpalspecError, match="stopped before its end"):
        read_study(tmp_path / "r")
    code, _, err = run(argv, capsys)
    assert code == 0 and "holds a study that stopped before its end: its files are replaced" in err
    assert (
        read_study(tmp_path / "r")
        .record["notes"][0]
        .endswith("held a study that had stopped before its end; its files are replaced")
    )


# -- the API gets the same checks and sentences ----------------------------------------------------


@pytest.mark.parametrize("vertices", [np.zeros((4, 3), dtype=complex), np.full((4, 3), "1.0")], ids=["complex", "text"])
def test_a_mesh_of_vertices_that_are_not_real_numbers_is_refused(vertices):
    """Once: complex vertices gave a warning, then numbers of the real part."""
    from carpalspec import Mesh, spectrum

    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    with pytest.raises(TypeError, match="vertices must be real numbers"):
        spectrum((vertices, faces), 2)
    with pytest.raises(TypeError, match="vertices must be real numbers"):
        Mesh(vertices, faces)


@pytest.mark.parametrize(
    "text, said",
    [
        ("mesh,area\na,1.0\n", "eigenvalues of shape (1, 0)"),  # once: a signature of no eigenvalues
        ("mesh,area,lambda_1,lambda_2\na,nan,1,2\n", "row 1 (a) holds no spectrum"),
        ("mesh,area,lambda_1,lambda_2\na,1.0,2,1\n", "row 1 (a) holds no spectrum"),
        ("mesh,area,lambda_1,lambda_2\na,1.0,1,2\nb,1.0\n", "not a signature table (TypeError"),  # once: a traceback
    ],
    ids=["empty", "nan-area", "descending", "short-row"],
)
def test_load_signatures_refuses_what_is_no_signature(text, said, tmp_path):
    from carpalspec import load_signatures

    (tmp_path / "s.csv").write_text(text)
    with pytest.raises(ValueError, match=said.replace("(", r"\(").replace(")", r"\)")):
        load_signatures(tmp_path / "s.csv")


def test_read_study_refuses_a_tampered_folder_with_a_sentence(tmp_path, capsys):
    import os

    pd.DataFrame(manifest(tmp_path)).to_csv(tmp_path / "m.csv", index=False)
    assert run(["study", "--manifest", tmp_path / "m.csv", *STUDY, "-o", tmp_path / "r"], capsys)[0] == 0
    folder = tmp_path / "r"
    (folder / "study.json").write_text("[1, 2]")
    with pytest.raises(CarpalspecError, match="not a study record .a JSON list, not an object"):
        read_study(folder)
    (folder / "study.json").write_text("{}")
    matrix = folder / "distance_matrices" / "lunate_right.csv"
    matrix.write_text(matrix.read_text().replace("subject,", "subject,x", 1))
    with pytest.raises(CarpalspecError, match="not a distance matrix"):
        read_study(folder)
    matrix.unlink()
    (folder / "atlas.csv").unlink()
    os.mkfifo(folder / "atlas.csv")  # would block a reader for ever
    with pytest.raises(CarpalspecError, match="atlas.csv: not a table of a study .the table .* is a FIFO"):
        read_study(folder)


def test_public_entry_points_say_what_they_take():
    from carpalspec import gps_signature, run_study
    from carpalspec.phantoms import icosphere

    with pytest.raises(TypeError, match="run_study takes a Cohort .* not a str"):
        run_study("folder", "out")  # once: AttributeError
    with pytest.raises(TypeError, match="gps_signature takes a Spectrum .* not a Mesh"):
        gps_signature(icosphere(1))  # once: AttributeError


def test_a_labels_to_mesh_run_that_stopped_is_said_by_the_next(tmp_path, capsys):
    _labels(tmp_path / "w.nii.gz")
    argv = ["labels-to-mesh", tmp_path / "w.nii.gz", "--labels", "2=lunate", "--target-vertices", "200", "-q"]
    assert run([*argv, "-o", tmp_path / "o"], capsys)[0] == 0
    assert not (tmp_path / "o" / "meshing.incomplete.json").exists()  # a finished run leaves no mark
    (tmp_path / "o" / "meshing.incomplete.json").write_text("{}")  # as a run killed half-way leaves it
    code, _, err = run([*argv, "-o", tmp_path / "o"], capsys)
    assert code == 0 and "holds a labels-to-mesh run that stopped before its end" in err
    assert not (tmp_path / "o" / "meshing.incomplete.json").exists()
    assert list(pd.read_csv(tmp_path / "o" / "meshing.csv")["mesh"]) == ["w_lunate.vtp"]
