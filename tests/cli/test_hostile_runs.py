"""Hostile runs of the study: broken cohorts and tables, odd groups, torn and unwritable
caches, repairs that would leave fragments, interrupts, kills and concurrent runs, a
scheduler that never answers. Each case asserts the exit code, the message and what is kept."""

import csv
import os
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import hang_guard, read_until, wait_for_exit
from conftest import run_cli as run

from carpalspec import CarpalspecError, Mesh, read_study, save_mesh
from carpalspec.mesh import face_areas
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.stats import hotelling_t2, manova
from carpalspec.study.cache import read_entry
from carpalspec.study.folder import output_lock

STUDY = ["-k", "5", "--coordinates", "3", "--permutations", "50", "--classifier-permutations", "5", "--jobs", "1", "-q"]
STUDY += ["--no-figures"]  # the figures are tested in tests/study; here the runs, files and messages
CARPALSPEC = [sys.executable, "-m", "carpalspec.cli"]


def table(path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def write_table(path, rows, encoding="utf-8"):
    with open(path, "w", newline="", encoding=encoding) as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return path


def cohort(folder: Path, groups=(("a", 3), ("b", 3)), same=(), mesh=None):
    """A manifest of small phantoms (42 vertices); subjects of the groups in ``same`` share one
    mesh (a copy-paste error); ``mesh(i)`` replaces the phantom of subject i."""
    rows, i = [], 0
    for group, n in groups:
        for j in range(n):
            path = folder / "meshes" / f"{group}{j}.stl"
            save_mesh(path, mesh(i) if mesh else bone_phantom(0 if group in same else i + 1, level=1))
            rows.append(
                {"path": str(path), "subject": f"{group}{j}", "group": group, "side": "right", "bone": "lunate"}
            )
            i += 1
    return rows


def test_three_groups_end_to_end(tmp_path, capsys):
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path, (("a", 3), ("b", 3), ("c", 3))))
    code, out, err = run(["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 0, err  # once: liblinear refused more than two classes
    (row,) = table(tmp_path / "r" / "table1.csv")
    assert row["groups"] == "a vs b vs c" and row["manova_method"] == "Wilks' lambda"
    assert 0 <= float(row["classifier_accuracy"]) <= 1 and 0 < float(row["classifier_p"]) <= 1


def test_identical_subjects_get_a_reason_not_a_crash(tmp_path, capsys):
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path, (("a", 4), ("b", 4)), same=("a",)))
    code, _, err = run(["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 0, err  # once: LinAlgError: Singular matrix
    assert len(table(tmp_path / "r" / "table1.csv")) == 1
    X = np.tile([1.0, 2.0, 3.0], (4, 1))
    Y = np.random.default_rng(0).normal(size=(3, 3))  # rank 2 of 3: with X constant, S is singular
    for result in (hotelling_t2(X, Y), manova([X, Y])):
        assert result.p_value is None and "pooled covariance is singular" in result.reason


def test_latin1_and_bom_tables(tmp_path, capsys):
    rows = cohort(tmp_path)
    rows[0]["subject"] = "Müller"
    write_table(tmp_path / "latin1.csv", rows, encoding="cp1252")
    code, _, err = run(["study", "--manifest", tmp_path / "latin1.csv", *STUDY, "-o", tmp_path / "r1"], capsys)
    assert code == 0 and "is not UTF-8 (byte 0xfc on line 2); read as cp1252" in err
    assert table(tmp_path / "r1" / "gps.csv")[0]["subject"] == "Müller"
    assert "read as cp1252" in (tmp_path / "r1" / "report.md").read_text()
    write_table(tmp_path / "bom.csv", rows, encoding="utf-8-sig")  # as Excel writes
    code, _, err = run(["study", "--manifest", tmp_path / "bom.csv", *STUDY, "-o", tmp_path / "r2"], capsys)
    assert code == 0 and err == ""  # once: "missing columns path"
    assert table(tmp_path / "r2" / "gps.csv")[0]["subject"] == "Müller"


def _folder_cohort(tmp_path):
    for subject in ("S1", "S2", "S3"):
        save_mesh(tmp_path / "db" / subject / f"{subject}_R_lunate.stl", bone_phantom(int(subject[1]), level=1))
    save_mesh(tmp_path / "db" / "S3" / "S1_R_lunate.stl", bone_phantom(9, level=1))  # misfiled: not S3's
    return tmp_path / "db"


def test_pattern_with_a_repeated_field(tmp_path, capsys):
    db = _folder_cohort(tmp_path)
    code, _, err = run(
        ["study", "--folder", db, "--pattern", "{subject}/{subject}_{side}_{bone}.stl", *STUDY, "-o", tmp_path / "r"],
        capsys,
    )
    assert code == 0, err  # once: re.error: redefinition of group name
    rows = table(tmp_path / "r" / "gps.csv")
    assert sorted(r["subject"] for r in rows) == ["S1", "S2", "S3"]
    assert all(Path(r["path"]).parent.name == r["subject"] for r in rows)  # S3/S1_R_lunate.stl not taken


@pytest.mark.parametrize(
    "people, fragment",
    [
        (
            [("S1", "f"), ("S2", "m"), ("S1", "m"), ("S3", "f")],
            "subject S1 is listed twice, differently, on lines 2 and 4",
        ),
        ([("S1", "f"), ("S2", "m"), ("S1", "f"), ("S3", "f")], None),  # the same row twice: harmless
        ([("S1", "f"), ("S2", "m")], "subjects without demographics"),
    ],
)
def test_demographics_rows_that_conflict(people, fragment, tmp_path, capsys):
    db = _folder_cohort(tmp_path)
    demographics = write_table(tmp_path / "d.csv", [{"subject": s, "sex": g} for s, g in people])
    code, _, err = run(
        [
            "study",
            "--folder",
            db,
            "--pattern",
            "{subject}/{subject}_{side}_{bone}.stl",
            "--demographics",
            demographics,
            *STUDY,
            "-o",
            tmp_path / "r",
        ],
        capsys,
    )
    if fragment is None:
        assert code == 0, err
    else:  # refused before any mesh is computed
        assert code == 1 and fragment in err and not (tmp_path / "r" / "gps.csv").exists()


@pytest.mark.parametrize(
    "content, fragment",
    [
        (b'path\n"' + b"a" * 200_000 + b'"\n', "not a CSV table (field larger than field limit"),
        (b"", "no rows"),
        (b"path,subject,group,side\n", "no rows"),
        (b"path,subject,group,side\na.stl,S1,f,R\n", "missing columns bone"),
        (b"path,subject,group,side,bone\nnowhere.stl,S1,f,R,lunate\n", "mesh file"),
        (b"path,subject,group,side,bone\nnowhere.stl,S1,f,up,lunate\n", "unknown side 'up'"),
    ],
)
def test_broken_manifests(content, fragment, tmp_path, capsys):
    (tmp_path / "m.csv").write_bytes(content)
    code, _, err = run(["study", "--manifest", tmp_path / "m.csv", *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 1 and fragment in err and str(tmp_path / "m.csv") in err and "Traceback" not in err


def test_every_mesh_failing_writes_no_gps_table_and_says_so(tmp_path, capsys):
    rows = cohort(tmp_path)
    for r in rows:
        Path(r["path"]).write_bytes(b"solid broken\n")
    manifest = write_table(tmp_path / "m.csv", rows)
    code, out, _ = run(["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 1 and "0 of 6 meshes computed; wrote failures.csv, study.json, report.html, report.md" in out
    assert not (tmp_path / "r" / "gps.csv").exists() and len(table(tmp_path / "r" / "failures.csv")) == 6


def _entries(cache):
    return sorted(Path(cache).rglob("*.npz"))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "folder"])
def test_torn_cache_entries_are_recomputed_and_replaced(damage, tmp_path, capsys):
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path))
    argv = ["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r", "--cache", tmp_path / "cache"]
    assert run(argv, capsys)[0] == 0
    first = table(tmp_path / "r" / "gps.csv")
    for entry in _entries(tmp_path / "cache"):  # every entry torn: the worst case
        data = entry.read_bytes()
        entry.unlink()
        if damage == "folder":
            entry.mkdir()
        else:
            entry.write_bytes({"truncate": data[:100], "garbage": os.urandom(300), "empty": b""}[damage])
    code, out, err = run(argv, capsys)
    assert code == 0 and err.count("is unreadable") == 6 and "6 of 6 meshes computed; wrote gps.csv" in out
    assert table(tmp_path / "r" / "gps.csv") == first  # the same numbers, none lost
    assert "note: cache entry" in (tmp_path / "r" / "report.md").read_text()
    if damage != "folder":  # replaced: the next run reads them
        assert all(read_entry(e, 5)[0] is not None for e in _entries(tmp_path / "cache"))


@pytest.mark.parametrize(
    "edit",
    [
        lambda lam: np.zeros_like(lam),
        lambda lam: -lam,
        lambda lam: lam[::-1].copy(),
        lambda lam: np.where(np.arange(len(lam)) == 2, np.nan, lam),
        lambda lam: lam[:-1],
    ],
    ids=["zeros", "negative", "unsorted", "nan", "too-few"],
)
def test_entries_that_are_no_spectrum_are_recomputed(edit, tmp_path, capsys):
    """An entry is checked before use: k finite, strictly positive, ascending eigenvalues (once: zeros
    were used as they were). What a valid-looking edit does is the trust model's (README)."""
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path))
    argv = ["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r", "--cache", tmp_path / "cache"]
    assert run(argv, capsys)[0] == 0
    first = table(tmp_path / "r" / "gps.csv")
    for entry in _entries(tmp_path / "cache"):
        with np.load(entry) as data:
            fields = {name: data[name] for name in data.files}
        fields["eigenvalues"] = edit(fields["eigenvalues"])
        np.savez(entry, **fields)
    code, out, err = run(argv, capsys)
    assert code == 0 and err.count("holds no valid result; recomputed") == 6, err
    assert table(tmp_path / "r" / "gps.csv") == first  # recomputed: the same numbers


