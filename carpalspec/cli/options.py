"""Option types and option groups shared by the commands: each type rejects an out-of-range
value with a sentence (exit 2, before any work).
"""

from __future__ import annotations

import argparse
import inspect
import re
import sys
from dataclasses import dataclass

from .._repr import summarised

# The library's own constants and defaults are imported where an option is declared: a command's
# parser loads its own command's modules and no other's.

# Ceilings of the size-like options, each from the work it sizes. Eigenpairs: a dense block of
# MAX_EIGENPAIRS vectors of a 100k-vertex bone is 1.6 GB, and no study of shapes uses more than a few
# hundred; workers: a machine's cores (capped at run time to the cores and meshes, with a sentence);
# permutations and simulations: a million relabellings of a 20-subject table take minutes, more take
# hours and answer nothing a million does not.
MAX_EIGENPAIRS = 2000
MAX_WORKERS = 1024
MAX_PERMUTATIONS = 1_000_000
MAX_VERTICES = 2_000_000  # a meshed label surface: ~1 GB of operators and eigenvectors at k = 30


def _index_list(text: str) -> tuple[int, ...]:
    """'1-4' -> (1, 2, 3, 4); '5,20,50' -> (5, 20, 50)."""
    out = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            lo, hi = int(lo), int(hi or lo)
            if hi - lo > MAX_EIGENPAIRS:  # a range of a billion is refused before it is listed
                raise argparse.ArgumentTypeError(f"each must be at most {MAX_EIGENPAIRS}, got {text!r}")
            out += range(lo, hi + 1)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a list of numbers or ranges: {text!r}") from None
    if not out or min(out) < 1:
        raise argparse.ArgumentTypeError(f"expected positive numbers, got {text!r}")
    if max(out) > MAX_EIGENPAIRS:
        raise argparse.ArgumentTypeError(f"each must be at most {MAX_EIGENPAIRS}, got {text!r}")
    return tuple(out)


def bone_value(text: str) -> str:
    from ..study.cohort import CohortError, canonical_bone

    try:
        return canonical_bone(text)
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def side_value(text: str) -> str:
    from ..study.cohort import CohortError, canonical_side

    try:
        return canonical_side(text)
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _bone_list(text: str) -> tuple[str, ...]:
    from ..study.cohort import CohortError, canonical_bone

    try:
        return tuple(dict.fromkeys(canonical_bone(b) for b in text.split(",")))
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _tolerance(text: str) -> float:
    from ..spectral.eigen import MAX_TOL, MIN_TOL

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
        shown = (lambda x: str(x)) if kind is int else (lambda x: f"{x:g}")  # noqa: E731 - 1000000, not 1e+06
        if hi is None:
            allowed = f"must be {'>' if open_lo else '>='} {shown(lo)}"
        else:
            allowed = f"must be in {'(' if open_lo else '['}{shown(lo)}, {shown(hi)}{')' if open_hi else ']'}"
        raise argparse.ArgumentTypeError(f"{allowed}, got {text}")
    return value


@summarised
@dataclass(frozen=True)
class PathValue:
    """The type of every option that names a file or folder, and what it is to the command: ``"input"``
    (read, never written), ``"folder"`` (an output folder) or ``"table"`` (an output file, with its
    companions beside it: ``gps.csv`` and ``gps.json``). :func:`carpalspec.cli.app.main` confines each
    command's writes to the outputs its options name, found by this type, so a new output option is
    confined by being declared, and tests/test_invariants.py checks every option of every command by it."""

    role: str  # "input", "folder" or "table"

    __name__ = "path"  # argparse names the type in its messages

    def __call__(self, text: str) -> str:
        if not text or "\0" in text:
            raise argparse.ArgumentTypeError(f"not a file or folder name: {text!r}")
        return text


INPUT, OUTPUT_FOLDER, OUTPUT_TABLE = PathValue("input"), PathValue("folder"), PathValue("table")


