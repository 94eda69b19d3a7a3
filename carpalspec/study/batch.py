"""GPS of every mesh of a cohort: in parallel, cached on disk, failures kept apart.

Each mesh is one task: read, (repair,) validate, solve, and store the
eigenvalues and the area in the cache. The cache entry is an ``.npz`` file
(no pickle) named by the SHA-256 of the file's bytes and the parameters, so a
rerun, or another worker, finds it whatever the mesh is called, and a changed
file or parameter is recomputed. Entries are written atomically (a temporary
file moved into place), so two workers computing the same mesh, or an
interrupted run, never leave a torn file.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._files import read_regular
from .._pool import default_jobs, spread
from .._repr import summarised
from ..errors import CarpalspecError, VolumeReadError
from ..io import load_mesh, mesh_file_bytes
from ..mesh.tetrahedra import EDGE_FRACTION
from ..spectral.anisotropy import Anisotropy
from ..spectral.eigen import DEFAULT_TOL
from ..spectral.gps import Signature, gps_values, normalising_size
from ..spectral.signature_files import signature_row
from ..volumes import DEFAULT_TARGET_VERTICES, label_file_surface, volume_files
from .cache import read_entry, row_cache_entry, row_label, store

log = logging.getLogger(__name__)

# Bump when a change alters computed eigenvalues, so old cache entries are not reused.
CACHE_VERSION = 2  # 2: purified Lanczos vectors and a Rayleigh-Ritz step (eigenvalues move by ~1e-11)
# Bump when the meshing of label volumes changes (carpalspec.volumes.meshing).
MESHING_VERSION = 1


@summarised
@dataclass(frozen=True)
class GpsParameters:
    """What a cached result depends on, besides the mesh file's bytes.

    Parameters
    ----------
    k : int
        Eigenpairs per mesh.
    stiffness : {"cotan", "intrinsic_delaunay", "anisotropic"}
    mass : {"full", "voronoi", "barycentric"}
    tol : float
        The eigensolver's tolerance.
    anisotropy : Anisotropy or None
        The anisotropic operator's settings (``stiffness="anisotropic"``; None: its defaults).
    repair : bool
        Repair each mesh first (refusing a repair that would leave a fragment).
    mirror : bool
        Mirror the left bones.
    target_vertices : int
        Of the surfaces meshed from label volumes.
    domain : {"surface", "solid"}
        The surface's spectrum, or the solid's (:func:`carpalspec.solid_spectrum`; the volume signature).
    edge_fraction : float
        The solid's tetrahedralisation (:func:`carpalspec.mesh.tetrahedralize`).
    """

    k: int = 30
    stiffness: str = "cotan"
    mass: str = "full"
    tol: float = DEFAULT_TOL
    repair: bool = False
    mirror: bool = False
    target_vertices: int = DEFAULT_TARGET_VERTICES  # of surfaces meshed from label volumes
    anisotropy: Anisotropy | None = None
    domain: str = "surface"
    edge_fraction: float = EDGE_FRACTION

    def key(self, content: bytes, label: str | None = None) -> str:
        """The cache key of a file's bytes; ``label``: the file is a label volume and this label
        is meshed, so the meshing parameters count too (they do not for mesh files, whose keys
        are the same as before label volumes existed)."""
        # The surface's keys stay as they were before solids: the solid's settings count for solids only.
        skipped = ("target_vertices", "anisotropy") + (("domain", "edge_fraction") if self.domain == "surface" else ())
        fields = {k: v for k, v in self.__dict__.items() if k not in skipped}
        if self.stiffness == "anisotropic":  # every setting of the operator; isotropic keys stay as they were
            fields["anisotropy"] = (self.anisotropy or Anisotropy()).settings()
        if label is not None:
            fields.update(label=label, target_vertices=self.target_vertices, meshing_version=MESHING_VERSION)
        text = json.dumps({**fields, "cache_version": CACHE_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode() + b"\0" + content).hexdigest()


@summarised
@dataclass(frozen=True, eq=False)
class MeshGps:
    """The outcome for one cohort row: eigenvalues and area, or the reason it failed.

    ``ok`` (a property) is True when there are eigenvalues; ``table_row()`` is its ``gps.csv`` row.

    Parameters
    ----------
    index : int
        The row's position in the cohort.
    row : dict
        The cohort row.
    eigenvalues : (k,) float64 array or None
        None when the mesh failed.
    area : float or None
    n_vertices : int or None
    cached : bool
        Read from the cache.
    seconds : float
        The time it took.
    error : str
        The exception's type when it failed.
    reason : str
        Why it failed (the file and the problem).
    notes : tuple of str
        What the user should know about a result that is kept (cache trouble).
    repairs : str
        What ``repair`` changed, if anything.
    backend : str
        The sparse Cholesky backend that solved it.
    area_removed : float
        The share of the surface area the repair removed.
    volume : float or None
        The solid's volume (``domain="solid"``), else None.
    """

    index: int
    row: dict
    eigenvalues: np.ndarray | None
    area: float | None
    n_vertices: int | None
    cached: bool = False
    seconds: float = 0.0
    error: str = ""
    reason: str = ""
    notes: tuple = ()  # what the user should know about a result that is kept (cache trouble)
    repairs: str = ""  # what --repair changed, if anything
    backend: str = ""  # the sparse Cholesky backend that solved it (carpalspec.spectral.eigen)
    area_removed: float = 0.0  # share of the surface area the repair removed
    volume: float | None = None  # the solid's (domain "solid"), whose GPS is 1/sqrt(lambda V^(2/3))

    @property
    def ok(self) -> bool:
        return self.eigenvalues is not None

    def table_row(self) -> dict:
        """The ``gps.csv`` row: cohort columns, vertex count, area (and a solid's volume), eigenvalues, GPS, raw GPS."""
        size = normalising_size(self.area, self.volume)
        sig = Signature(gps_values(self.eigenvalues, size), self.eigenvalues, self.area, volume=self.volume)
        values = signature_row(sig)
        del values["mesh"]
        return {**self.row, "n_vertices": self.n_vertices, "backend": self.backend, **values}

    def _who(self) -> dict:
        return {c: self.row.get(c, "") for c in ("path", "subject", "group", "side", "bone")}

    def repair_row(self) -> dict:
        return {**self._who(), "area_removed": repr(self.area_removed), "changes": self.repairs}

    def failure_row(self) -> dict:
        return {**self._who(), "error": self.error, "reason": self.reason}


def mirrored(mesh):
    """The mirror image ``x -> -x`` with faces re-oriented (outward normals stay outward)."""
    from ..mesh import Mesh

    V = np.array(mesh.vertices)
    V[:, 0] *= -1.0
    return Mesh(V, np.asarray(mesh.faces)[:, ::-1], mesh.name)


def row_files(row: dict) -> dict[str, bytes]:
    """The bytes a cohort row's result depends on, by file name: its mesh file, or its label volume
    and the detached data file the volume's header names (``.mhd`` + ``.raw``, ``.nhdr`` + data).
    Regular files only; a problem is one sentence naming the file."""
    path = Path(row["path"])
    if row_label(row) is None:
        return {path.name: mesh_file_bytes(path)}
    files = {}
    for file in volume_files(path):
        try:
            files[file.name] = read_regular(file, what="the label volume" if file == path else "its data file")
        except OSError as exc:
            raise VolumeReadError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    return files


def _keep_freed_memory() -> None:
    """Let glibc keep freed memory for reuse (Dask workers start with ``MALLOC_TRIM_THRESHOLD_=65536``).

    With that setting every large temporary array of the solver is returned
    to the system when freed and faults its pages in again when the next one
    is allocated: a 15k-vertex mesh took 0.86 s instead of 0.43 s. Raising
    the trim and mmap thresholds (256 MB, 32 MB) brought it to 0.47 s. Linux
    with glibc only; elsewhere nothing happens.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return
    libc.mallopt(-1, 256 * 2**20)  # M_TRIM_THRESHOLD
    libc.mallopt(-3, 32 * 2**20)  # M_MMAP_THRESHOLD


def study_mesh(row: dict, params: GpsParameters, files: dict[str, bytes] | None = None):
    """``(mesh, repair result or None)``: the surface a study computes for one cohort row: read (or
    meshed from its label volume), repaired with ``params.repair``, a left bone mirrored with
    ``params.mirror``. ``files``: the row's :func:`row_files` when already read."""
    from ..mesh import REPAIR_REFUSED, repair

    path = Path(row["path"])
    label = row_label(row)
    mesh = (
        load_mesh(path, content=None if files is None else files[path.name])
        if label is None
        else label_file_surface(
            path, label, row.get("bone", ""), target_vertices=params.target_vertices, files=files
        ).mesh
    )
    repaired = None
    if params.repair:
        repaired = repair(mesh, max_area_removed=REPAIR_REFUSED)
        mesh = repaired.mesh
    if params.mirror and row.get("side") == "left":
        mesh = mirrored(mesh)
    return mesh, repaired


def mesh_gps(
    index: int,
    row: dict,
    params: GpsParameters,
    *,
    cache_dir=None,
    files: dict[str, bytes] | None = None,
    on_dask: bool = False,
) -> MeshGps:
    """One task of the batch: the spectrum of one cohort row; never raises for a bad mesh.

    The solve runs on one BLAS thread (:func:`carpalspec.spectrum`'s default), in serial runs too:
    several threads would oversubscribe the cores of parallel workers, and they round differently,
    so a serial and a parallel run would not give bit-identical results.

    Parameters
    ----------
    index : int
    row : dict
    params : GpsParameters
    cache_dir : str or Path, optional
    files : dict of str to bytes, optional
        The row's files when the caller read them (workers that cannot see the path); otherwise
        they are read here.
    on_dask : bool
        The task runs in a Dask worker.

    Returns
    -------
    MeshGps
    """
    from ..spectral import domain_spectrum

    start = time.perf_counter()
    if on_dask:
        _keep_freed_memory()
    path = Path(row["path"])
    notes = []
    try:
        files = row_files(row) if files is None else files
        entry = None
        if cache_dir is not None:
            entry = row_cache_entry(cache_dir, params, row, files)
            hit, problem = read_entry(entry, params.k, solid=params.domain == "solid")
            if hit is not None:
                log.debug("%s: from the cache entry %s", path, entry)
                return MeshGps(index, row, **hit, cached=True, seconds=time.perf_counter() - start)
            notes += [problem] if problem else []
        mesh, repaired = study_mesh(row, params, files)
        options = (
            {"edge_fraction": params.edge_fraction}
            if params.domain == "solid"
            else {"stiffness": params.stiffness, "mass": params.mass, "anisotropy": params.anisotropy}
        )
        spec = domain_spectrum(mesh, params.k, domain=params.domain, vectors=False, tol=params.tol, **options)
    except Exception as exc:  # noqa: BLE001 - one bad mesh must not end the batch; the reason is kept
        return _failed(index, row, exc, time.perf_counter() - start)
    result = MeshGps(
        index,
        row,
        np.asarray(spec.values),
        float(spec.area),
        mesh.n_vertices,
        seconds=time.perf_counter() - start,
        backend=spec.backend,
        volume=spec.volume,
        **_repair_record(repaired),
    )
    if entry is not None:
        notes += store(entry, result, params)
    return dataclasses.replace(result, notes=tuple(notes)) if notes else result


def _repair_record(repaired) -> dict:
    if repaired is None or repaired.changes == ("nothing to repair",):
        return {}
    return {"repairs": "; ".join(repaired.changes), "area_removed": repaired.area_removed}


def _failed(index, row, exc, seconds=0.0) -> MeshGps:
    path = str(row["path"])
    reason = str(exc) if path in str(exc) else f"{path}: {exc}"
    return MeshGps(index, row, None, None, None, seconds=seconds, error=type(exc).__name__, reason=reason)


def iter_gps(
    rows,
    params: GpsParameters = GpsParameters(),
    *,
    n_jobs: int = 0,
    cache_dir=None,
    client=None,
    ship_meshes: bool = False,
):
    """The spectrum of every cohort row, yielded as each finishes (not in row order).

    Parameters
    ----------
    rows : sequence of dict
        Cohort rows.
    params : GpsParameters
    n_jobs : int
        Processes, this one among them (:func:`carpalspec._pool.spread`); ``0`` (the default) or ``-1``: one
        per core.
    cache_dir : str or Path, optional
        A result is read from and written to it, keyed by the file's bytes and ``params``.
    client : dask.distributed.Client, optional
        Sends the rows to its cluster instead (see :func:`iter_gps_dask`).
    ship_meshes : bool
        Send the files' bytes to the workers (they need not see the paths).

    Yields
    ------
    MeshGps
        Never raises for a bad mesh: its reason is in the result.
    """
    rows = list(rows)
    if client is not None:
        yield from iter_gps_dask(rows, params, client, cache_dir=cache_dir, ship_meshes=ship_meshes)
        return
    solve = functools.partial(mesh_gps, cache_dir=cache_dir)
    yield from spread(solve, [(i, row, params) for i, row in enumerate(rows)], n_jobs, ordered=False)


def iter_gps_dask(rows, params: GpsParameters, client, *, cache_dir=None, ship_meshes: bool = False):
    """The batch on a Dask cluster: one task per mesh not already in the cache.

    The cache is looked up here, before anything is sent. By default the
    workers read the mesh files and write the cache themselves: both paths
    must mean the same on every worker (a shared filesystem). With
    ``ship_meshes`` this process reads each file and sends its bytes, and
    writes the cache entries itself as results arrive, so the workers need
    to see nothing. A task whose worker dies is retried by Dask on another
    worker (``distributed.scheduler.allowed-failures`` times); one that still
    cannot finish comes back as a failure saying so, and the others are kept.
    """
    from distributed import as_completed

    futures = {}
    for i, row in enumerate(rows):
        files, problem = None, ""
        if cache_dir is not None or ship_meshes:
            try:
                files = row_files(row)
            except CarpalspecError as exc:
                yield _failed(i, row, exc)
                continue
            if cache_dir is not None:
                hit, problem = read_entry(
                    row_cache_entry(cache_dir, params, row, files), params.k, solid=params.domain == "solid"
                )
                if hit is not None:
                    yield MeshGps(i, row, **hit, cached=True)
                    continue
        worker_cache = None if ship_meshes else cache_dir
        future = client.submit(
            mesh_gps,
            i,
            row,
            params,
            cache_dir=worker_cache,
            files=files if ship_meshes else None,
            on_dask=True,
            pure=False,
            key=f"carpalspec-gps-{i}-{os.getpid()}-{time.time_ns()}",
        )
        # bytes kept only to cache them; a torn entry is reported here when the worker skips the cache
        futures[future] = (i, row, files if ship_meshes else None, problem if ship_meshes else "")
    try:
        for future in as_completed(list(futures)):
            i, row, files, problem = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: report it, keep the rest
                yield _failed(i, row, RuntimeError(f"lost on the cluster ({type(exc).__name__}: {exc})"))
                continue
            if ship_meshes and cache_dir is not None and result.ok:
                notes = [problem] if problem else []
                notes += store(row_cache_entry(cache_dir, params, row, files), result, params)
                result = dataclasses.replace(result, notes=result.notes + tuple(notes))
            yield result
    finally:
        client.cancel(list(futures))


def _answers(scheduler: str, timeout: str) -> None:
    """Raise unless ``scheduler`` completes distributed's handshake within ``timeout``: the
    Client's own connect waits for the handshake without a bound (a server that accepts TCP
    and never answers hangs it for ever)."""
    import asyncio

    from dask.utils import parse_timedelta
    from distributed.comm import connect

    seconds = parse_timedelta(timeout)

    async def probe():
        comm = await asyncio.wait_for(connect(scheduler, timeout=seconds), seconds + 1)  # its own error first
        await comm.close()

    try:
        asyncio.run(probe())
    except (OSError, TimeoutError, asyncio.TimeoutError, ValueError) as exc:
        why = str(exc) or f"no answer within {seconds:g} s (is it a Dask scheduler?)"
        raise CarpalspecError(f"cannot reach the Dask scheduler at {scheduler}: {why}") from None


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, *, timeout: str = "20s"):
    """A ``dask.distributed.Client``: connected to ``scheduler`` (``tcp://HOST:PORT``), or to a
    local cluster of ``workers`` processes (one thread each) started here and stopped on exit."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise CarpalspecError(
            "running on Dask needs the 'distributed' extra: pip install 'carpalspec[distributed]'"
        ) from None
    if scheduler:
        _answers(scheduler, timeout)
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise CarpalspecError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        with client:
            yield client
        return
    with (
        LocalCluster(
            n_workers=workers or default_jobs(), threads_per_worker=1, processes=True, dashboard_address=":0"
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client
