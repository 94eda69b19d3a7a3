"""``carpalspec study``: the population study into one folder."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import time
from pathlib import Path

from ..phantoms import write_phantom_cohort
from ..study.analysis import LOCAL_TESTS, PRIMARY_TESTS, StudyOptions
from ..study.cohort import cohort_from_moore
from ..study.folder import INCOMPLETE_NAME
from ..volumes import DEFAULT_TARGET_VERTICES
from .driver import _labels_option, _refuse_output, _say, _usage_error
from .options import (
    INPUT,
    MAX_PERMUTATIONS,
    MAX_VERTICES,
    MAX_WORKERS,
    OUTPUT_FOLDER,
    _at_least,
    _bone_list,
    _column_list,
    _coordinates,
    _fraction,
    _pattern,
    _scheduler,
    add_domain,
    add_figure_options,
    add_jobs,
    add_labels,
    add_output,
    add_solver,
    default_of,
    name_value,
)

OPTIONS = StudyOptions()  # the library's defaults, shown and used by the options
MAX_SHAPE_MODES = 10  # modes drawn per cell: each is five meshes and a row of the strip
MAX_PHANTOM_SUBJECTS = 500  # 18 meshes a subject: 18,000 phantoms, hours of spectra and 10 GB of files


def _study_cohort(args):
    """The cohort the arguments name, or the built-in phantom cohort; and whether it is synthetic."""
    from ..phantoms import PHANTOM_BONES, write_phantom_cohort
    from ..study.cohort import cohort_from_manifest, cohort_from_moore, cohort_from_pattern

    sources = [x for x in (args.manifest, args.folder, args.moore_db) if x]
    if len(sources) > 1:
        _usage_error("give one of --manifest, --folder or --moore-db")
    if args.folder and not args.pattern:
        _usage_error("--folder needs --pattern, e.g. '{subject}_{side}_{bone}.stl'")
    labels = _labels_option(args)
    if labels and not args.folder:
        _usage_error("--labels and --label-table name the bones of label volumes in --folder")
    if args.folder and not labels and "{bone}" not in args.pattern:
        _usage_error(f"--pattern {args.pattern!r} has no {{bone}} field (or give --labels for label volumes)")
    if labels:
        from ..study.cohort import CohortError, canonical_bone

        try:
            labels = {value: canonical_bone(bone) for value, bone in labels.items()}
        except CohortError as exc:
            _usage_error(f"--labels: {exc}")
    if args.manifest:
        cohort = cohort_from_manifest(args.manifest, mirror_left=args.mirror_left)
    elif args.folder:
        cohort = cohort_from_pattern(
            args.folder,
            args.pattern,
            demographics=args.demographics,
            group_column=args.group_column,
            mirror_left=args.mirror_left,
            labels=labels,
        )
    elif args.moore_db:
        cohort = cohort_from_moore(args.moore_db, args.demographics, group_column=args.group_column)
    else:
        folder = Path(args.output) / "phantom_cohort"
        _say(args, f"no data given: writing the SYNTHETIC phantom cohort to {folder}")
        bones = args.bones or tuple(PHANTOM_BONES)
        unknown = [b for b in bones if b not in PHANTOM_BONES]
        if unknown:
            _usage_error(f"--bones: no phantom of {', '.join(unknown)} (phantoms: {', '.join(PHANTOM_BONES)})")
        manifest = write_phantom_cohort(
            folder,
            n_per_group=args.subjects,
            size_effect=args.size_effect,
            shape_effect=args.shape_effect,
            local_effect=args.local_effect,
            bones=bones,
            seed=args.seed,
        )
        return cohort_from_manifest(manifest), True
    if args.bones:
        cohort = cohort.restricted(bones=args.bones)
    # A manifest written by carpalspec.phantoms marks its rows: keep saying so.
    return cohort, cohort.synthetic


class _Progress:
    """One status line per mesh on a terminal (rewritten in place), else a line per 10%."""

    def __init__(self, args):
        self.args, self.start, self.tty = args, time.perf_counter(), sys.stderr.isatty()
        self.failed = self.cached = 0

    def __call__(self, done, total, result):
        self.failed += not result.ok
        self.cached += result.cached
        for text in ([result.reason] if not result.ok else []) + list(result.notes):
            print(("\n" if self.tty else "") + f"carpalspec: {text}", file=sys.stderr, flush=True)
        if self.args.quiet:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / done * (total - done)
        text = (
            f"[{done}/{total}] {elapsed:.0f} s, about {eta:.0f} s left; {self.cached} from cache, {self.failed} failed"
        )
        if self.tty:
            print("\r" + text, end="\n" if done == total else "", file=sys.stderr, flush=True)
        elif done == total or done % max(1, total // 10) == 0:
            print(text, file=sys.stderr, flush=True)


def run(args) -> int:
    """The main job: GPS of a cohort, group and left/right statistics, atlas, report."""
    from .._pool import worker_count
    from ..study.batch import GpsParameters, dask_client
    from ..study.cache import usable_cache
    from ..study.run import run_study
    from ..volumes.meshing import DEFAULT_TARGET_VERTICES

    noise = _checked_before_any_work(args)
    cohort, synthetic = _study_cohort(args)
    _say_cohort(args, cohort)
    params = GpsParameters(
        k=args.k,
        stiffness="anisotropic" if args.anisotropy else args.stiffness,
        anisotropy=args.anisotropy,
        mass=args.mass,
        tol=args.tol,
        repair=args.repair,
        target_vertices=args.target_vertices or DEFAULT_TARGET_VERTICES,
        domain=args.domain,
        edge_fraction=args.tet_edge,
    )
    if args.domain == "solid" and any("volume" in row for row in cohort.rows):
        _usage_error(f"--domain solid writes each bone's volume in the column 'volume': {cohort.source} has one")
    if any(r.get("label") for r in cohort.rows):
        _say(
            args,
            f"label volumes: meshed at {params.target_vertices} vertices per bone"
            + ("" if args.target_vertices else " (the default; README)"),
        )
    options = _study_options(args, cohort, synthetic)
    if args.local and not args.prealign and synthetic:
        _say(
            args,
            "--local: the phantoms share one frame, so the correspondences align centroids and size only "
            "(--prealign none; their smooth near-symmetric shapes cannot be oriented by principal axes)",
        )
    cache, problem = usable_cache(None if args.no_cache else os.path.abspath(args.cache or Path(args.output) / "cache"))
    if problem:  # a warning, shown with --quiet too
        print(f"carpalspec: {problem}", file=sys.stderr, flush=True)
    jobs = worker_count(args.jobs, len(cohort.rows))
    if args.jobs and jobs < args.jobs:
        _say(args, f"--jobs {args.jobs}: using {jobs} (one per core and mesh)")
    with contextlib.ExitStack() as stack:
        client = None
        workers = args.workers and worker_count(args.workers, len(cohort.rows))  # more only cost memory
        if args.workers and workers < args.workers:
            _say(args, f"--workers {args.workers}: starting {workers} (one per core and mesh)")
        if args.scheduler or workers:
            client = stack.enter_context(dask_client(args.scheduler, workers))
            _say(args, f"Dask cluster: {len(client.scheduler_info()['workers'])} workers")
        result = run_study(
            cohort,
            args.output,
            params=params,
            options=options,
            n_jobs=jobs,
            cache_dir=cache,
            client=client,
            ship_meshes=args.ship_meshes,
            synthetic=synthetic,
            figures=not args.no_figures,
            figure_formats=args.figure_format,
            dpi=args.dpi,
            on_mesh=_Progress(args),
            command=args.command_line,
            noise=noise,
            on_local=lambda bone, side, seconds: _say(args, f"local maps: {bone} {side} ({seconds:.1f} s)"),
            on_step=_StepProgress(args),
        )
    print(
        ("SYNTHETIC data: " if synthetic else "") + f"{result.n_meshes - result.n_failed} of "
        f"{result.n_meshes} meshes computed; wrote {', '.join(result.files)} to {result.output}"
    )
    if result.n_failed:
        print(f"{result.n_failed} meshes failed: see {Path(args.output) / 'failures.csv'}")
    return 1 if result.n_failed else 0


def _checked_before_any_work(args):
    """What can be checked before the first spectrum: the options together, the output, the noise
    table (returned), and whether the folder holds a run that stopped before its end."""
    _check_coordinates(args)
    if args.covariates and args.primary not in (None, "adjusted"):
        _usage_error(
            f"--primary {args.primary}: with --covariates the primary test is the group effect adjusted for "
            "them (adjusted); an unadjusted test of confounded groups answers another question"
        )
    if args.primary == "adjusted" and not args.covariates:
        _usage_error("--primary adjusted tests the group effect adjusted for --covariates: give them")
    if args.shape_modes is not None and not args.local:
        _usage_error("--shape-modes draws the shape modes of --local's correspondence: give --local")
    if args.local_test and not args.local:
        _usage_error("--local-test chooses the test of --local's maps: give --local")
    if args.joint_space and not args.local:
        _usage_error("--joint-space maps the joint space through --local's correspondence: give --local")
    _refuse_output("-o", args.output, [], folder=True)
    noise = None
    if args.segmentation_noise:
        from ..study.noise import read_noise

        try:
            noise = read_noise(args.segmentation_noise)
        except ValueError as exc:
            _usage_error(f"--segmentation-noise {exc}")
    if (Path(args.output) / INCOMPLETE_NAME).is_file():
        print(f"carpalspec: {args.output} holds a study that stopped before its end: its files are replaced",
              file=sys.stderr)  # fmt: skip
    return noise


class _StepProgress:
    """The phases after the spectra said as they go (stderr, not with -q): each step's time, and for
    Table 1's cells and the figures the count and the time left at the pace so far."""

    def __init__(self, args):
        self.args, self.spent = args, 0.0

    def __call__(self, what: str, done: int, total: int, seconds: float) -> None:
        if total > 1:
            self.spent = self.spent + seconds if done > 1 else seconds
            left = self.spent / done * (total - done)
            _say(self.args, f"{what} ({done} of {total}, {seconds:.1f} s, about {left:.0f} s left)")
        else:
            _say(self.args, f"{what} ({seconds:.1f} s)")


