"""The command line: exit codes, tables written, failures kept apart from results."""

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from carpalspec import load_signatures, save_mesh
from carpalspec.cli import main
from carpalspec.phantoms import bone_phantom, icosphere


def read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture
def folder(tmp_path):
    for seed in (0, 1):
        save_mesh(tmp_path / f"bone{seed}.stl", bone_phantom(seed))
    return tmp_path


def test_help_for_every_command(capsys):
    for argv in ([], ["check"], ["gps"], ["invariance"], ["reconstruct"], ["render"], ["robustness"], ["study"]):
        with pytest.raises(SystemExit) as info:
            main(argv + ["--help"])
        assert info.value.code == 0
    assert "invariance" in capsys.readouterr().out


def test_entry_point_installed():
    exe = Path(sys.executable).parent / "carpalspec"  # the script pip installed beside python
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, check=True)
    assert "Spectral shape analysis of bones" in out.stdout


def test_usage_errors_exit_2(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["gps"])  # no mesh
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["gps", str(tmp_path), "-k", "0"])
    assert info.value.code == 2
    save_mesh(tmp_path / "b.stl", bone_phantom(0, level=2))
    with pytest.raises(SystemExit) as info:
        main(["gps", str(tmp_path / "b.stl"), "-o", str(tmp_path / "gps.txt")])
    assert info.value.code == 2 and ".csv or .npz" in capsys.readouterr().err
    for bad in ("0", "nan", "-1", "1"):  # once a hang (0, nan, -1): refused before any work
        with pytest.raises(SystemExit) as info:
            main(["gps", str(tmp_path / "b.stl"), "--tol", bad])
        assert info.value.code == 2 and "--tol: must be in [1e-14, 0.01]" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit) as info:
        main(["gps", str(tmp_path / "empty")])  # a folder without meshes
    assert info.value.code == 2


def test_check_clean_and_defective(folder, tmp_path, capsys):
    assert main(["check", str(folder), "-o", str(tmp_path / "report.csv")]) == 0
    rows = read(tmp_path / "report.csv")
    assert [r["ok"] for r in rows] == ["True", "True"]
    sphere = icosphere(2)
    save_mesh(folder / "open.stl", type(sphere)(sphere.vertices, sphere.faces[:-3], "open"))
    (folder / "junk.stl").write_bytes(b"\x00\x01garbage")
    assert main(["check", str(folder)]) == 1
    out = capsys.readouterr().out
    assert "junk.stl" in out and "unreadable" in out and "Neumann" in out


def test_gps_keeps_results_when_one_mesh_fails(folder, tmp_path, capsys):
    (folder / "zz_broken.stl").write_bytes(b"not a mesh at all")
    out = tmp_path / "gps.csv"
    assert main(["gps", str(folder), "-k", "10", "-o", str(out), "-q"]) == 1
    sigs = load_signatures(out)
    assert [s.name.split("/")[-1] for s in sigs] == ["bone0.stl", "bone1.stl"]
    failures = read(tmp_path / "gps_failures.csv")
    assert len(failures) == 1 and failures[0]["mesh"].endswith("zz_broken.stl")
    assert failures[0]["error"] == "MeshReadError"
    assert "zz_broken.stl" in capsys.readouterr().err


def test_gps_repair_option(shared_meshes, tmp_path):
    out = tmp_path / "gps.csv"
    pisiform = str(shared_meshes / "pisiform.stl")
    assert main(["gps", pisiform, "-k", "5", "-o", str(out), "-q"]) == 1
    assert main(["gps", pisiform, "-k", "5", "-o", str(out), "-q", "--repair"]) == 0
    assert len(load_signatures(out)) == 1


def test_gps_values_match_the_library(folder, tmp_path):
    from carpalspec import gps_signature, load_mesh, spectrum

    out = tmp_path / "gps.npz"
    assert main(["gps", str(folder / "bone0.stl"), "-k", "12", "-o", str(out), "-q"]) == 0
    expected = gps_signature(spectrum(load_mesh(folder / "bone0.stl"), 12, vectors=False))
    np.testing.assert_array_equal(load_signatures(out)[0].values, expected.values)


