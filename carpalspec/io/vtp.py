"""VTK XML PolyData (``.vtp``), read by our own code: VTK's reader aborts the interpreter on a
damaged file (a negative ``NumberOfPoints`` is enough).

Data arrays in every layout VTK, pyvista, ParaView and 3D Slicer write: ``ascii``,
``binary`` (base64, inline) and ``appended`` (raw or base64), uncompressed or compressed
with zlib or LZMA, headers of ``UInt32`` or ``UInt64``, either byte order. ``Polys`` and
``Strips`` make the surface; every piece is read; point and cell data are skipped.
"""

from __future__ import annotations

import base64
import binascii
import lzma
import zlib
from xml.etree import ElementTree

import numpy as np

from .._files import inflate
from ..errors import MeshReadError
from ..mesh import FRAMES
from .vrml import polygons_to_triangles, strips_to_triangles

_TYPES = {
    "Int8": "i1",
    "UInt8": "u1",
    "Int16": "i2",
    "UInt16": "u2",
    "Int32": "i4",
    "UInt32": "u4",
    "Int64": "i8",
    "UInt64": "u8",
    "Float32": "f4",
    "Float64": "f8",
}
_DECOMPRESS = {"vtkZLibDataCompressor": "zlib", "vtkLZMADataCompressor": "lzma"}  # codecs of _files.inflate
# What damaged bytes raise on the way through the XML, base64 and the codecs.
_DAMAGED = (ValueError, KeyError, IndexError, OverflowError, TypeError, binascii.Error, zlib.error, lzma.LZMAError,
            ElementTree.ParseError)  # fmt: skip


def parse_vtp(data: bytes, *, source: str = "<bytes>"):
    """``(V, F, space)`` of a ``.vtp`` file's bytes, ``space`` the frame its field data names (see
    :func:`_space`); every defect a :class:`MeshReadError` naming ``source``."""
    try:
        return _parse(data, source)
    except MeshReadError:
        raise
    except _DAMAGED as exc:  # what damaged bytes raise on the way
        raise MeshReadError(f"{source}: truncated or corrupt .vtp file ({type(exc).__name__}: {exc})") from None


def _space(root, layout) -> str:
    """The frame a ``.vtp`` names in its ``SPACE`` field data, as 3D Slicer writes and reads it:
    ``"RAS"``, ``"LPS"``, or ``""`` (none, or one that cannot be read: the frame is a label, and a
    damaged one costs only itself, not the mesh)."""
    element = root.find("PolyData/FieldData/Array[@Name='SPACE']")
    if element is None or element.get("type") != "String":
        return ""
    layout.limit = 64  # "RAS" and a terminating NUL: a few bytes, never more inflated
    try:
        text = layout.payload(element, "SPACE")
    except _DAMAGED:
        return ""
    value = text.split(b"\0")[0].decode("latin-1").strip().upper()
    return value if value in FRAMES else ""


def _root(data: bytes, source: str):
    """``(the XML root, the array layout)`` of a .vtp's bytes."""
    appended, xml = None, data
    tag = data.find(b"<AppendedData")
    if tag >= 0:  # raw bytes follow '_': not XML, so cut them off before parsing
        start = data.index(b"_", data.index(b">", tag)) + 1
        end = data.rfind(b"</AppendedData>")
        encoding = b'encoding="raw"' in data[tag:start]
        appended = (data[start : end if end > start else len(data)], encoding)
        xml = data[:tag] + b"</VTKFile>"
    root = ElementTree.fromstring(xml)
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise MeshReadError(f'{source}: not a VTK PolyData file (<VTKFile type="PolyData"> missing)')
    return root, _Layout(root, appended, source)


def _parse(data: bytes, source: str):
    root, layout = _root(data, source)
    pieces = root.findall("PolyData/Piece")
    if not pieces:
        raise MeshReadError(f"{source}: .vtp without a Piece")
    points, triangles, offset = [], [], 0
    for piece in pieces:
        n = _count(piece, "NumberOfPoints", source)
        if n == 0:  # an empty piece (pyvista writes one for an empty PolyData)
            continue
        P = layout.array(piece.find("Points/DataArray"), 3 * n, "Points").reshape(n, 3)
        for kind, convert in (("Polys", polygons_to_triangles), ("Strips", strips_to_triangles)):
            m = _count(piece, f"NumberOf{kind}", source)
            if m:
                index = _cells(layout, piece.find(kind), m, kind, source)
                triangles.append(convert(index, n, source) + offset)
        points.append(P.astype(np.float64))
        offset += n
    if not points:
        raise MeshReadError(f"{source}: no triangles could be read (the file holds no points)")
    if not triangles:
        raise MeshReadError(f"{source}: the file holds no polygons (only points or lines)")
    return np.vstack(points), np.vstack(triangles), _space(root, layout)


def _count(piece, name: str, source: str) -> int:
    n = int(piece.get(name, "0"))
    if n < 0:
        raise MeshReadError(f'{source}: {name}="{n}" is negative')
    return n


