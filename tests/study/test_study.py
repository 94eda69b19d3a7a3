"""The population study end to end: batch, cache, failures, ragged cohorts, interrupts, outputs."""

import csv
import shutil

import numpy as np
import pytest

from carpalspec import spectrum
from carpalspec.cli import main
from carpalspec.phantoms import phantom_bone, phantom_subjects, write_phantom_cohort
from carpalspec.stats import hotelling_t2, permutation_test
from carpalspec.study.analysis import StudyOptions
from carpalspec.study.batch import GpsParameters, iter_gps, mirrored
from carpalspec.study.cohort import cohort_from_manifest
from carpalspec.study.run import run_study
from carpalspec.tables import gps_matrix

QUICK = StudyOptions(n_coordinates=3, n_permutations=200, classifier_permutations=20)


def read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def cohort_dir(tmp_path_factory):
    """4 + 4 synthetic subjects, two bones, both sides, 162-vertex meshes: 32 meshes, seconds to run."""
    folder = tmp_path_factory.mktemp("cohort")
    write_phantom_cohort(folder, n_per_group=4, bones=("lunate", "scaphoid"), level=2)
    return folder


def manifest_with(cohort_dir, tmp_path, extra_rows=(), drop=lambda row: False):
    rows = [r for r in read(cohort_dir / "manifest.csv") if not drop(r)]
    for r in rows:
        r["path"] = str(cohort_dir / r["path"])
    rows += list(extra_rows)
    path = tmp_path / "manifest.csv"
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return cohort_from_manifest(path)


def test_study_writes_every_output(cohort_dir, tmp_path):
    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")
    result = run_study(cohort, tmp_path, options=QUICK, cache_dir=tmp_path / "cache", synthetic=True)
    assert result.n_meshes == 32 and result.n_failed == 0
    for name in (
        "gps.csv",
        "failures.csv",
        "table1.csv",
        "table1.md",
        "figure4.png",
        "effect_sizes.csv",
        "left_right.csv",
        "left_right_summary.csv",
        "atlas.csv",
        "atlas_distances.csv",
        "embedding.png",
        "report.md",
        "report.html",
        "study.json",
        "cohort.png",
        "p_curves.png",
        "weyl.png",
        "effect_sizes.png",
        "atlas_scores.png",
        "distance_matrices.png",
        "distance_matrices/lunate_right.csv",
    ):
        assert (tmp_path / name).is_file(), name
    gps = read(tmp_path / "gps.csv")
    assert len(gps) == 32 and {
        "path",
        "subject",
        "group",
        "side",
        "bone",
        "age",
        "n_vertices",
        "area",
        "lambda_30",
        "gps_30",
        "gps_raw_30",
    } <= set(gps[0])
    table1 = read(tmp_path / "table1.csv")
    assert [(r["bone"], r["side"]) for r in table1] == [
        ("lunate", "right"),
        ("lunate", "left"),
        ("scaphoid", "right"),
        ("scaphoid", "left"),
    ]
    # The table holds what the statistics functions give on the GPS table it wrote.
    cell = [r for r in gps if r["bone"] == "scaphoid" and r["side"] == "left"]
    X = gps_matrix([r for r in cell if r["group"] == "female"], "gps", 3)
    Y = gps_matrix([r for r in cell if r["group"] == "male"], "gps", 3)
    row = table1[3]
    assert float(row["manova_p"]) == hotelling_t2(X, Y).p_value
    assert float(row["permutation_p"]) == permutation_test(X, Y).p_value
    assert (row["n"], row["n_female"], row["n_male"], row["groups"]) == ("8", "4", "4", "female vs male")
    assert len(read(tmp_path / "left_right_summary.csv")) == 2 * 3  # 2 bones x (female, male, all)
    assert len(read(tmp_path / "left_right.csv")) == 2 * 3 * 30
    assert "SYNTHETIC DATA" in (tmp_path / "report.md").read_text()
    assert (tmp_path / "figure4.png").stat().st_size > 10_000
    markdown = (tmp_path / "table1.md").read_text()
    assert "| lunate | " in markdown and "Right MANOVA" in markdown


def test_untestable_cells_say_why(cohort_dir, tmp_path):
    """Ragged cohorts: 17 coordinates for 8 subjects, 1 vs 2 subjects, one group, one side."""

    def drop(r):
        return (r["bone"] == "lunate" and r["side"] == "right" and r["subject"] not in ("S01", "S05", "S06")) or (
            r["bone"] == "scaphoid" and r["side"] == "right" and r["group"] == "male"
        )

    cohort = manifest_with(cohort_dir, tmp_path, drop=drop)
    run_study(cohort, tmp_path / "out", options=StudyOptions(classifier_permutations=10), figures=False)
    table1 = {(r["bone"], r["side"]): r for r in read(tmp_path / "out" / "table1.csv")}
    assert (table1[("lunate", "right")]["n_female"], table1[("lunate", "right")]["n_male"]) == ("1", "2")
    assert "n = 1 vs 2" in table1[("lunate", "right")]["reason"] and table1[("lunate", "right")]["manova_p"] == ""
    assert table1[("scaphoid", "right")]["reason"] == "only one group (female) present"  # once, not per GPS kind
    assert table1[("scaphoid", "right")]["permutation_p"] == ""
    assert "17 coordinates need more than 18 subjects, have 8" in table1[("lunate", "left")]["reason"]
    assert table1[("lunate", "left")]["permutation_p"] != ""  # the permutation test has no such limit
    summary = {(r["bone"], r["group"]): r for r in read(tmp_path / "out" / "left_right_summary.csv")}
    assert summary[("scaphoid", "male")]["n_pairs"] == "0" and summary[("scaphoid", "male")]["signed_rank_min_p"] == ""
    assert "0 pairs" in summary[("scaphoid", "male")]["reason"]
    assert "n/a" in (tmp_path / "out" / "table1.md").read_text()


