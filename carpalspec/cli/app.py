"""The ``carpalspec`` command: the parser of every subcommand, and :func:`main`.

Exit codes: 0 success; 1 some meshes failed (results for the others are
written, the failures listed); 2 bad command line.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import shlex
import signal
import sys

from .._version import __version__
from ..errors import CarpalspecError

# Each command, in the order --help lists them (the main job first), with its line there. A command's
# module (cli/<name>.py) declares its options and runs it; it is imported only when that command is
# asked for, so `carpalspec --version` and each command load nothing the command does not use.
COMMANDS = {
    "study": "the population study (paper's Table 1, Figure 4, left vs right, atlas)",
    "gps": "GPS signature of each mesh, one CSV row per mesh",
    "check": "validation table of meshes",
    "labels-to-mesh": "one closed surface per label of segmentation volumes (NIfTI, NRRD, MetaImage)",
    "power": "power and subjects needed of the group tests, simulated from a study's gps.csv",
    "invariance": "the paper's scale/rotation/translation experiment",
    "reconstruct": "NMSE of the surface rebuilt from the first k eigenfunctions (paper fig. 3)",
    "render": "PNG per bone: reconstructions and eigenfunctions (paper fig. 2)",
    "robustness": "how the GPS moves when the mesh is simplified (or jittered), or the mask re-segmented",
    "correspond": "each vertex of one bone's point on another bone of the same kind (map.csv)",
    "operators": "the isotropic and anisotropic operators compared: eigenfunctions needed, separation, verdict",
}


def command_module(name: str):
    """The module of the command ``name`` (``labels-to-mesh``: :mod:`~.labels_to_mesh`)."""
    return importlib.import_module(f".{name.replace('-', '_')}", __package__)


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The command line's parser: every command, its options and their checks.

    Every numeric option is checked by its type, so a value out of range is refused (exit 2) before
    any work.

    Parameters
    ----------
    command : str, optional
        Declare the options of this command only (the others are listed, without options): what
        :func:`main` parses with. Default: every command's.

    Returns
    -------
    argparse.ArgumentParser
    """
    parser = argparse.ArgumentParser(
        prog="carpalspec",
        description="Spectral shape analysis of bones: Laplace-Beltrami spectra and Global Point Signatures.",
    )
    parser.add_argument("--version", action="version", version=f"carpalspec {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    common.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="also what each step did (-v: files read, solves; -vv: cache hits)",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for name, line in COMMANDS.items():
        p = sub.add_parser(name, parents=[common], help=line)
        if command in (None, name):
            command_module(name).add_options(p)
    return parser


def command_parsers(parser: argparse.ArgumentParser) -> dict:
    """Each command's own parser, by name."""
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def paths_named(parser: argparse.ArgumentParser, args) -> dict[str, list]:
    """The files and folders the command line names, by their role (``input``, ``folder``, ``table``),
    found by their options' type (:class:`~carpalspec.cli.options.PathValue`)."""
    named: dict[str, list] = {"input": [], "folder": [], "table": []}
    for action in command_parsers(parser)[args.command]._actions:
        role, value = getattr(action.type, "role", None), getattr(args, action.dest, None)
        if role in named and value:
            named[role] += value if isinstance(value, list) else [value]
    return named


def outputs(parser: argparse.ArgumentParser, args) -> tuple[list, list]:
    """``(folders, tables)``: the outputs the command line names; the command writes there and
    nowhere else."""
    named = paths_named(parser, args)
    return named["folder"], named["table"]


def _open_standard_streams() -> None:
    """Give each of the standard descriptors 0-2 that is closed ``/dev/null``: a command started with
    stderr closed would otherwise find the next file it opens at descriptor 2, and its progress lines
    would go into that file (a table, the lock)."""
    import os

    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:  # the lowest free descriptor is the closed one
                os.dup2(null, fd)
                os.close(null)
            # os.open's descriptors close on exec: a worker process would start with it closed, no
            # sys.stderr, and die at its first line.
            os.set_inheritable(fd, True)
    # Python makes a stream it found closed None, and print(file=None) writes to stdout.
    if sys.stderr is None:
        sys.stderr = open(2, "w", closefd=False)  # noqa: SIM115 - the process's stream (on /dev/null)
    if sys.stdout is None:
        sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler, ``docker stop``): handled like Ctrl-C."""


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    """Run the command line (``carpalspec ...``, ``python -m carpalspec ...``).

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 success; 1 some inputs failed (the rest written) or an output could not be
        used; 2 a bad command line; 130 interrupted (Ctrl-C); 143 terminated (SIGTERM).
    """
    _open_standard_streams()
    for stream in (sys.stdout, sys.stderr):  # a file name that is not UTF-8 is shown, never a crash
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv and argv[0] in COMMANDS else "")
    args = parser.parse_args(argv)
    if hasattr(args, "operator"):
        from .options import check_operator

        check_operator(command_parsers(parser)[args.command], args)
    if hasattr(args, "domain"):
        from .options import check_domain

        check_domain(command_parsers(parser)[args.command], args)
    from .._files import synthetic_inputs, writing_into

    named = paths_named(parser, args)
    args.folders, args.tables = named["folder"], named["table"]
    # Results of synthetic input say so in every file, whatever the command (a phantom mesh, a table
    # of phantoms' GPS).
    args.synthetic = synthetic_inputs(named["input"])
    args.command_line = shlex.join(["carpalspec", *argv])
    previous = None
    with contextlib.suppress(ValueError):  # not the main thread: no handler, no change
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    logger, handler = logging.getLogger("carpalspec"), logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("carpalspec: %(message)s"))
    logger.addHandler(handler)
    level = logger.level
    verbosity = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
    logger.setLevel(logging.ERROR if args.quiet else verbosity)
    try:
        with writing_into(*args.folders, tables=args.tables, synthetic=args.synthetic):  # nothing outside them
            return args.func(args)
    except CarpalspecError as exc:
        print(f"carpalspec: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # the file system refused something not caught nearer: one sentence
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"carpalspec: {where}{exc.strerror or exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        what = "terminated" if isinstance(exc, Terminated) else "interrupted"
        print(f"carpalspec: {what}; tables written so far are complete", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