def _check_coordinates(args) -> None:
    """Before any work: an explicit --coordinates must not exceed -k; the default yields to a smaller -k."""
    if args.coordinates is None and args.k < OPTIONS.n_coordinates:
        args.coordinates = args.k
        print(f"carpalspec: testing {args.k} GPS coordinates (-k {args.k}; the default is {OPTIONS.n_coordinates})",
              file=sys.stderr)  # fmt: skip
    elif args.coordinates not in (None, "auto") and args.coordinates > args.k:
        _usage_error(f"--coordinates {args.coordinates} exceeds -k {args.k}")


def _say_cohort(args, cohort) -> None:
    counts = cohort.summary()
    _say(args, f"cohort: {len(cohort.rows)} meshes from {cohort.source}")
    for note in cohort.notes:
        print(f"carpalspec: {note}", file=sys.stderr)
    for bone in dict.fromkeys(b for b, _, _ in counts):
        cells = ", ".join(f"{side} {group} {n}" for (b, side, group), n in counts.items() if b == bone)
        _say(args, f"  {bone}: {cells}")


def _study_options(args, cohort, synthetic: bool):
    """The statistics' options; a column the cohort does not have is a usage error."""
    from ..study.analysis import StudyOptions

    for option, names in (
        ("--covariates", args.covariates),
        ("--continuous", args.continuous),
        ("--dominance", (args.dominance,) if args.dominance else ()),
    ):
        missing = [c for c in names if not all(c in r for r in cohort.rows)]
        if missing:
            _usage_error(
                f"{option}: no column {', '.join(map(repr, missing))} in the cohort (give it in the "
                "manifest or the --demographics table)"
            )
    options = StudyOptions(
        n_coordinates=OPTIONS.n_coordinates if args.coordinates is None else args.coordinates,
        n_permutations=args.permutations,
        equivalence_margin=args.equivalence_margin,
        covariates=args.covariates,
        continuous=args.continuous,
        dominance=args.dominance,
        statistic=args.statistic,
        primary=args.primary or ("adjusted" if args.covariates else OPTIONS.primary),
        classifier_permutations=args.classifier_permutations,
        seed=args.seed,
        local=args.local,
        local_permutations=args.local_permutations,
        shape_modes=OPTIONS.shape_modes if args.shape_modes is None else args.shape_modes,
        local_test=args.local_test or OPTIONS.local_test,
        joint_space=args.joint_space or (),
        prealign=args.prealign or ("none" if synthetic else "axes"),
    )
    return options