def test_a_cache_that_cannot_be_written_costs_the_reuse_not_the_results(tmp_path, capsys):
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path))
    (tmp_path / "cachefile").write_text("not a folder")
    code, out, err = run(
        ["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r", "--cache", tmp_path / "cachefile"], capsys
    )
    assert code == 0 and "cannot be written" in err and "computing without it" in err
    assert "6 of 6 meshes computed" in out and len(table(tmp_path / "r" / "gps.csv")) == 6
    # Every shard folder name taken by a file: each entry write fails, each result is kept.
    cache = tmp_path / "cache"
    cache.mkdir()
    for i in range(256):
        (cache / f"{i:02x}").write_text("")
    code, out, err = run(["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r2", "--cache", cache], capsys)
    assert code == 0 and err.count("result kept, but cannot write") == 6
    assert len(table(tmp_path / "r2" / "gps.csv")) == 6


def _spheres(*radii) -> Mesh:
    parts = [icosphere(2, radius=r) for r in radii]
    V = np.vstack([p.vertices + [3.0 * i, 0, 0] for i, p in enumerate(parts)])
    offsets = np.cumsum([0] + [p.n_vertices for p in parts[:-1]])
    return Mesh(V, np.vstack([p.faces + o for p, o in zip(parts, offsets)]), "spheres")


