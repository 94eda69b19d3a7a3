"""The ``carpalspec`` command: parse, call the library, write tables. Nothing else.

Exit codes: 0 success; 1 some meshes failed (results for the others are
written, the failures listed); 2 bad command line.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import shlex
import signal
import sys
import time
from pathlib import Path

import numpy as np

from .._files import atomic_path, write_csv, write_table
from ..errors import CarpalspecError
from ..io import FORMATS, find_mesh_files, load_mesh, save_mesh
from ..mesh import REPAIR_REFUSED, check_mesh, repair
from ..sensitivity.segmentation import PERTURBATIONS
from ..spectral.eigen import (
    BOUNDARY_CONDITIONS,
    DEFAULT_TOL,
    MAX_TOL,
    MIN_TOL,
    spectrum,
)
from ..spectral.gps import gps_signature
from ..spectral.operators import MASS_KINDS, STIFFNESS_KINDS
from ..spectral.signature_files import save_signatures


def _usage_error(text: str):
    print(f"carpalspec: {text}", file=sys.stderr)
    raise SystemExit(2)


def _say(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _refuse_output(option: str, path, files, *, folder: bool = False, suffixes=()) -> Path:
    """Usage error (exit 2, before any work) for an output that cannot be written where it
    is asked for, or would replace an input mesh."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        _usage_error(f"{option} {path}: is a file; give a folder")
    if not folder:
        if path.is_dir():
            _usage_error(f"{option} {path}: is a folder; give a file name")
        if path.suffix.lower() in FORMATS:
            _usage_error(f"{option} {path}: the extension says it is a mesh; results are tables "
                         f"({', '.join(suffixes or ('.csv',))}), and a mesh there would be overwritten")
        if suffixes and path.suffix.lower() not in suffixes:
            _usage_error(f"{option} {path}: written as {' or '.join(suffixes)}")
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                _usage_error(f"{option} {path}: {parent} is a file, not a folder")
            break
    _refuse_overwriting(option, [path], files)
    return path


def _refuse_overwriting(option: str, targets, files) -> None:
    """Usage error when a file to be written is one of the input meshes (same inode: links count)."""
    inputs = {}
    for f in files:
        with contextlib.suppress(OSError):
            st = os.stat(f)
            inputs[(st.st_dev, st.st_ino)] = f
    for target in targets:
        try:
            st = os.stat(target)
        except OSError:
            continue
        if (st.st_dev, st.st_ino) in inputs:
            _usage_error(f"{option}: writing {target} would overwrite the input mesh "
                         f"{inputs[(st.st_dev, st.st_ino)]}; choose another name")


def _mesh_files(paths) -> list[Path]:
    files = find_mesh_files(paths)
    if not files:
        _usage_error("no mesh files found in the given paths")
    return files


def _each_mesh(args, paths):
    """Yield each mesh file found in ``paths``, with one progress line per mesh on stderr."""
    files = _mesh_files(paths)
    for i, path in enumerate(files, 1):
        start = time.perf_counter()
        yield path
        _say(args, f"[{i}/{len(files)}] {path} ({time.perf_counter() - start:.2f} s)")


def _load(args, path):
    mesh = load_mesh(path)
    if getattr(args, "repair", False):
        fixed = repair(mesh, max_area_removed=REPAIR_REFUSED)
        if fixed.changes != ("nothing to repair",):
            _say(args, f"{path}: repaired ({fixed.area_removed:.1%} of the area removed): "
                 + "; ".join(fixed.changes))
        mesh = fixed.mesh
    return mesh


def _failure(args, failures, path, exc) -> None:
    failures.append({"mesh": str(path), "error": type(exc).__name__, "reason": str(exc)})
    print(f"carpalspec: {exc}", file=sys.stderr, flush=True)


def _write_failures(out: Path, failures) -> None:
    if failures:
        write_csv(out.with_name(out.stem + "_failures.csv"), failures, ["mesh", "error", "reason"])


def _repair_target(folder, path: Path) -> Path:
    target = Path(folder) / path.name
    return target.with_suffix(".ply") if target.suffix.lower() == ".off" else target  # no OFF writer