def test_gps_dirichlet_option(folder, tmp_path):
    from carpalspec import gps_signature, load_mesh, spectrum
    from carpalspec.phantoms import unit_square

    save_mesh(tmp_path / "square.ply", unit_square(20))
    out = tmp_path / "gps.npz"
    argv = ["gps", str(tmp_path / "square.ply"), "-k", "8", "-o", str(out), "-q", "--boundary", "dirichlet"]
    assert main(argv) == 0
    square = load_mesh(tmp_path / "square.ply")
    expected = gps_signature(spectrum(square, 8, boundary="dirichlet", vectors=False))
    np.testing.assert_array_equal(load_signatures(out)[0].values, expected.values)
    # A closed bone has no boundary: a failure row, the other results kept.
    argv[1:2] = [str(tmp_path / "square.ply"), str(folder / "bone0.stl")]
    assert main(argv) == 1
    assert len(load_signatures(out)) == 1
    assert "needs an open surface" in read(tmp_path / "gps_failures.csv")[0]["reason"]


def test_invariance_command(folder, tmp_path, capsys):
    out = tmp_path / "inv.csv"
    assert main(["invariance", str(folder / "bone0.stl"), "-k", "10", "-o", str(out), "-q", "--units", "mm"]) == 0
    rows = read(out)
    assert len(rows) == 36 and {r["transform"] for r in rows} == {"scale", "rotate", "translate"}
    assert max(float(r["nmse"]) for r in rows) < 1e-12
    assert "mean NMSE" in capsys.readouterr().out


def test_reconstruct_command(folder, tmp_path, capsys):
    out = tmp_path / "recon.csv"
    code = main(
        [
            "reconstruct",
            str(folder),
            "--eigenfunctions",
            "12",
            "-o",
            str(out),
            "--plot",
            str(tmp_path / "r.png"),
            "--write-k",
            "5",
            "--write-dir",
            str(tmp_path / "surf"),
            "-q",
        ]
    )
    assert code == 0
    rows = read(out)
    assert len(rows) == 2 * 12 and rows[0]["k"] == "1" and float(rows[0]["nmse"]) == pytest.approx(1.0)
    assert (tmp_path / "r.png").stat().st_size > 10_000
    assert sorted(p.name for p in (tmp_path / "surf").iterdir()) == ["bone0_k5.ply", "bone1_k5.ply"]
    assert "below 1% from k" in capsys.readouterr().out
    with pytest.raises(SystemExit) as info:
        main(["reconstruct", str(folder), "--eigenfunctions", "12", "--write-k", "20"])
    assert info.value.code == 2


def test_verbose_and_quiet_set_what_the_library_logs(folder, capsys):
    mesh = str(folder / "bone0.stl")
    assert main(["gps", mesh, "-k", "5", "-o", str(folder / "g.csv"), "-v"]) == 0
    err = capsys.readouterr().err
    assert f"carpalspec: {mesh}: read " in err and "triangles (stl)" in err and "5 eigenpairs in" in err
    assert main(["gps", mesh, "-k", "5", "-o", str(folder / "g.csv")]) == 0
    assert "eigenpairs in" not in capsys.readouterr().err  # the default: warnings only
    assert main(["gps", mesh, "-k", "5", "-o", str(folder / "g.csv"), "-q"]) == 0
    assert capsys.readouterr().err == ""


def test_the_statistics_phase_says_how_far_it_is(tmp_path, capsys):
    """After the last mesh the study used to be silent through the statistics (minutes on a loaded
    machine): each step is said on stderr, each bone and side of Table 1 with its count and the
    time left; -q says nothing."""
    argv = ["study", "--subjects", "3", "--bones", "lunate,scaphoid", "--permutations", "19",
            "--classifier-permutations", "2", "--no-figures", "--no-cache"]  # fmt: skip
    assert main([*argv, "-o", str(tmp_path / "a")]) == 0
    said = [line for line in capsys.readouterr().err.splitlines() if line.startswith("statistics: ")]
    assert said[:2] == [s for s in said if "left and right" in s or "the atlas" in s]
    cells = [line for line in said if line.startswith("statistics: Table 1: ")]
    assert [c.split(" (")[0].removeprefix("statistics: Table 1: ") for c in cells] == [
        "lunate right", "lunate left", "scaphoid right", "scaphoid left"]  # fmt: skip
    assert [c.split(" (")[1].split(",")[0] for c in cells] == ["1 of 4", "2 of 4", "3 of 4", "4 of 4"]
    assert all(c.endswith("s left)") for c in cells)
    assert main([*argv, "-q", "-o", str(tmp_path / "b")]) == 0
    assert "statistics:" not in capsys.readouterr().err
