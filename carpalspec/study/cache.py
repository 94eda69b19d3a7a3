"""The result cache: one ``.npz`` entry per mesh (no pickle), named by the SHA-256 of the mesh file's
bytes and the parameters (:meth:`carpalspec.study.batch.GpsParameters.key`), written atomically,
and read back only after every check: a regular file of bounded size, reached through no link,
filed under its own key, holding a valid spectrum.

Whoever can write the cache decides the results read from it (docs: what carpalspec promises): the
checks keep out torn, foreign, copied, edited and planted entries, not a forger.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np

from .._files import atomic_write, make_folder, read_own
from ..errors import OutputError

# The largest member a cache entry may announce: k eigenvalues (8 bytes each, k <= a few hundred), the
# repair record and the parameters take kB; an entry announcing more is not one (a zip bomb inflates GBs).
ENTRY_MEMBER_LIMIT = 1 << 20
ENTRY_FILE_LIMIT = 4 << 20  # the whole entry, read before it is opened: a few kB in practice


def read_entry(path: Path, k: int, solid: bool = False):
    """``(hit, problem)``: the cached fields of a :class:`MeshGps` or None, and why an
    entry that exists could not be used ("" when there is none or it is fine).

    An entry is used only if it is a regular file (no link, no FIFO) of bounded size, it names the key
    it is filed under (an entry copied from another mesh's name is not this mesh's), and it holds k
    float64 eigenvalues, finite, positive and ascending, with a positive float64 area, and a solid's
    (``solid``) its positive volume, a surface's none."""
    import io
    import zipfile

    try:
        data = read_own(path, limit=ENTRY_FILE_LIMIT, what="cache entry")
        with zipfile.ZipFile(io.BytesIO(data)) as archive:  # the members' sizes, before any is inflated
            biggest = max((info.file_size for info in archive.infolist()), default=0)
        if biggest > ENTRY_MEMBER_LIMIT:
            return None, f"cache entry {path} announces a {biggest:,}-byte member (a spectrum needs kB); recomputed"
        with np.load(io.BytesIO(data), allow_pickle=False) as entry:
            lam, area, n = entry["eigenvalues"], entry["area"], int(entry["n_vertices"])
            key = str(entry["key"]) if "key" in entry.files else ""
            extra = (
                {"repairs": str(entry["repairs"]), "area_removed": float(entry["area_removed"])}
                if "repairs" in entry.files
                else {}
            )
            if "backend" in entry.files:
                extra["backend"] = str(entry["backend"])
            if "volume" in entry.files:  # a solid's (its key says so: domain "solid")
                extra["volume"] = float(entry["volume"])
    except FileNotFoundError:
        return None, ""
    except Exception as exc:  # noqa: BLE001 - torn, truncated, foreign, a link: zipfile, OSError, KeyError, ...
        return None, f"cache entry {path} is unreadable ({type(exc).__name__}: {exc}); recomputed"
    if key != path.stem:
        why = (
            "records no key (an older carpalspec wrote it)" if not key else "is another entry's, filed under this name"
        )
        return None, f"cache entry {path} {why}; recomputed"
    # What a spectrum must be: k float64 eigenvalues, finite, strictly positive and ascending; a
    # positive float64 area and a vertex count. An entry that is not (torn, edited, from a bug, of
    # text, of float16 precision) is never used.
    if not (
        lam.shape == (k,)
        and lam.dtype == np.float64
        and np.all(np.isfinite(lam))
        and np.all(lam > 0)
        and np.all(np.diff(lam) >= 0)
        and area.shape == ()
        and area.dtype == np.float64
        and np.isfinite(area)
        and area > 0
        and n >= 4
        and ("volume" in extra) == solid  # a solid's entry holds its volume, a surface's none
        and (not solid or (np.isfinite(extra["volume"]) and extra["volume"] > 0))
    ):
        return None, f"cache entry {path} holds no valid result; recomputed"
    return {"eigenvalues": lam, "area": float(area), "n_vertices": n, **extra}, ""


def usable_cache(cache_dir):
    """``(cache_dir, "")`` when entries can be written there, else ``(None, why not)``:
    a cache that cannot be written means computing without it, not failing."""
    if cache_dir is None:
        return None, ""
    cache_dir = Path(cache_dir)
    try:
        make_folder(cache_dir)  # inside an output folder, through no link planted there
        with tempfile.TemporaryFile(dir=cache_dir):
            pass
    except (OSError, OutputError) as exc:
        return (
            None,
            f"the cache {cache_dir} cannot be written ({getattr(exc, 'strerror', None) or exc}): computing without it",
        )
    return cache_dir, ""


def cache_entry(cache_dir, params, content: bytes, label: str | None = None) -> Path:
    """Where the result for a mesh file (or a label of a label volume) with these bytes and
    parameters is cached."""
    key = params.key(content, label)
    return Path(cache_dir) / key[:2] / f"{key}.npz"


def row_label(row: dict) -> str | None:
    """The label a cohort row meshes from its label volume (None for a mesh file)."""
    return str(row["label"]) if row.get("label") not in (None, "") else None


def row_cache_entry(cache_dir, params, row: dict, files: dict[str, bytes]) -> Path:
    """The cache entry of a cohort row: everything that decides its result (the bytes of its files,
    the label it meshes, the parameters, the cache version). Every backend looks entries up by this
    one function: the Dask path once used the bytes alone, so the labels of one image shared an entry,
    and a volume's detached data file once counted for nothing."""
    contents = list(files.values())
    # One file: its bytes, so mesh files keep their keys. A header and its data: each with its length,
    # so that no two splits of the same bytes share a key.
    content = contents[0] if len(contents) == 1 else b"".join(len(c).to_bytes(8, "little") + c for c in contents)
    return cache_entry(cache_dir, params, content, row_label(row))


def write_entry(entry: Path, result, params) -> None:
    solid = {} if result.volume is None else {"volume": result.volume}
    with atomic_write(entry, "wb") as handle:  # a unique temporary name, then a rename
        np.savez(
            handle,
            **solid,
            eigenvalues=result.eigenvalues,
            area=result.area,
            n_vertices=result.n_vertices,
            repairs=result.repairs,
            area_removed=result.area_removed,
            backend=result.backend,
            source=str(result.row["path"]),
            key=entry.stem,  # the entry names its own key: a copy under another name is refused
            parameters=json.dumps(dataclasses.asdict(params)),
        )


def store(entry: Path, result, params) -> list[str]:
    """Write the cache entry; a cache that cannot be written costs the reuse, never the result."""
    try:
        write_entry(entry, result, params)
    except OSError as exc:
        return [f"{result.row['path']}: result kept, but {exc}"]
    return []
