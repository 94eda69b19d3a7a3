"""Legacy VTK ``POLYDATA`` files, read by our own code: VTK's reader crashes the interpreter
on a truncated or damaged binary file, and reads a truncated ASCII one without an error.

ASCII and BINARY (big-endian), the cell layout of versions <= 4 (``POLYGONS n size`` then
``count id id ...``) and of 5.x (``OFFSETS`` and ``CONNECTIVITY`` arrays). ``POLYGONS`` and
``TRIANGLE_STRIPS`` make the surface; vertices, lines and point or cell data are skipped.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import MeshReadError
from .vrml import polygons_to_triangles, strips_to_triangles

_TYPES = {
    b"bit": None,
    b"unsigned_char": "u1",
    b"char": "i1",
    b"unsigned_short": "u2",
    b"short": "i2",
    b"unsigned_int": "u4",
    b"int": "i4",
    b"unsigned_long": "u8",
    b"long": "i8",
    b"float": "f4",
    b"double": "f8",
    b"vtktypeint64": "i8",
    b"vtktypeint32": "i4",
    b"vtkidtype": "i4",
}  # VTK writes and reads vtkIdType as 32-bit int in legacy files
_CELLS = (b"VERTICES", b"LINES", b"POLYGONS", b"TRIANGLE_STRIPS")
_STOP = (b"POINT_DATA", b"CELL_DATA", b"FIELD")


def is_polydata(data: bytes) -> bool:
    """Whether a legacy VTK file declares ``DATASET POLYDATA`` (else VTK reads it)."""
    return re.search(rb"^DATASET\s+POLYDATA\b", data[:1024], flags=re.MULTILINE | re.IGNORECASE) is not None


def parse_vtk_legacy(data: bytes, *, source: str = "<bytes>"):
    """``(V, F)`` of a legacy VTK POLYDATA file's bytes; every defect a :class:`MeshReadError`."""
    try:
        return _parse(data, source)
    except MeshReadError:
        raise
    except (ValueError, IndexError, OverflowError) as exc:  # what damaged bytes raise on the way
        raise MeshReadError(f"{source}: corrupt legacy VTK file ({type(exc).__name__}: {exc})") from None


def _parse(data: bytes, source: str):
    lines = data.split(b"\n", 4)
    if len(lines) < 5 or not lines[0].startswith(b"# vtk DataFile"):
        raise MeshReadError(f"{source}: not a legacy VTK file (no '# vtk DataFile' header)")
    encoding = lines[2].strip().upper()
    if encoding not in (b"ASCII", b"BINARY"):
        raise MeshReadError(f"{source}: legacy VTK line 3 must say ASCII or BINARY, not {encoding[:20]!r}")
    start = len(b"\n".join(lines[:3])) + 1
    reader = _Reader(data, start, encoding == b"BINARY", source)
    points, cells, section = None, {}, ""
    while True:
        word = reader.word()
        if word is not None and word.upper() == b"FIELD" and points is None:  # the data set's field data first
            at = data.find(b"\nPOINTS ", reader.at)  # (e.g. 3D Slicer's SPACE): metadata, skipped whole
            if at < 0:
                break
            reader.at = at
            continue
        if word is None or word.upper() in _STOP:
            break
        word = word.upper()
        if word == b"DATASET":
            reader.word()
        elif word == b"POINTS":
            n, kind = reader.count("POINTS"), reader.kind()
            points = reader.values(3 * n, kind, "POINTS").reshape(n, 3).astype(np.float64)
            section = f"POINTS {n}"
        elif word in _CELLS:
            cells[word] = reader.cells(word.decode())
            section = word.decode()
        elif word == b"METADATA":
            reader.skip_metadata()
        elif section:  # after a section's values: most often its count is wrong, and this is data
            what = repr(word.decode()) if re.fullmatch(rb"[A-Z_][A-Z0-9_]{0,29}", word) else "data"
            raise MeshReadError(
                f"{source}: legacy VTK: after the values of {section} its header announces comes {what}, not a "
                "POLYDATA keyword (the count is wrong, or the file is damaged)"
            )
        else:
            raise MeshReadError(f"{source}: legacy VTK keyword {word[:30].decode('latin-1')!r} is not part of POLYDATA")
    if points is None:
        raise MeshReadError(f"{source}: legacy VTK without POINTS")
    polys, strips = cells.get(b"POLYGONS"), cells.get(b"TRIANGLE_STRIPS")
    F = [polygons_to_triangles(polys, len(points), source)] if polys is not None else []
    F += [strips_to_triangles(strips, len(points), source)] if strips is not None else []
    if not F:
        raise MeshReadError(f"{source}: the file holds no polygons (only points or lines)")
    return points, np.vstack(F)


_SECTION_PARTS = (b"METADATA", b"OFFSETS", b"CONNECTIVITY")