def add_options(p) -> None:
    p.description = (
        "Without --manifest, --folder or --moore-db: the built-in SYNTHETIC "
        "phantom cohort (9 bones, 2 sides, 2 groups)."
    )
    _add_data_options(p)
    _add_phantom_options(p)
    add_solver(p)
    add_domain(p)
    _add_statistics_options(p)
    _add_local_options(p)
    _add_run_options(p)
    p.set_defaults(func=run)


def _add_data_options(p) -> None:
    data = p.add_argument_group("data (one of; none: the phantom cohort)")
    data.add_argument(
        "--manifest", metavar="CSV", type=INPUT, help="cohort table: path, subject, group, side, bone, ..."
    )
    data.add_argument("--folder", metavar="DIR", type=INPUT, help="folder of meshes named by --pattern")
    data.add_argument("--pattern", type=_pattern, help="e.g. '{subject}_{side}_{bone}.stl' (relative to --folder)")
    data.add_argument("--moore-db", metavar="DIR", type=INPUT, help="the Moore et al. (2007) wrist database folder")
    data.add_argument("--demographics", metavar="CSV", type=INPUT, help="subject table joined on 'subject'")
    data.add_argument(
        "--group-column",
        type=name_value,
        default=default_of(cohort_from_moore, "group_column"),
        help="demographics column of the groups (default %(default)s)",
    )
    data.add_argument("--mirror-left", action="store_true", help="mirror the left bones (x -> -x)")
    add_labels(
        data,
        "--folder holds label volumes (NIfTI, NRRD, MetaImage) named by --pattern without {bone}, "
        "e.g. '{subject}_{side}.nii.gz'; these labels are meshed, e.g. 1=scaphoid,2=lunate",
    )
    data.add_argument(
        "--target-vertices",
        type=_at_least(100, MAX_VERTICES),
        metavar="N",
        help=f"vertices of each surface meshed from a label volume, >= 100 (default {DEFAULT_TARGET_VERTICES})",
    )
    data.add_argument(
        "--bones",
        type=_bone_list,
        metavar="B,...",
        help="study only these bones, e.g. lunate,scaphoid or cap,sca (default: all)",
    )


