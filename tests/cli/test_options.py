"""The command line says the same things the same way in every command (issue #23, item 4)."""

import argparse
import subprocess
import sys

import pytest

import carpalspec
from carpalspec.cli import build_parser, main

PARSER = build_parser()
COMMANDS = {
    name: parser
    for action in PARSER._actions
    if isinstance(action, argparse._SubParsersAction)
    for name, parser in action.choices.items()
}
SHARED = {"-h", "-q", "-v"}


def _options(parser):
    return [a for a in parser._actions if a.option_strings and a.help is not argparse.SUPPRESS]


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_option_says_what_it_is_and_its_default(command):
    for action in _options(COMMANDS[command]):
        if set(action.option_strings) & SHARED:
            continue
        assert action.help and len(action.help) > 8, (command, action.option_strings)
        takes_value = action.nargs != 0 and not isinstance(action, argparse._StoreTrueAction)
        if takes_value and action.default not in (None, (), False) and not action.required:
            assert "default" in action.help, (command, action.option_strings, action.help)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_output_is_a_table_or_a_folder_said_alike(command):
    outputs = [a for a in _options(COMMANDS[command]) if "-o" in a.option_strings]
    if not outputs:  # every command writes somewhere
        pytest.fail(f"{command} has no -o")
    (out,) = outputs
    assert (out.metavar, out.help.split(":")[0]) in {("FILE", "output table"), ("DIR", "output folder")}, out.help


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_the_synopsis_lists_each_option_once(command):
    usage = COMMANDS[command].format_usage().replace("[", " ").replace("]", " ").split()
    flags = [w for w in usage if w.startswith("-") and w != "-"]
    assert len(flags) == len(set(flags)), sorted(f for f in flags if flags.count(f) > 1)


def test_write_vtp_takes_a_folder_everywhere():
    having = {c: a for c, p in COMMANDS.items() for a in _options(p) if "--write-vtp" in a.option_strings}
    assert set(having) == {"gps", "render", "correspond"}
    assert {a.metavar for a in having.values()} == {"DIR"}


def test_jobs_wherever_many_meshes_are_computed():
    having = {c for c, p in COMMANDS.items() for a in _options(p) if "--jobs" in a.option_strings}
    assert having >= {"gps", "invariance", "reconstruct", "render", "robustness", "study"}


@pytest.mark.parametrize(
    "argv, said",
    [
        (["reconstruct", "m.stl", "-K", "8"], "-K is now --eigenfunctions"),
        (["render", "m.stl", "--write-vtp"], "--write-vtp now takes a folder: --write-vtp DIR"),
        (["correspond", "a.stl", "b.stl", "--write-vtp"], "--write-vtp now takes a folder"),
    ],
)
def test_old_spellings_are_answered_with_the_new_one(argv, said, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert said in capsys.readouterr().err


def test_version_and_python_dash_m(tmp_path):
    for module in ("carpalspec", "carpalspec.cli"):
        run = subprocess.run([sys.executable, "-m", module, "--version"], capture_output=True, text=True, cwd=tmp_path)
        assert run.returncode == 0 and run.stdout.strip() == f"carpalspec {carpalspec.__version__}", run


def test_defaults_are_the_librarys():
    from carpalspec.phantoms import write_phantom_cohort
    from carpalspec.spectral import spectrum
    from carpalspec.spectral.reconstruct import eigenbasis
    from carpalspec.study import StudyOptions

    study = PARSER.parse_args(["study"])
    options = StudyOptions()
    assert (study.permutations, study.seed) == (options.n_permutations, options.seed)
    assert study.coordinates is None and f"default {options.n_coordinates}" in _help(COMMANDS["study"], "--coordinates")
    assert study.subjects == 10 == write_phantom_cohort.__kwdefaults__["n_per_group"]
    gps = PARSER.parse_args(["gps", "m.stl"])
    assert (gps.k, gps.tol, gps.mass) == (30, spectrum.__kwdefaults__["tol"], spectrum.__kwdefaults__["mass"])
    assert PARSER.parse_args(["reconstruct", "m.stl"]).eigenfunctions == eigenbasis.__defaults__[0]


def _help(parser, option):
    return next(a.help for a in parser._actions if option in a.option_strings)


def test_a_default_never_makes_a_valid_option_illegal(tmp_path, capsys):
    """-k 5 with the default 17 coordinates: 5 are tested, and the run says so (once: refused)."""
    argv = ["study", "-k", "5", "--subjects", "2", "--bones", "lunate", "--no-figures", "--no-cache", "-q"]
    assert main(argv + ["--classifier-permutations", "5", "-o", str(tmp_path / "r")]) == 0
    assert "testing 5 GPS coordinates (-k 5; the default is 17)" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:  # given explicitly, it is still checked
        main(["study", "-k", "5", "--coordinates", "6", "-o", str(tmp_path / "s")])
    assert info.value.code == 2 and "--coordinates 6 exceeds -k 5" in capsys.readouterr().err


@pytest.mark.parametrize("address", ["tcp://[::1]:8786", "tcp://[fe80::1]:8786", "tcp://node-7:8786"])
def test_the_scheduler_addresses_dask_takes_are_accepted(address):
    """IPv6 in brackets too (once: refused by the parser)."""
    assert PARSER.parse_args(["study", "--scheduler", address]).scheduler == address