def name_value(text: str) -> str:
    """A column or group name: any non-empty text without control characters."""
    if not text.strip() or re.search(r"[\x00-\x1f\x7f]", text):
        raise argparse.ArgumentTypeError(f"not a column name: {text!r}")
    return text.strip()


def _at_least(lo: int, hi: int | None = None):
    """An integer in ``[lo, hi]``: ``hi`` a ceiling from the work (a count of permutations, workers or
    vertices beyond it would exhaust the machine before saying anything)."""

    def parse(text):
        return _number(text, int, lo, hi)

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


# tcp://HOST:PORT with a host name, an IPv4 address or a bracketed IPv6 one. Other protocols are refused
# by name: tls needs certificates, ucx and ws transports carpalspec does not configure, inproc another
# process cannot reach.
_SCHEDULER = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+)(:(\d+))?")


def _scheduler(text: str) -> str:
    protocol = text.partition("://")[0] if "://" in text else ""
    if protocol in ("tls", "ucx", "ws", "wss", "inproc"):
        raise argparse.ArgumentTypeError(
            f"{protocol}:// schedulers are not supported (give a tcp://HOST:PORT address): {text!r}"
        )
    match = _SCHEDULER.fullmatch(text)
    if not match or (match.group(3) is not None and not 0 < int(match.group(3)) < 65536):
        raise argparse.ArgumentTypeError(f"not a Dask scheduler address like tcp://HOST:PORT: {text!r}")
    return text


def _perturbation_list(text: str) -> tuple[str, ...]:
    from ..sensitivity.segmentation import PERTURBATIONS

    names = tuple(dict.fromkeys(t.strip() for t in text.split(",")))
    unknown = [n for n in names if n not in PERTURBATIONS]
    if "threshold" in unknown:
        raise argparse.ArgumentTypeError(
            "'threshold' is now called 'smooth': the mask blurred by one voxel and cut again leaves a flat "
            "boundary where it was (a binary mask holds no position finer than a voxel) and moves only "
            "corners and thin parts"
        )
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown perturbation {', '.join(map(repr, unknown))} (known: {', '.join(PERTURBATIONS)})"
        )
    return names


def _figure_formats(text: str) -> tuple[str, ...]:
    from ..viz.figure import FIGURE_FORMATS

    names = tuple(dict.fromkeys(t.strip().lower().lstrip(".") for t in text.split(",")))
    unknown = [n for n in names if n not in FIGURE_FORMATS]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown figure format {', '.join(map(repr, unknown))} (known: {', '.join(FIGURE_FORMATS)})"
        )
    return names


def add_figure_options(p) -> None:
    """``--figure-format`` and ``--dpi``, checked by the parser (before any work)."""
    from ..viz.figure import DEFAULT_DPI, MAX_DPI, MIN_DPI

    p.add_argument(
        "--figure-format",
        type=_figure_formats,
        default=("png",),
        metavar="png,pdf,svg",
        help="the figures' formats, comma-separated (PNG is always written: the report shows it; default: png)",
    )
    p.add_argument(
        "--dpi",
        type=_fraction(MIN_DPI, MAX_DPI),
        default=DEFAULT_DPI,
        help=f"resolution of the PNGs (and of the images inside PDF and SVG), in [{MIN_DPI}, {MAX_DPI}] "
        "(default: %(default)s)",
    )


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
    try:
        return tuple(dict.fromkeys(name_value(t) for t in text.split(",")))
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"not a list of column names: {text!r}") from None


def _coordinates(text: str):
    return "auto" if text == "auto" else _number(text, int, 1, MAX_EIGENPAIRS)


def _effect(text: str):
    """``observed``, ``pc=X`` (X SDs along the most variable direction), ``g=X`` (every coordinate
    shifted by X SDs), X in (0, 10], or D in (0, 100]."""
    if text == "observed":
        return text
    for prefix in ("pc=", "g="):
        if text.startswith(prefix):
            return f"{prefix}{_number(text[len(prefix) :], float, 0.0, 10.0, open_lo=True):g}"
    return _number(text, float, 0.0, 100.0, open_lo=True)


