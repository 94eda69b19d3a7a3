"""The invariants every command keeps, checked for every command and every option its parser has.

- Nothing outside the outputs a command line names is created, changed or removed (inode, size,
  mtime, mode and content of everything else in the sandbox, the inputs included).
- The exit code is honest, every problem is a sentence, never a traceback.
- A link of either kind, or a FIFO, planted where a command writes is never followed or written
  through, and never hangs it.
- With stderr closed, no progress line lands on stdout.
- A value out of range is refused by the parser (exit 2) before any work: nothing is created.
- Results of synthetic input carry the mark in every file.
- Memory stays under a ceiling.

A new command or option joins by being in the parser: the tests enumerate them from it, and fail
until a command has a recipe here and an option a type (:class:`carpalspec.cli.options.PathValue`
for files and folders, a checking function for everything else).
"""

import argparse
import hashlib
import json
import os
import stat
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import hang_guard, oblique_affine, write_volume
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from carpalspec import load_mesh, save_mesh
from carpalspec._files import SYNTHETIC_COLUMN, marked_synthetic, truthy
from carpalspec.cli import build_parser, main
from carpalspec.cli.app import command_parsers, outputs
from carpalspec.cli.options import PathValue
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.viz.figure import SYNTHETIC_MARK

PARSER = build_parser()
COMMANDS = command_parsers(PARSER)


# -- the sandbox and each command's recipe ---------------------------------------------------------


def make_inputs(root: Path) -> None:
    """Small inputs of every kind a command reads, under ``root/in``: meshes, a label volume, a
    synthetic GPS table."""
    meshes = root / "in" / "meshes"
    save_mesh(meshes / "a.stl", icosphere(1))  # 42 vertices: milliseconds a solve
    save_mesh(meshes / "b.stl", bone_phantom(1, level=2))
    save_mesh(meshes / "c.stl", bone_phantom(2, level=2))
    with marked_synthetic():  # the same shapes as phantoms say they are (write_phantom_cohort's files)
        for name in ("a", "b", "c"):
            save_mesh(root / "in" / "phantoms" / f"{name}.vtp", load_mesh(meshes / f"{name}.stl"))
    labels = np.zeros((24, 20, 20), dtype=np.int16)
    grid = np.indices(labels.shape).transpose(1, 2, 3, 0) * 0.5
    labels[np.linalg.norm(grid - (5.5, 5.0, 5.0), axis=-1) < 3.5] = 2
    (root / "in" / "volumes").mkdir(parents=True)
    write_volume(root / "in" / "volumes" / "w.nii.gz", labels, oblique_affine(0.5))
    rng = np.random.default_rng(0)
    rows = [
        {"subject": f"{g}{i}", "group": g, "side": "right", "bone": "lunate", SYNTHETIC_COLUMN: True,
         **{f"gps_{j}": 0.1 + 0.01 * rng.standard_normal() + (0.004 if g == "m" and j == 1 else 0) for j in (1, 2, 3)}}
        for g in ("f", "m") for i in range(6)
    ]  # fmt: skip
    (root / "in" / "tables").mkdir(parents=True)
    pd.DataFrame(rows).to_csv(root / "in" / "tables" / "gps.csv", index=False)


@dataclass(frozen=True)
class Recipe:
    """A command line that does real work on the sandbox's inputs (paths relative to the sandbox)."""

    argv: tuple
    synthetic: bool = False  # its input is synthetic: every file it writes must say so