def cmd_check(args) -> int:
    rows, bad = [], 0
    files = _mesh_files(args.meshes)
    if args.output:
        _refuse_output("-o", args.output, files)
    if args.repair_to is not None:
        _refuse_output("--repair-to", args.repair_to, files, folder=True)
        _refuse_overwriting("--repair-to", [_repair_target(args.repair_to, f) for f in files], files)
    width = min(60, max(len(str(f)) for f in files))
    print(f"{'mesh':<{width}} {'verts':>7} {'faces':>7} {'comp':>4} {'bdry':>5} {'nm-e':>5} "
          f"{'genus':>5} {'units':>7}  status")
    for path in _each_mesh(args, files):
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
            target = _repair_target(args.repair_to, path)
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
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files, suffixes=(".csv", ".npz"))
    names = _output_names(files)
    if args.write_vtp:
        _refuse_output("--write-vtp", args.write_vtp, files, folder=True)
        _refuse_overwriting("--write-vtp", [Path(args.write_vtp) / f"{n}.vtp" for n in names.values()], files)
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
    from ..sensitivity.invariance import invariance_experiment

    rows, failures = [], []
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files)
    for path in _each_mesh(args, files):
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
    from ..spectral.reconstruct import eigenbasis
    from ..viz.plots import fewest_eigenfunctions, plot_reconstruction_curves

    if args.write_k and max(args.write_k) > args.K:
        _usage_error(f"--write-k {max(args.write_k)} exceeds -K {args.K}")
    rows, failures, curves = [], [], {}
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files)
    if args.plot:
        _refuse_output("--plot", args.plot, files, suffixes=(".png",))
    names = _output_names(files)
    if args.write_k:
        _refuse_output("--write-dir", args.write_dir, files, folder=True)
        _refuse_overwriting("--write-k", [Path(args.write_dir) / f"{n}_k{k}.{args.format}"
                                          for n in names.values() for k in args.write_k], files)
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            basis = eigenbasis(mesh, args.K, boundary=args.boundary, **_spectrum_options(args))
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
    from ..spectral.reconstruct import eigenbasis
    from ..viz.render import render_bone

    failures = []
    files = _mesh_files(args.meshes)
    out = _refuse_output("-o", args.output, files, folder=True)
    names = _output_names(files)
    _refuse_overwriting("render", [out / f"{n}.{x}" for n in names.values() for x in ("png", "vtp")], files)
    K = max(max(args.modes) + 1, max(args.recon))
    for path in _each_mesh(args, files):
        try:
            mesh = _load(args, path)
            basis = eigenbasis(mesh, K, boundary=args.boundary, **_spectrum_options(args))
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
        raise argparse.ArgumentTypeError(f"unknown perturbation {', '.join(map(repr, unknown))} "
                                         f"(known: {', '.join(PERTURBATIONS)})")
    return names


def _pattern(text: str) -> str:
    from ..study.cohort import CohortError, pattern_regex

    try:  # {bone} may come from --labels instead: checked with the other options
        pattern_regex(text, required=("subject", "side"))
    except CohortError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def cmd_robustness(args) -> int:
    from ..sensitivity.tessellation import (
        noise_to_population,
        population_spread,
        robustness_study,
    )
    from ..spectral.signature_files import load_signatures
    from ..viz.plots import plot_robustness

    if not args.meshes and not args.segmentation:
        _usage_error("robustness needs meshes, or label volumes with --segmentation")
    files = _mesh_files(args.meshes) if args.meshes else []
    images = _volume_files(args.segmentation, "--segmentation") if args.segmentation else []
    out = _refuse_output("-o", args.output, files + images, folder=True)
    labels = _labels_option(args)
    spread = population_spread(load_signatures(args.cohort)) if args.cohort else None
    names = _output_names(files) if files else {}
    rows, ratios, failures = [], [], []

    def keep(result, png, title, plot):
        nonlocal rows, ratios
        rows += [r.as_row() for r in result]
        write_csv(out / "robustness.csv", rows, list(max(rows, key=len).keys()))
        plot(result, out / png, title=title)
        if spread is not None:
            ratios += noise_to_population(result, spread)
            write_csv(out / "noise_to_population.csv", ratios, list(ratios[0].keys()))

    for path in _each_mesh(args, files) if files else ():
        try:
            mesh = _load(args, path)
            result, skipped = robustness_study(mesh, args.k, reductions=args.reductions,
                                               jitter_fraction=args.jitter, seed=args.seed)
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, path, exc)
            continue
        for variant, reduction, reason in skipped:
            _failure(args, failures, f"{path} [{variant}, reduction {reduction:g}]", ValueError(reason))
        keep(result, f"{names[path]}_robustness.png", path.name, plot_robustness)
        for r in result:
            if r.variant == result[0].variant and r.reduction:
                print(f"{path.name}: reduction {r.reduction:g} -> {r.n_vertices} vertices, "
                      f"NMSE {r.nmse:.2g}, {r.leading_within_tolerance} leading coordinates within 0.1%")
    for image in images:
        failures += _segmentation_robustness(args, image, labels, keep)
    _write_failures(out / "robustness.csv", failures)
    return 1 if failures else 0


