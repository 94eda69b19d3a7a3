"""Stanford PLY, read by our own code: VTK's reader crashes the interpreter on a truncated
binary file. ASCII and binary (either byte order); the ``vertex`` element's ``x y z`` and
the ``face`` element's vertex index list; other elements and properties are skipped.
"""

from __future__ import annotations

import numpy as np

from ..errors import MeshReadError
from .vrml import polygons_to_triangles

_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


def parse_ply(data: bytes, *, source: str = "<bytes>"):
    """``(V, F)`` of a PLY file's bytes; every defect a :class:`MeshReadError` naming ``source``."""
    try:
        with np.errstate(all="ignore"):  # damaged numbers are refused below, not warned about
            return _parse(data, source)
    except MeshReadError:
        raise
    except (ValueError, KeyError, IndexError, OverflowError, TypeError) as exc:  # e.g. a property twice
        raise MeshReadError(f"{source}: corrupt PLY file ({type(exc).__name__}: {exc})") from None


def _parse(data: bytes, source: str):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise MeshReadError(f"{source}: not a PLY file (no 'ply' ... 'end_header' header)")
    body_start = data.find(b"\n", end) + 1 or len(data)
    order, elements = _header(data[:end].decode("latin-1"), source)
    if order is None:
        values = _ascii(data[body_start:], elements, source)
    else:
        values = _binary(data, body_start, order, elements, source)
    vertex = values.get("vertex")
    if vertex is None or not all(c in vertex for c in "xyz"):
        raise MeshReadError(f"{source}: PLY without a 'vertex' element with x, y, z")
    V = np.stack([np.asarray(vertex[c], dtype=np.float64) for c in "xyz"], axis=1)
    faces = values.get("face", {})
    lists = [faces[name] for name in ("vertex_indices", "vertex_index") if name in faces]
    if not lists:
        raise MeshReadError(f"{source}: PLY without faces (no 'face' element with vertex_indices)")
    polygons = lists[0]
    kinds = {name: item for element, _, props in elements if element == "face" for name, _, item in props}
    if (kinds.get("vertex_indices") or kinds.get("vertex_index") or "i4")[0] not in "iu":
        raise MeshReadError(f"{source}: PLY face indices stored as floating-point numbers")
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2:  # equal lengths: no Python loop
        index = np.hstack([polygons.astype(np.int64), np.full((len(polygons), 1), -1)]).ravel()
    else:
        index = (
            np.concatenate([np.append(np.asarray(p, dtype=np.int64), -1) for p in polygons])
            if len(polygons)
            else np.zeros(0, np.int64)
        )
    return V, polygons_to_triangles(index, len(V), source)


def _header(text: str, source: str):
    lines = [ln.split() for ln in text.splitlines()[1:] if ln.strip()]
    order: str | None = "missing"
    elements: list = []
    for fields in lines:
        key = fields[0]
        try:
            if key == "format":
                order = _FORMATS[fields[1]]
            elif key == "element":
                elements.append((fields[1], int(fields[2]), []))
                if elements[-1][1] < 0:
                    raise ValueError("a negative count")
            elif key == "property":
                if fields[1] == "list":
                    elements[-1][2].append((fields[4], _TYPES[fields[2]], _TYPES[fields[3]]))
                else:
                    elements[-1][2].append((fields[2], _TYPES[fields[1]], None))
            elif key not in ("comment", "obj_info"):
                raise ValueError(f"unknown header line {' '.join(fields)!r}")
        except (IndexError, KeyError, ValueError) as exc:
            raise MeshReadError(f"{source}: PLY header line {' '.join(fields)!r} is malformed ({exc})") from None
    if order == "missing":
        raise MeshReadError(f"{source}: PLY header without a 'format' line")
    return order, elements


def _ascii(body: bytes, elements, source: str) -> dict:
    tokens = body.split()
    at, out = 0, {}
    for name, count, props in elements:
        columns: dict = {p: [] for p, _, _ in props}
        try:
            if all(item is None for _, _, item in props):  # scalar properties only: one block
                block = np.array(tokens[at : at + count * len(props)], dtype=np.float64)
                if block.size != count * len(props):
                    raise IndexError
                block = block.reshape(count, len(props))
                columns = {p: block[:, j] for j, (p, _, _) in enumerate(props)}
                at += count * len(props)
            else:
                for _ in range(count):
                    for p, _, item in props:
                        if item is None:
                            columns[p].append(float(tokens[at]))
                            at += 1
                        else:
                            n = int(tokens[at])
                            columns[p].append(np.array([int(t) for t in tokens[at + 1 : at + 1 + n]], np.int64))
                            if len(columns[p][-1]) != n:
                                raise IndexError
                            at += 1 + n
        except IndexError:
            raise MeshReadError(
                f"{source}: PLY header announces {count} {name} elements; the file ends before them: truncated?"
            ) from None
        except (ValueError, OverflowError) as exc:
            raise MeshReadError(f"{source}: PLY {name} data is not numbers ({exc})") from None
        out[name] = columns
    return out


def _binary(data: bytes, at: int, order: str, elements, source: str) -> dict:
    out = {}
    for name, count, props in elements:
        if all(item is None for _, _, item in props):
            record = np.dtype([(p, order + t) for p, t, _ in props])
            if len(data) - at < count * record.itemsize:
                raise MeshReadError(
                    f"{source}: PLY header announces {count} {name} elements "
                    f"({count * record.itemsize} bytes); the file holds "
                    f"{max(len(data) - at, 0)}: truncated?"
                )
            block = np.frombuffer(data, dtype=record, count=count, offset=at)
            out[name] = {p: block[p] for p, _, _ in props}
            at += count * record.itemsize
        else:
            out[name], at = _binary_lists(data, at, order, name, count, props, source)
    return out


def _binary_lists(data, at, order, name, count, props, source):
    """An element with list properties: each record sized by its own counts."""
    if len(props) == 1 and count and len(data) - at >= np.dtype(order + props[0][1]).itemsize:
        p, t, item = props[0]  # the usual face element: try "every list as long as the first"
        first = int(np.frombuffer(data, dtype=order + t, count=1, offset=at)[0])
        record = np.dtype([("n", order + t), ("v", order + item, (max(first, 0),))])
        if first > 0 and len(data) - at >= count * record.itemsize:
            block = np.frombuffer(data, dtype=record, count=count, offset=at)
            if np.all(block["n"] == first):
                return {p: block["v"]}, at + count * record.itemsize
    columns = {p: [] for p, _, _ in props}
    try:
        for _ in range(count):
            for p, t, item in props:
                kind = np.dtype(order + t)
                value = np.frombuffer(data, dtype=kind, count=1, offset=at)[0]
                at += kind.itemsize
                if item is None:
                    columns[p].append(value)
                    continue
                entry = np.dtype(order + item)
                if value < 0:
                    raise ValueError(f"a list of {value} entries")
                columns[p].append(np.frombuffer(data, dtype=entry, count=int(value), offset=at))
                at += int(value) * entry.itemsize
    except ValueError as exc:  # numpy: the buffer is smaller than requested
        raise MeshReadError(f"{source}: PLY {name} data ends early or is corrupt ({exc}): truncated?") from None
    return columns, at
