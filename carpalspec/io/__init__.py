"""Reading and writing meshes; atomic file writes.

``load_mesh`` reads STL (ASCII and binary, own reader: STL is a triangle soup
whose identical corners are merged here), Open Inventor ASCII, VRML 1.0 and
VRML 2.0 (``.iv``, ``.wrl``; the Moore et al. 2007 wrist database is VRML 1.0
in ``.iv`` files; own reader, :mod:`carpalspec.io.vrml`), OFF (own reader:
pyvista hands OFF to meshio, which exits the interpreter on polygons), OBJ
(own reader: VTK's splits every corner with its own texture coordinate), PLY
(own reader, :mod:`carpalspec.io.ply`: VTK's crashes on a truncated binary file),
legacy VTK POLYDATA and VTP (own readers, :mod:`carpalspec.io.vtk_legacy` and
:mod:`carpalspec.io.vtp`: VTK's crash or abort on damaged files) and, through
pyvista/VTK, other legacy VTK datasets. Every failure is a
:class:`~carpalspec.errors.MeshReadError` naming the file.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import os
import re
import struct
import tempfile
import threading
import warnings
from pathlib import Path

import numpy as np

from ..errors import MeshReadError, OutputError
from ..mesh import Mesh, as_mesh, to_polydata
from .ply import parse_ply
from .vtk_legacy import is_polydata, parse_vtk_legacy
from .vtp import parse_vtp
from .vrml import parse_scene, polygons_to_triangles

log = logging.getLogger(__name__)

PYVISTA_FORMATS = (".vtk", ".vtp")
SCENE_FORMATS = (".iv", ".wrl", ".vrml")  # Open Inventor, VRML 1.0 and 2.0: the header decides
FORMATS = (".stl", ".off", ".obj", ".ply") + SCENE_FORMATS + PYVISTA_FORMATS


_UMASK_LOCK = threading.Lock()


def _file_mode() -> int:
    """``0o666`` less the process's umask: what ``open()`` would have created."""
    with _UMASK_LOCK:  # reading the umask means setting it: one thread at a time
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_path(path):
    """Yield a fresh temporary path beside ``path`` (same suffix, for writers that pick
    the format from it); move it over ``path`` only if the block succeeds.

    The file gets the permissions ``open()`` would give it (``mkstemp`` makes it
    private). A file-system failure (no permission, a full disk, a file where a
    folder should be) is an :class:`~carpalspec.errors.OutputError` naming ``path``;
    ``path`` then keeps what it held before.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # An ASCII prefix: VTK's writers take UTF-8 names only, and the name stays short.
        prefix = "." + re.sub(r"[^\w-]", "_", path.stem, flags=re.ASCII)[:40] + "."
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=f".tmp{path.suffix}", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_os_reason(exc)}") from None
    try:
        yield Path(tmp)
        os.chmod(tmp, _file_mode())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {_os_reason(exc)}") from None
        raise


def _os_reason(exc: OSError) -> str:
    """The operating system's words, with what they mean for the user where that helps."""
    reason = exc.strerror or str(exc)
    if exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT):
        reason += " (the disk is full, or a quota or file-size limit is reached)"
    elif exc.errno in (errno.ENOTDIR, errno.EEXIST) and exc.filename:
        reason += f" ({exc.filename}: a file is where a folder should be)"
    elif exc.filename and exc.errno == errno.EACCES:
        reason += f" ({exc.filename})"
    return reason


@contextlib.contextmanager
def atomic_write(path, mode: str = "w", **kwargs):
    """Open a temporary file beside ``path``; move it over ``path`` only on success.

    Text is UTF-8; a file name that is not valid UTF-8 (held by Python as
    surrogate escapes) is written as its own bytes, so the text names the file exactly.
    """
    if "b" not in mode:
        kwargs = {"encoding": "utf-8", "errors": "surrogateescape", **kwargs}
    with atomic_path(path) as tmp, open(tmp, mode, **kwargs) as handle:
        yield handle