def test_failures_are_kept_apart_and_the_cache_is_used(cohort_dir, tmp_path):
    (tmp_path / "garbage.stl").write_bytes(b"\x00\x01 not a mesh at all" * 10)
    shutil.copy(cohort_dir / "S01_right_lunate.vtp", tmp_path / "copy.vtp")
    extra = [
        {
            "path": str(tmp_path / "garbage.stl"),
            "subject": "S09",
            "group": "male",
            "side": "right",
            "bone": "lunate",
            "age": "30",
            "synthetic": "yes",
        },
        {
            "path": str(tmp_path / "copy.vtp"),
            "subject": "S10",
            "group": "male",
            "side": "right",
            "bone": "lunate",
            "age": "30",
            "synthetic": "yes",
        },
    ]
    cohort = manifest_with(cohort_dir, tmp_path, extra)
    cache = tmp_path / "cache"
    seen = []
    result = run_study(
        cohort, tmp_path / "a", options=QUICK, cache_dir=cache, on_mesh=lambda done, total, r: seen.append(r)
    )
    assert result.n_failed == 1
    failures = read(tmp_path / "a" / "failures.csv")
    assert len(failures) == 1 and "garbage.stl" in failures[0]["reason"] and failures[0]["subject"] == "S09"
    assert len(read(tmp_path / "a" / "gps.csv")) == 33
    # The copy has the same bytes as S01's right lunate: one computation, one cache entry.
    assert sum(r.cached for r in seen) == 1 and len(list(cache.rglob("*.npz"))) == 32
    seen.clear()
    run_study(
        cohort, tmp_path / "b", options=QUICK, cache_dir=cache, on_mesh=lambda d, t, r: seen.append(r), figures=False
    )
    assert sum(r.cached for r in seen) == 33
    assert (tmp_path / "a" / "gps.csv").read_bytes() == (tmp_path / "b" / "gps.csv").read_bytes()
    # A torn or foreign cache entry is recomputed, never trusted.
    entry = sorted(cache.rglob("*.npz"))[0]
    entry.write_bytes(b"torn")
    repaired = list(iter_gps(cohort.rows[:32], cache_dir=cache))
    assert all(r.ok for r in repaired) and sum(r.cached for r in repaired) == 31
    rerun = list(iter_gps(cohort.rows[:32], cache_dir=cache))
    assert all(r.ok for r in rerun) and sum(r.cached for r in rerun) == 32
    # Other parameters, other entries.
    fresh = list(iter_gps(cohort.rows[:2], GpsParameters(k=10), cache_dir=cache))
    assert not any(r.cached for r in fresh) and len(fresh[0].eigenvalues) == 10


def test_interrupt_keeps_what_was_computed(cohort_dir, tmp_path):
    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")

    def stop_after_five(done, total, result):
        if done == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(cohort, tmp_path, options=QUICK, cache_dir=tmp_path / "cache", on_mesh=stop_after_five, figures=False)
    assert len(read(tmp_path / "gps.csv")) == 5
    rerun = list(iter_gps(cohort.rows, cache_dir=tmp_path / "cache"))
    # The 5 reported, and those the processes had finished (the tasks handed out: one each, one queued).
    from carpalspec._pool import QUEUED_PER_WORKER, worker_count

    workers = worker_count(0, len(cohort.rows)) - 1
    assert 5 <= sum(r.cached for r in rerun) <= 5 + 1 + workers * (1 + QUEUED_PER_WORKER)


def test_parallel_equals_serial(cohort_dir):
    rows = cohort_from_manifest(cohort_dir / "manifest.csv").rows[:6]
    serial = sorted(iter_gps(rows), key=lambda r: r.index)
    parallel = sorted(iter_gps(rows, n_jobs=2), key=lambda r: r.index)
    for a, b in zip(serial, parallel):
        # Same code, one BLAS thread in both: bit-identical.
        np.testing.assert_array_equal(a.eigenvalues, b.eigenvalues)


def test_mirrored_mesh_has_the_same_spectrum():
    mesh = phantom_bone("hamate", phantom_subjects(1)[0], level=2)
    flipped = mirrored(mesh)
    assert np.all(np.asarray(flipped.vertices)[:, 0] == -np.asarray(mesh.vertices)[:, 0])
    a, b = spectrum(mesh, 10, vectors=False), spectrum(flipped, 10, vectors=False)
    # A reflection is an isometry: the FEM matrices are identical, so the eigenvalues are too.
    np.testing.assert_allclose(a.values, b.values, rtol=1e-12)