class _Reader:
    """A cursor over the body: keywords are text; numbers text (ASCII) or big-endian binary."""

    def __init__(self, data: bytes, at: int, binary: bool, source: str):
        self.data, self.at, self.binary, self.source = data, at, binary, source

    def word(self):
        match = re.compile(rb"\s*(\S+)").match(self.data, self.at)
        if not match:
            return None
        self.at = match.end()
        return match.group(1)

    def count(self, what: str) -> int:
        word = self.word()
        try:
            n = int(word)
        except (TypeError, ValueError):
            raise MeshReadError(f"{self.source}: legacy VTK {what} without a count") from None
        if n < 0:
            raise MeshReadError(f"{self.source}: legacy VTK {what} with a negative count")
        return n

    def kind(self) -> str:
        word = self.word() or b""
        kind = _TYPES.get(word.lower())
        if kind is None:
            raise MeshReadError(f"{self.source}: legacy VTK data type {word[:20]!r} is not supported")
        return kind

    def values(self, n: int, kind: str, what: str) -> np.ndarray:
        if self.binary:
            self.at = self.data.index(b"\n", self.at) + 1 if b"\n" in self.data[self.at : self.at + 64] else self.at
            size = n * np.dtype(kind).itemsize
            if len(self.data) - self.at < size:
                raise MeshReadError(
                    f"{self.source}: legacy VTK {what} announces {n} values "
                    f"({size} bytes); the file holds {len(self.data) - self.at}: truncated?"
                )
            out = np.frombuffer(self.data, dtype=">" + kind, count=n, offset=self.at)
            self.at += size
            return out
        words: list = []
        for _ in range(n):
            word = self.word()
            if word is None:
                raise MeshReadError(
                    f"{self.source}: legacy VTK {what} announces {n} values; the file "
                    f"ends after {len(words)}: truncated?"
                )
            words.append(word)
        try:
            return np.array(words, dtype=np.float64 if kind[0] == "f" else np.int64)
        except (ValueError, OverflowError):
            keyword = next((w for w in words if w.upper() in _CELLS + _STOP + _SECTION_PARTS), None)
            if keyword is not None:  # the count is larger than what follows it
                raise MeshReadError(
                    f"{self.source}: legacy VTK {what} announces {n} values, but "
                    f"{keyword.decode()} comes after {words.index(keyword)}: a wrong count "
                    "or a damaged file"
                ) from None
            raise MeshReadError(f"{self.source}: legacy VTK {what} holds something that is not a number") from None

    def cells(self, what: str) -> np.ndarray:
        """A cell section as one ``-1``-terminated index array."""
        a, b = self.count(what), self.count(what)
        mark = self.at
        if (self.word() or b"").upper() == b"OFFSETS":  # version 5: offsets, then connectivity
            offsets = self.values(a, self.kind(), f"{what} OFFSETS").astype(np.int64)
            if (self.word() or b"").upper() != b"CONNECTIVITY":
                raise MeshReadError(
                    f"{self.source}: legacy VTK {what}: CONNECTIVITY does not follow the {a} OFFSETS its header "
                    "announces (the count is wrong, or the file is damaged)"
                )
            ids = self.values(b, self.kind(), f"{what} CONNECTIVITY").astype(np.int64)
            if a == 0 or offsets[0] != 0 or offsets[-1] != b or np.any(np.diff(offsets) < 0):
                raise MeshReadError(f"{self.source}: legacy VTK {what} OFFSETS do not fit its CONNECTIVITY")
            sizes = np.diff(offsets)
        else:  # versions <= 4: a cells, b integers (count, ids, count, ids, ...)
            self.at = mark
            flat = self.values(b, "i4", what).astype(np.int64)
            if b == 4 * a and np.all(flat[0::4] == 3):  # all triangles: no loop
                return np.column_stack([flat.reshape(a, 4)[:, 1:], np.full(a, -1)]).ravel()
            counts, at = [], 0
            for _ in range(a):
                if at >= b or flat[at] < 0 or at + 1 + flat[at] > b:
                    raise MeshReadError(f"{self.source}: legacy VTK {what} cell sizes do not add up to {b}")
                counts.append(int(flat[at]))
                at += 1 + flat[at]
            sizes = np.array(counts, dtype=np.int64)
            keep = np.ones(b, dtype=bool)
            keep[np.cumsum(np.r_[0, sizes[:-1] + 1]) if a else []] = False
            ids = flat[keep]
        ends = np.cumsum(sizes)
        return np.insert(ids, ends, -1) if len(ids) else np.zeros(0, np.int64)

    def skip_metadata(self) -> None:
        """Version 5 writes ``METADATA`` blocks after arrays; they end at a blank line."""
        end = self.data.find(b"\n\n", self.at)
        self.at = len(self.data) if end < 0 else end + 2