def _volume_files(paths, option: str = "") -> list[Path]:
    """The label volumes in ``paths`` (folders searched), or a usage error."""
    from ..volumes.read import VOLUME_SUFFIXES, find_volume_files, is_volume_path

    where = f"{option}: " if option else ""
    images = find_volume_files(paths)
    if not images:
        _usage_error(f"{where}no label volumes ({' '.join(VOLUME_SUFFIXES)}) found in the given paths")
    unknown = [str(p) for p in images if not is_volume_path(p)]
    if unknown:
        _usage_error(f"{where}not a label volume (by its suffix): {', '.join(unknown)}")
    return images


def _segmentation_robustness(args, image: Path, labels, keep) -> list[dict]:
    """The segmentation study of each label of one volume, beside the decimation of its surface."""
    from ..sensitivity.segmentation import VARIANT, segmentation_study
    from ..sensitivity.tessellation import robustness_study
    from ..viz.plots import plot_perturbations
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
                volume, value, bone, args.k, perturbations=chosen, target_vertices=args.target_vertices,
                seed=args.seed, base=base, on_level=lambda p, lv: _say(args, f"{image} [{bone}]: {p} {lv:g}"))
            decimated, dskipped = robustness_study(base, args.k, reductions=args.reductions,
                                                   variants={VARIANT: {}}, seed=args.seed)
        except (CarpalspecError, ValueError) as exc:
            _failure(args, failures, f"{image} [{bone}]", exc)
            continue
        for perturbation, level, reason in skipped:
            _failure(args, failures, f"{image} [{bone}, {perturbation} {level:g}]", ValueError(reason))
        for _, reduction, reason in dskipped:
            _failure(args, failures, f"{image} [{bone}, decimate {reduction:g}]", ValueError(reason))
        decimated = [r for r in decimated if r.level]  # its reference is the unperturbed mask's, already first
        keep(result + decimated, f"{volume_stem(image)}_{bone}_robustness.png", f"{image.name} [{bone}]",
             plot_perturbations)
        for r in result[1:]:
            print(f"{image.name} [{bone}]: {r.perturbation} {r.level:g} -> largest relative error of GPS 1-17 "
                  f"{max(r.relative_errors[:17]):.2g}, {r.leading_within_tolerance} leading coordinates within 0.1%")
        _say(args, f"{image} [{bone}]: {len(result) - 1} perturbations ({time.perf_counter() - start:.1f} s)")
    return failures


def _study_cohort(args):
    """The cohort the arguments name, or the built-in phantom cohort; and whether it is synthetic."""
    from ..phantoms import PHANTOM_BONES, write_phantom_cohort
    from ..study.cohort import (
        cohort_from_manifest,
        cohort_from_moore,
        cohort_from_pattern,
    )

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
        cohort = cohort_from_pattern(args.folder, args.pattern, demographics=args.demographics,
                                     group_column=args.group_column, mirror_left=args.mirror_left,
                                     labels=labels)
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
                                        shape_effect=args.shape_effect, local_effect=args.local_effect, bones=bones,
                                        seed=args.seed)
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
        for text in ([result.reason] if not result.ok else []) + list(result.notes):
            print(("\n" if self.tty else "") + f"carpalspec: {text}", file=sys.stderr, flush=True)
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