def test_study_command(tmp_path, capsys):
    out = tmp_path / "results"
    code = main(
        [
            "study",
            "--subjects",
            "3",
            "--bones",
            "lunate",
            "--coordinates",
            "3",
            "--classifier-permutations",
            "10",
            "-o",
            str(out),
            "-q",
            "--jobs",
            "1",
        ]
    )
    assert code == 0
    assert len(read(out / "gps.csv")) == 12 and (out / "phantom_cohort" / "manifest.csv").is_file()
    assert "SYNTHETIC" in capsys.readouterr().out
    # The phantom manifest given back as data is still labelled synthetic (its 'synthetic' column).
    assert (
        main(
            [
                "study",
                "--manifest",
                str(out / "phantom_cohort" / "manifest.csv"),
                "--coordinates",
                "3",
                "--classifier-permutations",
                "5",
                "--cache",
                str(out / "cache"),
                "-o",
                str(tmp_path / "again"),
                "-q",
                "--jobs",
                "1",
            ]
        )
        == 0
    )
    assert "SYNTHETIC DATA" in (tmp_path / "again" / "report.md").read_text()
    with pytest.raises(SystemExit) as info:
        main(["study", "--folder", str(tmp_path)])
    assert info.value.code == 2 and "--pattern" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["study", "--bones", "femur"])
    assert info.value.code == 2
    (tmp_path / "broken.stl").write_text("solid x\nendsolid x\n")
    manifest = tmp_path / "m.csv"
    rows = read(out / "phantom_cohort" / "manifest.csv")[:4]
    lines = ["path,subject,group,side,bone"] + [
        f"{out / 'phantom_cohort' / r['path']},{r['subject']},{r['group']},{r['side']},{r['bone']}" for r in rows
    ]
    manifest.write_text("\n".join(lines + [f"{tmp_path / 'broken.stl'},S99,male,right,lunate"]) + "\n")
    assert (
        main(
            [
                "study",
                "--manifest",
                str(manifest),
                "-o",
                str(tmp_path / "r2"),
                "-q",
                "--jobs",
                "1",
                "--coordinates",
                "2",
                "--classifier-permutations",
                "5",
            ]
        )
        == 1
    )
    assert "broken.stl" in read(tmp_path / "r2" / "failures.csv")[0]["reason"]


def test_study_on_the_moore_layout_and_a_pattern(tmp_path, capsys):
    """The same 8 meshes as a Moore et al. database copy and as a folder named by a pattern."""
    from carpalspec.io import save_mesh

    subjects = phantom_subjects(2)  # S01, S02 female; S03, S04 male
    for s in subjects:
        for side, folder, code in (("right", "RightIV", "R"), ("left", "LeftIV", "L")):
            mesh = phantom_bone("lunate", s, side, level=2)
            save_mesh(tmp_path / "db" / s.subject / folder / f"{s.subject}_lun_{code}.iv", mesh)
            save_mesh(tmp_path / "flat" / f"{s.subject}_{code}_Lunate.stl", mesh)
    (tmp_path / "people.csv").write_text(
        "subject,sex,age\n" + "".join(f"{s.subject},{s.group},{s.age}\n" for s in subjects)
    )
    common = ["--coordinates", "2", "--classifier-permutations", "5", "--jobs", "1", "-q"]
    assert (
        main(
            [
                "study",
                "--moore-db",
                str(tmp_path / "db"),
                "--demographics",
                str(tmp_path / "people.csv"),
                "-o",
                str(tmp_path / "a"),
            ]
            + common
        )
        == 0
    )
    assert (
        main(
            [
                "study",
                "--folder",
                str(tmp_path / "flat"),
                "--pattern",
                "{subject}_{side}_{bone}.stl",
                "--demographics",
                str(tmp_path / "people.csv"),
                "-o",
                str(tmp_path / "b"),
            ]
            + common
        )
        == 0
    )
    a, b = read(tmp_path / "a" / "gps.csv"), read(tmp_path / "b" / "gps.csv")
    assert len(a) == len(b) == 8 and {r["bone"] for r in a} == {"lunate"} and "age" in a[0]
    key = lambda r: (r["subject"], r["side"])  # noqa: E731
    for ra, rb in zip(sorted(a, key=key), sorted(b, key=key)):
        # .iv keeps every digit (repr); binary STL stores float32 coordinates: ~1e-7 apart.
        assert float(ra["gps_1"]) == pytest.approx(float(rb["gps_1"]), rel=1e-5)
    report = (tmp_path / "a" / "report.md").read_text()
    assert "Moore et al. 2007 layout" in report and "SYNTHETIC DATA" not in report


