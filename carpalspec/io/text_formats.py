"""STL (ASCII and binary), OFF and OBJ: the own readers of the plain mesh formats.

STL is a triangle soup whose identical corners are merged here; pyvista hands OFF to meshio,
which exits the interpreter on polygons; VTK's OBJ reader splits every corner with its own
texture coordinate.
"""

from __future__ import annotations

import re
import struct

import numpy as np

from ..errors import MeshReadError
from .vrml import polygons_to_triangles


def merge_identical_vertices(V: np.ndarray, F: np.ndarray):
    """Merge vertices with identical coordinates (STL stores each corner separately).

    The same as ``np.unique(V, axis=0, return_inverse=True)``, which compares rows as structured
    records, by a lexicographic sort of the columns: 4.5x faster (0.02 s against 0.09 s for the
    34k corners of an 11k-vertex bone), a fifth of the time of reading a folder of STL files.

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array

    Returns
    -------
    V : (u, 3) float array
        The distinct vertices, sorted lexicographically (by x, then y, then z).
    F : (m, 3) int array
        The faces on them.
    """
    if len(V) == 0:
        return V.reshape(0, 3), F
    order = np.lexsort(V.T[::-1])
    ranked = V[order]
    first = np.empty(len(V), dtype=bool)
    first[0] = True
    np.any(ranked[1:] != ranked[:-1], axis=1, out=first[1:])  # a NaN corner merges with none
    inverse = np.empty(len(V), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    return ranked[first], inverse[F]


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
            raise MeshReadError(
                f"{path}: binary STL of {len(data)} bytes, but its header announces {n} "
                f"triangles ({84 + 50 * n} bytes): truncated or corrupt"
            )
        text = _decode(data, path)
        numbers = re.findall(r"vertex\s+(\S+)\s+(\S+)\s+(\S+)", text, flags=re.IGNORECASE)
        try:
            V = np.array(numbers, dtype=np.float64).reshape(-1, 3)
        except ValueError as exc:
            raise MeshReadError(f"{path}: ASCII STL with a malformed vertex line") from exc
        if len(V) == 0 or len(V) % 3:
            raise MeshReadError(f"{path}: ASCII STL with {len(V)} vertex lines (need a positive multiple of 3)")
        if not re.search(rb"endsolid[^\n]*\s*$", data[-4096:], flags=re.IGNORECASE):
            raise MeshReadError(f"{path}: ASCII STL without its closing 'endsolid' line: truncated?")
        return V, np.arange(len(V), dtype=np.int64).reshape(-1, 3)
    raise MeshReadError(
        f"{path}: neither a binary STL (size does not match the triangle count in its header) "
        "nor an ASCII STL (no 'solid ... facet' text)"
    )


def parse_off(text: str, *, source: str = "<string>"):
    """Parse OFF text (``OFF`` header optional, ``#`` comments, polygons fan-triangulated).

    Parameters
    ----------
    text : str
    source : str
        The file, named in every error with its line.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array

    Raises
    ------
    MeshReadError
    """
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
        polygons = [np.array(ln[1 : 1 + int(ln[0])], dtype=np.int64) for ln in body[n_v : n_v + n_f]]
    except (IndexError, ValueError, OverflowError) as exc:
        raise MeshReadError(f"{source}: not a valid OFF file ({exc})") from None
    if V.shape != (n_v, 3) or len(polygons) != n_f:
        raise MeshReadError(
            f"{source}: OFF header announces {n_v} vertices and {n_f} faces, "
            f"the file holds {len(V)} and {len(polygons)}"
        )
    index = np.concatenate([np.append(p, -1) for p in polygons]) if polygons else np.zeros(0, np.int64)
    return V, polygons_to_triangles(index, n_v, source)


def parse_obj(text: str, *, source: str = "<string>"):
    """Parse Wavefront OBJ: ``v`` lines and ``f`` polygons (fan-triangulated).

    A corner ``i``, ``i/t``, ``i//n`` or ``i/t/n`` is its position index only (1-based, negative
    counted back from the last ``v``), so a closed surface stays closed (VTK's reader splits every
    vertex whose texture or normal index differs). Other statements (``vt``, ``vn``, ``g``,
    ``usemtl``, ...) are skipped.

    Parameters
    ----------
    text : str
    source : str
        The file, named in every error with its line.

    Returns
    -------
    V : (n, 3) float64 array
    F : (m, 3) int64 array

    Raises
    ------
    MeshReadError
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
                    raise MeshReadError(
                        f"{source}: line {number}: vertex index {i} is out of range "
                        f"(the file has {len(points)} vertices before this line)"
                    )
                index.append(j)
            index.append(-1)
    V = np.array(points, dtype=np.float64).reshape(-1, 3)
    return V, polygons_to_triangles(np.array(index, dtype=np.int64), len(V), source)