STUDY = ("-k", "5", "--subjects", "2", "--bones", "lunate", "--permutations", "50", "--classifier-permutations", "5")
RECIPES = {
    "check": Recipe(("check", "in/meshes/a.stl", "in/meshes/b.stl", "-o", "out/check.csv", "--repair-to", "out/fixed")),
    "gps": Recipe(("gps", "in/meshes", "-k", "5", "-o", "out/gps.csv", "--write-vtp", "out/vtp")),
    "invariance": Recipe(("invariance", "in/meshes/a.stl", "-k", "5", "-o", "out/invariance.csv")),
    "reconstruct": Recipe(
        (
            "reconstruct",
            "in/meshes/b.stl",
            "--eigenfunctions",
            "10",
            "-o",
            "out/recon.csv",
            "--plot",
            "out/recon.png",
            "--write-k",
            "5",
            "--write-dir",
            "out/surfaces",
        )
    ),
    "render": Recipe(("render", "in/meshes/b.stl", "--modes", "1", "--recon", "5", "-o", "out/renders")),
    "robustness": Recipe(("robustness", "in/meshes/b.stl", "-k", "5", "--reductions", "0.5", "-o", "out/rob")),
    "power": Recipe(
        (
            "power",
            "in/tables/gps.csv",
            "--bone",
            "lunate",
            "--coordinates",
            "3",
            "--sizes",
            "5",
            "--simulations",
            "20",
            "-o",
            "out/power",
        ),
        synthetic=True,
    ),
    "labels-to-mesh": Recipe(
        ("labels-to-mesh", "in/volumes/w.nii.gz", "--target-vertices", "200", "--format", "ply", "-o", "out/meshes")
    ),
    "correspond": Recipe(
        ("correspond", "in/meshes/b.stl", "in/meshes/c.stl", "-o", "out/map.csv", "--write-vtp", "out/vtp")
    ),
    "study": Recipe(("study", *STUDY, "--jobs", "1", "-o", "out/results"), synthetic=True),
    "operators": Recipe(
        ("operators", "in/meshes", "-k", "4", "--eigenfunctions", "8", "--alphas", "1", "-o", "out/ops")
    ),
}
CHEAP = sorted(set(RECIPES) - {"study"})  # the study's link cases have their own test (it takes seconds)


def on_phantoms(recipe: Recipe) -> Recipe | None:
    """The recipe on the phantoms' files instead of plain meshes (None where it reads no mesh)."""
    if not any(a.startswith("in/meshes") for a in recipe.argv):
        return None
    argv = tuple(a.replace("in/meshes", "in/phantoms").replace(".stl", ".vtp") for a in recipe.argv)
    return Recipe(argv, synthetic=True)


# The solid domain's runs: each surface tetrahedralised (coarsely, for the suite's time) and solved.
SOLID = ("--domain", "solid", "--tet-edge", "0.2")
SOLID_RUNS = {
    "gps": Recipe(("gps", "in/meshes", "-k", "5", *SOLID, "-o", "out/gps.csv", "--write-vtp", "out/vtp")),
    "invariance": Recipe(("invariance", "in/meshes/a.stl", "-k", "5", *SOLID, "-o", "out/invariance.csv")),
    "robustness": Recipe(("robustness", "in/meshes/b.stl", "-k", "5", "--reductions", "0.5", *SOLID, "-o", "out/rob")),
    "study": Recipe(("study", *STUDY, "--jobs", "1", *SOLID, "--no-figures", "-o", "out/results"), synthetic=True),
}
# The study's maps on the bone and shape models (every kind of file under local/), kept small.
LOCAL = ("--local", "--local-permutations", "19", "--shape-modes", "1", "--no-figures")
LOCAL_RUN = Recipe(("study", *STUDY, "--jobs", "1", *LOCAL, "-o", "out/results"), synthetic=True)
RUNS = {**{(c, "as given"): r for c, r in RECIPES.items()},
        ("study", "local"): LOCAL_RUN,
        **{(c, "on phantoms"): on_phantoms(r) for c, r in RECIPES.items() if on_phantoms(r)},
        **{(c, "solid"): r for c, r in SOLID_RUNS.items()},
        **{(c, "solid on phantoms"): on_phantoms(r) for c, r in SOLID_RUNS.items() if on_phantoms(r)}}  # fmt: skip


def output_paths(argv, root: Path) -> list[Path]:
    """The outputs the command line names, as the command itself finds them (by the options' types)."""
    args = PARSER.parse_args(list(argv))
    folders, tables = outputs(PARSER, args)
    return [root / p for p in folders + tables]


