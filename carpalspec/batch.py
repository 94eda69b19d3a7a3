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

import hashlib
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .eigen import DEFAULT_TOL
from .gps import Signature, signature_row
from .io import atomic_write, load_mesh

# Bump when a change alters computed eigenvalues, so old cache entries are not reused.
CACHE_VERSION = 1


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
    except (OSError, ValueError, KeyError):  # absent, torn by a crash before v1, or foreign
        return None
    if lam.shape != (k,) or not np.all(np.isfinite(lam)) or not area > 0:
        return None
    return lam, area, n


def mesh_gps(index: int, row: dict, params: GpsParameters, cache_dir=None) -> MeshGps:
    """One task of the batch (runs in a worker): never raises for a bad mesh."""
    from threadpoolctl import threadpool_limits

    from .eigen import spectrum
    from .mesh import repair

    start = time.perf_counter()
    path = Path(row["path"])
    try:
        content = path.read_bytes()
        entry = None
        if cache_dir is not None:
            entry = Path(cache_dir) / (params.key(content)[:2]) / f"{params.key(content)}.npz"
            hit = _read_cache(entry, params.k)
            if hit is not None:
                return MeshGps(index, row, *hit, cached=True, seconds=time.perf_counter() - start)
        mesh = load_mesh(path)
        if params.repair:
            mesh = repair(mesh).mesh
        if params.mirror and row.get("side") == "left":
            mesh = mirrored(mesh)
        with threadpool_limits(1):  # one BLAS thread per worker: no oversubscription
            spec = spectrum(mesh, params.k, vectors=False, stiffness=params.stiffness,
                            mass=params.mass, tol=params.tol)
        if entry is not None:
            with atomic_write(entry, "wb") as handle:
                np.savez(handle, eigenvalues=spec.values, area=spec.area, n_vertices=mesh.n_vertices,
                         source=str(path), parameters=json.dumps(params.__dict__))
        return MeshGps(index, row, np.asarray(spec.values), float(spec.area), mesh.n_vertices,
                       seconds=time.perf_counter() - start)
    except Exception as exc:  # noqa: BLE001 - one bad mesh must not end the batch; the reason is kept
        reason = str(exc) if str(path) in str(exc) else f"{path}: {exc}"
        return MeshGps(index, row, None, None, None, seconds=time.perf_counter() - start,
                       error=type(exc).__name__, reason=reason)


def iter_gps(rows, params: GpsParameters = GpsParameters(), *, n_jobs: int = 1, cache_dir=None):
    """Yield a :class:`MeshGps` per cohort row, as each finishes (not in row order).

    ``n_jobs > 1`` runs the rows in that many joblib worker processes (``-1``:
    one per core); inside an active ``joblib.parallel_config(backend=...)``
    (e.g. Dask) the rows go to that backend instead.
    """
    rows = list(rows)
    if n_jobs == 1:
        for i, row in enumerate(rows):
            yield mesh_gps(i, row, params, cache_dir)
        return
    from joblib import Parallel, delayed

    tasks = (delayed(mesh_gps)(i, row, params, cache_dir) for i, row in enumerate(rows))
    yield from Parallel(n_jobs=n_jobs, return_as="generator_unordered")(tasks)


def default_jobs() -> int:
    """Worker processes to use: the cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