def load_mesh(path, *, name: str | None = None, content: bytes | None = None) -> Mesh:
    """Read a triangle mesh from a file.

    Parameters
    ----------
    path : str or Path
        ``.stl``, ``.iv``, ``.wrl``, ``.obj``, ``.ply``, ``.off``, ``.vtk`` or ``.vtp``.
        A file whose first bytes declare its format (``#VRML``, ``#Inventor``,
        ``ply``, ``OFF``, a binary STL header, ...) is read as that format, whatever its suffix.
    name : str, optional
        Name used in messages and tables; defaults to the path.
    content : bytes, optional
        The file's bytes, when they were read elsewhere (e.g. shipped to a
        worker that cannot see ``path``); ``path`` then only gives the format
        and the name.

    Returns
    -------
    Mesh
        Polygons are fan-triangulated. The mesh is not validated here: call
        :func:`carpalspec.check_mesh`.
    """
    path = Path(path)
    label = name if name is not None else str(path)
    suffix = path.suffix.lower()
    if content is None and not path.is_file():
        if suffix not in FORMATS:
            raise MeshReadError(f"{path}: unknown mesh format {path.suffix!r} (supported: {', '.join(FORMATS)})")
        raise MeshReadError(f"{path}: no such file")
    try:
        data = path.read_bytes() if content is None else content
    except OSError as exc:  # permission denied, an I/O error, a folder of that name
        raise MeshReadError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not data.strip():
        raise MeshReadError(f"{path}: the file is empty")
    kind = sniff_format(data) or suffix
    if kind not in FORMATS:
        raise MeshReadError(f"{path}: unknown mesh format {path.suffix!r} (supported: {', '.join(FORMATS)})")
    if kind == ".stl":
        V, F = _parse_stl(data, path)
        V, F = merge_identical_vertices(V, F)
    elif kind in SCENE_FORMATS:
        V, F = parse_scene(_decode(data, path), source=str(path))
    elif kind == ".off":
        V, F = parse_off(_decode(data, path), source=str(path))
    elif kind == ".obj":
        V, F = parse_obj(_decode(data, path), source=str(path))
    elif kind == ".ply":
        V, F = parse_ply(data, source=str(path))
    elif kind == ".vtk" and is_polydata(data):
        V, F = parse_vtk_legacy(data, source=str(path))
    elif kind == ".vtp":
        V, F = parse_vtp(data, source=str(path))
    elif content is None and kind == suffix and _utf8(str(path)):
        V, F = _read_with_pyvista(path)
    else:  # VTK reads files only, by UTF-8 names, and picks the reader by suffix: a scratch copy
        fd, tmp = tempfile.mkstemp(suffix=kind)
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
            V, F = _read_with_pyvista(Path(tmp), label=path)
        finally:
            os.unlink(tmp)
    if len(F) == 0:
        raise MeshReadError(f"{path}: no triangles could be read")
    log.info("%s: read %d vertices, %d triangles (%s)", label, len(V), len(F), kind.lstrip("."))
    return Mesh(V, F, label)


def save_mesh(path, mesh) -> None:
    """Write a mesh (``.iv`` by the own writer, other formats through pyvista), atomically.

    ``mesh``: anything :func:`carpalspec.mesh.as_mesh` takes."""
    mesh = as_mesh(mesh)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".iv":
        with atomic_write(path) as handle:
            handle.write(format_iv(mesh.vertices, mesh.faces))
        return
    if suffix not in (".stl", ".obj", ".ply") + PYVISTA_FORMATS:
        raise ValueError(f"{path}: cannot write format {path.suffix!r}")
    with atomic_path(path) as tmp:
        to_polydata(mesh).save(tmp)


def readable(text: str, *, ascii: bool = False) -> str:
    """``text`` fit for a figure title or a VTK string: the bytes of a file name that is not
    UTF-8 (held as surrogate escapes) shown as ``\\xNN``; with ``ascii``, every other
    non-ASCII character too (VTK's string arrays take ASCII only)."""
    text = os.fsencode(text).decode("utf-8", "backslashreplace")
    return text.encode("ascii", "backslashreplace").decode("ascii") if ascii else text


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:  # a file name that is not UTF-8, held as surrogate escapes
        return False
    return True


def sniff_format(data: bytes) -> str | None:
    """The format a file's first bytes declare (as a suffix), or None when they declare none.

    Formats with a signature are read by it, whatever the file is called: an ``.iv`` file
    that is VRML 1.0, a ``.wrl`` that is Open Inventor, a ``.stl`` that is a PLY. OBJ has
    none and is known by its suffix only.
    """
    head = data[:256].lstrip(b"\xef\xbb\xbf \t\r\n")
    if head.startswith((b"#Inventor", b"#VRML")):
        return ".iv"
    if head.startswith(b"ply") and head[3:4] in (b"\n", b"\r"):
        return ".ply"
    if head.startswith(b"# vtk DataFile"):
        return ".vtk"
    if head.startswith(b"<?xml") and b"<VTKFile" in data[:1024] and b'type="PolyData"' in data[:1024]:
        return ".vtp"
    if head[:3] in (b"OFF", b"COF", b"NOF", b"STO") and head.split(None, 1)[0].endswith(b"OFF"):
        return ".off"
    if len(data) >= 84 and len(data) == 84 + 50 * struct.unpack_from("<I", data, 80)[0]:
        return ".stl"  # binary STL: the size matches the triangle count in the header
    return None