def test_repairs_that_remove_area_are_reported_or_refused(tmp_path, capsys):
    meshes = {0: _spheres(1.0, 0.3), 1: _spheres(1.0, 1.0, 1.0)}  # a speck; three equal bones
    rows = cohort(tmp_path, mesh=lambda i: meshes.get(i, bone_phantom(i + 1, level=1)))
    manifest = write_table(tmp_path / "m.csv", rows)
    code, out, err = run(["study", "--manifest", manifest, *STUDY, "--repair", "-o", tmp_path / "r"], capsys)
    assert code == 1 and "repair refused: it would remove 67% of the surface area" in err
    (failure,) = table(tmp_path / "r" / "failures.csv")
    assert failure["subject"] == "a1" and "leaving a fragment" in failure["reason"]
    (repaired,) = table(tmp_path / "r" / "repairs.csv")
    small = face_areas(icosphere(2, radius=0.3).vertices, icosphere(2).faces).sum()
    big = face_areas(icosphere(2).vertices, icosphere(2).faces).sum()
    # STL stores float32 coordinates: areas move by ~1e-7 relative, the share by less.
    assert repaired["subject"] == "a0" and abs(float(repaired["area_removed"]) - small / (small + big)) < 1e-6
    assert "repair removed 8.3% of the area" in (tmp_path / "r" / "report.md").read_text()
    code, _, err = run(["gps", rows[1]["path"], "--repair", "-k", "5", "-o", tmp_path / "g.csv", "-q"], capsys)
    assert code == 1 and "repair refused" in err


def test_a_study_holding_the_folder_refuses_a_second(tmp_path, capsys):
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path))
    out = tmp_path / "r"
    with output_lock(out):
        code, _, err = run(["study", "--manifest", manifest, *STUDY, "-o", out], capsys)
    assert code == 1 and f"another carpalspec study is writing here (process {os.getpid()})" in err
    assert [p.name for p in out.rglob("*") if p.is_file()] == [".carpalspec-study.lock"]  # nothing written
    assert run(["study", "--manifest", manifest, *STUDY, "-o", out], capsys)[0] == 0  # released


