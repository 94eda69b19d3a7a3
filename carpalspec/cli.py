"""The ``carpalspec`` command: parse, call the library, write tables. Nothing else.

Exit codes: 0 success; 1 some meshes failed (results for the others are
written, the failures listed); 2 bad command line.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from .eigen import BOUNDARY_CONDITIONS, DEFAULT_TOL, MAX_TOL, MIN_TOL, spectrum
from .errors import CarpalspecError
from .gps import gps_signature, save_signatures
from .io import find_mesh_files, load_mesh, save_mesh, write_csv
from .mesh import check_mesh, repair
from .operators import MASS_KINDS, STIFFNESS_KINDS


def _usage_error(text: str):
    print(f"carpalspec: {text}", file=sys.stderr)
    raise SystemExit(2)


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _each_mesh(args, paths):
    """Yield each mesh file found in ``paths``, with one progress line per mesh on stderr."""
    files = find_mesh_files(paths)
    if not files:
        _usage_error("no mesh files found in the given paths")
    for i, path in enumerate(files, 1):
        start = time.perf_counter()
        yield path
        _say(args, f"[{i}/{len(files)}] {path} ({time.perf_counter() - start:.2f} s)")


def _load(args, path):
    mesh = load_mesh(path)
    if getattr(args, "repair", False):
        fixed = repair(mesh)
        if fixed.changes != ("nothing to repair",):
            _say(args, f"{path}: repaired: " + "; ".join(fixed.changes))
        mesh = fixed.mesh
    return mesh


def _failure(args, failures, path, exc) -> None:
    failures.append({"mesh": str(path), "error": type(exc).__name__, "reason": str(exc)})
    print(f"carpalspec: {exc}", file=sys.stderr, flush=True)


def _write_failures(out: Path, failures) -> None:
    if failures:
        write_csv(out.with_name(out.stem + "_failures.csv"), failures, ["mesh", "error", "reason"])


def cmd_check(args) -> int:
    rows, bad = [], 0
    width = min(60, max(len(str(f)) for f in find_mesh_files(args.meshes) or [Path("mesh")]))
    print(f"{'mesh':<{width}} {'verts':>7} {'faces':>7} {'comp':>4} {'bdry':>5} {'nm-e':>5} "
          f"{'genus':>5} {'units':>7}  status")
    for path in _each_mesh(args, args.meshes):
        try:
            mesh = load_mesh(path)
        except CarpalspecError as exc:
            bad += 1
            rows.append({"name": str(path), "ok": False, "problems": str(exc)})
            print(f"{str(path):<{width}} unreadable: {exc}")
            continue
        report = check_mesh(mesh)
        if args.repair_to is not None:
            fixed = repair(mesh)
            target = Path(args.repair_to) / path.name
            if target.suffix.lower() == ".off":  # no OFF writer: PLY keeps the same data
                target = target.with_suffix(".ply")
            save_mesh(target, fixed.mesh)
            _say(args, f"{path}: wrote {target}: " + "; ".join(fixed.changes))
        bad += not report.ok
        rows.append(report.as_row())
        status = "ok" if report.ok else "; ".join(report.problems)
        genus = "-" if report.genus is None else report.genus
        print(f"{str(path):<{width}} {report.n_vertices:>7} {report.n_faces:>7} {report.n_components:>4} "
              f"{report.n_boundary_edges:>5} {report.n_nonmanifold_edges:>5} {genus:>5} "
              f"{report.unit_guess:>7}  {status}")
        for note in report.notes[:-1]:  # the last note is the unit guess, shown in its column
            print(f"{'':<{width}} note: {note}")
    if args.output:
        write_csv(args.output, rows, list(max(rows, key=len).keys()))
    return 1 if bad else 0


def _spectrum_options(args) -> dict:
    return {"stiffness": args.stiffness, "mass": args.mass, "tol": args.tol}


def cmd_gps(args) -> int:
    signatures, failures, backends, notes = [], [], {}, {}
    out = Path(args.output)
    if out.suffix.lower() not in (".csv", ".npz"):
        _usage_error(f"-o {out}: GPS tables are written as .csv or .npz")
    files = find_mesh_files(args.meshes)
    names = _output_names(files)
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            spec = spectrum(mesh, args.k, vectors=bool(args.write_vtp), boundary=args.boundary,
                            **_spectrum_options(args))
            if args.write_vtp:
                spec.write_vtp(Path(args.write_vtp) / f"{names[path]}.vtp", mesh)
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        if spec.solver_note:
            notes[str(path)] = spec.solver_note
            _say(args, f"{path}: {spec.solver_note}")
        backends[spec.backend] = backends.get(spec.backend, 0) + 1
        signatures.append(gps_signature(spec))
        provenance = {"tol": args.tol, "repair": args.repair, "backends": backends, "solver_notes": notes,
                      "command": args.command_line}
        # Rewritten after each mesh: an interrupt loses nothing.
        save_signatures(out, signatures, provenance=provenance)
    _write_failures(out, failures)
    _say(args, f"wrote {len(signatures)} signatures to {out}"
         + (f" (provenance in {out.with_suffix('.json').name})" if out.suffix.lower() == ".csv" else "")
         + (f"; {len(failures)} failed (see {out.stem}_failures.csv)" if failures else ""))
    return 1 if failures else 0


def cmd_invariance(args) -> int:
    from .invariance import invariance_experiment

    rows, failures = [], []
    out = Path(args.output)
    for path in _each_mesh(args, args.meshes):
        try:
            mesh = _load(args, path)
            result = invariance_experiment(mesh, args.k, units=args.units, **_spectrum_options(args))
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        rows += [r.__dict__ for r in result]
        write_csv(out, rows)
        errors = np.array([r.nmse for r in result])
        print(f"{path}: NMSE mean {errors.mean():.3g}, max {errors.max():.3g} over {len(errors)} copies")
    _write_failures(out, failures)
    if rows:
        print(f"all meshes: mean NMSE {np.mean([r['nmse'] for r in rows]):.3g} "
              "(paper, section 3.2: 5e-5)")
    return 1 if failures else 0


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


def _output_names(files) -> dict:
    """Output name (PNG, VTP) per mesh file: its stem, or, where two stems collide, its path
    below the files' common folder with '_' for '/' (S01/LeftIV/sca.iv -> S01_LeftIV_sca)."""
    stems = [f.stem for f in files]
    root = Path(os.path.commonpath([str(f.resolve().parent) for f in files])) if files else Path()
    out = {}
    for f in files:
        if stems.count(f.stem) == 1:
            out[f] = f.stem
        else:
            out[f] = "_".join(f.resolve().relative_to(root).with_suffix("").parts)
    return out