def test_a_run_where_everything_fails_leaves_no_stale_tables(cohort_dir, tmp_path):
    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")
    run_study(cohort, tmp_path, options=QUICK)
    assert (tmp_path / "table1.csv").is_file()
    (tmp_path / "bad.stl").write_text("solid x\nendsolid x\n")
    (tmp_path / "m.csv").write_text(f"path,subject,group,side,bone\n{tmp_path / 'bad.stl'},S1,F,R,lunate\n")
    result = run_study(cohort_from_manifest(tmp_path / "m.csv"), tmp_path, options=QUICK)
    assert result.n_failed == 1
    assert not (tmp_path / "gps.csv").exists() and not (tmp_path / "table1.csv").exists()
    assert not (tmp_path / "figure4.png").exists() and not list((tmp_path / "distance_matrices").iterdir())
    assert "No mesh could be computed" in (tmp_path / "report.md").read_text()
    assert len(read(tmp_path / "failures.csv")) == 1


def test_hotelling_as_the_permutation_statistic(cohort_dir):
    from carpalspec.study.table1 import group_comparison

    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")
    table = [r.table_row() for r in sorted(iter_gps(cohort.rows), key=lambda r: r.index)]
    options = StudyOptions(n_coordinates=3, statistic="hotelling", classifier_permutations=5)
    row = group_comparison(table, options).iloc[0]  # lunate, right
    cell = [r for r in table if r["bone"] == "lunate" and r["side"] == "right"]
    X = gps_matrix([r for r in cell if r["group"] == "female"], "gps", 3)
    Y = gps_matrix([r for r in cell if r["group"] == "male"], "gps", 3)
    assert "hotelling" in row["permutation_method"]
    assert float(row["permutation_p"]) == permutation_test(X, Y, statistic="hotelling").p_value


def test_the_wrist_database_as_distributed(tmp_path, capsys):
    """The Moore et al. layout as the database ships it: VRML 1.0 (Geomagic) in .iv files,
    upper- and lower-case bone codes, one side only, no demographics. check, gps and study
    run without a failure, and the eigenvalues equal LaPy's."""
    lapy = pytest.importorskip("lapy")
    from conftest import geomagic_vrml1

    from carpalspec import load_mesh

    db = tmp_path / "WristDB"
    subjects = phantom_subjects(2)
    for s in subjects:
        for bone, code in (("scaphoid", "SCA"), ("lunate", "lun")):
            mesh = phantom_bone(bone, s, "left", level=3)
            path = db / s.subject / "LeftIV" / f"{s.subject}_{code}_L.iv"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(geomagic_vrml1(mesh.vertices, mesh.faces))
    files = sorted(db.rglob("*.iv"))
    assert main(["check", str(db), "-o", str(tmp_path / "check.csv")]) == 0
    assert all(r["ok"] == "True" for r in read(tmp_path / "check.csv"))
    assert main(["gps", str(db), "-k", "20", "-o", str(tmp_path / "gps.csv")]) == 0
    gps = {r["mesh"]: r for r in read(tmp_path / "gps.csv")}
    for f in files:
        mesh = load_mesh(f)
        theirs = lapy.Solver(lapy.TriaMesh(np.asarray(mesh.vertices), np.asarray(mesh.faces)), lump=False).eigs(21)[0][
            1:
        ]
        ours = [float(gps[str(f)][f"lambda_{i}"]) for i in range(1, 21)]
        np.testing.assert_allclose(ours, theirs, rtol=1e-8)  # the bar
    common = ["--coordinates", "2", "--classifier-permutations", "5", "--jobs", "1", "-q"]
    assert main(["study", "--moore-db", str(db), "-o", str(tmp_path / "study")] + common) == 0
    rows = read(tmp_path / "study" / "gps.csv")
    assert len(rows) == 8 and {r["side"] for r in rows} == {"left"} and {r["group"] for r in rows} == {"all"}
    assert {r["bone"] for r in rows} == {"scaphoid", "lunate"}
    assert read(tmp_path / "study" / "failures.csv") == []
    report = (tmp_path / "study" / "report.md").read_text()
    assert "No group comparison: the cohort has one group" in report


