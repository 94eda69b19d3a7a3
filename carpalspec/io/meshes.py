"""Reading and writing meshes: the format table, :func:`load_mesh`, :func:`save_mesh`.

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

import logging
import os
import re
import struct
import tempfile
from pathlib import Path

from .._files import _utf8, atomic_write, read_regular, save_polydata
from ..errors import MeshReadError
from ..mesh import Mesh, as_mesh, to_polydata
from ._vtk import _read_with_pyvista
from .ply import parse_ply
from .text_formats import _decode, _parse_stl, merge_identical_vertices, parse_obj, parse_off
from .vrml import format_iv, parse_scene
from .vtk_legacy import is_polydata, parse_vtk_legacy
from .vtp import parse_vtp

log = logging.getLogger(__name__)


PYVISTA_FORMATS = (".vtk", ".vtp")


SCENE_FORMATS = (".iv", ".wrl", ".vrml")  # Open Inventor, VRML 1.0 and 2.0: the header decides


FORMATS = (".stl", ".off", ".obj", ".ply") + SCENE_FORMATS + PYVISTA_FORMATS


def mesh_file_bytes(path) -> bytes:
    """The bytes of a mesh file, which must be a regular file (a FIFO or a device would block or never end).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    bytes

    Raises
    ------
    MeshReadError
        Saying what the path is instead of a regular file, or why it cannot be read.
    """
    path = Path(path)
    if not os.path.lexists(path):
        if path.suffix.lower() not in FORMATS:
            raise MeshReadError(f"{path}: unknown mesh format {path.suffix!r} (supported: {', '.join(FORMATS)})")
        raise MeshReadError(f"{path}: no such file")
    if path.is_symlink() and not path.exists():  # a loop, or a target that is gone
        raise MeshReadError(f"{path}: a symbolic link that leads to no file (a loop, or its target is gone)")
    try:
        return read_regular(path, what="mesh")
    except OSError as exc:  # permission denied, an I/O error, a folder or a FIFO of that name
        raise MeshReadError(f"{path}: cannot be read ({exc.strerror or exc})") from None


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
    data = mesh_file_bytes(path) if content is None else content
    if not data.strip():
        raise MeshReadError(f"{path}: the file is empty")
    kind = sniff_format(data) or suffix
    space = ""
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
        V, F, space = parse_vtp(data, source=str(path))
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
    return Mesh(V, F, label, space if kind == ".vtp" else header_space(data))


# 3D Slicer's tag of a mesh file's frame: in legacy VTK's title line, a PLY or OBJ comment, the STL header.
_SPACE_TAG = re.compile(rb"SPACE=(RAS|LPS)\b")


def header_space(data: bytes) -> str:
    """The frame a mesh file's header names (``"RAS"``, ``"LPS"``) as 3D Slicer tags it (``SPACE=...``;
    a ``.vtp`` has field data instead, read by its parser), else ``""``."""
    match = _SPACE_TAG.search(data[:1024])  # the header, where the tag is written
    return match[1].decode() if match else ""


def save_mesh(path, mesh) -> None:
    """Write a mesh, atomically: its format from the suffix (``.iv`` by the own writer, others through pyvista).

    Parameters
    ----------
    path : str or Path
        ``.vtp``, ``.vtk``, ``.ply``, ``.stl``, ``.obj`` or ``.iv``. The mesh's frame
        (``Mesh.space``) is written as 3D Slicer writes it.
    mesh : Mesh, pyvista.PolyData or (V, F)
        Anything :func:`carpalspec.mesh.as_mesh` takes.

    Raises
    ------
    OutputError
        When the file could not be written whole (``path`` keeps what it held).
    """
    mesh = as_mesh(mesh)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".iv":
        text = format_iv(mesh.vertices, mesh.faces)
        if mesh.space:  # a comment after the header line, as Slicer tags its other formats
            head, rest = text.split("\n", 1)
            text = f"{head}\n# SPACE={mesh.space}\n{rest}"
        with atomic_write(path) as handle:
            handle.write(text)
        return
    if suffix not in (".stl", ".obj", ".ply") + PYVISTA_FORMATS:
        raise ValueError(f"{path}: cannot write format {path.suffix!r}")
    save_polydata(to_polydata(mesh), path)


def sniff_format(data: bytes) -> str | None:
    """The format a file's first bytes declare, as a suffix.

    Formats with a signature are read by it, whatever the file is called: an ``.iv`` file that is
    VRML 1.0, a ``.wrl`` that is Open Inventor, a ``.stl`` that is a PLY. OBJ has none and is known
    by its suffix only.

    Parameters
    ----------
    data : bytes
        The file's content (its first kilobytes are enough).

    Returns
    -------
    str or None
        E.g. ``".ply"``; None when the bytes declare no format.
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


def find_mesh_files(paths) -> list[Path]:
    """Expand folders to the mesh files inside them (recursively, sorted); keep files as given.

    Parameters
    ----------
    paths : iterable of str or Path
        Files and folders.

    Returns
    -------
    list of Path
    """
    found = []
    for p in map(Path, paths):
        if p.is_dir():
            found += sorted(f for f in p.rglob("*") if f.is_file() and f.suffix.lower() in FORMATS)
        else:
            found.append(p)
    return found
