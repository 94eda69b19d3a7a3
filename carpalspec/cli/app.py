"""The ``carpalspec`` command: the parser of every subcommand, and :func:`main`.

Exit codes: 0 success; 1 some meshes failed (results for the others are
written, the failures listed); 2 bad command line.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import shlex
import signal
import sys

from .._version import __version__
from ..errors import CarpalspecError
from . import check, correspond, gps, invariance, labels_to_mesh, power, reconstruct, render, robustness, study

COMMANDS = (check, gps, invariance, reconstruct, render, robustness, power, labels_to_mesh, correspond, study)


def build_parser() -> argparse.ArgumentParser:
    """The command line's parser: every command, its options and their checks.

    Every numeric option is checked by its type, so a value out of range is refused (exit 2) before
    any work.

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
    for command in COMMANDS:
        command.add_parser(sub, common)
    return parser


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
    for stream in (sys.stdout, sys.stderr):  # a file name that is not UTF-8 is shown, never a crash
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = shlex.join(["carpalspec", *(sys.argv[1:] if argv is None else argv)])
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