def merge_identical_vertices(V: np.ndarray, F: np.ndarray):
    """Merge vertices with bit-identical coordinates (STL stores each corner separately)."""
    unique, inverse = np.unique(V, axis=0, return_inverse=True)
    return unique, inverse.reshape(-1)[F]


def _decode(data: bytes, path) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        try:
            return data.decode("latin-1")
        except UnicodeDecodeError as exc:  # pragma: no cover - latin-1 decodes any byte
            raise MeshReadError(f"{path}: not a text file") from exc


def _parse_stl(data: bytes, path):
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        if len(data) == 84 + 50 * n:
            record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            tri = np.frombuffer(data, dtype=record, count=n, offset=84)["v"]
            V = tri.reshape(-1, 3).astype(np.float64)
            return V, np.arange(3 * n, dtype=np.int64).reshape(-1, 3)
    if data.lstrip()[:5].lower() == b"solid":
        if len(data) >= 84 and b"facet" not in data[:4096].lower():  # a binary STL whose header says "solid"
            n = struct.unpack_from("<I", data, 80)[0]
            raise MeshReadError(f"{path}: binary STL of {len(data)} bytes, but its header announces {n} "
                                f"triangles ({84 + 50 * n} bytes): truncated or corrupt")
        text = _decode(data, path)
        numbers = re.findall(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text, flags=re.IGNORECASE)
        try:
            V = np.array(numbers, dtype=np.float64).reshape(-1, 3)
        except ValueError as exc:
            raise MeshReadError(f"{path}: ASCII STL with a malformed vertex line") from exc
        if len(V) == 0 or len(V) % 3:
            raise MeshReadError(
                f"{path}: ASCII STL with {len(V)} vertex lines (need a positive multiple of 3)"
            )
        if not re.search(rb"endsolid[^\n]*\s*$", data[-4096:], flags=re.IGNORECASE):
            raise MeshReadError(f"{path}: ASCII STL without its closing 'endsolid' line: truncated?")
        return V, np.arange(len(V), dtype=np.int64).reshape(-1, 3)
    raise MeshReadError(
        f"{path}: neither a binary STL (size does not match the triangle count in its header) "
        "nor an ASCII STL (no 'solid ... facet' text)"
    )


