"""``carpalspec robustness``: how the GPS moves when the mesh is simplified or jittered, or the mask re-segmented."""

from __future__ import annotations

import itertools
import time
from pathlib import Path

from .._files import RunNames, write_csv
from ..errors import CarpalspecError
from ..sensitivity.segmentation import PERTURBATIONS, perturbation_label
from ..sensitivity.tessellation import robustness_study
from ..volumes import DEFAULT_TARGET_VERTICES
from .driver import (
    _failed,
    _failure,
    _labels_option,
    _load,
    _mesh_files,
    _output_names,
    _refuse_output,
    _say,
    _usage_error,
    _volume_files,
    _write_failures,
    mesh_outcomes,
)
from .options import (
    INPUT,
    MAX_EIGENPAIRS,
    MAX_VERTICES,
    _at_least,
    _float_list,
    _fraction,
    _perturbation_list,
    add_domain,
    add_jobs,
    add_labels,
    add_output,
    default_of,
)


def _compute(args, path: Path):
    """One mesh simplified (and jittered) against itself: in a worker process with ``--jobs``."""
    return robustness_study(
        _load(args, path),
        args.k,
        reductions=args.reductions,
        jitter_fraction=args.jitter,
        seed=args.seed,
        variants=_solid_variant(args),
    )


def _solid_variant(args) -> dict | None:
    """The solid's one operator with ``--domain solid``, else None (the surface's variants)."""
    from ..sensitivity.segmentation import SOLID_VARIANT

    if args.domain != "solid":
        return None
    return {SOLID_VARIANT: {"domain": "solid", "edge_fraction": args.tet_edge}}


def run(args) -> int:
    from ..sensitivity.tessellation import noise_to_population, population_spread
    from ..spectral.signature_files import load_signatures
    from ..viz.curves import plot_robustness

    if not args.meshes and not args.segmentation:
        _usage_error("robustness needs meshes, or label volumes with --segmentation")
    files = _mesh_files(args.meshes) if args.meshes else []
    images = _volume_files(args.segmentation, "--segmentation") if args.segmentation else []
    out = _refuse_output("-o", args.output, files + images, folder=True)
    labels = _labels_option(args)
    try:
        cohort = load_signatures(args.cohort) if args.cohort else None
    except ValueError as exc:
        _usage_error(f"--cohort {exc}")
    spread = None
    if cohort:
        solids = {s.volume is not None for s in cohort}
        if solids != {args.domain == "solid"}:
            _usage_error(
                f"--cohort {args.cohort} holds {'solids' if True in solids else 'surfaces'}' signatures: "
                f"with --domain {args.domain} it must hold {args.domain}s' (carpalspec gps --domain {args.domain})"
            )
        spread = population_spread(cohort)
    run_names = RunNames(reserved=("robustness.csv", "noise_to_population.csv", "robustness_failures.csv"))
    pngs = {path: run_names.claim(f"{name}_robustness", ".png") for path, name in _output_names(files).items()}
    rows, ratios, failures = [], [], []

    def keep(result, png, title, plot) -> list[dict]:
        """The rows of one mesh written (and its ratios to the population, returned: [] without --cohort)."""
        nonlocal rows, ratios
        rows += [r.as_row() for r in result]
        write_csv(out / "robustness.csv", rows, list(max(rows, key=len).keys()))
        plot(result, out / png, title=title)
        if spread is None:
            return []
        mine = noise_to_population(result, spread)
        ratios += mine
        write_csv(out / "noise_to_population.csv", ratios, list(ratios[0].keys()))
        return mine

    for outcome in mesh_outcomes(args, files, _compute) if files else ():
        if not outcome.ok:
            _failed(failures, outcome)
            continue
        (result, skipped), path = outcome.result, outcome.path
        for variant, reduction, reason in skipped:
            _failure(args, failures, f"{path} [{variant}, reduction {reduction:g}]", ValueError(reason))
        keep(result, pngs[path], path.name, plot_robustness)
        for r in result:
            if r.variant == result[0].variant and r.reduction:
                print(
                    f"{path.name}: reduction {r.reduction:g} -> {r.n_vertices} vertices, "
                    f"NMSE {r.nmse:.2g}, {r.leading_within_tolerance} leading coordinates within 0.1%"
                )
    if images and spread is None:
        print(
            "relative changes mean little without the population's spread: give --cohort GPS_CSV (the same bone "
            "across your subjects) for the noise in population SDs and the verdict on the GPS's robustness"
        )
    for image in images:
        failures += _segmentation_robustness(args, image, labels, keep, run_names)
    _write_failures(out / "robustness.csv", failures)
    return 1 if failures else 0