def cmd_reconstruct(args) -> int:
    from .plots import fewest_eigenfunctions, plot_reconstruction_curves
    from .reconstruct import eigenbasis

    if args.write_k and max(args.write_k) > args.K:
        _usage_error(f"--write-k {max(args.write_k)} exceeds -K {args.K}")
    rows, failures, curves = [], [], {}
    out = Path(args.output)
    files = find_mesh_files(args.meshes)
    names = _output_names(files)
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            basis = eigenbasis(mesh, args.K, **_spectrum_options(args))
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        curve = basis.reconstruction_error()
        curves[names[path]] = curve
        rows += [{"mesh": str(path), "k": k, "nmse": repr(float(e))} for k, e in enumerate(curve, 1)]
        write_csv(out, rows, ["mesh", "k", "nmse"])
        k = fewest_eigenfunctions(curve)
        print(f"{path}: NMSE {curve[-1]:.3g} at k={len(curve)}; "
              f"below 1% from k = {k if k else '> ' + str(len(curve))}")
        for k in args.write_k or ():
            target = Path(args.write_dir) / f"{names[path]}_k{k}.{args.format}"
            if args.format == "vtp":  # the rebuilt surface carrying the eigenfunctions
                basis.write_vtp(target, k=k)
            else:
                save_mesh(target, basis.reconstruct_mesh(k))
            _say(args, f"wrote {target}")
    _write_failures(out, failures)
    if args.plot and curves:
        plot_reconstruction_curves(curves, args.plot)
        _say(args, f"wrote {args.plot}")
    return 1 if failures else 0