def test_tables_are_dataframes_of_numbers_and_read_back_exactly(cohort_dir, tmp_path):
    """The statistics take a DataFrame (or records) and give DataFrames with numeric columns;
    read_study gives back the same frames from the folder, dtypes and all."""
    import pandas as pd

    from carpalspec import read_study
    from carpalspec.study.analysis import atlas_tables
    from carpalspec.study.left_right import left_right
    from carpalspec.study.table1 import group_comparison

    cohort = manifest_with(cohort_dir, tmp_path, drop=lambda r: r["bone"] == "scaphoid" and r["group"] == "male")
    run_study(cohort, tmp_path / "out", options=QUICK, command="carpalspec study (test)", figures=False)
    study = read_study(tmp_path / "out")
    gps = pd.read_csv(tmp_path / "out" / "gps.csv", dtype={"subject": str})

    def unmarked(frame):  # every table of the phantoms says synthetic on each row, and holds what it computed
        assert frame.pop("synthetic").all()
        return frame

    t1 = group_comparison(gps, QUICK)
    pd.testing.assert_frame_equal(t1, group_comparison(gps.to_dict("records"), QUICK))
    pd.testing.assert_frame_equal(unmarked(study.table1), t1)  # CSV keeps full precision: equal, not close
    assert t1["permutation_p"].dtype == float and t1["n_female"].dtype == "Int64"
    scaphoid = t1[t1["bone"] == "scaphoid"]
    assert scaphoid["permutation_p"].isna().all() and (scaphoid["reason"] == "only one group (female) present").all()
    assert (t1.loc[t1["bone"] == "lunate", "permutation_p"] < 1).all()  # numbers: filter them as numbers
    from carpalspec.study.table1 import group_tests

    curves = group_tests(gps, QUICK)[1]
    at_n = curves[curves["coordinates"] == QUICK.n_coordinates].set_index(["bone", "side"])["permutation_p"]
    # The curve at n coordinates is Table 1's p: the same relabellings. A cell with one group has no curve.
    table_p = t1.set_index(["bone", "side"])["permutation_p"]
    pd.testing.assert_series_equal(at_n, table_p.loc[at_n.index], check_names=False)
    assert sorted(set(table_p.index) - set(at_n.index)) == [("scaphoid", "left"), ("scaphoid", "right")]
    pd.testing.assert_frame_equal(unmarked(study.p_curves), curves)
    pd.testing.assert_frame_equal(unmarked(study.left_right_summary), left_right(gps, QUICK)[1])
    atlas, distances, matrices = atlas_tables(gps, QUICK)
    pd.testing.assert_frame_equal(unmarked(study.atlas_distances), distances)
    subjects, D = matrices[("lunate", "right")]
    np.testing.assert_array_equal(study.distance_matrices[("lunate", "right")].loc[subjects, subjects].to_numpy(), D)
    assert study.record["command"] == "carpalspec study (test)" and study.record["options"]["n_coordinates"] == 3
    assert study.repairs is None and len(study.failures) == 0


def test_read_study_refuses_a_folder_that_is_not_one(tmp_path):
    from carpalspec import CarpalspecError, read_study

    with pytest.raises(CarpalspecError, match="not a carpalspec study folder"):
        read_study(tmp_path)


def test_unattainable_is_said_apart_from_not_reached(tmp_path):
    """3 vs 3: 20 relabellings, the swap gives the same statistic, so p >= 0.1: Figure 4 and
    the report say 'unattainable', not '> k'."""
    from carpalspec.stats import permutation_curve
    from carpalspec.viz.plots import fewest_mark

    rng = np.random.default_rng(0)
    curve = permutation_curve([rng.normal(size=(3, 4)), rng.normal(size=(3, 4)) + 5])
    assert curve.smallest_p == 0.1 and np.nanmin(curve.p_values) == 0.1  # reached: the best there is
    assert permutation_curve([rng.normal(size=(4, 2)), rng.normal(size=(5, 2))]).smallest_p == 1 / 126
    row = {"permutation_p": 0.1, "min_coordinates": float("nan"), "smallest_possible_p": 0.1}
    assert fewest_mark(row, "", 30, 0.05) == "unattainable (p >= 0.1)"
    assert fewest_mark({**row, "smallest_possible_p": 0.01}, "", 30, 0.05) == ">30"
    assert fewest_mark({"permutation_p": float("nan")}, "", 30, 0.05) == "n/a"
    out = tmp_path / "r"
    assert (
        main(
            [
                "study",
                "--no-figures",
                "--subjects",
                "3",
                "--bones",
                "lunate",
                "--coordinates",
                "3",
                "-k",
                "6",
                "--classifier-permutations",
                "5",
                "-o",
                str(out),
                "-q",
                "--jobs",
                "1",
            ]
        )
        == 0
    )
    assert "unattainable (p >= 0.1)" in (out / "report.md").read_text()


def test_coordinates_auto(tmp_path, capsys):
    """--coordinates auto: 4 + 4 subjects allow 3 coordinates (Hotelling then has 4 error df);
    segmentation noise that makes coordinate 2 of the lunate unreliable leaves 1; the report
    says which and why."""
    import pandas as pd

    from carpalspec import read_study
    from carpalspec.cli import main

    common = [
        "study",
        "--no-figures",
        "--subjects",
        "4",
        "--bones",
        "lunate,hamate",
        "--permutations",
        "20",
        "--classifier-permutations",
        "2",
        "--coordinates",
        "auto",
        "-q",
    ]
    assert main(common + ["-o", str(tmp_path / "a")]) == 0
    study = read_study(tmp_path / "a")
    assert set(study.table1["n_coordinates"]) == {3} and set(study.table1["manova_df2"]) == {4}
    assert (
        "first 3 coordinates (auto: 3 of 30, the most at which Hotelling's test has as many error degrees"
        in (tmp_path / "a" / "report.md").read_text()
    )
    assert study.record["options"]["n_coordinates"] == 3
    # Noise: coordinate 2 of the lunate moves by half the spread of any population.
    noise = pd.DataFrame(
        {
            "mesh": ["m [lunate]"],
            "perturbation": ["dilate"],
            "level": [1],
            **{f"rel_err_{i}": [0.5 if i == 2 else 0.0] for i in range(1, 31)},
        }
    )
    noise.to_csv(tmp_path / "robustness.csv", index=False)
    assert main(common + ["--segmentation-noise", str(tmp_path / "robustness.csv"), "-o", str(tmp_path / "b")]) == 0
    study = read_study(tmp_path / "b")
    assert set(study.table1["n_coordinates"]) == {1}
    assert "; 1: the leading coordinates whose segmentation noise" in (tmp_path / "b" / "report.md").read_text()