def test_two_concurrent_studies_on_one_folder(tmp_path):
    """Started together: one runs, the other is refused at once (or both run one after the
    other); either way the folder ends complete, every matrix the report lists present."""
    subprocess.run(
        CARPALSPEC
        + [
            "study",
            "--subjects",
            "3",
            "--bones",
            "lunate,scaphoid",
            "--coordinates",
            "3",
            "-o",
            tmp_path / "seed",
            "-q",
            "--classifier-permutations",
            "5",
            "--no-cache",
            "--no-figures",
        ],
        check=True,
    )  # only to write the phantom cohort
    manifest = tmp_path / "seed" / "phantom_cohort" / "manifest.csv"
    argv = CARPALSPEC + [
        "study",
        "--manifest",
        str(manifest),
        "--coordinates",
        "3",
        "--jobs",
        "1",
        "-q",
        "--classifier-permutations",
        "5",
        "--no-figures",
        "-o",
        str(tmp_path / "r"),
        "--no-cache",
    ]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    codes = sorted(c for c, _ in results)
    assert codes in ([0, 0], [0, 1])
    if codes == [0, 1]:
        assert "another carpalspec study is writing here" in [e for c, e in results if c == 1][0]
    matrices = sorted(p.name for p in (tmp_path / "r" / "distance_matrices").iterdir())
    assert matrices == ["lunate_left.csv", "lunate_right.csv", "scaphoid_left.csv", "scaphoid_right.csv"]
    assert len(table(tmp_path / "r" / "gps.csv")) == 24


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        text = (task / "children").read_text().split()
        out += [int(c) for c in text]
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def _start_study(out: Path, *extra):
    argv = CARPALSPEC + [
        "study",
        "--subjects",
        "4",
        "--jobs",
        "2",
        "--coordinates",
        "3",
        "--permutations",
        "50",
        "--classifier-permutations",
        "5",
        "--no-figures",  # the runs, signals and files are under test here, not the figures
        "-o",
        str(out),
        *extra,
    ]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # Events, not a clock: a progress line per 10% of the meshes, and gps.csv once the first
    # meshes are written; the study is then under way with most of its meshes still to do.
    read_until(proc.stderr, lambda line: line.startswith("[") and (out / "gps.csv").exists())
    return proc, argv