def _segmentation_robustness(args, image: Path, labels, keep, names: RunNames) -> list[dict]:
    """The segmentation study of each label of one volume, beside the decimation of its surface."""
    from ..sensitivity.segmentation import VARIANT, segmentation_study
    from ..sensitivity.tessellation import robustness_study
    from ..viz.curves import plot_perturbations
    from ..volumes.meshing import default_labels, surface_of_label
    from ..volumes.read import read_label_volume, volume_stem

    failures = []
    try:
        volume = read_label_volume(image)
        wanted = labels or default_labels(volume)
    except CarpalspecError as exc:
        _failure(args, failures, image, exc)
        return failures
    chosen = {p: PERTURBATIONS[p] for p in args.perturbations}
    for value, bone in wanted.items():
        start = time.perf_counter()
        try:
            base = surface_of_label(volume, value, bone, target_vertices=args.target_vertices).mesh
            result, skipped = segmentation_study(
                volume,
                value,
                bone,
                args.k,
                perturbations=chosen,
                target_vertices=args.target_vertices,
                seed=args.seed,
                base=base,
                on_level=lambda p, lv, image=image, bone=bone: _say(args, f"{image} [{bone}]: {p} {lv:g}"),
                n_jobs=args.jobs,
                domain=args.domain,
                edge_fraction=args.tet_edge,
            )
            decimated, dskipped = robustness_study(
                base, args.k, reductions=args.reductions, variants=_solid_variant(args) or {VARIANT: {}}, seed=args.seed
            )
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, f"{image} [{bone}]", exc)
            continue
        for perturbation, level, reason in skipped:
            _failure(args, failures, f"{image} [{bone}, {perturbation} {level:g}]", ValueError(reason))
        for _, reduction, reason in dskipped:
            _failure(args, failures, f"{image} [{bone}, decimate {reduction:g}]", ValueError(reason))
        decimated = [r for r in decimated if r.level]  # its reference is the unperturbed mask's, already first
        ratios = keep(
            result + decimated,
            names.claim(f"{volume_stem(image)}_{bone}_robustness", ".png"),
            f"{image.name} [{bone}]",
            plot_perturbations,
        )
        n = args.coordinates or _study_coordinates()
        for r, ratio in itertools.zip_longest(result[1:], ratios[1 : len(result)]):
            what = perturbation_label(r.perturbation, r.level, r.voxel_mm)
            if ratio is None:
                shown = min(n, len(r.relative_errors))
                print(
                    f"{image.name} [{bone}]: {what} -> largest relative error of GPS 1-{shown} "
                    f"{max(r.relative_errors[:n]):.2g}, {r.leading_within_tolerance} leading coordinates within 0.1%"
                )
            else:
                print(f"{image.name} [{bone}]: {what} -> {_in_population_sds(ratio, n)}")
        if ratios:
            print(f"{image.name} [{bone}]: {_verdict(ratios[1 : len(result)], n)}")
        _say(args, f"{image} [{bone}]: {len(result) - 1} perturbations ({time.perf_counter() - start:.1f} s)")
    return failures


def _study_coordinates() -> int:
    """The study's default number of tested coordinates (imported when used: building the parser stays light)."""
    from ..study.analysis import StudyOptions

    return StudyOptions.n_coordinates


def _tested(ratio: dict, n: int):
    """A perturbation's ratios to the population's spread on the first ``n`` coordinates."""
    import numpy as np

    return np.array([ratio[f"ratio_{i}"] for i in range(1, n + 1) if f"ratio_{i}" in ratio])


def _in_population_sds(ratio: dict, n: int) -> str:
    """One perturbation's noise against the population's spread on the tested coordinates, worst first."""
    import numpy as np

    from ..sensitivity.tessellation import RELIABLE_RATIO, leading_within, variance_share

    tested = _tested(ratio, n)
    worst = int(np.argmax(tested))
    return (
        f"moves GPS {worst + 1} by {tested[worst]:.2g} population SDs ({variance_share(tested[worst]):.0%} of its "
        f"variance); {int(np.sum(tested >= RELIABLE_RATIO))} of the {len(tested)} tested coordinates at "
        f"{RELIABLE_RATIO:g} SD or more, {leading_within(tested, RELIABLE_RATIO)} leading coordinates below"
    )