def test_left_right_equivalence_columns():
    """Each coordinate's TOST uses the margin in SDs of the right sides; the summary counts the
    coordinates of the first n_coordinates shown equivalent."""
    from carpalspec.stats import paired_equivalence_test
    from carpalspec.study.analysis import StudyOptions
    from carpalspec.study.left_right import left_right

    rng = np.random.default_rng(7)
    rows = []
    for i in range(12):
        base = 0.1 * (1 + 0.05 * rng.standard_normal(4))
        for side in ("right", "left"):
            gps = base + 1e-4 * rng.standard_normal(4)
            rows.append(
                {
                    "subject": f"s{i}",
                    "bone": "lunate",
                    "side": side,
                    "group": "all",
                    **{f"gps_{j + 1}": v for j, v in enumerate(gps)},
                    **{f"gps_raw_{j + 1}": v for j, v in enumerate(gps)},
                }
            )
    options = StudyOptions(n_coordinates=3, equivalence_margin=0.05)
    per, summary = left_right(rows, options)
    R = np.array([[r[f"gps_{j}"] for j in range(1, 5)] for r in rows if r["side"] == "right"])
    L = np.array([[r[f"gps_{j}"] for j in range(1, 5)] for r in rows if r["side"] == "left"])
    row = per[per["coordinate"] == 2].iloc[0]
    margin = 0.05 * R[:, 1].mean()  # a share of the coordinate's mean
    assert row["equivalence_margin"] == pytest.approx(margin, rel=1e-12)
    assert row["equivalence_p"] == pytest.approx(paired_equivalence_test(R[:, 1], L[:, 1], margin).p_value, rel=1e-12)
    # Sides differ by 1e-4 against a between-subject SD of ~5e-3: every coordinate is equivalent,
    # and the count stops at the first 3.
    assert summary["equivalent_coordinates"].iloc[0] == 3


def test_covariates_adjust_the_group_tests(tmp_path, capsys):
    from carpalspec import read_study
    from carpalspec.cli import main
    from carpalspec.stats import freedman_lane, mancova

    argv = [
        "study",
        "--no-figures",
        "--subjects",
        "4",
        "--bones",
        "lunate",
        "--coordinates",
        "5",
        "--permutations",
        "99",
        "--classifier-permutations",
        "2",
        "-q",
    ]
    assert main(argv + ["--covariates", "age", "-o", str(tmp_path / "a")]) == 0
    study = read_study(tmp_path / "a")
    row = study.table1[study.table1["side"] == "right"].iloc[0]
    gps = study.gps[(study.gps["bone"] == "lunate") & (study.gps["side"] == "right")]
    names = sorted(gps["group"].unique())
    cell = [gps[gps["group"] == g] for g in names]
    Y = np.vstack([c[[f"gps_{j}" for j in range(1, 6)]].to_numpy() for c in cell])
    group = np.repeat([0.0, 1.0], [len(cell[0]), len(cell[1])])
    age = np.concatenate([c["age"].to_numpy(float) for c in cell])
    assert row["covariates"] == "age"
    assert row["adjusted_p"] == freedman_lane(Y, group, age, n_permutations=99, seed=0).p_value
    assert row["mancova_p"] == pytest.approx(mancova(Y, group, age).p_value, rel=1e-12)
    # 8 subjects, 3 terms, 5 coordinates: F on (5, 1) df, flagged as Hotelling is below n coordinates.
    assert mancova(Y, group, age).df == (5, 1) and row["mancova_df2"] == 1
    report = (tmp_path / "a" / "report.md").read_text()
    assert "adjusted for age" in report and "at 1 error df: valid but weak" in report
    # With covariates the study's answer is the adjusted test: primary p, record and report say so.
    assert (study.table1["primary_test"] == "adjusted").all()
    assert np.array_equal(study.table1["primary_p"], study.table1["adjusted_p"], equal_nan=True)
    assert study.record["options"]["primary"] == "adjusted"
    assert "**the group effect adjusted for age** (Freedman-Lane" in report
    with pytest.raises(SystemExit) as info:
        main(argv + ["--covariates", "height", "-o", str(tmp_path / "b")])
    assert info.value.code == 2 and "--covariates: no column 'height' in the cohort" in capsys.readouterr().err
    for extra, message in (
        (["--covariates", "age", "--primary", "standardized"], "--primary standardized: with --covariates the"),
        (["--primary", "adjusted"], "--primary adjusted tests the group effect adjusted for --covariates"),
    ):
        with pytest.raises(SystemExit) as info:
            main(argv + extra + ["-o", str(tmp_path / "c")])
        assert info.value.code == 2 and message in capsys.readouterr().err
        assert not (tmp_path / "c").exists()