@pytest.mark.parametrize("how, code, word", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")])
def test_sigterm_and_sigint_keep_what_was_computed_and_stop_the_workers(how, code, word, tmp_path):
    out = tmp_path / "r"
    proc, argv = _start_study(out)
    workers = _children(proc.pid)
    proc.send_signal(how)
    assert proc.wait(timeout=60) == code
    assert f"carpalspec: {word}; tables written so far are complete" in proc.stderr.read()
    kept = table(out / "gps.csv")
    assert 0 < len(kept) < 144
    assert workers and all(wait_for_exit(w) for w in workers)  # once: loky's workers lived on for ~5 minutes
    if how == signal.SIGINT:  # the rerun is the same code path after either signal
        return
    rerun = subprocess.run(argv + ["-q"], capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0 and "144 of 144 meshes computed" in rerun.stdout
    assert "holds a study that stopped before its end: its files are replaced" in rerun.stderr
    assert read_study(out).record["n_meshes"] == 144  # finished: the mark of the stopped run is gone
    again = {r["path"]: r for r in table(out / "gps.csv")}
    assert all(again[r["path"]] == r for r in kept)  # the kept rows, bit for bit


def test_kill_9_tears_no_file_and_leaves_no_stale_lock(tmp_path):
    out = tmp_path / "r"
    proc, _ = _start_study(out)
    proc.kill()
    proc.wait(timeout=30)
    for path in out.rglob("*.csv"):
        if not path.name.startswith("."):  # a temporary file may stay; a named one is whole
            with open(path, newline="") as f:
                rows = list(csv.reader(f))
            assert rows and len({len(r) for r in rows}) == 1, path
    with output_lock(out):  # taken at once: the killed study left no lock behind
        pass
    # The folder says it holds a run that stopped: read_study refuses it, or reads what was kept.
    with pytest.raises(CarpalspecError, match="stopped before its end .* may mix two runs"):
        read_study(out)
    assert len(read_study(out, allow_incomplete=True).gps) == len(table(out / "gps.csv")) > 0


@pytest.fixture
def silent_server():
    """A TCP server that accepts connections and never says a word."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held = []

    def accept():
        while True:
            try:
                held.append(server.accept()[0])
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}"
    server.close()
    for c in held:
        c.close()


def test_a_scheduler_that_never_answers_is_an_error_within_the_timeout(silent_server):
    pytest.importorskip("distributed", reason="the 'distributed' extra is not installed")
    from carpalspec.errors import CarpalspecError
    from carpalspec.study.batch import dask_client

    # A hang (once: > 90 s) becomes a failure at the guard; the check is that it raises at all.
    with hang_guard(60), pytest.raises(CarpalspecError, match="no answer within 2 s"):
        with dask_client(silent_server, timeout="2s"):
            pass


def test_a_full_disk_during_a_study_is_one_sentence(tmp_path):
    """Under a 2 kB file-size limit (a full disk to a writer) no cache entry and no gps.csv can
    be written: a note per entry, then exit 1 naming gps.csv, no traceback; the rerun works."""
    import resource

    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path))

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))

    argv = CARPALSPEC + ["study", "--manifest", str(manifest), *STUDY, "-o", str(tmp_path / "r")]
    done = subprocess.run(argv, capture_output=True, text=True, preexec_fn=limit, timeout=120)
    assert done.returncode == 1 and "Traceback" not in done.stderr
    assert "gps.csv: File too large (the disk is full, or a quota or file-size limit is reached)" in done.stderr
    assert done.stderr.count("result kept, but cannot write") == 6 and not (tmp_path / "r" / "gps.csv").exists()
    rerun = subprocess.run(argv, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0 and "6 of 6 meshes computed" in rerun.stdout


@pytest.mark.parametrize("link", [".carpalspec-study.lock", "distance_matrices", "table1.csv"])
def test_a_link_in_the_study_folder_is_never_followed(link, tmp_path, capsys):
    """A link in -o, where the study would write, lock or remove: a sentence and exit 1, nothing outside
    touched (once: the lock's target truncated, an outside folder's *_*.csv deleted)."""
    manifest = write_table(tmp_path / "m.csv", cohort(tmp_path))
    outside, out = tmp_path / "outside", tmp_path / "r"
    outside.mkdir()
    out.mkdir()
    (outside / "lunate_right.csv").write_text("precious\n")
    (outside / "notes.txt").write_text("precious\n")
    target = outside if link == "distance_matrices" else outside / "notes.txt"
    (out / link).symlink_to(target, target_is_directory=target.is_dir())
    code, _, err = run(["study", "--manifest", manifest, *STUDY, "-o", out], capsys)
    assert code == 1 and "symbolic link" in err and "Traceback" not in err
    assert (outside / "lunate_right.csv").read_text() == "precious\n"
    assert (outside / "notes.txt").read_text() == "precious\n"
    assert sorted(p.name for p in outside.iterdir()) == ["lunate_right.csv", "notes.txt"]


@pytest.mark.filterwarnings("error::RuntimeWarning")  # once: a quantile of NaNs warned on stderr
def test_a_cohort_of_one_mesh_copied_for_every_subject_is_said(tmp_path, capsys):
    """Every subject the same mesh: zero covariance in every test, a reason per cell and exit 0
    (once: LinAlgError 'not positive definite' from the shrinkage test's Cholesky factor)."""
    rows = cohort(tmp_path)
    for r in rows:
        r["path"] = rows[0]["path"]
    manifest = write_table(tmp_path / "m.csv", rows)
    code, _, err = run(["study", "--manifest", manifest, *STUDY, "-o", tmp_path / "r"], capsys)
    assert code == 0 and "Traceback" not in err and "LinAlgError" not in err
    (row,) = table(tmp_path / "r" / "table1.csv")
    assert "every subject has the same GPS" in row["reason"] and row["permutation_p"] == ""


def test_sigint_while_gmsh_fills_a_solid_is_an_interrupt_not_a_kill(tmp_path):
    """gmsh's API would put SIGINT back to its default (death, nothing cleaned up) while it fills a
    surface; carpalspec keeps Python's handler, so the run ends as any interrupted run does."""
    pytest.importorskip("gmsh")
    for i in range(6):
        save_mesh(tmp_path / "in" / f"s{i}.stl", icosphere(3))
    out = tmp_path / "gps.csv"
    argv = CARPALSPEC + ["gps", str(tmp_path / "in"), "-k", "5", "--domain", "solid", "--tet-edge", "0.02"]
    proc = subprocess.Popen([*argv, "--jobs", "1", "-o", str(out)], stderr=subprocess.PIPE, text=True)
    read_until(proc.stderr, lambda line: line.startswith("[") and out.exists())  # a mesh written, more to go
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=120) == 130  # a kill by the signal would be -2
    assert "carpalspec: interrupted; tables written so far are complete" in proc.stderr.read()
    assert 1 <= len(table(out)) < 6