def _size_list(text: str) -> tuple[int, ...]:
    return tuple(sorted({_number(x, int, 3, 10_000) for x in text.split(",")}))


def default_of(function, name: str):
    """The library's default of ``function``'s parameter ``name``: the command line shows and uses it,
    and never holds a copy that could drift from it."""
    return inspect.signature(function).parameters[name].default


class _Renamed(argparse.Action):
    """An option's old spelling: a usage error naming the new one, before any work."""

    def __init__(self, option_strings, dest, new: str = "", **kwargs):
        self.new = new
        super().__init__(option_strings, dest, nargs="?", help=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        parser.error(f"{option_string} is now {self.new} (see CHANGELOG.md)")


def add_renamed(p, old: str, new: str) -> None:
    """Answer ``old`` with a sentence naming ``new``."""
    p.add_argument(old, action=_Renamed, new=new, dest=f"renamed_{old.strip('-').replace('-', '_')}")


def add_output(p, default, *, folder: bool, what: str, required: bool = False) -> None:
    """``-o``: a table (FILE) or a folder (DIR), said the same way in every command."""
    kind = "folder" if folder else "table"
    help_text = f"output {kind}: {what}" + ("" if required or default is None else " (default %(default)s)")
    p.add_argument("-o", "--output", default=default, required=required, metavar="DIR" if folder else "FILE",
                   type=OUTPUT_FOLDER if folder else OUTPUT_TABLE, help=help_text)  # fmt: skip


class _FolderValue(argparse.Action):
    """``--write-vtp DIR``; the bare flag that render and correspond once took is a usage error naming it."""

    def __call__(self, parser, namespace, values, option_string=None):
        if not values:
            parser.error(f"{option_string} now takes a folder: {option_string} DIR (see CHANGELOG.md)")
        setattr(namespace, self.dest, values)


def add_write_vtp(p, what: str) -> None:
    """``--write-vtp DIR`` in every command that can write ``.vtp`` files."""
    p.add_argument(
        "--write-vtp",
        metavar="DIR",
        nargs="?",
        type=OUTPUT_FOLDER,
        action=_FolderValue,
        help=f"also write DIR/{what} (ParaView, 3D Slicer)",
    )


def add_jobs(p, what: str = "processes (this one among them), each on one BLAS thread") -> None:
    """``--jobs``: every command that works mesh by mesh uses every core unless told otherwise."""
    p.add_argument(
        "--jobs",
        type=_at_least(0, MAX_WORKERS),
        default=0,
        help=f"{what}, at most one per core and mesh; 0: one per core (the default)",
    )


def add_meshes(p):
    p.add_argument(
        "meshes",
        nargs="+",
        type=INPUT,
        metavar="MESH",
        help="mesh files (.stl .iv .wrl .obj .ply .off .vtk .vtp) or folders of them",
    )


def add_boundary(p):
    from ..spectral.eigen import BOUNDARY_CONDITIONS
    from ..spectral.surface import spectrum

    p.add_argument(
        "--boundary",
        choices=BOUNDARY_CONDITIONS,
        default=default_of(spectrum, "boundary"),
        help="condition on the boundary of open surfaces: natural (neumann, the default, as in "
        "the paper) or phi = 0 (dirichlet; closed surfaces are then refused)",
    )


def add_labels(p, help_text):
    which = p.add_mutually_exclusive_group()
    which.add_argument("--labels", type=_label_map, metavar="N=BONE,...", help=help_text)
    which.add_argument("--label-table", metavar="CSV", type=INPUT, help="the same as a table with columns label, bone")


def add_solver(p, k=True):
    from ..spectral.eigen import MAX_TOL, MIN_TOL
    from ..spectral.operators import MASS_KINDS, STIFFNESS_KINDS
    from ..spectral.surface import spectrum

    if k:
        p.add_argument(
            "-k",
            type=_at_least(1, MAX_EIGENPAIRS),
            default=default_of(spectrum, "k"),
            help="non-trivial eigenpairs (lambda_1 .. lambda_k; the constant mode is not counted; default %(default)s)",
        )
    p.add_argument(
        "--stiffness",
        choices=tuple(kind for kind in STIFFNESS_KINDS if kind != "anisotropic"),  # --operator builds that one
        default=default_of(spectrum, "stiffness"),
        help="stiffness matrix: cotangent weights on the given triangles, or on their intrinsic Delaunay "
        "triangulation (default %(default)s)",
    )
    p.add_argument(
        "--mass",
        choices=MASS_KINDS,
        default=default_of(spectrum, "mass"),
        help="mass matrix: consistent linear FEM (full, the paper's eq. 8) or lumped (default %(default)s)",
    )
    p.add_argument(
        "--tol",
        type=_tolerance,
        default=default_of(spectrum, "tol"),
        help=f"eigensolver tolerance (relative residual of each pair), in [{MIN_TOL:g}, {MAX_TOL:g}] "
        "(default %(default)g)",
    )
    p.add_argument("--repair", action="store_true", help="repair each mesh first (carpalspec.repair)")
    add_operator(p)


OPERATOR_OPTIONS = {  # option: the Anisotropy field it sets
    "--alpha": "alpha",
    "--theta": "theta",
    "--psi": "psi",
    "--curvature-estimator": "estimator",
    "--curvature-smoothing": "smoothing",
    "--curvature-rings": "rings",
    "--curvature-scale": "scale",
}


def _scale_value(text: str):
    # A length in the meshes' units: above 1e9 (a million km in mm) is no bone's scale.
    return "area" if text == "area" else _number(text, float, 0, 1e9, open_lo=True)


def add_operator(p):
    """``--operator`` and the anisotropic operator's settings; :func:`check_operator` builds them."""
    from ..mesh.curvature import ESTIMATORS
    from ..spectral.anisotropy import CURVATURES, DEFAULT_RINGS, DEFAULT_SMOOTHING, PSI

    group = p.add_argument_group("operator (carpalspec.spectral.Anisotropy)")
    group.add_argument(
        "--operator",
        choices=("isotropic", *CURVATURES),
        default="isotropic",
        help="the Laplace-Beltrami operator: isotropic (the paper's), or diffusion slowed by the principal "
        "curvatures along their directions, or by the mean curvature (default %(default)s)",
    )
    finite = lambda text: _number(text, float, -1e6, 1e6)  # noqa: E731 - radians; NaN and infinities refused
    group.add_argument(
        "--alpha", type=lambda t: _number(t, float, 0, 1e6), help="anisotropy strength, >= 0 (default 1)"
    )
    group.add_argument(
        "--theta",
        type=finite,
        help="--operator principal: turn its frame by this angle about the normal, in radians (default 0)",
    )
    group.add_argument(
        "--psi", choices=PSI, help="how curvature slows diffusion: 1/(1 + alpha|x|) or exp(-alpha|x|) (default inverse)"
    )
    group.add_argument(
        "--curvature-estimator", choices=ESTIMATORS, help="the principal curvatures' estimator (default libigl)"
    )
    group.add_argument(
        "--curvature-smoothing",
        type=lambda t: _number(t, float, 0, 10),
        help=f"smoothing length of the curvature, in units of the scale c (default {DEFAULT_SMOOTHING:g})",
    )
    group.add_argument(
        "--curvature-rings",
        type=lambda t: _number(t, int, 2, 50),
        help=f"--curvature-estimator libigl: its k-ring (default {DEFAULT_RINGS})",
    )
    group.add_argument(
        "--curvature-scale",
        type=_scale_value,
        metavar="area|LENGTH",
        help="c, which makes curvature dimensionless: the radius of the sphere of the bone's area (area, the default: "
        "the GPS stays scale-invariant) or a length in the meshes' units (the GPS then depends on size)",
    )  # fmt: skip


def add_domain(p):
    """``--domain``: the spectrum of the bone's surface or of its solid (:func:`check_domain`)."""
    from ..spectral.domain import DOMAINS

    p.add_argument(
        "--domain",
        choices=DOMAINS,
        default="surface",
        help="the spectrum of the bone's surface (the paper's) or of the solid it bounds: linear tetrahedral "
        "FEM on the surface filled by gmsh (pip install 'carpalspec[solid]'); its signature is "
        "1/sqrt(lambda V^(2/3)) (default %(default)s)",
    )
    p.add_argument(
        "--tet-edge",
        type=lambda t: _number(t, float, 0.002, 0.5),
        metavar="FRACTION",
        # The default is set by check_domain: importing the tetrahedra here would cost every --help 0.3 s.
        help="--domain solid: the largest edge inside, as a fraction of each surface's bounding-box diagonal, "
        "in [0.002, 0.5] (default 1/80 = 0.0125: the 30th eigenvalue within 1%% of a finer mesh's)",
    )


def check_domain(parser, args) -> None:
    """A usage error for ``--domain solid`` with options of the surface's operators, or without gmsh."""
    import importlib.util

    if getattr(args, "domain", "surface") != "solid":
        if getattr(args, "tet_edge", None) is not None:
            parser.error("--tet-edge sets the tetrahedra of --domain solid")
        return
    if getattr(args, "tet_edge", None) is None:
        from ..mesh.tetrahedra import EDGE_FRACTION

        args.tet_edge = EDGE_FRACTION
    surface_only = {
        "--operator": ("operator", "isotropic"),
        "--stiffness": ("stiffness", "cotan"),
        "--mass": ("mass", "full"),
        "--boundary": ("boundary", "neumann"),
    }
    for option, (dest, plain) in surface_only.items():
        value = getattr(args, dest, plain)
        if value != plain:
            parser.error(
                "--domain solid has one operator (tetrahedral stiffness, consistent mass, Neumann): "
                f"{option} {value} does not apply"
            )
    if getattr(args, "local", False):
        parser.error("--local maps the surfaces' eigenfunctions vertex by vertex: it needs --domain surface")
    if importlib.util.find_spec("gmsh") is None:
        parser.error(
            "--domain solid tetrahedralises each surface with gmsh, which is not installed: "
            "pip install 'carpalspec[solid]'"
        )


def check_operator(parser, args) -> None:
    """``args.anisotropy``: the Anisotropy the operator options give (None for the isotropic operator),
    or a usage error for options that do not go together."""
    import warnings

    from ..spectral.anisotropy import Anisotropy

    given = {option: getattr(args, field.replace("-", "_")) for option, field in _operator_dests().items()}
    given = {option: value for option, value in given.items() if value is not None}
    args.anisotropy = None
    if args.operator == "isotropic":
        if given:
            parser.error(f"{', '.join(given)} {'needs' if len(given) == 1 else 'need'} --operator principal or mean")
        return
    if getattr(args, "refine", "zoomout") != "zoomout":
        parser.error(f"--operator {args.operator} changes only --refine zoomout (its eigenfunctions)")
    if getattr(args, "stiffness", "cotan") != "cotan":
        parser.error(
            f"--operator {args.operator} is built on the given triangles: --stiffness {args.stiffness} does not apply"
        )
    if args.operator == "mean" and "--theta" in given:
        parser.error("--theta turns the principal frame: it needs --operator principal")
    fields = {OPERATOR_OPTIONS[option]: value for option, value in given.items()}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            args.anisotropy = Anisotropy(curvature=args.operator, **fields)
        except ValueError as exc:
            parser.error(str(exc))
    for warning in caught:
        print(f"carpalspec: warning: {warning.message}", file=sys.stderr)


def _operator_dests() -> dict:
    return {option: option.lstrip("-") for option in OPERATOR_OPTIONS}