def parse_off(text: str, *, source: str = "<string>"):
    """Parse OFF text (``OFF`` header optional, ``#`` comments, polygons fan-triangulated)."""
    lines = [ln.split("#", 1)[0].split() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if lines and lines[0][0].upper().endswith("OFF"):
        head = lines[0][1:] or (lines[1] if len(lines) > 1 else [])
        body = lines[1:] if lines[0][1:] else lines[2:]
    else:
        head, body = (lines[0] if lines else []), lines[1:]
    try:
        n_v, n_f = int(head[0]), int(head[1])
        V = np.array(body[:n_v], dtype=np.float64)[:, :3]
        polygons = [np.array(ln[1:1 + int(ln[0])], dtype=np.int64) for ln in body[n_v:n_v + n_f]]
    except (IndexError, ValueError, OverflowError) as exc:
        raise MeshReadError(f"{source}: not a valid OFF file ({exc})") from None
    if V.shape != (n_v, 3) or len(polygons) != n_f:
        raise MeshReadError(f"{source}: OFF header announces {n_v} vertices and {n_f} faces, "
                            f"the file holds {len(V)} and {len(polygons)}")
    index = np.concatenate([np.append(p, -1) for p in polygons]) if polygons else np.zeros(0, np.int64)
    return V, polygons_to_triangles(index, n_v, source)


def parse_obj(text: str, *, source: str = "<string>"):
    """Parse Wavefront OBJ: ``v`` lines and ``f`` polygons, whose corners may be ``i``,
    ``i/t``, ``i//n`` or ``i/t/n`` (1-based, negative = counted back from the last ``v``).

    A corner is its position index only, so a closed surface stays closed (VTK's reader
    splits every vertex whose texture or normal index differs). Other statements
    (``vt``, ``vn``, ``g``, ``usemtl``, ...) are skipped.
    """
    points, index = [], []
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        if fields[0] == "v":
            try:
                points.append([float(x) for x in fields[1:4]])
            except ValueError:
                raise MeshReadError(f"{source}: line {number}: a vertex that is not three numbers") from None
            if len(points[-1]) != 3:
                raise MeshReadError(f"{source}: line {number}: a vertex with fewer than three coordinates")
        elif fields[0] == "f":
            if len(fields) < 4:
                raise MeshReadError(f"{source}: line {number}: a face with fewer than 3 corners")
            for corner in fields[1:]:
                try:
                    i = int(corner.split("/", 1)[0])
                except ValueError:
                    raise MeshReadError(f"{source}: line {number}: {corner!r} is not a vertex index") from None
                j = i - 1 if i > 0 else len(points) + i  # OBJ counts from 1; -1 is the latest vertex
                if i == 0 or not 0 <= j < len(points):
                    raise MeshReadError(f"{source}: line {number}: vertex index {i} is out of range "
                                        f"(the file has {len(points)} vertices before this line)")
                index.append(j)
            index.append(-1)
    V = np.array(points, dtype=np.float64).reshape(-1, 3)
    return V, polygons_to_triangles(np.array(index, dtype=np.int64), len(V), source)


def format_iv(V: np.ndarray, F: np.ndarray) -> str:
    """Open Inventor ASCII text for one shape; ``repr`` floats so a round trip is exact."""
    points = ",\n".join(" ".join(repr(float(x)) for x in row) for row in V)
    index = ",\n".join(f"{a}, {b}, {c}, -1" for a, b, c in F)
    return (
        "#Inventor V2.1 ascii\n\n"
        "Separator {\n"
        "  Coordinate3 {\n    point [\n" + points + "\n    ]\n  }\n"
        "  IndexedFaceSet {\n    coordIndex [\n" + index + "\n    ]\n  }\n"
        "}\n"
    )


@contextlib.contextmanager
def _no_logging():
    """pyvista.read logs VTK's errors through ``logging`` as well: ours say them instead."""
    previous = logging.root.manager.disable
    logging.disable(logging.CRITICAL)
    try:
        yield
    finally:
        logging.disable(previous)


def _read_with_pyvista(path: Path, label=None):
    """Legacy VTK datasets other than POLYDATA (unstructured grids, ...), through pyvista."""
    import pyvista as pv
    from pyvista.core.utilities.observers import VtkErrorCatcher

    label = path if label is None else label
    try:  # VTK's own messages are caught here and said in ours
        with pv.vtk_verbosity("off"), warnings.catch_warnings(), _no_logging(), \
                VtkErrorCatcher(send_to_logging=False) as caught:
            warnings.simplefilter("ignore")
            data = pv.read(path)
    except Exception as exc:  # pyvista raises bare Exception subclasses of many kinds
        raise MeshReadError(f"{label}: could not be read as {path.suffix} ({exc})") from None
    errors = [e.alert.strip().splitlines()[-1] for e in caught.events
              if e.alert.strip() and (e.kind == "ERROR" or "error" in e.alert.lower())]
    if errors:  # VTK reads what it can of a damaged file and says so only in its log
        raise MeshReadError(f"{label}: truncated or corrupt {path.suffix} file (VTK: {errors[0]})")
    if isinstance(data, pv.MultiBlock):
        data = data.combine()
    if not isinstance(data, pv.PolyData):
        data = data.extract_surface(algorithm="dataset_surface")
    if data.n_points == 0 or data.n_cells == 0:
        raise MeshReadError(f"{label}: no triangles could be read (empty or not a {path.suffix} file)")
    if data.n_strips or not data.is_all_triangles:  # strips and quads: every 2-D cell is read
        with warnings.catch_warnings():  # pyvista's checks of cell data we do not use
            warnings.simplefilter("ignore")
            data = data.triangulate()
    faces = data.faces
    if faces.size == 0:
        raise MeshReadError(f"{label}: the file holds no polygons (only points or lines)")
    F = faces.reshape(-1, 4)[:, 1:]
    return np.asarray(data.points, dtype=np.float64), np.asarray(F, dtype=np.int64)


def write_csv(path, rows, columns=None) -> None:
    """Write a list of dicts as CSV, atomically (``columns`` defaults to the first row's keys)."""
    import csv

    rows = list(rows)
    columns = list(columns if columns is not None else (rows[0].keys() if rows else []))
    with atomic_write(path, newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def write_table(path, frame) -> None:
    """Write a DataFrame as CSV, atomically: full precision, NaN and missing counts as empty cells."""
    with atomic_write(path, newline="") as handle:
        frame.to_csv(handle, index=False)


def find_mesh_files(paths) -> list[Path]:
    """Expand folders to the mesh files inside them (recursively, sorted); keep files as given."""
    found = []
    for p in map(Path, paths):
        if p.is_dir():
            found += sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in FORMATS)
        else:
            found.append(p)
    return found
