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
import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .eigen import DEFAULT_TOL
from .errors import CarpalspecError
from .gps import Signature, signature_row
from .io import atomic_write, load_mesh

# Bump when a change alters computed eigenvalues, so old cache entries are not reused.
CACHE_VERSION = 2  # 2: purified Lanczos vectors and a Rayleigh-Ritz step (eigenvalues move by ~1e-11)


@dataclass(frozen=True)
class GpsParameters:
    """What a cached result depends on, besides the mesh file's bytes."""

    k: int = 30
    stiffness: str = "cotan"
    mass: str = "full"
    tol: float = DEFAULT_TOL
    repair: bool = False
    mirror: bool = False

    def key(self, content: bytes) -> str:
        text = json.dumps({**self.__dict__, "cache_version": CACHE_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode() + b"\0" + content).hexdigest()


@dataclass(frozen=True, eq=False)
class MeshGps:
    """The outcome for one cohort row: eigenvalues and area, or the reason it failed."""

    index: int
    row: dict
    eigenvalues: np.ndarray | None
    area: float | None
    n_vertices: int | None
    cached: bool = False
    seconds: float = 0.0
    error: str = ""
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.eigenvalues is not None

    def table_row(self) -> dict:
        """The ``gps.csv`` row: cohort columns, vertex count, area, eigenvalues, GPS, raw GPS."""
        sig = Signature(1 / np.sqrt(self.eigenvalues * self.area), self.eigenvalues, self.area)
        values = signature_row(sig)
        del values["mesh"]
        return {**self.row, "n_vertices": self.n_vertices, **values}

    def failure_row(self) -> dict:
        keys = ("path", "subject", "group", "side", "bone")
        return {**{c: self.row.get(c, "") for c in keys}, "error": self.error, "reason": self.reason}


def mirrored(mesh):
    """The mirror image ``x -> -x`` with faces re-oriented (outward normals stay outward)."""
    from .mesh import Mesh

    V = np.array(mesh.vertices)
    V[:, 0] *= -1.0
    return Mesh(V, np.asarray(mesh.faces)[:, ::-1], mesh.name)


def _read_cache(path: Path, k: int):
    try:
        with np.load(path, allow_pickle=False) as data:
            lam, area, n = data["eigenvalues"], float(data["area"]), int(data["n_vertices"])
    except (OSError, ValueError, KeyError):  # absent, unreadable, or not an entry of ours
        return None
    if lam.shape != (k,) or not np.all(np.isfinite(lam)) or not area > 0:
        return None
    return lam, area, n


def cache_entry(cache_dir, params: GpsParameters, content: bytes) -> Path:
    """Where the result for a mesh file with these bytes and parameters is cached."""
    key = params.key(content)
    return Path(cache_dir) / key[:2] / f"{key}.npz"


def _write_cache(entry: Path, result: "MeshGps", params: GpsParameters) -> None:
    with atomic_write(entry, "wb") as handle:  # a unique temporary name, then a rename
        np.savez(handle, eigenvalues=result.eigenvalues, area=result.area, n_vertices=result.n_vertices,
                 source=str(result.row["path"]), parameters=json.dumps(params.__dict__))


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


def mesh_gps(index: int, row: dict, params: GpsParameters, *, cache_dir=None, content: bytes | None = None,
             on_dask: bool = False) -> MeshGps:
    """One task of the batch: never raises for a bad mesh.

    ``content`` is the mesh file's bytes when they were read by the caller
    (workers that cannot see the path); otherwise the file is read here.
    BLAS gets one thread, in serial runs too: several threads would
    oversubscribe the cores of parallel workers, and they round differently,
    so a serial and a parallel run would not give bit-identical results.
    ``on_dask``: the task runs in a Dask worker (see :func:`_keep_freed_memory`).
    """
    from .eigen import one_blas_thread, spectrum
    from .mesh import repair

    start = time.perf_counter()
    if on_dask:
        _keep_freed_memory()
    path = Path(row["path"])
    try:
        data = path.read_bytes() if content is None else content
        entry = None
        if cache_dir is not None:
            entry = cache_entry(cache_dir, params, data)
            hit = _read_cache(entry, params.k)
            if hit is not None:
                return MeshGps(index, row, *hit, cached=True, seconds=time.perf_counter() - start)
        mesh = load_mesh(path, content=data)
        if params.repair:
            mesh = repair(mesh).mesh
        if params.mirror and row.get("side") == "left":
            mesh = mirrored(mesh)
        with one_blas_thread():
            spec = spectrum(mesh, params.k, vectors=False, stiffness=params.stiffness,
                            mass=params.mass, tol=params.tol)
        result = MeshGps(index, row, np.asarray(spec.values), float(spec.area), mesh.n_vertices,
                         seconds=time.perf_counter() - start)
        if entry is not None:
            _write_cache(entry, result, params)
        return result
    except Exception as exc:  # noqa: BLE001 - one bad mesh must not end the batch; the reason is kept
        return _failed(index, row, exc, time.perf_counter() - start)


def _failed(index, row, exc, seconds=0.0) -> MeshGps:
    path = str(row["path"])
    reason = str(exc) if path in str(exc) else f"{path}: {exc}"
    return MeshGps(index, row, None, None, None, seconds=seconds, error=type(exc).__name__, reason=reason)


def iter_gps(rows, params: GpsParameters = GpsParameters(), *, n_jobs: int = 1, cache_dir=None,
             client=None, ship_meshes: bool = False):
    """Yield a :class:`MeshGps` per cohort row, as each finishes (not in row order).

    ``n_jobs > 1`` runs the rows in that many joblib worker processes (``-1``:
    one per core). ``client``, a ``dask.distributed.Client``, sends them to
    its cluster instead (see :func:`iter_gps_dask`).
    """
    rows = list(rows)
    if client is not None:
        yield from iter_gps_dask(rows, params, client, cache_dir=cache_dir, ship_meshes=ship_meshes)
        return
    if n_jobs == 1:
        for i, row in enumerate(rows):
            yield mesh_gps(i, row, params, cache_dir=cache_dir)
        return
    from joblib import Parallel, delayed

    tasks = (delayed(mesh_gps)(i, row, params, cache_dir=cache_dir) for i, row in enumerate(rows))
    yield from Parallel(n_jobs=n_jobs, return_as="generator_unordered")(tasks)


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
        content = None
        if cache_dir is not None or ship_meshes:
            try:
                content = Path(row["path"]).read_bytes()
            except OSError as exc:
                yield _failed(i, row, exc)
                continue
            if cache_dir is not None:
                hit = _read_cache(cache_entry(cache_dir, params, content), params.k)
                if hit is not None:
                    yield MeshGps(i, row, *hit, cached=True)
                    continue
        worker_cache = None if ship_meshes else cache_dir
        future = client.submit(mesh_gps, i, row, params, cache_dir=worker_cache,
                               content=content if ship_meshes else None, on_dask=True, pure=False,
                               key=f"carpalspec-gps-{i}-{os.getpid()}-{time.time_ns()}")
        futures[future] = (i, row, content if ship_meshes else None)  # bytes kept only to cache them
    try:
        for future in as_completed(list(futures)):
            i, row, content = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: report it, keep the rest
                yield _failed(i, row, RuntimeError(f"lost on the cluster ({type(exc).__name__}: {exc})"))
                continue
            if ship_meshes and cache_dir is not None and result.ok:
                _write_cache(cache_entry(cache_dir, params, content), result, params)
            yield result
    finally:
        client.cancel(list(futures))


def default_jobs() -> int:
    """Worker processes to use: the cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, *, timeout: str = "20s"):
    """A ``dask.distributed.Client``: connected to ``scheduler`` (``tcp://HOST:PORT``), or to a
    local cluster of ``workers`` processes (one thread each) started here and stopped on exit."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise CarpalspecError("running on Dask needs the 'distributed' extra: "
                              "pip install 'carpalspec[distributed]'") from None
    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise CarpalspecError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        with client:
            yield client
        return
    with LocalCluster(n_workers=workers or default_jobs(), threads_per_worker=1, processes=True,
                      dashboard_address=":0") as cluster, Client(cluster) as client:
        yield client