def _add_phantom_options(p) -> None:
    phantom = p.add_argument_group("phantom cohort")
    phantom.add_argument(
        "--subjects",
        type=_at_least(2, MAX_PHANTOM_SUBJECTS),
        default=default_of(write_phantom_cohort, "n_per_group"),
        help=f"subjects per group, in [2, {MAX_PHANTOM_SUBJECTS}] (default %(default)s)",
    )
    phantom.add_argument(
        "--size-effect",
        type=_fraction(-0.5, 1.0),
        default=default_of(write_phantom_cohort, "size_effect"),
        help="second group's extra linear size, in [-0.5, 1] (default %(default)s)",
    )
    phantom.add_argument(
        "--shape-effect",
        type=_fraction(-0.5, 1.0),
        default=default_of(write_phantom_cohort, "shape_effect"),
        help="second group's stretch of the long against the short axis, in [-0.5, 1] (default %(default)s)",
    )
    phantom.add_argument(
        "--local-effect",
        type=_fraction(-0.5, 0.5),
        default=default_of(write_phantom_cohort, "local_effect"),
        help="second group's first bump raised by this fraction of the radius, in [-0.5, 0.5] "
        "(default 0): a difference in one place, for --local",
    )


def _add_statistics_options(p) -> None:
    stats = p.add_argument_group("statistics")
    stats.add_argument(
        "--coordinates",
        type=_coordinates,
        default=None,  # the paper's 17, or -k when that is smaller: a default never makes -k illegal
        help=f"GPS coordinates tested, at most -k (default {OPTIONS.n_coordinates}, the paper's, or -k when it is "
        "smaller), or 'auto': the most "
        "at which Hotelling's test is well-posed with these subjects (and, with "
        "--segmentation-noise, reliable in every bone)",
    )
    stats.add_argument(
        "--permutations",
        type=_at_least(1, MAX_PERMUTATIONS),
        default=OPTIONS.n_permutations,
        help="random relabellings when exact enumeration is too large (default %(default)s)",
    )
    stats.add_argument(
        "--primary",
        choices=tuple(PRIMARY_TESTS),
        help="Table 1's primary test, declared before the data: its p, Holm-adjusted across every bone and "
        f"side, is the study's answer; every other p is secondary (default {OPTIONS.primary}; with "
        "--covariates the group effect adjusted for them, adjusted, and no other)",
    )
    stats.add_argument(
        "--statistic",
        choices=("mean_distance", "hotelling"),
        default=OPTIONS.statistic,
        help="of the permutation test: distance between the group means (the paper's) or Hotelling's T^2 "
        "(default %(default)s)",
    )
    stats.add_argument(
        "--classifier-permutations",
        type=_at_least(1, MAX_PERMUTATIONS),
        default=OPTIONS.classifier_permutations,
        help="permutations of the classifier's accuracy test (default %(default)s)",
    )
    stats.add_argument(
        "--seed", type=_at_least(0), default=OPTIONS.seed, help="of every random choice (default %(default)s)"
    )
    stats.add_argument(
        "--covariates",
        type=_column_list,
        default=(),
        metavar="C,...",
        help="demographics columns to adjust the group tests for, e.g. age,height,dominant_side "
        "(numbers, or categories as indicators): Freedman-Lane permutation and MANCOVA",
    )
    stats.add_argument(
        "--continuous",
        type=_column_list,
        default=(),
        metavar="C,...",
        help="numeric columns (e.g. age) whose association with the GPS is tested per bone and "
        "side, adjusted for --covariates and the group (association.csv)",
    )
    stats.add_argument(
        "--dominance",
        type=name_value,
        metavar="COLUMN",
        help="demographics column of each subject's dominant hand (left/right): the left/right "
        "summary adds right vs left adjusted for it, and dominant vs non-dominant",
    )
    stats.add_argument(
        "--equivalence-margin",
        type=_fraction(0.0, 1.0, open_lo=True),
        metavar="SHARE",
        help="margin of the left/right equivalence tests, a share of each coordinate's mean, in (0, 1], "
        "fixed in advance (default: the bone's segmentation noise with --segmentation-noise, else 0.01)",
    )
    stats.add_argument(
        "--segmentation-noise",
        metavar="CSV",
        type=INPUT,
        help="robustness.csv of 'carpalspec robustness --segmentation' for the study's bones: "
        "marks the coordinates whose segmentation noise is not small against the spread",
    )


