"""Hostile input through the command line: malformed and odd files, odd names, bad options,
outputs that would destroy inputs or cannot be written. Every case asserts the exit code,
the message, and what is kept. (Cohorts, caches, interrupts and concurrency:
test_hostile_runs.py.)"""

import csv
import functools
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import hang_guard
from conftest import run_cli as run

from carpalspec import save_mesh
from carpalspec.io import format_iv
from carpalspec.phantoms import bone_phantom, icosphere

GOOD = icosphere(1)  # 42 vertices: every solve below takes milliseconds
K = ["-k", "5"]


def table(path):
    with open(path, newline="", encoding="utf-8", errors="surrogateescape") as f:
        return list(csv.DictReader(f))


@functools.lru_cache
def valid(suffix: str, binary: bool = True) -> bytes:
    """The bytes of GOOD written as ``suffix`` by pyvista (binary or ASCII)."""
    import tempfile

    import pyvista as pv

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"good{suffix}"
        poly = pv.PolyData.from_regular_faces(GOOD.vertices, GOOD.faces)
        poly.save(path, binary=binary)
        return path.read_bytes()


def ascii_stl(mesh, scale=1.0) -> bytes:
    lines = ["solid good"]
    for f in mesh.faces:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += [f"vertex {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in mesh.vertices[f] * scale]
        lines += ["endloop", "endfacet"]
    return ("\n".join(lines + ["endsolid good"]) + "\n").encode()


def obj_text(mesh, corner="{i}") -> bytes:
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in mesh.vertices]
    lines += ["vt 0 0", "vn 0 0 1"]
    lines += ["f " + " ".join(corner.format(i=i + 1) for i in f) for f in mesh.faces]
    return ("\n".join(lines) + "\n").encode()


def off_text(V, F) -> bytes:
    return (
        f"OFF\n{len(V)} {len(F)} 0\n"
        + "".join(f"{x} {y} {z}\n" for x, y, z in V)
        + "".join(f"3 {a} {b} {c}\n" for a, b, c in F)
    ).encode()


TRI = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
IV = format_iv(GOOD.vertices, GOOD.faces)
PLY_HEADER_END = valid(".ply").index(b"end_header") + len(b"end_header\n")