def test_dominance_adjusts_left_right(cohort_dir, tmp_path, capsys):
    """--dominance hand: the left/right summary's side_adjusted_p and dominance_p equal
    side_and_dominance on the pairs of the cell; odd values and a missing column are said."""
    from carpalspec import read_study
    from carpalspec.cli import main
    from carpalspec.stats import side_and_dominance

    rows = read(cohort_dir / "manifest.csv")
    hands = {s: ("left" if i % 3 == 0 else "Right") for i, s in enumerate(sorted({r["subject"] for r in rows}))}
    for r in rows:
        r["path"], r["hand"] = str(cohort_dir / r["path"]), hands[r["subject"]]
    manifest = tmp_path / "manifest.csv"
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    argv = [
        "study",
        "--no-figures",
        "--manifest",
        str(manifest),
        "--coordinates",
        "3",
        "--permutations",
        "99",
        "--classifier-permutations",
        "2",
        "-q",
    ]
    assert main(argv + ["--dominance", "hand", "-o", str(tmp_path / "a")]) == 0
    study = read_study(tmp_path / "a")
    row = study.left_right_summary[
        (study.left_right_summary["bone"] == "lunate") & (study.left_right_summary["group"] == "all")
    ].iloc[0]
    gps = study.gps[study.gps["bone"] == "lunate"].sort_values("subject")
    columns = ["gps_1", "gps_2", "gps_3"]
    right, left = (gps[gps["side"] == side][columns].to_numpy() for side in ("right", "left"))
    dominant_right = [hands[s] == "Right" for s in sorted(hands)]
    side, dominance = side_and_dominance(right, left, dominant_right, n_permutations=99)
    assert (row["n_dominant_right"], row["n_dominant_left"]) == (sum(dominant_right), 8 - sum(dominant_right))
    # The same exact count over all 256 flips, read back from CSV text: equal to rounding.
    assert row["side_adjusted_p"] == pytest.approx(side.p_value, abs=1e-12) and side.method.endswith("exact")
    assert row["dominance_p"] == pytest.approx(dominance.p_value, abs=1e-12)
    assert "Hand dominance (`hand`)" in (tmp_path / "a" / "report.md").read_text()

    for r in rows:
        r["hand"] = "ambidextrous" if r["subject"] == sorted(hands)[0] else "right"
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    assert main(argv + ["--dominance", "hand", "-o", str(tmp_path / "b")]) == 0
    summary = read_study(tmp_path / "b").left_right_summary
    assert summary["side_adjusted_p"].isna().all()
    assert summary["dominance_reason"].str.contains("hand is not left or right for some subjects: 'ambidextrous'").any()
    with pytest.raises(SystemExit) as info:
        main(argv + ["--dominance", "handedness", "-o", str(tmp_path / "c")])
    assert info.value.code == 2 and "--dominance: no column 'handedness' in the cohort" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_continuous_association(tmp_path):
    """--continuous age: per coordinate the t of age adjusted for the group equals statsmodels'
    OLS t; the multivariate row has the permutation and MANCOVA p."""
    sm = pytest.importorskip("statsmodels.api")

    from carpalspec import read_study
    from carpalspec.cli import main
    from carpalspec.stats import freedman_lane

    assert (
        main(
            [
                "study",
                "--no-figures",
                "--subjects",
                "4",
                "--bones",
                "lunate",
                "--coordinates",
                "3",
                "--permutations",
                "99",
                "--classifier-permutations",
                "2",
                "--continuous",
                "age",
                "-q",
                "-o",
                str(tmp_path),
            ]
        )
        == 0
    )
    study = read_study(tmp_path)
    table = study.association
    assert set(table["coordinate"]) == {0, 1, 2, 3} and set(table["variable"]) == {"age"}
    gps = study.gps[(study.gps["bone"] == "lunate") & (study.gps["side"] == "left")]
    age, group = gps["age"].to_numpy(float), (gps["group"] == sorted(gps["group"].unique())[1]).to_numpy(float)
    fit = sm.OLS(gps["gps_2"].to_numpy(), np.column_stack([np.ones(len(age)), age, group])).fit()
    row = table[(table["side"] == "left") & (table["coordinate"] == 2)].iloc[0]
    assert row["statistic"] == pytest.approx(fit.tvalues[1], rel=1e-9)
    assert row["p"] == freedman_lane(gps[["gps_2"]].to_numpy(), age, group[:, None], n_permutations=99).p_value
    whole = table[(table["side"] == "left") & (table["coordinate"] == 0)].iloc[0]
    assert 0 < whole["p"] <= 1 and 0 < whole["mancova_p"] <= 1
    assert "## Association with age" in (tmp_path / "report.md").read_text()