def is_output(path: Path, roots) -> bool:
    """``path`` lies in an output folder, is an output table or one of its companions, or is a folder
    on the way to an output (made for it)."""
    for root in roots:
        if path == root or root in path.parents or (path in root.parents and path.is_dir()):
            return True
        companion = path.name == root.name or path.name.startswith((root.stem + "_", root.stem + "."))
        if root.suffix and path.parent == root.parent and companion:  # a table (the recipes' have suffixes)
            return True
    return False


def snapshot(root: Path, roots) -> dict:
    """Everything under ``root`` but the outputs: kind, inode, size, mtime, mode and content digest."""
    state = {}
    for folder, subfolders, files in os.walk(root):
        for name in subfolders + files:
            path = Path(folder) / name
            if is_output(path, roots):
                continue
            info = os.lstat(path)
            if stat.S_ISREG(info.st_mode):
                content = hashlib.sha256(path.read_bytes()).hexdigest()
            elif stat.S_ISLNK(info.st_mode):
                content = os.readlink(path)
            else:
                content = None
            state[str(path.relative_to(root))] = (info.st_mode, info.st_ino, info.st_size, info.st_mtime_ns, content)
        subfolders[:] = [d for d in subfolders if not (Path(folder) / d).is_symlink()]
    return state


def assert_unchanged(before: dict, after: dict) -> None:
    created = sorted(set(after) - set(before))
    removed = sorted(set(before) - set(after))
    changed = sorted(k for k in set(before) & set(after) if before[k] != after[k])
    assert not (created or removed or changed), (
        f"outside the outputs: created {created}, removed {removed}, changed {changed}"
    )


def run_here(argv, root: Path, capsys) -> tuple[int, str, str]:
    """The command line run in this process with ``root`` as the working folder."""
    here = os.getcwd()
    os.chdir(root)
    try:
        code = main(list(argv))
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    finally:
        os.chdir(here)
    out = capsys.readouterr()
    return code, out.out, out.err


# The child's own peak: VmHWM of its address space. Not getrusage's ru_maxrss, which Linux carries
# across execve from the forking parent: under a parent of 1.2 GB a child that holds 10 MB reads 1.17 GB.
CHILD = """
import os, re, sys
from carpalspec.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
with open("/proc/self/status") as status:
    peak = re.search(r"VmHWM:\\s+(\\d+) kB", status.read()).group(1)
with open(os.environ["CARPALSPEC_TEST_RSS"], "w") as f:
    f.write(peak)
sys.exit(code)
"""


def run_child(argv, root: Path, *, close_stderr: bool = False):
    """The command line in a process of its own: ``(completed, peak resident memory in bytes)``."""
    rss = root / ".." / f"rss-{os.getpid()}-{close_stderr}"
    env = {**os.environ, "CARPALSPEC_TEST_RSS": str(rss)}
    streams = (
        {"stdout": subprocess.PIPE, "preexec_fn": lambda: os.close(2)} if close_stderr else {"capture_output": True}
    )
    run = subprocess.run([sys.executable, "-c", CHILD, *argv], cwd=root, env=env, text=True, timeout=600, **streams)
    peak = int(rss.read_text()) * 1024  # Linux: kilobytes
    rss.unlink()
    return run, peak


# -- the synthetic mark --------------------------------------------------------------------------------


def marked(path: Path) -> bool:
    """Whether a file says that it derives from synthetic data, by its kind."""
    suffix = path.suffix.lower()
    data = path.read_bytes()
    if suffix == ".csv":
        table = pd.read_csv(path, keep_default_na=False)
        return SYNTHETIC_COLUMN in table and all(truthy(v) for v in table[SYNTHETIC_COLUMN])
    if suffix == ".json":
        record = json.loads(data)
        return isinstance(record, dict) and truthy(record.get(SYNTHETIC_COLUMN, ""))
    if suffix in (".md", ".html"):
        return b"SYNTHETIC" in data
    if suffix == ".png":
        from PIL import Image

        with Image.open(path) as image:
            return image.text.get("Description") == SYNTHETIC_MARK
    if suffix in (".pdf", ".svg"):
        return SYNTHETIC_MARK.encode() in data
    if suffix in (".vtp", ".vtu"):
        return b'Name="synthetic"' in data
    if suffix in (".ply", ".stl", ".vtk", ".obj"):
        return b"SYNTHETIC" in data[:1024]
    raise AssertionError(f"{path}: a kind of output the harness cannot read the mark of: teach marked() its kind")