def _label_map(text: str) -> dict:
    from ..volumes.meshing import parse_label_map

    try:
        return parse_label_map(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _labels_option(args) -> dict | None:
    """The label-to-bone map of --labels or --label-table (a usage error when unreadable)."""
    from ..volumes.meshing import read_label_table

    if getattr(args, "label_table", None):
        try:
            return read_label_table(args.label_table)
        except ValueError as exc:
            _usage_error(f"--label-table {exc}")
    return getattr(args, "labels", None)


def cmd_labels_to_mesh(args) -> int:
    from ..volumes.meshing import DEFAULT_TARGET_VERTICES, label_surfaces
    from ..volumes.read import read_label_volume, volume_stem

    images = _volume_files(args.images)
    out = _refuse_output("-o", args.output, images, folder=True)
    labels = _labels_option(args)
    if args.edge_length is None:
        target = args.target_vertices or DEFAULT_TARGET_VERTICES
        _say(args, f"meshing at {target} vertices per surface" + ("" if args.target_vertices else
             " (the default: its tessellation error is a ninth or less of a one-voxel boundary shift's; README)"))
    else:
        _say(args, f"meshing at edge length {args.edge_length:g} mm")
    rows, failures = [], []
    out.mkdir(parents=True, exist_ok=True)
    for i, path in enumerate(images, 1):
        start = time.perf_counter()
        try:
            volume = read_label_volume(path)
            surfaces = label_surfaces(volume, labels, target_vertices=args.target_vertices,
                                      edge_length=args.edge_length)
        except CarpalspecError as exc:
            _failure(args, failures, path, exc)
            write_csv(out / "meshing_failures.csv", failures, ["mesh", "error", "reason"])
            continue
        for surface in surfaces:
            target = out / f"{volume_stem(path)}_{surface.bone}.{args.format}"
            save_mesh(target, surface.mesh)
            rows.append({**surface.row, "mesh": target.name})
            for note in surface.notes:
                print(f"carpalspec: {path} [{surface.bone}]: {note}", file=sys.stderr, flush=True)
            write_csv(out / "meshing.csv", rows)  # after each surface: an interrupt loses nothing
        _say(args, f"[{i}/{len(images)}] {path}: {len(surfaces)} surfaces ({time.perf_counter() - start:.1f} s)")
    print(f"wrote {len(rows)} surfaces and meshing.csv to {out}"
          + (f"; {len(failures)} images failed (see meshing_failures.csv)" if failures else ""))
    return 1 if failures else 0


def cmd_correspond(args) -> int:
    from ..correspondence.dense import correspond, cycle_error
    from ..mesh import require_valid, surface_area, to_polydata

    files = [Path(args.source), Path(args.target)]
    out = _refuse_output("-o", args.output, files, suffixes=(".csv",))
    meshes = []
    for path in files:
        mesh = _load(args, path)
        require_valid(mesh)  # a defective mesh is named with its defects, never mapped silently
        meshes.append(mesh)
    mirror = {"no": False, "yes": True, "auto": None}[args.mirror]
    start = time.perf_counter()
    forward = correspond(*meshes, mirror=mirror, prealign=args.prealign, refine=args.refine)
    _say(args, f"{files[0].name} -> {files[1].name}: scale {forward.alignment.scale:.4g}"
         + (", mirrored" if forward.alignment.mirrored else "")
         + f", mean distance {forward.distance:.2e} sqrt(area) ({time.perf_counter() - start:.2f} s)")
    if args.cycle:
        backward = correspond(meshes[1], meshes[0], mirror=mirror, prealign=args.prealign, refine=args.refine)
        error = cycle_error(forward, backward, meshes[0].vertices, surface_area(meshes[0]))
        _say(args, f"cycle {files[0].name} -> {files[1].name} -> {files[0].name}: mean error {error:.2e} sqrt(area)")
    write_table(out, forward.table())
    if args.write_vtp:
        surface = to_polydata(meshes[0], forward.points)
        surface.point_data["source_vertex"] = np.arange(len(forward.points))
        surface.point_data["target_triangle"] = forward.triangle
        with atomic_path(out.with_suffix(".vtp")) as tmp:
            surface.save(tmp)
    _say(args, f"wrote {out}" + (f" and {out.with_suffix('.vtp')}" if args.write_vtp else ""))
    return 0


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


def cmd_power(args) -> int:
    import pandas as pd

    from ..stats.power import cell_model, mahalanobis, power_curve
    from ..study.cohort import CohortError, canonical_bone, canonical_side
    from ..tables import gps_matrix, records
    from ..viz.plots import plot_power

    try:
        bone, side = canonical_bone(args.bone), canonical_side(args.side)
    except CohortError as exc:
        _usage_error(str(exc))
    out = _refuse_output("-o", args.output, [args.gps], folder=True)
    try:
        table = pd.read_csv(args.gps, dtype={"subject": str}, keep_default_na=False, na_values=[""])
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        _usage_error(f"{args.gps}: not a readable CSV ({exc})")
    missing = [c for c in ("bone", "side", "group", "gps_1") if c not in table.columns]
    if missing:
        _usage_error(f"{args.gps}: needs the columns of a study's gps.csv (missing {', '.join(missing)})")
    rows = [r for r in records(table) if r["bone"] == bone and r["side"] == side]
    names = list(dict.fromkeys(r["group"] for r in rows))
    if len(names) != 2:
        _usage_error(f"{args.gps}: {bone} {side} has {len(names)} groups ({', '.join(names) or 'none'}); power "
                     "compares two")
    groups = [[r for r in rows if r["group"] == g] for g in names]
    n = min(args.coordinates, sum(c.startswith("gps_") and c[4:].isdigit() for c in table.columns))
    X, Y = (gps_matrix(g, "gps", n) for g in groups)
    if min(len(X), len(Y)) < 2:
        _usage_error(f"{bone} {side}: each group needs >= 2 subjects, has {len(X)} and {len(Y)}")
    delta, covariance = cell_model(X, Y)
    if args.effect != "observed":
        delta = delta * args.effect / mahalanobis(delta, covariance)
    current = min(len(X), len(Y))
    sizes = tuple(sorted(set(args.sizes) | {current}))
    _say(args, f"{bone} {side}: {names[0]} {len(X)} vs {names[1]} {len(Y)} subjects, {n} coordinates; "
         f"simulating {args.simulations} studies per size")
    curve = power_curve(delta, covariance, sizes, simulations=args.simulations, seed=args.seed,
                        on_size=lambda m: _say(args, f"  {m} subjects per group"))
    rows_out = [{"bone": bone, "side": side, "test": t, "n_per_group": m, "power": pw, "stderr": se,
                 "mahalanobis": curve.distance, "n_coordinates": n, "simulations": args.simulations}
                for t in curve.power for m, pw, se in zip(sizes, curve.power[t], curve.stderr[t])]
    write_csv(out / "power.csv", rows_out)
    plot_power(curve, out / "power.png", current=current, title=f"{bone} {side}: power of {names[0]} vs {names[1]}")
    for t in curve.power:
        now = curve.power[t][sizes.index(current)]
        need = curve.needed[t]
        print(f"{t}: power {now:.2f} at {current} per group; 80% "
              + (f"from {need} per group" if need else f"not reached up to {max(sizes)} per group"))
    return 0


def cmd_study(args) -> int:
    """The main job: GPS of a cohort, group and left/right statistics, atlas, report."""
    from ..study.analysis import StudyOptions
    from ..study.batch import GpsParameters, dask_client, usable_cache, worker_count
    from ..study.run import run_study
    from ..volumes.meshing import DEFAULT_TARGET_VERTICES

    _refuse_output("-o", args.output, [], folder=True)
    noise = None
    if args.segmentation_noise:
        from ..study.analysis import read_noise
        try:
            noise = read_noise(args.segmentation_noise)
        except ValueError as exc:
            _usage_error(f"--segmentation-noise {exc}")
    cohort, synthetic = _study_cohort(args)
    counts = cohort.summary()
    _say(args, f"cohort: {len(cohort.rows)} meshes from {cohort.source}")
    for note in cohort.notes:
        print(f"carpalspec: {note}", file=sys.stderr)
    for bone in dict.fromkeys(b for b, _, _ in counts):
        cells = ", ".join(f"{side} {group} {n}" for (b, side, group), n in counts.items() if b == bone)
        _say(args, f"  {bone}: {cells}")
    params = GpsParameters(k=args.k, stiffness=args.stiffness, mass=args.mass, tol=args.tol, repair=args.repair,
                           target_vertices=args.target_vertices or DEFAULT_TARGET_VERTICES)
    if any(r.get("label") for r in cohort.rows):
        _say(args, f"label volumes: meshed at {params.target_vertices} vertices per bone"
             + ("" if args.target_vertices else " (the default; README)"))
    for option, names in (("--covariates", args.covariates), ("--continuous", args.continuous),
                          ("--dominance", (args.dominance,) if args.dominance else ())):
        missing = [c for c in names if not all(c in r for r in cohort.rows)]
        if missing:
            _usage_error(f"{option}: no column {', '.join(map(repr, missing))} in the cohort (give it in the "
                         "manifest or the --demographics table)")
    options = StudyOptions(n_coordinates=args.coordinates, n_permutations=args.permutations,
                           equivalence_margin=args.equivalence_margin, covariates=args.covariates,
                           continuous=args.continuous, dominance=args.dominance,
                           statistic=args.statistic, classifier_permutations=args.classifier_permutations,
                           seed=args.seed, local=args.local, local_permutations=args.local_permutations,
                           prealign=args.prealign or ("none" if synthetic else "axes"))
    if args.local and not args.prealign and synthetic:
        _say(args, "--local: the phantoms share one frame, so the correspondences align centroids and size only "
             "(--prealign none; their smooth near-symmetric shapes cannot be oriented by principal axes)")
    cache, problem = usable_cache(None if args.no_cache else Path(args.cache or Path(args.output) / "cache").resolve())
    if problem:  # a warning, shown with --quiet too
        print(f"carpalspec: {problem}", file=sys.stderr, flush=True)
    jobs = worker_count(args.jobs, len(cohort.rows))
    if args.jobs and jobs < args.jobs:
        _say(args, f"--jobs {args.jobs}: using {jobs} (one per core and mesh)")
    with contextlib.ExitStack() as stack:
        client = None
        if args.scheduler or args.workers:
            client = stack.enter_context(dask_client(args.scheduler, args.workers))
            _say(args, f"Dask cluster: {len(client.scheduler_info()['workers'])} workers")
        result = run_study(cohort, args.output, params=params, options=options,
                           n_jobs=jobs, cache_dir=cache, client=client,
                           ship_meshes=args.ship_meshes, synthetic=synthetic, on_mesh=_Progress(args),
                           command=args.command_line, noise=noise,
                           on_local=lambda bone, side, seconds: _say(args, f"local maps: {bone} {side} ({seconds:.1f} s)"))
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
    common.add_argument("-v", "--verbose", action="count", default=0,
                        help="also what each step did (-v: files read, solves; -vv: cache hits)")
    sub = parser.add_subparsers(dest="command", required=True)

    def meshes(p):
        p.add_argument("meshes", nargs="+", metavar="MESH",
                       help="mesh files (.stl .iv .wrl .obj .ply .off .vtk .vtp) or folders of them")

    def boundary(p):
        p.add_argument("--boundary", choices=BOUNDARY_CONDITIONS, default="neumann",
                       help="condition on the boundary of open surfaces: natural (neumann, the default, as in "
                            "the paper) or phi = 0 (dirichlet; closed surfaces are then refused)")

    def labels(p, help_text):
        which = p.add_mutually_exclusive_group()
        which.add_argument("--labels", type=_label_map, metavar="N=BONE,...", help=help_text)
        which.add_argument("--label-table", metavar="CSV", help="the same as a table with columns label, bone")

    def solver(p, k=True):
        if k:
            p.add_argument("-k", type=_at_least(1), default=30, help="number of non-trivial eigenvalues (default 30)")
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
    boundary(p)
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
    p.add_argument("-K", type=_at_least(2), default=100,
                   help="largest number of eigenfunctions, zero mode included (default 100)")
    p.add_argument("-o", "--output", default="recon.csv", help="CSV of mesh, k, nmse (default recon.csv)")
    p.add_argument("--plot", metavar="PNG", help="also plot all curves on one log-scale figure")
    p.add_argument("--write-k", type=_index_list, metavar="K,...",
                   help="write the surfaces rebuilt from these k (PLY, or VTP with the eigenfunctions)")
    p.add_argument("--write-dir", default=".", metavar="DIR", help="folder for --write-k (default .)")
    p.add_argument("--format", choices=("ply", "vtp"), default="ply",
                   help="file format of --write-k: ply (default) or vtp (with point arrays phi_i)")
    boundary(p)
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
    boundary(p)
    p.set_defaults(func=cmd_render)

    p = sub.add_parser("robustness", parents=[common],
                       help="how the GPS moves when the mesh is simplified (or jittered), or the mask re-segmented")
    p.add_argument("meshes", nargs="*", metavar="MESH",
                   help="mesh files (.stl .iv .wrl .obj .ply .off .vtk .vtp) or folders of them")
    p.add_argument("--segmentation", nargs="+", metavar="IMAGE",
                   help="label volumes: each label's mask perturbed as segmentations differ and meshed again")
    labels(p, "labels of --segmentation to study (default: every non-zero label)")
    p.add_argument("--perturbations", type=_perturbation_list, default=tuple(PERTURBATIONS),
                   help=f"of --segmentation, any of {','.join(PERTURBATIONS)} (default all)")
    p.add_argument("--target-vertices", type=_at_least(100), metavar="N",
                   help="vertices of the surfaces meshed from --segmentation, >= 100 (default 8000)")
    p.add_argument("-k", type=_at_least(1), default=30, help="number of GPS coordinates (default 30)")
    p.add_argument("--reductions", type=_float_list, default=(0.5, 0.8, 0.9, 0.95, 0.98, 0.99),
                   help="fractions of faces removed (default 0.5,0.8,0.9,0.95,0.98,0.99)")
    p.add_argument("--jitter", type=_fraction(0.0, 1.0, open_hi=True), default=0.0,
                   help="also move vertices by noise of this fraction of the mean edge length, in [0, 1)")
    p.add_argument("--seed", type=_at_least(0), default=0, help="seed of the jitter")
    p.add_argument("--cohort", metavar="GPS_CSV",
                   help="GPS table of the same bone across subjects (carpalspec gps): "
                        "adds the noise-to-population ratio per coordinate")
    p.add_argument("--repair", action="store_true", help="repair each mesh first")
    p.add_argument("-o", "--output", default="robustness", help="output folder (default robustness/)")
    p.set_defaults(func=cmd_robustness)

    p = sub.add_parser("power", parents=[common],
                       help="power and subjects needed of the group tests, simulated from a study's gps.csv")
    p.add_argument("gps", metavar="GPS_CSV", help="gps.csv of a study (columns bone, side, group, gps_1..)")
    p.add_argument("--bone", required=True, help="e.g. scaphoid or sca")
    p.add_argument("--side", default="right", help="right (default) or left")
    p.add_argument("--effect", type=_effect, default="observed",
                   help="'observed' (the observed mean difference, default) or a Mahalanobis distance D > 0 "
                        "in its direction")
    p.add_argument("--coordinates", type=_at_least(1), default=17, help="GPS coordinates tested (default 17)")
    p.add_argument("--sizes", type=_size_list, default=(5, 10, 15, 20, 30, 40, 60),
                   help="subjects per group to simulate, each in [3, 10000] (default 5,10,15,20,30,40,60; the "
                        "current n is added)")
    p.add_argument("--simulations", type=_at_least(20), default=200, help="simulated studies per size, >= 20 "
                   "(default 200: power to +-0.03)")
    p.add_argument("--seed", type=_at_least(0), default=0)
    p.add_argument("-o", "--output", default="power", help="output folder (default power/)")
    p.set_defaults(func=cmd_power)

    p = sub.add_parser("labels-to-mesh", parents=[common],
                       help="one closed surface per label of segmentation volumes (NIfTI, NRRD, MetaImage)")
    p.add_argument("images", nargs="+", metavar="IMAGE",
                   help="label volumes (.nii .nii.gz .nrrd .seg.nrrd .mha .mhd) or folders of them")
    labels(p, "labels to mesh and their bone names, e.g. 2=trapezium,3=scaphoid (default: every "
              "non-zero label, named by the file's segment names or label<N>)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--target-vertices", type=_at_least(100), metavar="N",
                      help="vertices per surface, >= 100 (default 8000)")
    size.add_argument("--edge-length", type=_fraction(0.0, 1e3, open_lo=True), metavar="MM",
                      help="mean edge length in mm, in (0, 1000]")
    p.add_argument("--format", choices=("vtp", "ply"), default="vtp", help="mesh files written (default vtp)")
    p.add_argument("-o", "--output", required=True, help="output folder")
    p.set_defaults(func=cmd_labels_to_mesh)

    p = sub.add_parser("correspond", parents=[common],
                       help="each vertex of one bone's point on another bone of the same kind (map.csv)")
    p.add_argument("source", help="mesh whose vertices are mapped")
    p.add_argument("target", help="mesh they are mapped onto")
    p.add_argument("-o", "--output", default="map.csv",
                   help="map.csv: source_vertex, triangle, b0, b1, b2, x, y, z (default map.csv)")
    p.add_argument("--write-vtp", action="store_true",
                   help="also write map.vtp: the source's triangles at the mapped points (ParaView, Slicer)")
    p.add_argument("--mirror", choices=("no", "yes", "auto"), default="no",
                   help="mirror the source first: no (same side, default), yes (left against right), "
                        "auto (the better alignment)")
    p.add_argument("--prealign", choices=("axes", "none"), default="axes",
                   help="principal axes with every sign choice (default), or none: the meshes share a frame")
    p.add_argument("--refine", choices=("closest", "zoomout"), default="closest",
                   help="closest points after alignment (default), or the ZoomOut functional-map point map")
    p.add_argument("--cycle", action="store_true",
                   help="also map target -> source and report the cycle error source -> target -> source")
    p.add_argument("--repair", action="store_true", help="repair each mesh first (carpalspec.repair)")
    p.set_defaults(func=cmd_correspond)

    p = sub.add_parser("study", parents=[common],
                       help="the population study (paper's Table 1, Figure 4, left vs right, atlas)",
                       description="Without --manifest, --folder or --moore-db: the built-in SYNTHETIC "
                                   "phantom cohort (9 bones, 2 sides, 2 groups).")
    data = p.add_argument_group("data (one of; none: the phantom cohort)")
    data.add_argument("--manifest", metavar="CSV", help="cohort table: path, subject, group, side, bone, ...")
    data.add_argument("--folder", metavar="DIR", help="folder of meshes named by --pattern")
    data.add_argument("--pattern", type=_pattern, help="e.g. '{subject}_{side}_{bone}.stl' (relative to --folder)")
    data.add_argument("--moore-db", metavar="DIR", help="the Moore et al. (2007) wrist database folder")
    data.add_argument("--demographics", metavar="CSV", help="subject table joined on 'subject'")
    data.add_argument("--group-column", default="sex", help="demographics column of the groups (default sex)")
    data.add_argument("--mirror-left", action="store_true", help="mirror the left bones (x -> -x)")
    labels(data, "--folder holds label volumes (NIfTI, NRRD, MetaImage) named by --pattern without {bone}, "
                 "e.g. '{subject}_{side}.nii.gz'; these labels are meshed, e.g. 1=scaphoid,2=lunate")
    data.add_argument("--target-vertices", type=_at_least(100), metavar="N",
                      help="vertices of each surface meshed from a label volume, >= 100 (default 8000)")
    data.add_argument("--bones", type=_bone_list, metavar="B,...",
                      help="study only these bones, e.g. lunate,scaphoid or cap,sca (default: all)")
    phantom = p.add_argument_group("phantom cohort")
    phantom.add_argument("--subjects", type=_at_least(2), default=10, help="subjects per group, >= 2 (default 10)")
    phantom.add_argument("--size-effect", type=_fraction(-0.5, 1.0), default=0.10,
                         help="second group's extra linear size, in [-0.5, 1] (default 0.10)")
    phantom.add_argument("--shape-effect", type=_fraction(-0.5, 1.0), default=0.05,
                         help="second group's stretch of the long against the short axis, in [-0.5, 1] (default 0.05)")
    phantom.add_argument("--local-effect", type=_fraction(-0.5, 0.5), default=0.0,
                         help="second group's first bump raised by this fraction of the radius, in [-0.5, 0.5] "
                              "(default 0): a difference in one place, for --local")
    solver(p)
    stats = p.add_argument_group("statistics")
    stats.add_argument("--coordinates", type=_coordinates, default=17,
                       help="GPS coordinates tested, at most -k (default 17, the paper's), or 'auto': the most "
                            "at which Hotelling's test is well-posed with these subjects (and, with "
                            "--segmentation-noise, reliable in every bone)")
    stats.add_argument("--permutations", type=_at_least(1), default=1000,
                       help="random relabellings when exact enumeration is too large (default 1000)")
    stats.add_argument("--statistic", choices=("mean_distance", "hotelling"), default="mean_distance",
                       help="of the permutation test: distance between the group means (the paper's, "
                            "default) or Hotelling's T^2")
    stats.add_argument("--classifier-permutations", type=_at_least(1), default=100, help="(default 100)")
    stats.add_argument("--seed", type=_at_least(0), default=0, help="of every random choice (default 0)")
    stats.add_argument("--covariates", type=_column_list, default=(), metavar="C,...",
                       help="demographics columns to adjust the group tests for, e.g. age,height,dominant_side "
                            "(numbers, or categories as indicators): Freedman-Lane permutation and MANCOVA")
    stats.add_argument("--continuous", type=_column_list, default=(), metavar="C,...",
                       help="numeric columns (e.g. age) whose association with the GPS is tested per bone and "
                            "side, adjusted for --covariates and the group (association.csv)")
    stats.add_argument("--dominance", metavar="COLUMN",
                       help="demographics column of each subject's dominant hand (left/right): the left/right "
                            "summary adds right vs left adjusted for it, and dominant vs non-dominant")
    stats.add_argument("--equivalence-margin", type=_fraction(0.0, 10.0, open_lo=True),
                       help="margin of the left/right equivalence tests, in between-subject SDs, in (0, 10] "
                            "(default: the bone's segmentation noise with --segmentation-noise, else 0.5)")
    where = p.add_argument_group("where on the bone")
    where.add_argument("--local", action="store_true",
                       help="per bone and side: every mesh mapped onto one template, mean bones, per-vertex group "
                            "maps (t, TFCE, Hotelling, FWE by permutation), matched modes (OUTPUT/local/)")
    where.add_argument("--local-permutations", type=_at_least(19), default=1000,
                       help="relabellings of the per-vertex tests, >= 19 (default 1000)")
    where.add_argument("--prealign", choices=("axes", "none"),
                       help="of the correspondences: principal axes with every sign choice, or none when the "
                            "meshes share one frame (default: none for the phantom cohort, else axes)")
    stats.add_argument("--segmentation-noise", metavar="CSV",
                       help="robustness.csv of 'carpalspec robustness --segmentation' for the study's bones: "
                            "marks the coordinates whose segmentation noise is not small against the spread")
    p.add_argument("--jobs", type=_at_least(0), default=0,
                   help="worker processes, at most one per core and mesh (default 0: one per core)")
    dask = p.add_argument_group("Dask (pip install 'carpalspec[distributed]')")
    dask.add_argument("--scheduler", type=_scheduler, metavar="tcp://HOST:PORT",
                      help="run the meshes on this Dask cluster")
    dask.add_argument("--workers", type=_at_least(1), help="start a local Dask cluster of N worker processes")
    dask.add_argument("--ship-meshes", action="store_true",
                      help="send the mesh bytes to the workers (they need not see the files or the cache)")
    p.add_argument("--cache", metavar="DIR", help="result cache (default OUTPUT/cache)")
    p.add_argument("--no-cache", action="store_true", help="compute every mesh afresh, store nothing")
    p.add_argument("-o", "--output", default="results", help="output folder (default results/)")
    p.set_defaults(func=cmd_study)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM (a job scheduler, ``docker stop``): handled like Ctrl-C."""


def _on_sigterm(signum, frame):
    raise Terminated()


def main(argv=None) -> int:
    for stream in (sys.stdout, sys.stderr):  # a file name that is not UTF-8 is shown, never a crash
        with contextlib.suppress(AttributeError, ValueError):
            stream.reconfigure(errors="backslashreplace")
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = shlex.join(["carpalspec", *(sys.argv[1:] if argv is None else argv)])
    if hasattr(args, "k") and getattr(args, "coordinates", "auto") != "auto" and args.coordinates > args.k:
        parser.error(f"--coordinates {args.coordinates} exceeds -k {args.k}")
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


if __name__ == "__main__":
    sys.exit(main())