def test_table1_power_and_interval_columns(tmp_path):
    """The power at this n is power_curve's on the cell (same seed, 100 studies), and the interval
    is the max-T coordinate's exact interval of g."""
    from carpalspec import read_study
    from carpalspec.cli import main
    from carpalspec.stats import simultaneous_hedges_g_intervals
    from carpalspec.stats.power import cell_model, standardized_power, subjects_needed

    assert (
        main(
            [
                "study",
                "--no-figures",
                "--subjects",
                "4",
                "--bones",
                "lunate",
                "--coordinates",
                "3",
                "--permutations",
                "99",
                "--classifier-permutations",
                "2",
                "-q",
                "-o",
                str(tmp_path),
            ]
        )
        == 0
    )
    study = read_study(tmp_path)
    row = study.table1[study.table1["side"] == "right"].iloc[0]
    gps = study.gps[(study.gps["bone"] == "lunate") & (study.gps["side"] == "right")]
    X, Y = (gps[gps["group"] == g][["gps_1", "gps_2", "gps_3"]].to_numpy() for g in sorted(gps["group"].unique()))
    _, covariance = cell_model(X, Y)
    for g in (0.5, 0.8):  # stated effects: every coordinate shifted by g SDs (never the observed one)
        shift = g * np.sqrt(np.diag(covariance))
        assert row[f"power_standardized_g{g:g}"] == standardized_power(shift, covariance, (4,))[0]
        assert row[f"n_for_80_g{g:g}"] == subjects_needed(shift, covariance)
    assert "power_permutation" not in row and "power_standardized" not in row
    j = int(row["max_t_coordinate"]) - 1
    _, low, high = simultaneous_hedges_g_intervals(X[:, j : j + 1], Y[:, j : j + 1], row["max_abs_hedges_g_null95"])
    assert (row["max_t_hedges_g_ci_low"], row["max_t_hedges_g_ci_high"]) == pytest.approx((low[0], high[0]), rel=1e-9)
    assert "power at g = 0.5 / 0.8" in (tmp_path / "report.md").read_text()


def test_equivalence_margin_from_segmentation_noise():
    """Without --equivalence-margin, a bone with segmentation-noise rows takes its margin from
    them (a difference re-segmenting makes is no difference); a given margin wins; a bone without
    rows gets 0.5 SD."""
    import pandas as pd

    from carpalspec.study.analysis import StudyOptions
    from carpalspec.study.left_right import left_right

    rng = np.random.default_rng(8)
    rows = []
    for bone in ("lunate", "hamate"):
        for i in range(8):
            base = 0.1 * (1 + 0.05 * rng.standard_normal(3))
            for side in ("right", "left"):
                rows.append(
                    {
                        "subject": f"s{i}",
                        "bone": bone,
                        "side": side,
                        "group": "all",
                        **{f"gps_{j + 1}": v for j, v in enumerate(base + 1e-4 * rng.standard_normal(3))},
                    }
                )
    noise = pd.DataFrame(
        {
            "mesh": ["x [lunate]", "x [lunate]"],
            "perturbation": ["dilate", "erode"],
            "level": [1, 1],
            "rel_err_1": [0.01, 0.02],
            "rel_err_2": [0.03, 0.01],
            "rel_err_3": [0.0, 0.005],
            "bone": ["lunate", "lunate"],
        }
    )
    per, _ = left_right(rows, StudyOptions(n_coordinates=3), noise)
    lunate = per[(per["bone"] == "lunate") & (per["group"] == "all")].sort_values("coordinate")
    right = np.array(
        [[r[f"gps_{j}"] for j in (1, 2, 3)] for r in rows if r["bone"] == "lunate" and r["side"] == "right"]
    )
    np.testing.assert_allclose(
        lunate["equivalence_margin"], np.array([0.02, 0.03, 0.005]) * right.mean(axis=0), rtol=1e-12
    )
    assert set(lunate["equivalence_margin_from"]) == {"segmentation noise"}
    hamate = per[(per["bone"] == "hamate") & (per["group"] == "all")]
    assert set(hamate["equivalence_margin_from"]) == {"0.01 of the mean"}
    given, _ = left_right(rows, StudyOptions(n_coordinates=3, equivalence_margin=0.2), noise)
    assert set(given["equivalence_margin_from"]) == {"0.2 of the mean"}


def test_an_adjusted_primary_without_covariates_is_refused_before_any_work(cohort_dir, tmp_path):
    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")
    with pytest.raises(ValueError, match=r"the adjusted primary test needs covariates \(--covariates\)"):
        run_study(cohort, tmp_path / "out", options=StudyOptions(primary="adjusted"))
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "options, message",
    [
        ({"shape_modes": -1}, "shape_modes must be an integer >= 0"),
        ({"shape_modes": 1.5}, "shape_modes must be an integer >= 0"),
        ({"joint_space": ("scaphoid:lunate",)}, r"\(bone, bone\) pairs"),
        ({"joint_space": (("scaphoid", "scaphoid"),)}, "pairs a bone with itself"),
    ],
)
def test_malformed_local_options_are_refused_before_any_work(cohort_dir, tmp_path, options, message):
    cohort = cohort_from_manifest(cohort_dir / "manifest.csv")
    with pytest.raises(ValueError, match=message):
        run_study(cohort, tmp_path / "out", options=StudyOptions(local=True, **options))
    assert not (tmp_path / "out").exists()