def _verdict(ratios: list[dict], n: int) -> str:
    """The paper's claim (the GPS is robust to segmentation) for this bone against the given cohort, on
    the ``n`` coordinates a study tests and the re-segmentations of this acquisition; a coarser
    acquisition is another image, said apart."""
    import numpy as np

    from ..sensitivity.segmentation import COARSER
    from ..sensitivity.tessellation import RELIABLE_RATIO, leading_within

    def worst(rows):
        r = max(rows, key=lambda r: _tested(r, n).max())
        tested = _tested(r, n)
        return r, tested, int(np.argmax(tested))

    def said(r):
        return perturbation_label(r["perturbation"], r["level"], r["voxel_mm"])

    fine = [r for r in ratios if r["perturbation"] != COARSER]
    coarse = [r for r in ratios if r["perturbation"] == COARSER]
    parts = []
    if fine:
        r, tested, i = worst(fine)
        if tested[i] < RELIABLE_RATIO:
            parts.append(
                f"the GPS is robust to these re-segmentations against this cohort: every one of the {len(tested)} "
                f"tested coordinates moves by less than {RELIABLE_RATIO:g} population SDs (at most "
                f"{tested[i]:.2g}, {said(r)})"
            )
        else:
            leading = min(leading_within(_tested(x, n), RELIABLE_RATIO) for x in fine)
            parts.append(
                f"the GPS is not robust to these re-segmentations against this cohort: {said(r)} moves GPS {i + 1} "
                f"by {tested[i]:.2g} population SDs; {leading} leading coordinates of the {len(tested)} tested "
                f"stay below {RELIABLE_RATIO:g} under every one"
            )
    if coarse:
        r, tested, i = worst(coarse)
        parts.append(f"apart, {said(r)} moves GPS {i + 1} by {tested[i]:.2g} population SDs")
    return "; ".join(parts)


def add_options(p) -> None:
    p.add_argument(
        "meshes",
        nargs="*",
        type=INPUT,
        metavar="MESH",
        help="mesh files (.stl .iv .wrl .obj .ply .off .vtk .vtp) or folders of them",
    )
    p.add_argument(
        "--segmentation",
        nargs="+",
        type=INPUT,
        metavar="IMAGE",
        help="label volumes: each label's mask perturbed as segmentations differ and meshed again",
    )
    add_labels(p, "labels of --segmentation to study (default: every non-zero label)")
    p.add_argument(
        "--perturbations",
        type=_perturbation_list,
        default=tuple(PERTURBATIONS),
        help=f"of --segmentation, any of {','.join(PERTURBATIONS)} (default all)",
    )
    p.add_argument(
        "--target-vertices",
        type=_at_least(100, MAX_VERTICES),
        metavar="N",
        help=f"vertices of the surfaces meshed from --segmentation, >= 100 (default {DEFAULT_TARGET_VERTICES})",
    )
    p.add_argument(
        "-k",
        type=_at_least(1, MAX_EIGENPAIRS),
        default=default_of(robustness_study, "k"),
        help="non-trivial eigenpairs, as many GPS coordinates (default %(default)s)",
    )
    p.add_argument(
        "--reductions",
        type=_float_list,
        default=default_of(robustness_study, "reductions"),
        help="fractions of faces removed (default "
        + ",".join(f"{r:g}" for r in default_of(robustness_study, "reductions"))
        + ")",
    )
    p.add_argument(
        "--jitter",
        type=_fraction(0.0, 1.0, open_hi=True),
        default=default_of(robustness_study, "jitter_fraction"),
        help="also move vertices by noise of this fraction of the mean edge length, in [0, 1) (default %(default)s)",
    )
    p.add_argument(
        "--seed",
        type=_at_least(0),
        default=default_of(robustness_study, "seed"),
        help="seed of the jitter (default %(default)s)",
    )
    p.add_argument(
        "--cohort",
        metavar="GPS_CSV",
        type=INPUT,
        help="GPS table of the same bone across subjects (carpalspec gps): "
        "adds the noise-to-population ratio per coordinate",
    )
    p.add_argument(
        "--coordinates",
        type=_at_least(1, MAX_EIGENPAIRS),
        metavar="N",
        help="with --cohort: the leading GPS coordinates a study tests, which the verdict is on "
        "(default: the study's default)",
    )
    p.add_argument("--repair", action="store_true", help="repair each mesh first")
    add_output(p, "robustness", folder=True, what="robustness.csv, noise_to_population.csv, a PNG per mesh")
    add_domain(p)
    add_jobs(p)
    p.set_defaults(func=run)