def _cells(layout, element, m: int, kind: str, source: str) -> np.ndarray:
    """A cell section (``connectivity`` and end ``offsets``) as one ``-1``-terminated index."""
    if element is None:
        raise MeshReadError(f'{source}: NumberOf{kind}="{m}" but no <{kind}> element')
    arrays = {a.get("Name"): a for a in element.findall("DataArray")}
    if "connectivity" not in arrays or "offsets" not in arrays:
        raise MeshReadError(f"{source}: <{kind}> needs DataArrays 'connectivity' and 'offsets'")
    ends = layout.array(arrays["offsets"], m, f"{kind} offsets").astype(np.int64)
    total = int(ends[-1]) if m else 0
    ids = layout.array(arrays["connectivity"], total, f"{kind} connectivity").astype(np.int64)
    sizes = np.diff(np.r_[0, ends])
    if np.any(sizes < 0):
        raise MeshReadError(f"{source}: <{kind}> offsets decrease")
    return np.insert(ids, ends, -1)


class _Layout:
    """How the file stores its arrays: byte order, header size, compressor, appended block."""

    def __init__(self, root, appended, source: str):
        self.order = "<" if root.get("byte_order", "LittleEndian") == "LittleEndian" else ">"
        self.header = self.order + {"UInt32": "u4", "UInt64": "u8"}[root.get("header_type", "UInt32")]
        compressor = root.get("compressor")
        if compressor and compressor not in _DECOMPRESS:
            raise MeshReadError(f"{source}: compressor {compressor} is not supported (zlib and LZMA are)")
        self.decompress = _DECOMPRESS.get(compressor)
        self.appended, self.source = appended, source
        self.limit = 0  # bytes the array being read needs (set by array())

    def array(self, element, count: int, what: str) -> np.ndarray:
        if element is None:
            raise MeshReadError(f"{self.source}: no DataArray for {what}")
        kind = self.order + _TYPES[element.get("type")]
        self.limit = count * np.dtype(kind).itemsize  # what the array needs: no block inflates past it
        if element.get("format", "ascii") == "ascii":
            values = np.array((element.text or "").split(), dtype=np.float64 if "f" in kind else np.int64)
        else:
            values = np.frombuffer(self.payload(element, what), dtype=kind)
        if values.size < count:
            raise MeshReadError(
                f"{self.source}: {what} holds {values.size} values where {count} are announced: truncated?"
            )
        return values[:count]

    def payload(self, element, what: str) -> bytes:
        """The bytes of an array (at most ``self.limit`` inflated); ASCII: its values as bytes."""
        form = element.get("format", "ascii")
        if form == "ascii":
            return bytes(int(v) & 0xFF for v in (element.text or "").split()[: self.limit])
        if form == "binary":
            return self._binary((element.text or "").strip().encode())
        if form != "appended":
            raise MeshReadError(f"{self.source}: DataArray format {form!r} is not known")
        if self.appended is None:
            raise MeshReadError(f"{self.source}: {what} is appended, but the file has no AppendedData")
        block, raw = self.appended
        offset = int(element.get("offset", "0"))
        return self._raw(block, offset) if raw else self._binary(block[offset:])

    def _sizes(self, data: bytes, at: int):
        """The block header at ``at``: ``(payload sizes, header bytes)``."""
        size = np.dtype(self.header).itemsize
        if self.decompress is None:
            (n,) = np.frombuffer(data, self.header, count=1, offset=at)
            return [int(n)], size
        nblocks, block, last = (int(x) for x in np.frombuffer(data, self.header, count=3, offset=at))
        compressed = np.frombuffer(data, self.header, count=nblocks, offset=at + 3 * size)
        return [int(c) for c in compressed], (3 + nblocks) * size, (block, last)

    def _raw(self, block: bytes, offset: int) -> bytes:
        info = self._sizes(block, offset)
        at = offset + info[1]
        return self._payload(block, at, info)

    def _binary(self, text: bytes) -> bytes:
        """One base64 array: uncompressed, header and data are encoded together; compressed,
        the header is encoded on its own, then the blocks. Only this array's characters are
        decoded (appended base64 arrays follow one another)."""
        text = b"".join(text.split())
        size = np.dtype(self.header).itemsize
        if self.decompress is None:
            (n,) = np.frombuffer(base64.b64decode(text[: 4 * -(-size // 3)]), self.header, count=1)
            if n > len(text):
                raise ValueError(f"an array of {n} bytes in {len(text)} characters")
            data = base64.b64decode(text[: 4 * -(-(size + int(n)) // 3)])
            return self._payload(data, size, ([int(n)],))
        first = base64.b64decode(text[: 4 * -(-3 * size // 3)])
        nblocks = int(np.frombuffer(first, self.header, count=1)[0])
        if nblocks > len(text):
            raise ValueError(f"{nblocks} compressed blocks in {len(text)} characters")
        head = 4 * -(-((3 + nblocks) * size) // 3)
        info = self._sizes(base64.b64decode(text[:head]), 0)
        if sum(info[0]) > len(text):
            raise ValueError(f"{sum(info[0])} compressed bytes in {len(text)} characters")
        return self._payload(base64.b64decode(text[head : head + 4 * -(-sum(info[0]) // 3)]), 0, info)

    def _payload(self, data: bytes, at: int, info) -> bytes:
        sizes = info[0]
        if at + sum(sizes) > len(data):
            raise MeshReadError(
                f"{self.source}: a data block announces {sum(sizes)} bytes; the file holds {len(data) - at}: truncated?"
            )
        if self.decompress is None:
            return data[at : at + sizes[0]]
        out, have = [], 0
        for size in sizes:
            if have >= self.limit:  # every byte the array needs is there
                break
            block, _ = inflate(data[at : at + size], self.decompress, self.limit - have)
            out.append(block)
            have += len(block)
            at += size
        return b"".join(out)