# (file name, its bytes, a fragment the message must hold)
MALFORMED = [
    ("empty.stl", lambda: b"", "the file is empty"),
    ("blank.obj", lambda: b"  \n\t\n", "the file is empty"),
    ("truncated_binary.stl", lambda: valid(".stl")[:-30], "size does not match the triangle count"),
    (
        "solid_header_binary.stl",
        lambda: b"solid exported by CAD".ljust(80) + valid(".stl")[80:-30],
        "header announces 80 triangles",
    ),
    ("no_endsolid.stl", lambda: ascii_stl(GOOD).rsplit(b"endsolid", 1)[0], "without its closing 'endsolid'"),
    ("bad_vertex.stl", lambda: ascii_stl(GOOD).replace(b"vertex", b"vertex x", 1), "malformed vertex line"),
    (
        "four_vertices.stl",
        lambda: b"solid x\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nvertex 0 0 1\nendsolid x\n",
        "4 vertex lines",
    ),
    ("random_bytes.stl", lambda: np.random.default_rng(7).bytes(1000), "neither a binary STL"),
    ("overflow.stl", lambda: ascii_stl(GOOD, scale=1e300), "overflow"),
    ("underflow.stl", lambda: ascii_stl(GOOD, scale=1e-200), "underflow"),
    ("nan.off", lambda: off_text(np.vstack([GOOD.vertices[:-1], [np.nan, 0, 0]]), GOOD.faces), "NaN or infinite"),
    ("count.off", lambda: b"OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n", "announces 4 vertices and 4 faces"),
    ("words.off", lambda: b"OFF\n3 1 0\n0 0 zero\n1 0 0\n0 1 0\n3 0 1 2\n", "not a valid OFF file"),
    ("twogon.off", lambda: b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n", "fewer than 3 vertices"),
    ("range.off", lambda: b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", "out of range"),
    ("header_only.off", lambda: b"OFF\n", "not a valid OFF file"),
    ("index99.obj", lambda: obj_text(GOOD).replace(b"f 1 ", b"f 99 ", 1), "vertex index 99 is out of range"),
    ("index0.obj", lambda: (TRI + "f 0 1 2\n").encode(), "vertex index 0 is out of range"),
    ("short_vertex.obj", lambda: b"v 0 0\n", "line 1: a vertex with fewer than three coordinates"),
    ("word_vertex.obj", lambda: b"v a b c\n", "line 1: a vertex that is not three numbers"),
    ("twogon.obj", lambda: b"v 0 0 0\nv 1 0 0\nf 1 2\n", "line 3: a face with fewer than 3 corners"),
    ("word_index.obj", lambda: (TRI + "f a 2 3\n").encode(), "'a' is not a vertex index"),
    ("points_only.obj", lambda: TRI.encode(), "no triangles could be read"),
    ("brace.iv", lambda: IV.rstrip()[:-1].encode(), "a '}' is missing"),
    ("no_header.iv", lambda: IV.split("\n", 1)[1].encode(), "no '#Inventor' or '#VRML' header"),
    ("utf16.iv", lambda: IV.encode("utf-16"), "header"),
    ("inline.wrl", lambda: b'#VRML V2.0 utf8\nInline { url "other.wrl" }\n', "Inline includes another file"),
    ("proto.wrl", lambda: b"#VRML V2.0 utf8\nPROTO Bone [] { }\n", "PROTO defines new node types"),
    (
        "words.iv",
        lambda: b"#Inventor V2.1 ascii\nSeparator { Coordinate3 { point [ a b c ] } }",
        "'a', which is not a number",
    ),
    ("range.iv", lambda: format_iv(GOOD.vertices, GOOD.faces + np.array([0, 0, 100])).encode(), "out of range"),
    ("trunc60.ply", lambda: valid(".ply")[: int(0.6 * len(valid(".ply")))], "truncated?"),
    ("trunc95.ply", lambda: valid(".ply")[: int(0.95 * len(valid(".ply")))], "truncated?"),
    ("header_only.ply", lambda: valid(".ply")[:PLY_HEADER_END], "truncated?"),
    ("ascii_trunc.ply", lambda: valid(".ply", binary=False)[:-300], "truncated?"),
    ("bad_format.ply", lambda: b"ply\nformat utf9 1.0\nend_header\n", "PLY header line 'format utf9 1.0'"),
    (
        "no_faces.ply",
        lambda: (
            valid(".ply", binary=False).split(b"element face")[0]
            + b"end_header\n"
            + b"\n".join(valid(".ply", binary=False).split(b"end_header\n")[1].splitlines()[:42])
            + b"\n"
        ),
        "PLY without faces",
    ),
    ("trunc40.vtk", lambda: valid(".vtk")[: int(0.4 * len(valid(".vtk")))], "truncated?"),
    ("trunc80.vtk", lambda: valid(".vtk")[: int(0.8 * len(valid(".vtk")))], "truncated?"),
    ("trunc_ascii.vtk", lambda: valid(".vtk", binary=False)[:-100], "truncated?"),
    (
        "points_high.vtk",
        lambda: valid(".vtk", binary=False).replace(b"POINTS 42", b"POINTS 92"),
        "POINTS announces 276 values, but POLYGONS comes after 126",
    ),
    (
        "offsets.vtk",
        lambda: valid(".vtk", binary=False).replace(b"POLYGONS 81", b"POLYGONS 80"),
        "CONNECTIVITY does not follow the 80 OFFSETS",
    ),
    (
        "unknown_type.vtk",
        lambda: valid(".vtk", binary=False).replace(b"POINTS 42 double", b"POINTS 42 quad"),
        "data type b'quad' is not supported",
    ),
    (
        "unstructured.vtk",
        lambda: (
            b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET UNSTRUCTURED_GRID\n"
            b"POINTS 3 float\n0 0 0 1 0 0 0 1 0\nCELLS 1 2\n1 0\nCELL_TYPES 1\n1\n"
        ),
        "no polygons",
    ),
    ("no_points.vtk", lambda: b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\n", "legacy VTK without POINTS"),
    (
        "no_cells.vtk",
        lambda: b"# vtk DataFile Version 3.0\nx\nASCII\nDATASET POLYDATA\nPOINTS 1 float\n0 0 0\n",
        "the file holds no polygons",
    ),
    ("trunc.vtp", lambda: valid(".vtp")[:-200], "truncated or corrupt .vtp file"),
    (
        "duplicate.ply",
        lambda: valid(".ply").replace(b"property float y", b"property float x"),
        "corrupt PLY file (ValueError: field 'x' occurs more than once)",
    ),
    ("not_vtk.vtp", lambda: b'<?xml version="1.0"?>\n<foo/>\n', "not a VTK PolyData file"),
    (
        "negative.vtp",
        lambda: valid(".vtp").replace(b'NumberOfPoints="42"', b'NumberOfPoints="-1"'),
        'NumberOfPoints="-1" is negative',
    ),  # VTK's reader aborts the interpreter on this one
    ("points.xyz", lambda: b"0 0 0\n1 0 0\n", "unknown mesh format '.xyz'"),
]


@pytest.mark.parametrize("name, content, fragment", MALFORMED, ids=[m[0] for m in MALFORMED])
def test_malformed_file_is_refused_and_the_others_kept(name, content, fragment, tmp_path, capsys):
    bad, good = tmp_path / name, tmp_path / "good.stl"
    bad.write_bytes(content())
    save_mesh(good, GOOD)
    out = tmp_path / "gps.csv"
    code, _, err = run(["gps", bad, good, "-o", out, *K, "-q"], capsys)
    assert code == 1
    assert f"carpalspec: {bad}" in err and fragment in err and "Traceback" not in err
    assert [r["mesh"] for r in table(out)] == [str(good)]  # the good mesh's result is kept
    (failure,) = table(tmp_path / "gps_failures.csv")
    assert failure["mesh"] == str(bad) and fragment in failure["reason"]


ODD_NAMES = [
    "with space.stl",
    "ünïcödé_é.stl",
    os.fsdecode(b"latin1_\xe9\xff.stl"),
    os.fsdecode(b"latin1_\xe9.vtp"),
    "-dash.stl",
    'comma,"quote".stl',
    "UPPER.STL",
    "x" * 250 + ".stl",
    "new\nline.stl",
    "tab\tname.stl",
]


@pytest.mark.parametrize("name", ODD_NAMES, ids=range(len(ODD_NAMES)))
def test_odd_file_names_are_read_and_written_back_exactly(name, tmp_path, capsys):
    path = tmp_path / name
    save_mesh(path, GOOD)
    out = tmp_path / "gps.csv"
    code, _, err = run(["gps", path, "-o", out, *K, "-q"], capsys)
    assert code == 0 and err == ""
    (row,) = table(out)
    assert row["mesh"] == str(path)  # byte for byte, also when the name is not UTF-8
    code, stdout, _ = run(["check", path, "-o", tmp_path / "check.csv"], capsys)
    assert code == 0 and "ok" in stdout
    assert table(tmp_path / "check.csv")[0]["name"] == str(path)


# Options out of range: refused by the parser (exit 2) naming the option, before any work.
BAD_OPTIONS = [
    (["gps", "{mesh}", "-k", "0"], "-k: must be in [1, 2000]"),
    (["gps", "{mesh}", "-k", "-3"], "-k: must be in [1, 2000]"),
    (["gps", "{mesh}", "-k", "x"], "-k: not an integer"),
    (["gps", "{mesh}", "--tol", "0"], "--tol: must be in [1e-14, 0.01]"),
    (["gps", "{mesh}", "--tol", "nan"], "--tol: must be in [1e-14, 0.01]"),
    (["gps", "{mesh}", "--tol", "-1"], "--tol: must be in [1e-14, 0.01]"),
    (["gps", "{mesh}", "--tol", "inf"], "--tol: must be in [1e-14, 0.01]"),
    (["gps", "{mesh}", "--stiffness", "bogus"], "--stiffness: invalid choice"),
    (["gps", "{mesh}", "--boundary", "robin"], "--boundary: invalid choice"),
    (["reconstruct", "{mesh}", "--eigenfunctions", "1"], "--eigenfunctions: must be in [2, 2000]"),
    (["reconstruct", "{mesh}", "--write-k", "0"], "--write-k: expected positive numbers"),
    (
        ["reconstruct", "{mesh}", "--eigenfunctions", "10", "--write-k", "20"],
        "--write-k 20 exceeds --eigenfunctions 10",
    ),
    (["reconstruct", "{mesh}", "--format", "xyz"], "--format: invalid choice"),
    (["render", "{mesh}", "--modes", "0"], "--modes: expected positive numbers"),
    (["render", "{mesh}", "--recon", "x"], "--recon: not a list of numbers"),
    (["robustness", "{mesh}", "--jitter", "-1"], "--jitter: must be in [0, 1)"),
    (["robustness", "{mesh}", "--jitter", "nan"], "--jitter: must be in [0, 1)"),
    (["robustness", "{mesh}", "--reductions", "0"], "--reductions: must be in (0, 1)"),
    (["robustness", "{mesh}", "--reductions", "0.5,1.5"], "--reductions: must be in (0, 1)"),
    (["robustness", "{mesh}", "--reductions", "half"], "--reductions: not a number"),
    (["robustness", "{mesh}", "--seed", "-2"], "--seed: must be >= 0"),
    (["study", "--seed", "-1"], "--seed: must be >= 0"),
    (["study", "--subjects", "0"], "--subjects: must be in [2, 500]"),
    (["study", "--subjects", "1"], "--subjects: must be in [2, 500]"),
    (["study", "--coordinates", "0"], "--coordinates: must be in [1, 2000]"),
    (["study", "--coordinates", "40"], "--coordinates 40 exceeds -k 30"),
    (["study", "--classifier-permutations", "-1"], "--classifier-permutations: must be in [1, 1000000]"),
    (["study", "--permutations", "0"], "--permutations: must be in [1, 1000000]"),
    (["study", "--jobs", "-1"], "--jobs: must be in [0, 1024]"),
    (["study", "--workers", "0"], "--workers: must be in [1, 1024]"),
    (["study", "--size-effect", "5"], "--size-effect: must be in [-0.5, 1]"),
    (["study", "--shape-effect", "nan"], "--shape-effect: must be in [-0.5, 1]"),
    (["study", "--scheduler", "garbage://nowhere"], "--scheduler: not a Dask scheduler address"),
    (["study", "--scheduler", "tcp://127.0.0.1:notaport"], "--scheduler: not a Dask scheduler address"),
    (["study", "--scheduler", "tcp://host:70000"], "--scheduler: not a Dask scheduler address"),
    (["study", "--scheduler", "ucx://host:8786"], "--scheduler: ucx:// schedulers are not supported"),
    (["study", "--scheduler", "tls://host:8786"], "--scheduler: tls:// schedulers are not supported"),
    (["study", "--scheduler", "ws://host:8786"], "--scheduler: ws:// schedulers are not supported"),
    (["study", "--scheduler", "tcp://[::1]:70000"], "--scheduler: not a Dask scheduler address"),
    (["study", "--folder", "{dir}", "--pattern", "{{1x}}_{{side}}_{{bone}}.stl"], "{1x} is not a field name"),
    (["study", "--folder", "{dir}", "--pattern", "{{subject_{{side}}_{{bone}}.stl"], "unbalanced brace"),
    (["study", "--folder", "{dir}", "--pattern", "{{subject}}.stl"], "has no {side} field"),
    (["study", "--bones", "femur"], "--bones: unknown bone 'femur'"),
    (["study", "-k", "0"], "-k: must be in [1, 2000]"),
    (["study", "--manifest", "{mesh}", "--folder", "{dir}"], "give one of --manifest, --folder or --moore-db"),
    (["study", "--folder", "{dir}"], "--folder needs --pattern"),
    (["study", "--figure-format", "jpg"], "--figure-format: unknown figure format 'jpg' (known: png, pdf, svg)"),
    (["study", "--figure-format", "png,"], "--figure-format: unknown figure format ''"),
    (["study", "--dpi", "5"], "--dpi: must be in [50, 1200], got 5"),
    (["study", "--dpi", "nan"], "--dpi: must be in [50, 1200], got nan"),
    (["study", "--dpi", "300dpi"], "--dpi: not a number: '300dpi'"),
]


@pytest.mark.parametrize("argv, fragment", BAD_OPTIONS, ids=[" ".join(a[:1] + a[2:]) for a, _ in BAD_OPTIONS])
def test_bad_option_is_refused_before_any_work(argv, fragment, tmp_path, capsys):
    mesh = tmp_path / "in" / "bone.stl"
    save_mesh(mesh, GOOD)
    out = tmp_path / "out"
    argv = [a.format(mesh=mesh, dir=mesh.parent) for a in argv]
    code, stdout, err = run(argv + ["-o", out], capsys)
    assert code == 2 and fragment in err and "Traceback" not in err
    assert not out.exists() and os.listdir(mesh.parent) == ["bone.stl"]  # nothing computed, nothing written


def test_jobs_beyond_the_cores_are_capped_and_said(tmp_path, capsys):
    from carpalspec._pool import default_jobs, worker_count

    assert worker_count(1000, 8) == min(default_jobs(), 8) and worker_count(0, 1) == 1
    with pytest.raises(ValueError, match="n_jobs must be"):
        worker_count(-5, 3)
    code, _, err = run(
        [
            "study",
            "--subjects",
            "2",
            "--bones",
            "lunate",
            "--coordinates",
            "3",
            "-k",
            "5",
            "--classifier-permutations",
            "2",
            "--jobs",
            "1000",
            "-o",
            tmp_path / "r",
        ],
        capsys,
    )
    assert code == 0 and f"--jobs 1000: using {min(default_jobs(), 8)} (one per core and mesh)" in err


# Outputs that would replace an input or cannot be written: exit 2 before any work, inputs intact.
def _outputs(tmp):
    mesh = tmp / "bone.stl"
    return [
        (["check", mesh, "-o", mesh], "the extension says it is a mesh"),
        (["invariance", mesh, "-o", mesh], "the extension says it is a mesh"),
        (["reconstruct", mesh, "-o", mesh], "the extension says it is a mesh"),
        (["gps", mesh, "-o", mesh], "the extension says it is a mesh"),
        (["check", mesh, "-o", tmp / "link.csv"], f"would overwrite the input mesh {mesh}"),
        (["check", mesh, "--repair-to", tmp], f"would overwrite the input mesh {mesh}"),
        (["gps", tmp / "bone.vtp", "--write-vtp", tmp, "-o", tmp / "g.csv"], "would overwrite the input mesh"),
        (
            [
                "reconstruct",
                tmp / "bone.vtp",
                "--write-k",
                "1",
                "--format",
                "vtp",
                "--write-dir",
                tmp,
                "--eigenfunctions",
                "3",
                "-o",
                tmp / "r.csv",
            ],
            None,
        ),  # writes bone_k1.vtp: no clash, runs
        (["gps", mesh, "-o", tmp], "is a folder; give a file name"),
        (["gps", mesh, "-o", mesh / "gps.csv"], "is a file, not a folder"),
        (["check", mesh, "-o", tmp / "sub" / "x.csv"], None),  # a folder that does not exist yet: made
        (["render", mesh, "-o", mesh], "is a file; give a folder"),
        (["robustness", mesh, "-o", tmp / "notes.txt"], "is a file; give a folder"),
        (["study", "-o", tmp / "notes.txt"], "is a file; give a folder"),
        (["reconstruct", mesh, "--plot", tmp / "curves.jpg", "--eigenfunctions", "3"], "--plot"),
    ]


@pytest.mark.parametrize("case", range(15))
def test_output_that_would_destroy_an_input_is_refused(case, tmp_path, capsys):
    mesh = tmp_path / "bone.stl"
    save_mesh(mesh, GOOD)
    save_mesh(tmp_path / "bone.vtp", GOOD)
    os.link(mesh, tmp_path / "link.csv")  # another name of the same file
    (tmp_path / "notes.txt").write_text("mine")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    argv, fragment = _outputs(tmp_path)[case]
    code, _, err = run([*argv, "-q"] + (K if argv[0] in ("gps", "invariance") else []), capsys)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name in before}
    assert after == before  # no input, no foreign file touched
    if fragment is None:
        assert code == 0, err
    else:
        assert code == 2 and fragment in err and "Traceback" not in err


def _limited(limit_bytes):
    def set_limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return set_limit


def test_full_disk_keeps_the_previous_table(tmp_path):
    """A file-size limit (what a full disk looks like to a writer): one sentence, exit 1,
    and the table of the previous run is intact, no temporary file left."""
    for i in (1, 2):
        save_mesh(tmp_path / f"b{i}.stl", icosphere(i))
    exe = [sys.executable, "-m", "carpalspec.cli", "gps", "b1.stl", "b2.stl", "-o", "gps.csv", *K, "-q"]
    subprocess.run(exe, cwd=tmp_path, check=True)
    before = {name: (tmp_path / name).read_bytes() for name in ("gps.csv", "gps.json")}
    done = subprocess.run(exe, cwd=tmp_path, capture_output=True, text=True, preexec_fn=_limited(50))
    assert done.returncode == 1
    assert "cannot write gps.json: File too large (the disk is full" in done.stderr  # the first file written
    assert "Traceback" not in done.stderr and done.stderr.count("\n") == 1
    assert {name: (tmp_path / name).read_bytes() for name in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b1.stl", "b2.stl", "gps.csv", "gps.json"]


@pytest.mark.parametrize(
    "argv, written",
    [
        (["gps", "b.stl", "-o", "out/gps.csv", *K, "--write-vtp", "vtp"], "vtp/b.vtp"),
        (["render", "b.stl", "-o", "out", "--modes", "1", "--recon", "3", "--write-vtp", "vtp"], "vtp/b.vtp"),
        (["reconstruct", "b.stl", "-o", "out/r.csv", "--write-k", "3", "--format", "ply", "--write-dir", "vtp"],
         "vtp/b_k3.ply"),
    ],
    ids=["gps-vtp", "render-vtp", "reconstruct-ply"],
)  # fmt: skip
def test_a_full_disk_under_vtk_is_one_sentence_and_no_torn_mesh(argv, written, tmp_path):
    """VTK's writers fail on a full disk only through their log (once: exit 139 or 134, or a truncated
    .vtp renamed into place with exit 0): every mesh file is checked before its rename."""
    save_mesh(tmp_path / "b.stl", bone_phantom(2, level=3))
    (tmp_path / "vtp").mkdir()
    (tmp_path / "vtp" / Path(written).name).write_bytes(b"the previous file")
    exe = [sys.executable, "-m", "carpalspec.cli", *argv, "-q"]
    # 20 kB: the tables fit, a mesh file with its arrays does not
    done = subprocess.run(exe, cwd=tmp_path, capture_output=True, text=True, preexec_fn=_limited(20_000))
    assert done.returncode == 1, done.stderr
    assert "cannot write" in done.stderr and "Traceback" not in done.stderr
    assert (tmp_path / written).read_bytes() == b"the previous file"  # kept, not torn
    assert not [p for p in (tmp_path / "vtp").iterdir() if p.name.startswith(".")]  # no temporary left


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_outputs_honour_the_umask(umask, mode, tmp_path, capsys):
    save_mesh(tmp_path / "b.stl", GOOD)
    old = os.umask(umask)
    try:
        code, _, _ = run(
            ["gps", tmp_path / "b.stl", "-o", tmp_path / "out" / "gps.csv", *K, "-q", "--write-vtp", tmp_path / "out"],
            capsys,
        )
    finally:
        os.umask(old)
    assert code == 0
    for name in ("gps.csv", "gps.json", "b.vtp"):
        assert (tmp_path / "out" / name).stat().st_mode & 0o777 == mode, name


def test_mesh_that_cannot_be_read_is_a_failure_not_a_traceback(tmp_path, capsys):
    """An I/O error (here /proc/self/mem, which refuses reads at offset 0, even to root)."""
    bad, good = tmp_path / "io_error.stl", tmp_path / "good.stl"
    bad.symlink_to("/proc/self/mem")
    save_mesh(good, GOOD)
    code, _, err = run(["gps", bad, good, "-o", tmp_path / "gps.csv", *K, "-q"], capsys)
    assert code == 1 and f"{bad}: cannot be read (Input/output error)" in err
    assert [r["mesh"] for r in table(tmp_path / "gps.csv")] == [str(good)]


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads any file: permission cannot be denied")
def test_unreadable_mesh_is_a_failure_not_a_traceback(tmp_path, capsys):
    bad, good = tmp_path / "locked.stl", tmp_path / "good.stl"
    save_mesh(bad, GOOD)
    save_mesh(good, GOOD)
    bad.chmod(0)
    code, _, err = run(["gps", bad, good, "-o", tmp_path / "gps.csv", *K, "-q"], capsys)
    assert code == 1 and "Permission denied" in err and str(bad) in err
    assert [r["mesh"] for r in table(tmp_path / "gps.csv")] == [str(good)]


def test_vtk_with_polygons_and_strips_loses_no_triangle(tmp_path):
    import pyvista as pv

    from carpalspec import check_mesh, load_mesh

    F = GOOD.faces
    poly = pv.PolyData(GOOD.vertices, np.hstack([np.full((len(F) - 2, 1), 3), F[2:]]).ravel())
    poly.strips = np.hstack([[3, *F[0]], [3, *F[1]]])
    poly.save(tmp_path / "mixed.vtk")
    mesh = load_mesh(tmp_path / "mixed.vtk")
    assert mesh.n_faces == GOOD.n_faces and check_mesh(mesh).closed  # once 78 of 80: "open surface"


@pytest.mark.parametrize("corner", ["{i}/{i}/{i}", "{i}//{i}", "{i}/{i}", "-{i}"])
def test_obj_corners_with_texture_and_normals_stay_one_vertex(corner, tmp_path):
    from carpalspec import check_mesh, load_mesh

    text = obj_text(GOOD, corner)
    if corner.startswith("-"):  # relative indices: -1 is the last vertex so far
        text = obj_text(GOOD, "{i}")
        lines = text.decode().splitlines()
        n = GOOD.n_vertices
        text = "\n".join(
            ln if not ln.startswith("f ") else "f " + " ".join(str(int(i) - n - 1) for i in ln.split()[1:])
            for ln in lines
        ).encode()
    (tmp_path / "sphere.obj").write_bytes(text)
    mesh = load_mesh(tmp_path / "sphere.obj")
    np.testing.assert_array_equal(mesh.faces, GOOD.faces)
    assert check_mesh(mesh).ok and check_mesh(mesh).closed  # once: 798 duplicate vertices, 320 components


def test_a_mesh_of_bits_is_never_a_partial_result(tmp_path):
    """A broken OBJ with a valid prefix is refused whole: never the triangles before the fault."""
    from carpalspec import MeshReadError, load_mesh

    (tmp_path / "half.obj").write_bytes(obj_text(GOOD) + b"f 1 2 1000\n")
    with pytest.raises(MeshReadError, match="line 125: vertex index 1000 is out of range"):
        load_mesh(tmp_path / "half.obj")


@pytest.mark.parametrize("name", [os.fsdecode(b"latin1_\xe9\xff.stl"), "ünïcödé.stl"], ids=["latin1", "unicode"])
@pytest.mark.parametrize(
    "argv",
    [
        ["render", "-o", "{out}", "--write-vtp", "{out}", "--modes", "1", "--recon", "3"],
        ["robustness", *K, "--reductions", "0.5", "-o", "{out}"],
        [
            "reconstruct",
            "--eigenfunctions",
            "6",
            "-o",
            "{out}/r.csv",
            "--plot",
            "{out}/r.png",
            "--write-k",
            "3",
            "--format",
            "vtp",
            "--write-dir",
            "{out}",
        ],
        ["gps", *K, "--write-vtp", "{out}", "-o", "{out}/g.npz"],
        ["invariance", *K, "-o", "{out}/i.csv"],
    ],
    ids=["render", "robustness", "reconstruct", "gps-vtp", "invariance"],
)
def test_every_command_takes_names_that_are_not_ascii(name, argv, tmp_path, capsys):
    """Figure titles, VTK string arrays and tables once crashed on such names (surrogates not allowed,
    'non-ASCII characters that are not supported by VTK')."""
    save_mesh(tmp_path / name, GOOD)
    out = tmp_path / "out"
    code, _, err = run([a.replace("{out}", str(out)) for a in argv] + [tmp_path / name, "-q"], capsys)
    assert code == 0, err
    assert any(p.suffix in (".png", ".vtp", ".csv", ".npz") for p in out.iterdir())


@pytest.mark.parametrize("kind", ["object-array", "garbage", "empty-csv", "missing", "zero-eigenvalues"])
def test_a_cohort_table_that_is_none_is_one_sentence(kind, tmp_path, capsys):
    """robustness --cohort: once a traceback for an object-array .npz."""
    save_mesh(tmp_path / "b.stl", GOOD)
    table = tmp_path / ("c.csv" if kind == "empty-csv" else "c.npz")
    if kind == "object-array":
        np.savez(table, mesh=np.array([object()], dtype=object), area=np.ones(1), eigenvalues=np.ones((1, 5)))
    elif kind == "garbage":
        table.write_bytes(os.urandom(200))
    elif kind == "empty-csv":
        table.write_text("")
    elif kind == "zero-eigenvalues":
        np.savez(table, mesh=np.array(["a"]), area=np.ones(1), eigenvalues=np.zeros((1, 5)))
    code, _, err = run(["robustness", tmp_path / "b.stl", "--cohort", table, *K, "--reductions", "0.5",
                        "-o", tmp_path / "r"], capsys)  # fmt: skip
    assert code == 2 and f"--cohort {table}" in err and "Traceback" not in err, err
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("kind", ["loop", "dangling", "fifo"])
def test_a_mesh_path_that_is_no_file_fails_alone(kind, tmp_path, capsys):
    """A link loop, a dangling link or a FIFO among the meshes: that mesh's sentence, the others computed
    (once: a RuntimeError traceback before any mesh, or a read that blocked for ever)."""
    save_mesh(tmp_path / "good.stl", GOOD)
    odd = tmp_path / "odd.stl"
    if kind == "loop":
        odd.symlink_to(odd)
    elif kind == "dangling":
        odd.symlink_to(tmp_path / "gone.stl")
    else:
        os.mkfifo(odd)
    code, _, err = run(["gps", tmp_path / "good.stl", odd, *K, "-o", tmp_path / "g.csv"], capsys)
    assert code == 1 and "Traceback" not in err
    assert {"loop": "leads to no file", "dangling": "leads to no file", "fifo": "is a FIFO"}[kind] in err
    assert len(open(tmp_path / "g.csv").read().splitlines()) == 2  # the header and the good mesh


@pytest.mark.parametrize("kind", ["loop", "dangling", "fifo", "folder"])
@pytest.mark.parametrize("volume", [False, True])
def test_a_study_row_that_is_no_file_fails_alone(kind, volume, tmp_path):
    """The same in a study's batch, with and without its cache, for a mesh and for a label volume's
    detached data file (once: the batch read the FIFO itself and blocked for ever)."""
    from carpalspec.study.batch import GpsParameters, iter_gps

    odd = tmp_path / ("data.raw" if volume else "odd.stl")
    if kind == "loop":
        odd.symlink_to(odd)
    elif kind == "dangling":
        odd.symlink_to(tmp_path / "gone.stl")
    elif kind == "fifo":
        os.mkfifo(odd)
    else:
        odd.mkdir()
    if volume:
        dims = "DimSize = 10 10 10\nElementType = MET_UCHAR\n"
        (tmp_path / "odd.mhd").write_text(f"NDims = 3\n{dims}ElementDataFile = data.raw\n")
    save_mesh(tmp_path / "good.stl", GOOD)
    rows = [{"path": str(tmp_path / "good.stl")}, {"path": str(tmp_path / ("odd.mhd" if volume else "odd.stl"))}]
    rows[1] |= {"label": "1", "bone": "lunate"} if volume else {}
    for cache in (None, tmp_path / "cache"):
        with hang_guard(30):  # a guard against the hang, not a clock: the run takes 0.02 s
            results = sorted(iter_gps(rows, GpsParameters(k=4), cache_dir=cache), key=lambda r: r.index)
        assert results[0].ok and not results[1].ok
        reason = results[1].reason
        assert reason.startswith(rows[1]["path"] + ": ") and ("data" in reason) == volume
        link = "link that leads to no file" if volume else "link that leads to no file (a loop, or its target is gone)"
        assert {"loop": link, "dangling": link, "fifo": "is a FIFO", "folder": "is a folder"}[kind] in reason


def test_a_study_record_nested_beyond_reading_is_one_sentence(tmp_path):
    from carpalspec import CarpalspecError, read_study

    (tmp_path / "report.md").write_text("# x\n")
    (tmp_path / "study.json").write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(CarpalspecError, match="not a study record"):
        read_study(tmp_path)


def test_a_full_disk_under_write_vtu_keeps_the_previous_file(tmp_path):
    """The solid's writer goes through the same guarded layer: a short .vtu is never renamed into place."""
    pytest.importorskip("gmsh")
    (tmp_path / "solid.vtu").write_bytes(b"the previous file")
    code = (
        "import sys\n"
        "from carpalspec import solid_spectrum, OutputError\n"
        "from carpalspec.phantoms import icosphere\n"
        "from carpalspec.spectral import write_vtu\n"
        "spec = solid_spectrum(icosphere(2), 5, edge_fraction=0.1)\n"
        "try:\n"
        "    write_vtu('solid.vtu', spec)\n"
        "except OutputError as exc:\n"
        "    print(exc, file=sys.stderr)\n"
        "    sys.exit(1)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                          preexec_fn=_limited(20_000))  # fmt: skip
    assert done.returncode == 1 and "cannot write solid.vtu" in done.stderr, done.stderr
    assert (tmp_path / "solid.vtu").read_bytes() == b"the previous file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["solid.vtu"]  # no temporary left