# Files a run keeps for itself, not results: the lock (a process id) and the cache (eigenvalues filed
# by the bytes of their mesh, read back by carpalspec only).
def own_file(path: Path, roots) -> bool:
    return path.name.endswith(".lock") or any(r / "cache" in path.parents for r in roots)


def written(roots) -> list[Path]:
    """Every file in the output folders, and every output table with its companions."""
    files = set()
    for root in roots:
        if root.is_dir():
            files.update(p for p in root.rglob("*") if p.is_file() and not p.is_symlink())
        elif root.parent.is_dir():
            files.update(p for p in root.parent.iterdir() if p.is_file() and is_output(p, [root]))
    return sorted(files)


# -- the parser: every command has a recipe, every option a type -----------------------------------------


def test_every_command_has_a_recipe():
    assert set(RECIPES) == set(COMMANDS), "give each new command a recipe in tests/test_invariants.py"


def _value_options(parser):
    for action in parser._actions:
        if action.help is argparse.SUPPRESS or action.nargs == 0 or isinstance(action, argparse._HelpAction):
            continue
        yield action


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_option_is_typed(command):
    """A value-taking option is checked by its type (or its choices): a file or folder says whether it
    is read or written (PathValue), and everything else is a function that refuses what is out of range."""
    untyped = [
        a.option_strings or [a.dest] for a in _value_options(COMMANDS[command]) if a.type is None and not a.choices
    ]
    assert not untyped, f"{command}: options without a type: {untyped}"


def _hostile_cases():
    for command in sorted(COMMANDS):
        for action in _value_options(COMMANDS[command]):
            if not action.option_strings or isinstance(action.type, PathValue) or action.type is None:
                continue
            yield command, action.option_strings[-1]


# Values a careless user or a script with a bug gives. Numbers beyond any size the work has (a billion
# permutations or workers) must meet a ceiling; "-1", NaN and infinities are never a count, a size or a
# share; an empty string or a control character is never a name.
HOSTILE_NUMBERS = ("nan", "inf", "-inf", "-1", "1e999", "", "1000000000000")
HOSTILE_TEXT = ("", "\x00", "a\nb")
NO_CEILING = {"--seed": "any non-negative integer is a seed"}


def _is_numeric(action) -> bool:
    for text in ("1", "3", "0.5"):
        try:
            value = action.type(text)
        except (argparse.ArgumentTypeError, ValueError, TypeError):
            continue
        values = value if isinstance(value, tuple) else (value,)
        return all(isinstance(v, (int, float)) for v in values)
    return False


@pytest.mark.parametrize("command, option", list(_hostile_cases()))
def test_hostile_values_are_refused_before_any_work(command, option, tmp_path, capsys):
    action = next(a for a in COMMANDS[command]._actions if option in a.option_strings)
    values = HOSTILE_NUMBERS if _is_numeric(action) else HOSTILE_TEXT
    if option in NO_CEILING:
        values = tuple(v for v in values if v != "1000000000000")
    make_inputs(tmp_path)
    before = snapshot(tmp_path, [])
    for value in values:
        code, out, err = run_here([*RECIPES[command].argv, option, value], tmp_path, capsys)
        assert code == 2, f"{command} {option} {value!r} was accepted (exit {code}): {err[-300:]}"
        assert option in err or "argument" in err, err
        assert_unchanged(before, snapshot(tmp_path, []))  # refused before any work: nothing created


# -- every command's run: nothing outside its outputs, honest, marked, bounded ----------------------------

# Peak resident memory of one command on the sandbox's small inputs: 0.25-0.41 GB measured (numpy,
# scipy, VTK and matplotlib loaded; render's off-screen VTK the most); 1.5 GB leaves room for the
# libraries' growth and catches a run that sizes something by an option instead of by its work (the
# 1200-dpi figures once took 1.2 GB).
MEMORY_CEILING = 1.5 * 2**30