def cmd_render(args) -> int:
    from .reconstruct import eigenbasis
    from .render import render_bone

    failures = []
    out = Path(args.output)
    files = find_mesh_files(args.meshes)
    names = _output_names(files)
    K = max(max(args.modes) + 1, max(args.recon))
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            basis = eigenbasis(mesh, K, **_spectrum_options(args))
            render_bone(basis, out / f"{names[path]}.png", modes=args.modes, recon=args.recon,
                        title=path.name)
            if args.write_vtp:
                basis.write_vtp(out / f"{names[path]}.vtp")
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
    _write_failures(out / "render.csv", failures)
    _say(args, f"wrote {len(files) - len(failures)} images to {out}")
    return 1 if failures else 0


def _bone_list(text: str) -> tuple[str, ...]:
    from .cohort import CohortError, canonical_bone

    try:
        return tuple(dict.fromkeys(canonical_bone(b) for b in text.split(",")))
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _tolerance(text: str) -> float:
    try:
        tol = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not MIN_TOL <= tol <= MAX_TOL:  # NaN fails too
        raise argparse.ArgumentTypeError(f"must be in [{MIN_TOL:g}, {MAX_TOL:g}], got {text}")
    return tol


def _float_list(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of numbers: {text!r}") from None


def cmd_robustness(args) -> int:
    from .gps import load_signatures
    from .plots import plot_robustness
    from .robustness import noise_to_population, population_spread, robustness_study

    out = Path(args.output)
    spread = population_spread(load_signatures(args.cohort)) if args.cohort else None
    files = find_mesh_files(args.meshes)
    names = _output_names(files)
    rows, ratios, failures = [], [], []
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            result, skipped = robustness_study(mesh, args.k, reductions=args.reductions,
                                               jitter_fraction=args.jitter, seed=args.seed)
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        for variant, reduction, reason in skipped:
            _failure(args, failures, f"{path} [{variant}, reduction {reduction:g}]", ValueError(reason))
        rows += [r.as_row() for r in result]
        write_csv(out / "robustness.csv", rows, list(rows[0].keys()))
        plot_robustness(result, out / f"{names[path]}_robustness.png", title=path.name)
        if spread is not None:
            ratios += noise_to_population(result, spread)
            write_csv(out / "noise_to_population.csv", ratios, list(ratios[0].keys()))
        for r in result:
            if r.variant == result[0].variant and r.reduction:
                print(f"{path.name}: reduction {r.reduction:g} -> {r.n_vertices} vertices, "
                      f"NMSE {r.nmse:.2g}, {r.leading_within_tolerance} leading coordinates within 0.1%")
    _write_failures(out / "robustness.csv", failures)
    return 1 if failures else 0


def _study_cohort(args):
    """The cohort the arguments name, or the built-in phantom cohort; and whether it is synthetic."""
    from .cohort import cohort_from_manifest, cohort_from_moore, cohort_from_pattern
    from .phantoms import PHANTOM_BONES, write_phantom_cohort

    sources = [x for x in (args.manifest, args.folder, args.moore_db) if x]
    if len(sources) > 1:
        _usage_error("give one of --manifest, --folder or --moore-db")
    if args.folder and not args.pattern:
        _usage_error("--folder needs --pattern, e.g. '{subject}_{side}_{bone}.stl'")
    if args.manifest:
        cohort = cohort_from_manifest(args.manifest, mirror_left=args.mirror_left)
    elif args.folder:
        cohort = cohort_from_pattern(args.folder, args.pattern, demographics=args.demographics,
                                     group_column=args.group_column, mirror_left=args.mirror_left)
    elif args.moore_db:
        cohort = cohort_from_moore(args.moore_db, args.demographics, group_column=args.group_column)
    else:
        folder = Path(args.output) / "phantom_cohort"
        _say(args, f"no data given: writing the SYNTHETIC phantom cohort to {folder}")
        bones = args.bones or tuple(PHANTOM_BONES)
        unknown = [b for b in bones if b not in PHANTOM_BONES]
        if unknown:
            _usage_error(f"--bones: no phantom of {', '.join(unknown)} (phantoms: {', '.join(PHANTOM_BONES)})")
        manifest = write_phantom_cohort(folder, n_per_group=args.subjects, size_effect=args.size_effect,
                                        shape_effect=args.shape_effect, bones=bones, seed=args.seed)
        return cohort_from_manifest(manifest), True
    if args.bones:
        cohort = cohort.restricted(bones=args.bones)
    # A manifest written by carpalspec.phantoms marks its rows: keep saying so.
    return cohort, any(r.get("synthetic") == "yes" for r in cohort.rows)


class _Progress:
    """One status line per mesh on a terminal (rewritten in place), else a line per 10%."""

    def __init__(self, args):
        self.args, self.start, self.tty = args, time.perf_counter(), sys.stderr.isatty()
        self.failed = self.cached = 0

    def __call__(self, done, total, result):
        self.failed += not result.ok
        self.cached += result.cached
        if not result.ok:
            print(("\n" if self.tty else "") + f"carpalspec: {result.reason}", file=sys.stderr, flush=True)
        if self.args.quiet:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / done * (total - done)
        text = (f"[{done}/{total}] {elapsed:.0f} s, about {eta:.0f} s left; "
                f"{self.cached} from cache, {self.failed} failed")
        if self.tty:
            print("\r" + text, end="\n" if done == total else "", file=sys.stderr, flush=True)
        elif done == total or done % max(1, total // 10) == 0:
            print(text, file=sys.stderr, flush=True)


def cmd_study(args) -> int:
    """The main job: GPS of a cohort, group and left/right statistics, atlas, report."""
    from .batch import GpsParameters, dask_client, default_jobs
    from .report import run_study
    from .study import StudyOptions

    cohort, synthetic = _study_cohort(args)
    counts = cohort.summary()
    _say(args, f"cohort: {len(cohort.rows)} meshes from {cohort.source}")
    for bone in dict.fromkeys(b for b, _, _ in counts):
        cells = ", ".join(f"{side} {group} {n}" for (b, side, group), n in counts.items() if b == bone)
        _say(args, f"  {bone}: {cells}")
    params = GpsParameters(k=args.k, stiffness=args.stiffness, mass=args.mass, tol=args.tol, repair=args.repair)
    options = StudyOptions(n_coordinates=args.coordinates, n_permutations=args.permutations,
                           statistic=args.statistic, classifier_permutations=args.classifier_permutations,
                           seed=args.seed)
    cache = None if args.no_cache else Path(args.cache or Path(args.output) / "cache").resolve()
    with contextlib.ExitStack() as stack:
        client = None
        if args.scheduler or args.workers:
            client = stack.enter_context(dask_client(args.scheduler, args.workers))
            _say(args, f"Dask cluster: {len(client.scheduler_info()['workers'])} workers")
        result = run_study(cohort, args.output, params=params, options=options,
                           n_jobs=args.jobs or default_jobs(), cache_dir=cache, client=client,
                           ship_meshes=args.ship_meshes, synthetic=synthetic, on_mesh=_Progress(args))
    print(("SYNTHETIC data: " if synthetic else "") + f"{result.n_meshes - result.n_failed} of "
          f"{result.n_meshes} meshes computed; wrote {', '.join(result.files)} to {result.output}")
    if result.n_failed:
        print(f"{result.n_failed} meshes failed: see {Path(args.output) / 'failures.csv'}")
    return 1 if result.n_failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="carpalspec",
        description="Spectral shape analysis of bones: Laplace-Beltrami spectra and Global Point Signatures.",
    )
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress lines on stderr")
    sub = parser.add_subparsers(dest="command", required=True)

    def meshes(p):
        p.add_argument("meshes", nargs="+", metavar="MESH",
                       help="mesh files (.stl .iv .wrl .obj .ply .off .vtk .vtp) or folders of them")

    def solver(p, k=True):
        if k:
            p.add_argument("-k", type=int, default=30, help="number of non-trivial eigenvalues (default 30)")
        p.add_argument("--stiffness", choices=STIFFNESS_KINDS, default="cotan")
        p.add_argument("--mass", choices=MASS_KINDS, default="full")
        p.add_argument("--tol", type=_tolerance, default=DEFAULT_TOL,
                       help=f"ARPACK tolerance, in [{MIN_TOL:g}, {MAX_TOL:g}] (default {DEFAULT_TOL:g})")
        p.add_argument("--repair", action="store_true", help="repair each mesh first (carpalspec.repair)")

    p = sub.add_parser("check", parents=[common], help="validation table of meshes")
    meshes(p)
    p.add_argument("-o", "--output", help="also write the full report as CSV")
    p.add_argument("--repair-to", metavar="DIR", help="write repaired copies into DIR")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("gps", parents=[common], help="GPS signature of each mesh, one CSV row per mesh")
    meshes(p)
    solver(p)
    p.add_argument("-o", "--output", default="gps.csv", help="CSV or .npz (default gps.csv)")
    p.add_argument("--boundary", choices=BOUNDARY_CONDITIONS, default="neumann",
                   help="condition on the boundary of open surfaces: natural (neumann, the default, as in "
                        "the paper) or phi = 0 (dirichlet; closed surfaces are then refused)")
    p.add_argument("--write-vtp", metavar="DIR",
                   help="also write each mesh as DIR/<name>.vtp with point arrays phi_1..phi_k and "
                        "gps_embedding_1..k (for ParaView / 3D Slicer)")
    p.set_defaults(func=cmd_gps)

    p = sub.add_parser("invariance", parents=[common], help="the paper's scale/rotation/translation experiment")
    meshes(p)
    solver(p)
    p.add_argument("-o", "--output", default="invariance.csv")
    p.add_argument("--units", choices=("auto", "mm", "m"), default="auto",
                   help="length unit of the meshes, for the mm translations (default: guessed)")
    p.set_defaults(func=cmd_invariance)

    p = sub.add_parser("reconstruct", parents=[common],
                       help="NMSE of the surface rebuilt from the first k eigenfunctions (paper fig. 3)")
    meshes(p)
    solver(p, k=False)
    p.add_argument("-K", type=int, default=100,
                   help="largest number of eigenfunctions, zero mode included (default 100)")
    p.add_argument("-o", "--output", default="recon.csv", help="CSV of mesh, k, nmse (default recon.csv)")
    p.add_argument("--plot", metavar="PNG", help="also plot all curves on one log-scale figure")
    p.add_argument("--write-k", type=_index_list, metavar="K,...",
                   help="write the surfaces rebuilt from these k (PLY, or VTP with the eigenfunctions)")
    p.add_argument("--write-dir", default=".", metavar="DIR", help="folder for --write-k (default .)")
    p.add_argument("--format", choices=("ply", "vtp"), default="ply",
                   help="file format of --write-k: ply (default) or vtp (with point arrays phi_i)")
    p.set_defaults(func=cmd_reconstruct)

    p = sub.add_parser("render", parents=[common],
                       help="PNG per bone: reconstructions and eigenfunctions (paper fig. 2)")
    meshes(p)
    solver(p, k=False)
    p.add_argument("--modes", type=_index_list, default=(1, 2, 3, 4),
                   help="eigenfunctions to show, e.g. 1-4 (default) or 1-12")
    p.add_argument("--recon", type=_index_list, default=(5, 20, 50),
                   help="reconstructions from k eigenfunctions (default 5,20,50)")
    p.add_argument("-o", "--output", default="renders", help="output folder (default renders/)")
    p.add_argument("--write-vtp", action="store_true",
                   help="also write <name>.vtp beside each PNG, with point arrays phi_i (ParaView / 3D Slicer)")
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("robustness", parents=[common],
                       help="how the GPS moves when the mesh is simplified (or jittered)")
    meshes(p)
    p.add_argument("-k", type=int, default=30, help="number of GPS coordinates (default 30)")
    p.add_argument("--reductions", type=_float_list, default=(0.5, 0.8, 0.9, 0.95, 0.98, 0.99),
                   help="fractions of faces removed (default 0.5,0.8,0.9,0.95,0.98,0.99)")
    p.add_argument("--jitter", type=float, default=0.0,
                   help="also move vertices by noise of this fraction of the mean edge length")
    p.add_argument("--seed", type=int, default=0, help="seed of the jitter")
    p.add_argument("--cohort", metavar="GPS_CSV",
                   help="GPS table of the same bone across subjects (carpalspec gps): "
                        "adds the noise-to-population ratio per coordinate")
    p.add_argument("--repair", action="store_true", help="repair each mesh first")
    p.add_argument("-o", "--output", default="robustness", help="output folder (default robustness/)")
    p.set_defaults(func=cmd_robustness)

    p = sub.add_parser("study", parents=[common],
                       help="the population study (paper's Table 1, Figure 4, left vs right, atlas)",
                       description="Without --manifest, --folder or --moore-db: the built-in SYNTHETIC "
                                   "phantom cohort (9 bones, 2 sides, 2 groups).")
    data = p.add_argument_group("data (one of; none: the phantom cohort)")
    data.add_argument("--manifest", metavar="CSV", help="cohort table: path, subject, group, side, bone, ...")
    data.add_argument("--folder", metavar="DIR", help="folder of meshes named by --pattern")
    data.add_argument("--pattern", help="e.g. '{subject}_{side}_{bone}.stl' (relative to --folder)")
    data.add_argument("--moore-db", metavar="DIR", help="the Moore et al. (2007) wrist database folder")
    data.add_argument("--demographics", metavar="CSV", help="subject table joined on 'subject'")
    data.add_argument("--group-column", default="sex", help="demographics column of the groups (default sex)")
    data.add_argument("--mirror-left", action="store_true", help="mirror the left bones (x -> -x)")
    data.add_argument("--bones", type=_bone_list, metavar="B,...",
                      help="study only these bones, e.g. lunate,scaphoid or cap,sca (default: all)")
    phantom = p.add_argument_group("phantom cohort")
    phantom.add_argument("--subjects", type=int, default=10, help="subjects per group (default 10)")
    phantom.add_argument("--size-effect", type=float, default=0.10,
                         help="second group's extra linear size (default 0.10)")
    phantom.add_argument("--shape-effect", type=float, default=0.05,
                         help="second group's stretch of the long against the short axis (default 0.05)")
    solver(p)
    stats = p.add_argument_group("statistics")
    stats.add_argument("--coordinates", type=int, default=17, help="GPS coordinates tested (default 17)")
    stats.add_argument("--permutations", type=int, default=1000,
                       help="random relabellings when exact enumeration is too large (default 1000)")
    stats.add_argument("--statistic", choices=("mean_distance", "hotelling"), default="mean_distance",
                       help="of the permutation test: distance between the group means (the paper's, "
                            "default) or Hotelling's T^2")
    stats.add_argument("--classifier-permutations", type=int, default=100, help="(default 100)")
    stats.add_argument("--seed", type=int, default=0)
    p.add_argument("--jobs", type=int, default=0, help="worker processes (default: one per core)")
    dask = p.add_argument_group("Dask (pip install 'carpalspec[distributed]')")
    dask.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run the meshes on this Dask cluster")
    dask.add_argument("--workers", type=int, help="start a local Dask cluster of N worker processes")
    dask.add_argument("--ship-meshes", action="store_true",
                      help="send the mesh bytes to the workers (they need not see the files or the cache)")
    p.add_argument("--cache", metavar="DIR", help="result cache (default OUTPUT/cache)")
    p.add_argument("--no-cache", action="store_true", help="compute every mesh afresh, store nothing")
    p.add_argument("-o", "--output", default="results", help="output folder (default results/)")
    p.set_defaults(func=cmd_study)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = shlex.join(["carpalspec", *(sys.argv[1:] if argv is None else argv)])
    if getattr(args, "k", 1) < 1:
        parser.error(f"-k must be at least 1, got {args.k}")
    if getattr(args, "K", 2) < 2:
        parser.error(f"-K must be at least 2, got {args.K}")
    try:
        return args.func(args)
    except CarpalspecError as exc:
        print(f"carpalspec: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("carpalspec: interrupted; tables written so far are complete", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
