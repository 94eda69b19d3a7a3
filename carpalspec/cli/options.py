"""Option types and option groups shared by the commands: each type rejects an out-of-range
value with a sentence (exit 2, before any work).
"""

from __future__ import annotations

import argparse
import re

from ..sensitivity.segmentation import PERTURBATIONS
from ..spectral.eigen import BOUNDARY_CONDITIONS, DEFAULT_TOL, MAX_TOL, MIN_TOL
from ..spectral.operators import MASS_KINDS, STIFFNESS_KINDS


def _index_list(text: str) -> tuple[int, ...]:
    """'1-4' -> (1, 2, 3, 4); '5,20,50' -> (5, 20, 50)."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            out += range(int(lo), int(hi or lo) + 1)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a list of numbers or ranges: {text!r}") from None
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"expected positive numbers, got {text!r}")
    return tuple(out)


def _bone_list(text: str) -> tuple[str, ...]:
    from ..study.cohort import CohortError, canonical_bone

    try:
        return tuple(dict.fromkeys(canonical_bone(b) for b in text.split(",")))
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _tolerance(text: str) -> float:
    return _number(text, float, MIN_TOL, MAX_TOL)


def _number(text: str, kind, lo=None, hi=None, *, open_lo=False, open_hi=False):
    """``text`` as ``kind`` (int or float) within ``[lo, hi]`` (ends open where asked), or a usage error."""
    try:
        value = kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {'an integer' if kind is int else 'a number'}: {text!r}") from None
    below = lo is not None and (value <= lo if open_lo else value < lo)
    above = hi is not None and (value >= hi if open_hi else value > hi)
    if below or above or value != value:  # NaN compares false with everything
        if hi is None:
            allowed = f"must be {'>' if open_lo else '>='} {lo:g}"
        else:
            allowed = f"must be in {'(' if open_lo else '['}{lo:g}, {hi:g}{')' if open_hi else ']'}"
        raise argparse.ArgumentTypeError(f"{allowed}, got {text}")
    return value


def _at_least(lo: int):
    def parse(text):
        return _number(text, int, lo)

    parse.__name__ = "integer"  # argparse names the type in its messages
    return parse


def _fraction(lo: float, hi: float, **ends):
    def parse(text):
        return _number(text, float, lo, hi, **ends)

    parse.__name__ = "number"
    return parse


def _float_list(text: str) -> tuple[float, ...]:
    """Comma-separated fractions of faces to remove, each in (0, 1)."""
    return tuple(_number(x, float, 0.0, 1.0, open_lo=True, open_hi=True) for x in text.split(","))


_SCHEDULER = re.compile(r"(tcp|tls|ws|wss|ucx|inproc)://[^\s:/]+(:(\d+))?$")


def _scheduler(text: str) -> str:
    match = _SCHEDULER.match(text)
    if not match or (match.group(3) is not None and not 0 < int(match.group(3)) < 65536):
        raise argparse.ArgumentTypeError(f"not a Dask scheduler address like tcp://HOST:PORT: {text!r}")
    return text


def _perturbation_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(t.strip() for t in text.split(",")))
    unknown = [n for n in names if n not in PERTURBATIONS]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown perturbation {', '.join(map(repr, unknown))} (known: {', '.join(PERTURBATIONS)})"
        )
    return names


def _pattern(text: str) -> str:
    from ..study.cohort import CohortError, pattern_regex

    try:  # {bone} may come from --labels instead: checked with the other options
        pattern_regex(text, required=("subject", "side"))
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _label_map(text: str) -> dict:
    from ..volumes.meshing import parse_label_map

    try:
        return parse_label_map(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _column_list(text: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(t.strip() for t in text.split(",")))
    if not all(names):
        raise argparse.ArgumentTypeError(f"not a list of column names: {text!r}")
    return names


def _coordinates(text: str):
    return "auto" if text == "auto" else _number(text, int, 1)


def _effect(text: str):
    if text == "observed":
        return text
    return _number(text, float, 0.0, 100.0, open_lo=True)


def _size_list(text: str) -> tuple[int, ...]:
    return tuple(sorted({_number(x, int, 3, 10_000) for x in text.split(",")}))


def add_meshes(p):
    p.add_argument(
        "meshes",
        nargs="+",
        metavar="MESH",
        help="mesh files (.stl .iv .wrl .obj .ply .off .vtk .vtp) or folders of them",
    )


def add_boundary(p):
    p.add_argument(
        "--boundary",
        choices=BOUNDARY_CONDITIONS,
        default="neumann",
        help="condition on the boundary of open surfaces: natural (neumann, the default, as in "
        "the paper) or phi = 0 (dirichlet; closed surfaces are then refused)",
    )


def add_labels(p, help_text):
    which = p.add_mutually_exclusive_group()
    which.add_argument("--labels", type=_label_map, metavar="N=BONE,...", help=help_text)
    which.add_argument("--label-table", metavar="CSV", help="the same as a table with columns label, bone")


def add_solver(p, k=True):
    if k:
        p.add_argument("-k", type=_at_least(1), default=30, help="number of non-trivial eigenvalues (default 30)")
    p.add_argument("--stiffness", choices=STIFFNESS_KINDS, default="cotan")
    p.add_argument("--mass", choices=MASS_KINDS, default="full")
    p.add_argument(
        "--tol",
        type=_tolerance,
        default=DEFAULT_TOL,
        help=f"ARPACK tolerance, in [{MIN_TOL:g}, {MAX_TOL:g}] (default {DEFAULT_TOL:g})",
    )
    p.add_argument("--repair", action="store_true", help="repair each mesh first (carpalspec.repair)")