@pytest.mark.parametrize("command, inputs", sorted(RUNS))
def test_a_run_changes_nothing_outside_its_outputs(command, inputs, tmp_path):
    recipe = RUNS[(command, inputs)]
    make_inputs(tmp_path)
    roots = output_paths(recipe.argv, tmp_path)
    before = snapshot(tmp_path, roots)
    run, peak = run_child(recipe.argv, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "Traceback" not in run.stderr, run.stderr
    assert_unchanged(before, snapshot(tmp_path, roots))
    files = written(roots)
    assert files, f"{command} wrote nothing into {roots}"
    assert not [p for p in files if ".tmp" in p.name], "a temporary file was left behind"
    results = [p for p in files if not own_file(p, roots)]
    if recipe.synthetic:
        unmarked = [str(p.relative_to(tmp_path)) for p in results if not marked(p)]
        assert not unmarked, f"{command}: results of synthetic input without the mark: {unmarked}"
    else:  # and only those: real data are never called synthetic
        wrongly = [str(p.relative_to(tmp_path)) for p in results if marked(p)]
        assert not wrongly, f"{command}: results of real input marked synthetic: {wrongly}"
    assert peak < MEMORY_CEILING, f"{command}: {peak / 2**30:.2f} GB resident"


@pytest.mark.parametrize("command", CHEAP)
def test_a_closed_stderr_sends_nothing_into_stdout(command, tmp_path, capsys):
    """Started with stderr closed (a daemon, a cron job), a command's stdout holds what it holds
    with stderr open: its progress lines go nowhere, never into a table printed or a file opened."""
    make_inputs(tmp_path / "a")
    make_inputs(tmp_path / "b")
    argv = RECIPES[command].argv
    code, stdout, _ = run_here(argv, tmp_path / "a", capsys)  # what stdout holds with stderr open
    closed, _ = run_child(argv, tmp_path / "b", close_stderr=True)
    assert closed.returncode == code == 0
    assert closed.stdout == stdout
    roots = output_paths(argv, tmp_path / "b")
    for path in written(roots):
        if path.suffix == ".csv":  # no progress line in a table either
            assert "carpalspec:" not in path.read_text(errors="replace") and "[1/" not in path.read_text(
                errors="replace"
            )


# -- links and FIFOs where a command writes ----------------------------------------------------------------


def _entries(argv, tmp_path, capsys) -> tuple[list[str], list[str]]:
    """``(folders, files)`` a run writes below its outputs, relative to the sandbox (a first run's)."""
    root = tmp_path / "first"
    make_inputs(root)
    assert run_here(argv, root, capsys)[0] == 0
    roots = output_paths(argv, root)
    below = [p for r in roots if r.is_dir() for p in r.rglob("*")]
    folders = sorted(str(p.relative_to(root)) for p in below if p.is_dir())
    files = sorted(str(p.relative_to(root)) for p in written(roots))
    return folders, files


def _plant(root: Path, entries, make) -> None:
    trap = root / "trap"
    trap.mkdir(exist_ok=True)
    for i, entry in enumerate(entries):
        target = root / entry
        target.parent.mkdir(parents=True, exist_ok=True)
        make(target, trap, i)


def _link_to_folder(target, trap, i):
    (trap / f"folder{i}").mkdir()
    (trap / f"folder{i}" / "canary.txt").write_text("kept")
    os.symlink(trap / f"folder{i}", target)


def _link_to_file(target, trap, i):
    (trap / f"file{i}").write_text("kept")
    os.symlink(trap / f"file{i}", target)


def _hard_link(target, trap, i):
    (trap / f"file{i}").write_text("kept")
    os.link(trap / f"file{i}", target)


def _fifo(target, trap, i):
    os.mkfifo(target)


PLANTS = {"symlink to a folder": _link_to_folder, "symlink to a file": _link_to_file, "hard link": _hard_link,
          "FIFO": _fifo}  # fmt: skip


def _check_planted(argv, root, capsys, entries, make) -> None:
    make_inputs(root)
    roots = output_paths(argv, root)
    _plant(root, entries, make)
    before = snapshot(root, roots)
    with hang_guard(120):
        code, out, err = run_here(argv, root, capsys)
    assert code in (0, 1), err[-1000:]
    if code == 1:
        assert "carpalspec: " in err, err
    assert_unchanged(before, snapshot(root, roots))  # the trap, the inputs: untouched


def _depths(folders) -> list[list[str]]:
    """Folder entries by depth: a link planted at one depth, real folders above it."""
    by_depth = {}
    for f in folders:
        by_depth.setdefault(f.count("/"), []).append(f)
    return [by_depth[d] for d in sorted(by_depth)]


def _check_all_plants(argv, tmp_path, capsys) -> None:
    folders, files = _entries(argv, tmp_path, capsys)
    for n, level in enumerate(_depths(folders)):
        _check_planted(argv, tmp_path / f"folders{n}", capsys, level, _link_to_folder)
    for name, make in PLANTS.items():
        if files and make is not _link_to_folder:
            _check_planted(argv, tmp_path / name.replace(" ", "_"), capsys, files, make)


@pytest.mark.parametrize("command", CHEAP)
def test_links_and_fifos_where_a_command_writes_are_not_followed(command, tmp_path, capsys):
    _check_all_plants(RECIPES[command].argv, tmp_path, capsys)


def test_links_and_fifos_where_the_study_writes_are_not_followed(tmp_path, capsys):
    """The study's folder: the cache, the phantom cohort, the lock and every table and figure (once: a
    cache link was followed out of -o, and a lock hard-linked to a manifest was truncated)."""
    _check_all_plants(("study", *STUDY, "--jobs", "1", "--no-figures", "-q", "-o", "out/results"), tmp_path, capsys)


# -- the user's own links, and odd names -----------------------------------------------------------------


def _with_output(argv, replace) -> tuple:
    argv = list(argv)
    i = argv.index("-o") + 1
    argv[i] = replace(argv[i])
    return tuple(argv)


@pytest.mark.parametrize("command", sorted(RECIPES))
def test_an_output_folder_that_is_the_users_link_is_written_through(command, tmp_path, capsys):
    """-o naming a link the user made (to a folder of theirs) is theirs: written into, from the start
    (once: refused after the spectra)."""
    argv = RECIPES[command].argv
    if command == "study":
        argv = (*argv, "--no-figures", "-q")
    make_inputs(tmp_path)
    (tmp_path / "elsewhere").mkdir()
    os.symlink("elsewhere", tmp_path / "linked")
    argv = _with_output(argv, lambda o: "linked/" + Path(o).name)
    code, out, err = run_here(argv, tmp_path, capsys)
    assert code == 0, err[-1000:]
    assert any((tmp_path / "elsewhere").iterdir())


ODD_NAMES = {"non-ASCII": "résultats-男", "not UTF-8": os.fsdecode(b"out\xff\xfe")}


@pytest.mark.parametrize("kind", sorted(ODD_NAMES))
@pytest.mark.parametrize("command", sorted(RECIPES))
def test_outputs_of_odd_names(command, kind, tmp_path, capsys):
    """An output folder named in any script, or with bytes that are not UTF-8, is written, and every
    file lands in it (once: labels-to-mesh --format ply crashed on a non-UTF-8 folder)."""
    argv = RECIPES[command].argv
    if command == "study":
        argv = (*argv, "--no-figures", "-q")
    make_inputs(tmp_path)
    argv = _with_output(argv, lambda o: str(Path(ODD_NAMES[kind]) / Path(o).name))
    roots = output_paths(argv, tmp_path)
    before = snapshot(tmp_path, roots)
    code, out, err = run_here(argv, tmp_path, capsys)
    assert code == 0, err[-1000:]
    assert_unchanged(before, snapshot(tmp_path, roots))
    assert written(roots)


@pytest.mark.parametrize("kind", sorted(ODD_NAMES))
@pytest.mark.parametrize("command", sorted(RECIPES))
def test_inputs_of_odd_names(command, kind, tmp_path, capsys):
    """Inputs in a folder named in any script, or with bytes that are not UTF-8, are read, and every
    name they give (a table's path column, a figure's title) is said, never a crash."""
    argv = RECIPES[command].argv
    if command == "study":  # the study's inputs are its phantoms, written into -o: an odd -o is the case
        argv = _with_output((*argv, "--no-figures", "-q"), lambda o: str(Path(ODD_NAMES[kind]) / Path(o).name))
    make_inputs(tmp_path)
    (tmp_path / "in").rename(tmp_path / ODD_NAMES[kind])
    argv = tuple(a.replace("in/", ODD_NAMES[kind] + "/", 1) if a.startswith("in/") else a for a in argv)
    code, out, err = run_here(argv, tmp_path, capsys)
    assert code == 0, err[-1000:]
    assert written(output_paths(argv, tmp_path))


# -- properties: any value, any name, any table --------------------------------------------------------

PROPERTY = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])  # fmt: skip
ANY_TEXT = st.one_of(
    st.text(max_size=12),  # any script, control characters included
    st.sampled_from(["nan", "NaN", "inf", "-inf", "1e999", "-0", "0x10", "1_000", " 3 ", "1e-400", "2,", ",", "-"]),
    st.integers(-(10**15), 10**15).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


@pytest.mark.parametrize("command, option", list(_hostile_cases()))
def test_any_value_is_refused_by_the_parser_or_is_a_finite_value_in_range(command, option):
    """Whatever text an option is given, the parser refuses it (exit 2) or parses a value: a number
    parsed is finite, and a text one has no control character. Never another exception."""
    action = next(a for a in COMMANDS[command]._actions if option in a.option_strings)

    @PROPERTY
    @given(ANY_TEXT)
    def check(text):
        try:
            value = action.type(text)
        except (argparse.ArgumentTypeError, ValueError, TypeError):  # what argparse turns into exit 2
            return
        values = value if isinstance(value, tuple) else tuple(value.values()) if isinstance(value, dict) else (value,)
        for v in values:
            if isinstance(v, float):
                assert np.isfinite(v), (option, text, value)
            elif isinstance(v, str):
                assert not any(ord(c) < 32 or ord(c) == 127 for c in v), (option, text, value)

    check()


NAMES = st.text(st.characters(exclude_categories=("Cs",)), min_size=1, max_size=10).filter(
    lambda t: t.strip() == t and t.strip()
)


def test_any_names_in_a_manifest_are_kept_and_land_inside_the_output(tmp_path, capsys):
    """Subjects and groups named in any script, with separators, quotes, commas and dots: the study runs,
    its tables hold the names exactly (read back), and nothing is written outside -o."""
    meshes = tmp_path / "meshes"
    for i in range(4):
        save_mesh(meshes / f"m{i}.stl", bone_phantom(i + 1, level=1))

    @settings(PROPERTY, max_examples=8)  # a study each
    @given(
        st.lists(NAMES, min_size=4, max_size=4, unique_by=lambda t: t.casefold()),
        st.lists(NAMES, min_size=2, max_size=2, unique=True),
    )
    def check(subjects, groups):
        from carpalspec import read_study

        run = tmp_path / "run"
        if run.exists():
            import shutil

            shutil.rmtree(run)
        run.mkdir()
        rows = [{"path": str(meshes / f"m{i}.stl"), "subject": s, "group": groups[i % 2], "side": "right",
                 "bone": "lunate"} for i, s in enumerate(subjects)]  # fmt: skip
        pd.DataFrame(rows).to_csv(run / "m.csv", index=False)
        before = snapshot(tmp_path, [run / "out"])
        argv = ["study", "--manifest", str(run / "m.csv"), *STUDY, "--jobs", "1", "--no-figures", "--no-cache", "-q"]
        code, out, err = run_here([*argv, "-o", str(run / "out")], tmp_path, capsys)
        assert code == 0, err[-800:]
        assert_unchanged(before, snapshot(tmp_path, [run / "out"]))
        gps = read_study(run / "out").gps
        assert sorted(gps["subject"]) == sorted(subjects) and set(gps["group"]) == set(groups)

    check()


CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6), st.sampled_from(["", "RIGHT", "R", "l"])
)