def _bone_pairs(text: str) -> tuple:
    """``A:B[,C:D]``: pairs of two different bones."""
    pairs = []
    for item in text.split(","):
        first, colon, second = item.partition(":")
        if not colon:
            raise argparse.ArgumentTypeError(f"{item!r} is not a pair of bones A:B")
        pair = (_bone_list(first)[0] if first.strip() else "", _bone_list(second)[0] if second.strip() else "")
        if not all(pair) or pair[0] == pair[1]:
            raise argparse.ArgumentTypeError(f"{item!r}: give two different bones, as scaphoid:lunate")
        pairs.append(pair)
    return tuple(dict.fromkeys(pairs))


def _add_local_options(p) -> None:
    where = p.add_argument_group("where on the bone")
    where.add_argument(
        "--local",
        action="store_true",
        help="per bone and side: every mesh mapped onto one template, mean bones, per-vertex group "
        "maps (t, TFCE, Hotelling, FWE by permutation), matched modes (OUTPUT/local/)",
    )
    where.add_argument(
        "--local-permutations",
        type=_at_least(19, MAX_PERMUTATIONS),
        default=OPTIONS.local_permutations,
        help="relabellings of the per-vertex tests, >= 19 (default %(default)s)",
    )
    where.add_argument(
        "--local-test",
        choices=LOCAL_TESTS,
        help="the family-wise test of the maps that the conclusion rests on: TFCE or the maximum |t| over the "
        f"vertices (both are reported; default {OPTIONS.local_test}, chosen by their power on real bones)",
    )
    where.add_argument(
        "--shape-modes",
        type=_at_least(0, MAX_SHAPE_MODES),
        metavar="N",
        help="with --local: the first N shape modes (size removed and kept) written as meshes at -2..+2 SD "
        "and those with size removed drawn, per bone "
        f"and side, 0 to {MAX_SHAPE_MODES} (default {OPTIONS.shape_modes}; 0: the modes' tables only)",
    )
    where.add_argument(
        "--joint-space",
        type=_bone_pairs,
        metavar="A:B[,C:D]",
        help="with --local: the distance from each vertex of bone A to bone B of the same subject and side "
        "(their meshes in one frame, as segmented), mapped and tested between the groups, e.g. scaphoid:lunate",
    )
    where.add_argument(
        "--prealign",
        choices=("axes", "none"),
        help="of the correspondences: principal axes with every sign choice, or none when the "
        "meshes share one frame (default: none for the phantom cohort, else axes)",
    )


def _add_run_options(p) -> None:
    add_jobs(
        p,
        what="processes for the spectra and figures (this one among them, one BLAS thread each), threads for the tests",
    )
    dask = p.add_argument_group("Dask (pip install 'carpalspec[distributed]')")
    dask.add_argument(
        "--scheduler", type=_scheduler, metavar="tcp://HOST:PORT", help="run the meshes on this Dask cluster"
    )
    dask.add_argument(
        "--workers",
        type=_at_least(1, MAX_WORKERS),
        help="start a local Dask cluster of N worker processes (at most one per core and mesh)",
    )
    dask.add_argument(
        "--ship-meshes",
        action="store_true",
        help="send the mesh bytes to the workers (they need not see the files or the cache)",
    )
    p.add_argument("--cache", metavar="DIR", type=OUTPUT_FOLDER, help="result cache (default OUTPUT/cache)")
    p.add_argument("--no-cache", action="store_true", help="compute every mesh afresh, store nothing")
    p.add_argument(
        "--no-figures", action="store_true", help="write the tables and the report without drawing a figure (faster)"
    )
    add_figure_options(p)
    add_output(p, "results", folder=True, what="every table, figure and the report")