def test_any_gps_table_gives_power_or_one_sentence(tmp_path, capsys):
    """A GPS table damaged cell by cell (numbers of every kind, text, empty cells, sides spelled any
    way): power answers, or exits 2 with one sentence naming the table; never a traceback."""
    rng = np.random.default_rng(0)
    rows = [{"subject": f"{g}{i}", "group": g, "side": "right", "bone": "lunate",
             **{f"gps_{j}": 0.1 + 0.01 * rng.standard_normal() for j in (1, 2, 3)}}
            for g in "fm" for i in range(6)]  # fmt: skip

    columns = st.sampled_from(["gps_1", "gps_3", "side", "bone", "subject"])

    @settings(PROPERTY, max_examples=25)  # a power simulation each
    @given(st.lists(st.tuples(st.integers(0, 11), columns, CELLS), min_size=1, max_size=3))
    def check(damage):
        table = pd.DataFrame(rows).astype(object)
        for row, column, value in damage:
            table.loc[row, column] = value
        table.to_csv(tmp_path / "gps.csv", index=False)
        argv = ["power", str(tmp_path / "gps.csv"), "--bone", "lunate", "--coordinates", "3", "--sizes", "5"]
        code, out, err = run_here([*argv, "--simulations", "20", "-q", "-o", str(tmp_path / "p")], tmp_path, capsys)
        assert code in (0, 2), err
        if code == 2:
            assert err.startswith("carpalspec: ") and "gps.csv" in err and err.count("\n") == 1, err

    check()


def test_the_threat_model_states_the_ceilings_the_parser_holds():
    """The docs' table of ceilings is the parser's: each option's largest value passes, one more is
    refused, as the page says."""
    from carpalspec.cli.options import MAX_EIGENPAIRS, MAX_PERMUTATIONS, MAX_VERTICES, MAX_WORKERS
    from carpalspec.cli.study import MAX_PHANTOM_SUBJECTS
    from carpalspec.viz.figure import MAX_DPI, MAX_PIXELS

    page = (Path(__file__).resolve().parents[1] / "docs" / "guide" / "threat_model.md").read_text()
    stated = {"-k": MAX_EIGENPAIRS, "--jobs": MAX_WORKERS, "--permutations": MAX_PERMUTATIONS,
              "--target-vertices": MAX_VERTICES, "--subjects": MAX_PHANTOM_SUBJECTS, "--dpi": MAX_DPI}  # fmt: skip
    for option, ceiling in stated.items():
        row = next(line for line in page.splitlines() if line.startswith(f"| `{option}`"))
        assert f"{ceiling:,}" in row or str(ceiling) in row, (option, ceiling, row)
        argv = ["study", option] if option != "-k" else ["study", "-k"]
        assert getattr(PARSER.parse_args([*argv, str(ceiling)]), PARSER_DEST[option]) == ceiling
        with pytest.raises(SystemExit):
            PARSER.parse_args([*argv, str(ceiling + 1)])
    assert f"{MAX_PIXELS / 1e6:.0f} Mpx" in page


PARSER_DEST = {"-k": "k", "--jobs": "jobs", "--permutations": "permutations", "--target-vertices": "target_vertices",
               "--subjects": "subjects", "--dpi": "dpi"}  # fmt: skip


def test_the_largest_dpi_stays_within_memory(tmp_path):
    """--dpi 1200, the documented maximum, on the smallest study: each figure at most 50 Mpx and freed
    once written (once: 1.23 GB resident for eight figures held together)."""
    argv = ("study", *STUDY, "--jobs", "1", "--no-cache", "-q", "--dpi", "1200", "-o", "out")
    run, peak = run_child(argv, tmp_path)
    assert run.returncode == 0, run.stderr[-1000:]
    assert peak < 1 * 2**30, f"{peak / 2**30:.2f} GB resident"  # 0.68 GB measured
    notes = json.loads((tmp_path / "out" / "study.json").read_text())["notes"]
    assert any(n.startswith("figure4: drawn at") and "at most 50 Mpx" in n for n in notes), notes
