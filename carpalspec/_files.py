"""The one guarded layer for files written: atomic writes (a temporary beside the target, renamed
only on success and after a check), confinement to the output folders, CSV tables, safe names.

Every file carpalspec writes goes through :func:`atomic_path` or :func:`atomic_write`, every file it
removes through :func:`remove`. Inside :func:`writing_into` (a study, a command), every target must
lie inside one of the given folders, with no symbolic link between the folder and the file: a link
in an output folder is never followed, for a write, a lock or a removal. Names that come from the
data become file names through :func:`safe_name`, and through one :class:`RunNames` per run where
they may collide.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import errno
import os
import re
import stat
import tempfile
import threading
from pathlib import Path

from ._repr import summarised
from .errors import OutputError

_UMASK_LOCK = threading.Lock()


def _file_mode() -> int:
    """``0o666`` less the process's umask: what ``open()`` would have created."""
    with _UMASK_LOCK:  # reading the umask means setting it: one thread at a time
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


@summarised
@dataclasses.dataclass(frozen=True)
class Confinement:
    """Where a block may write (:func:`writing_into`), and whether what it writes derives from
    synthetic data."""

    folders: tuple[Path, ...] = ()
    tables: tuple[Path, ...] = ()  # output files named by the user: each with its companions
    synthetic: bool = False


_ROOTS: contextvars.ContextVar[Confinement | None] = contextvars.ContextVar("carpalspec_output_roots", default=None)


@contextlib.contextmanager
def writing_into(*folders, tables=(), synthetic: bool | None = None):
    """Confine every write and removal in this block to ``folders`` (and below them, through no link)
    and to the output files ``tables`` with their companions (``gps.csv``: ``gps.json``,
    ``gps_failures.csv``).

    ``synthetic``: what the block writes derives from synthetic data, and every table
    (:func:`write_table`, :func:`write_csv`: a ``synthetic`` column), figure and mesh written through
    this layer carries the mark; None keeps the enclosing block's.
    """
    outer = _ROOTS.get()
    mark = (outer.synthetic if outer else False) if synthetic is None else bool(synthetic)
    folders, tables = (tuple(Path(os.path.abspath(p)) for p in paths) for paths in (folders, tables))
    with confined_as(Confinement(folders, tables, mark)):
        yield


def current_confinement() -> Confinement | None:
    """The enclosing block's confinement (None: anywhere), for a worker's task (:func:`confined_as`)."""
    return _ROOTS.get()


@contextlib.contextmanager
def confined_as(confinement: Confinement | None):
    """A block confined as :func:`current_confinement` was where it was taken (a worker's task)."""
    token = _ROOTS.set(confinement)
    try:
        yield
    finally:
        _ROOTS.reset(token)


def synthetic_output() -> bool:
    """Whether the enclosing :func:`writing_into` block writes results of synthetic data."""
    confinement = _ROOTS.get()
    return bool(confinement and confinement.synthetic)


@contextlib.contextmanager
def marked_synthetic(synthetic: bool = True):
    """Within the enclosing block's confinement, mark what is written as derived from synthetic data
    (once a run has read synthetic input, nothing it writes can shed the mark: False changes nothing)."""
    outer = _ROOTS.get() or Confinement()
    with confined_as(dataclasses.replace(outer, synthetic=outer.synthetic or bool(synthetic))):
        yield


SYNTHETIC_COLUMN = "synthetic"  # True on every row of a table derived from synthetic data


_MESH_MARKS = {".vtp": b'Name="synthetic"', **dict.fromkeys((".ply", ".stl", ".vtk", ".obj"), b"SYNTHETIC")}
_TABLE_LIMIT = 256 << 20  # a table read to find the mark: a GPS table of 100,000 meshes is ~100 MB


def carries_synthetic_mark(path) -> bool:
    """Whether a file says that it derives from synthetic data, as carpalspec marks what it writes: a
    table with ``synthetic`` true on a row, a mesh with the ``synthetic`` field data (``.vtp``) or
    ``SYNTHETIC`` in its header. A file that cannot be read carries none (its reader says why)."""
    import csv
    import io

    path = Path(path)
    suffix = path.suffix.lower()
    try:
        if suffix in _MESH_MARKS:
            with open(regular(path), "rb") as handle:
                return _MESH_MARKS[suffix] in handle.read(4096)  # the header, or the field data before the points
        if suffix == ".csv" and os.stat(regular(path)).st_size <= _TABLE_LIMIT:
            text = read_regular(path).decode("utf-8-sig", errors="replace")
            rows = csv.DictReader(io.StringIO(text, newline=""))
            names = [n for n in rows.fieldnames or [] if n and n.strip().lower() == SYNTHETIC_COLUMN]
            return bool(names) and any(truthy(row.get(names[0], "")) for row in rows)
    except (OSError, csv.Error):
        return False
    return False


def synthetic_inputs(paths) -> bool:
    """Whether any file given, or any mesh inside a folder given (what a command reads of a folder),
    carries the synthetic mark."""
    for path in map(Path, paths):
        if path.is_dir():
            if any(carries_synthetic_mark(p) for p in path.rglob("*") if p.suffix.lower() in _MESH_MARKS):
                return True
        elif carries_synthetic_mark(path):
            return True
    return False


def truthy(value) -> bool:
    """A table cell's yes (``True``, ``true``, ``yes``, ``1``), as carpalspec and spreadsheets write it."""
    return str(value).strip().lower() in ("true", "yes", "1", "1.0")


def _companion(name: str, table: Path) -> bool:
    """``name`` is the output file ``table`` or one written beside it under its stem."""
    return name == table.name or name.startswith((table.stem + "_", table.stem + "."))


def guarded(path) -> Path:
    """``path``, after the checks every write and removal passes: not a link itself, and inside the
    block's output folders (:func:`writing_into`) with no link on the way down from the folder. An
    output folder the user named may itself be a link (theirs); a link below it is never followed.
    An :class:`~carpalspec.errors.OutputError` names the path and the problem."""
    path = Path(path)
    confinement = _ROOTS.get()
    absolute = Path(os.path.abspath(path))
    if confinement and absolute in confinement.folders:
        return path
    if path.is_symlink():
        raise OutputError(f"{path}: is a symbolic link; carpalspec does not write or remove through links")
    if not confinement or not (confinement.folders or confinement.tables):
        return path
    for root in confinement.folders:
        if root in absolute.parents:
            # Below the folder the user named (which may itself be a link they made: it is theirs).
            for part in reversed([a for a in absolute.parents if root in a.parents]):
                if part.is_symlink():
                    raise OutputError(f"{path}: {part} is a symbolic link inside the output folder; not followed")
            return path
    if any(absolute.parent == t.parent and _companion(absolute.name, t) for t in confinement.tables):
        return path
    allowed = [str(f) for f in confinement.folders] + [str(t) for t in confinement.tables]
    raise OutputError(f"{path}: outside the outputs this run was given ({', '.join(allowed)}); not written")


def _leads_to_output(absolute: Path, confinement: Confinement) -> bool:
    """``absolute`` is an output folder, the folder of an output table, or a folder on the way to one."""
    places = confinement.folders + tuple(t.parent for t in confinement.tables)
    return any(absolute == place or absolute in place.parents for place in places)


def make_folder(path) -> Path:
    """Make the folder ``path`` (and its missing parents) without following a link: each missing
    folder is made by itself, never through a link planted inside an output folder; a link or a
    file where a folder should be is an :class:`~carpalspec.errors.OutputError`. Inside a run's block
    (:func:`writing_into`) only folders inside its outputs, or on the way to them, are made."""
    path = Path(path)
    confinement = _ROOTS.get()
    absolute = Path(os.path.abspath(path))
    # Outside a run's block, or on the way to the outputs the user named, links are the user's own.
    theirs = confinement is None or _leads_to_output(absolute, confinement)
    if not theirs:
        guarded(path)
    missing, part = [], absolute
    while not os.path.lexists(part):
        missing.append(part)
        part = part.parent
    try:
        for folder in reversed(missing):
            with contextlib.suppress(FileExistsError):  # a concurrent run made it: checked below
                os.mkdir(folder)
        if not theirs:
            guarded(path)  # no link appeared on the way while the folders were made
        if not os.path.isdir(path):
            raise OSError(errno.ENOTDIR, "a file is where a folder should be", str(path))
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_os_reason(exc)}") from None
    return path


def remove(path, *, missing_ok: bool = True) -> None:
    """Remove a file that carpalspec wrote, through the same guard as a write. A link in its place is
    removed itself (unlinking a link leaves its target alone); a link on the way to it is refused."""
    path = Path(path)
    confinement = _ROOTS.get()
    if not (confinement and _leads_to_output(Path(os.path.abspath(path.parent)), confinement)):
        guarded(path.parent)  # (the folder of an output, or one on the way to it, is the user's own)
    with contextlib.suppress(*((FileNotFoundError,) if missing_ok else ())):
        (path if path.is_symlink() else guarded(path)).unlink()


def safe_name(text, *, limit: int = 80) -> str:
    """A name from the data (a group, a subject, a file's stem) as one file-name component: path
    separators, control characters and a leading dot replaced by ``_``, ``..`` impossible, at most
    ``limit`` characters. Letters of any script are kept."""
    name = re.sub(r"[/\\\x00-\x1f\x7f:*?\"<>|]", "_", str(text)).strip()
    name = re.sub(r"^\.+", lambda m: "_" * len(m.group(0)), name)[:limit]
    return name or "_"


class RunNames:
    """File names unique across a whole run, whatever their sources (an image's stem and a label, a
    mesh's stem and its format, a mesh and a volume): :meth:`claim` gives :func:`safe_name` of a text,
    made unique with ``-2``, ``-3``, ... against every name claimed before in the run and the
    ``reserved`` ones (case-insensitively, as some file systems compare names)."""

    def __init__(self, reserved=()):
        self._taken = {name.lower() for name in reserved}

    def claim(self, text, suffix: str = "") -> str:
        """A name for ``text`` (with ``suffix``, e.g. ``.vtp``) that no other in the run has."""
        base = safe_name(text)
        candidate, n = base, 1
        while (candidate + suffix).lower() in self._taken:
            n += 1
            candidate = f"{base}-{n}"
        self._taken.add((candidate + suffix).lower())
        return candidate + suffix


def unique_names(names) -> list[str]:
    """:func:`safe_name` of each, made unique with ``-2``, ``-3``, ... in order (:class:`RunNames`)."""
    run = RunNames()
    return [run.claim(name) for name in names]


@contextlib.contextmanager
def atomic_path(path, *, verify=None):
    """Yield a fresh temporary path beside ``path`` (same suffix, for writers that pick
    the format from it); move it over ``path`` only if the block succeeds.

    The file gets the permissions ``open()`` would give it (``mkstemp`` makes it
    private). A file-system failure (no permission, a full disk, a file where a
    folder should be) is an :class:`~carpalspec.errors.OutputError` naming ``path``;
    ``path`` then keeps what it held before. ``verify(tmp)``, when given, checks the written file
    before the rename (a writer that fails only through its log, as VTK's do): it raises
    :class:`~carpalspec.errors.OutputError` with the reason, and the old file stays.
    """
    path = guarded(path)
    make_folder(path.parent)
    try:
        # An ASCII prefix: VTK's writers take UTF-8 names only, and the name stays short.
        prefix = "." + re.sub(r"[^\w-]", "_", path.stem, flags=re.ASCII)[:40] + "."
        fd, tmp = tempfile.mkstemp(prefix=prefix, suffix=f".tmp{path.suffix}", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_os_reason(exc)}") from None
    try:
        yield Path(tmp)
        if verify is not None:
            verify(Path(tmp))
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


def readable(text: str, *, ascii: bool = False) -> str:
    """``text`` fit for a figure title or a VTK string: the bytes of a file name that is not
    UTF-8 (held as surrogate escapes) and control characters but the line break (no font has
    them) shown as ``\\xNN``; with ``ascii``, every other non-ASCII character too (VTK's string
    arrays take ASCII only)."""
    text = os.fsencode(text).decode("utf-8", "backslashreplace")
    text = re.sub(r"[\x00-\x09\x0b-\x1f\x7f-\x9f]", lambda m: f"\\x{ord(m[0]):02x}", text)
    return text.encode("ascii", "backslashreplace").decode("ascii") if ascii else text


def _utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:  # a file name that is not UTF-8, held as surrogate escapes
        return False
    return True


def write_csv(path, rows, columns=None) -> None:
    """Write a list of dicts as CSV, atomically (``columns`` defaults to the first row's keys).

    Inside a block writing synthetic results (:func:`writing_into`), every row gets
    ``synthetic = True``, whatever the caller's table holds."""
    import csv

    rows = list(rows)
    columns = list(columns if columns is not None else (rows[0].keys() if rows else []))
    if synthetic_output():
        columns += [] if SYNTHETIC_COLUMN in columns else [SYNTHETIC_COLUMN]
        rows = [{**row, SYNTHETIC_COLUMN: True} for row in rows]
    with atomic_write(path, newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def write_table(path, frame) -> None:
    """Write a DataFrame as CSV, atomically: full precision, NaN and missing counts as empty cells;
    with ``synthetic = True`` on every row inside a block writing synthetic results."""
    if synthetic_output():
        frame = frame.assign(**{SYNTHETIC_COLUMN: True})
    with atomic_write(path, newline="") as handle:
        frame.to_csv(handle, index=False)


def open_new_or_own(path, flags: int) -> int:
    """A descriptor of ``path`` opened for writing (made if missing), checked after opening: a regular
    file with one name. ``O_NOFOLLOW`` stops a symbolic link but not a hard link, and a hard link to
    an input (a manifest, a mesh) would be truncated or written through; so would a FIFO or a device."""
    fd = os.open(path, flags | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK, 0o644)
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink != 1:
        os.close(fd)
        what = "not a regular file" if not stat.S_ISREG(info.st_mode) else f"a hard link ({info.st_nlink} names)"
        raise OSError(errno.EINVAL, f"{path} is {what}; carpalspec does not write through it")
    os.set_blocking(fd, True)
    return fd


@contextlib.contextmanager
def folder_lock(folder: Path, name: str, what: str):
    """Hold ``folder`` while a ``what`` ("study", "labels-to-mesh run") writes there: a second one is
    refused with a sentence (it would overwrite and remove this one's files). The lock is the
    kernel's (``flock``), so a killed run leaves no stale lock; a link in place of the lock file, of
    either kind, is refused, never followed and truncated."""
    import fcntl

    from .errors import StudyBusyError

    folder = make_folder(folder)
    try:
        handle = os.fdopen(open_new_or_own(guarded(folder / name), os.O_RDWR), "a+")
    except OSError as exc:
        raise OutputError(f"cannot write to {folder}: {exc.strerror or exc}") from None
    with handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise StudyBusyError(
                f"{folder}: another carpalspec {what} is writing here (process {holder}); "
                "wait for it to finish or choose another -o"
            ) from None
        handle.truncate(0)
        handle.write(str(os.getpid()))
        handle.flush()
        yield  # the lock goes with the file's closing


def begin_marked_run(folder: Path, marker: str, command: str, finished=()) -> bool:
    """Mark ``folder`` as holding a run in progress, before the run writes anything else: the
    ``finished`` files of the earlier run go (they would describe a folder whose files change now)
    and ``marker`` says what runs; :func:`end_marked_run` removes it when the run is done. Returns
    whether the earlier run had itself stopped before its end (its marker was still there)."""
    import json
    import time

    earlier = (folder / marker).is_file() and not (folder / marker).is_symlink()
    for name in finished:
        remove(folder / name)
    with atomic_write(folder / marker) as handle:
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        json.dump({"command": command, "started": started, SYNTHETIC_COLUMN: synthetic_output()}, handle)
    return earlier


def end_marked_run(folder: Path, marker: str) -> None:
    """The run is done: its marker goes."""
    remove(folder / marker)


# -- the bounded input layer ------------------------------------------------------------------------


def regular(path, *, what: str = "file") -> Path:
    """``path``, if it is a regular file (a FIFO, a device or a folder would block a reader or never
    end); otherwise an ``OSError`` saying what it is. Checked before any reader opens it."""
    path = Path(path)
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "not a regular file"
        raise OSError(errno.EINVAL, f"{what} {path} is {kind}")
    return path


def read_own(path, *, limit: int, what: str = "file") -> bytes:
    """The bytes of ``path``, a regular file of at most ``limit`` bytes reached through no symbolic link
    at its end: for files a run finds in its own folders (cache entries), where a link planted there,
    a FIFO (which would block the reader) or a file grown beyond any entry's size is refused with an
    ``OSError`` saying which. ``FileNotFoundError`` when there is none."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OSError(errno.ELOOP, f"{what} {path} is a symbolic link (not followed)") from None
        raise
    with os.fdopen(fd, "rb") as handle:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise OSError(errno.EINVAL, f"{what} {path} is not a regular file")
        if info.st_size > limit:
            raise OSError(errno.EFBIG, f"{what} {path} holds {info.st_size:,} bytes (at most {limit:,} expected)")
        return handle.read(limit + 1)


def read_regular(path, *, what: str = "file") -> bytes:
    """The bytes of ``path``, a regular file (:func:`regular`)."""
    return regular(path, what=what).read_bytes()


def inflate(data: bytes, codec: str, limit: int) -> tuple[bytes, bool]:
    """``(the first limit bytes of the decompressed data, whether it holds more)``: never more than
    ``limit + 1`` bytes are produced, whatever the stream announces (a 1 MB stream may inflate to
    GBs). ``codec``: ``zlib``, ``gzip``, ``bz2`` or ``lzma``."""
    import bz2
    import lzma
    import zlib

    if codec in ("zlib", "gzip"):
        inflater = zlib.decompressobj(zlib.MAX_WBITS | (16 if codec == "gzip" else 0))
        out = inflater.decompress(data, limit + 1)
    elif codec == "lzma":
        out = lzma.LZMADecompressor().decompress(data, max_length=limit + 1)
    elif codec == "bz2":
        out = bz2.BZ2Decompressor().decompress(data, max_length=limit + 1)
    else:
        raise ValueError(f"unknown codec {codec!r}")
    return out[:limit], len(out) > limit


def beside(header: Path, name: str, *, what: str) -> Path:
    """A data file that a header names (MetaImage ``ElementDataFile``, NRRD ``data file``): only a
    plain file name in the header's own folder, never an absolute path, ``..`` or a link out of it."""
    candidate = Path(name)
    if candidate.is_absolute() or len(candidate.parts) != 1 or name in (".", ".."):
        raise OSError(errno.EINVAL, f"{what} {name!r} is not a file beside {header.name} (it must be one)")
    target = header.parent / candidate
    if target.is_symlink() and not target.exists():  # a loop, or a target that is gone
        raise OSError(errno.ENOENT, f"{what} {name!r} is a link that leads to no file")
    if target.is_symlink() and target.resolve().parent != header.parent.resolve():
        raise OSError(errno.EINVAL, f"{what} {name!r} is a link out of {header.parent}")
    return target


def _tag_header(tmp: Path, text: str) -> None:
    """Say ``text`` in a mesh file's header: the frame where 3D Slicer reads it
    (``vtkMRMLModelStorageNode``: ``SPACE=RAS``), and ``SYNTHETIC``: in a legacy VTK file's title line,
    a PLY comment, the STL header, an OBJ comment (a ``.vtp`` has field data)."""
    suffix, tag = tmp.suffix.lower(), text.encode()
    data = tmp.read_bytes()
    if suffix == ".vtk":
        version, _, rest = data.split(b"\n", 2)
        data = b"\n".join([version, b"vtk output " + tag, rest])
    elif suffix == ".ply":
        magic, form, rest = data.split(b"\n", 2)
        data = b"\n".join([magic, form, b"comment " + tag, rest])
    elif suffix == ".stl" and not data.startswith(b"solid"):  # binary: an 80-byte free header
        data = tag.ljust(80, b" ") + data[80:]
    elif suffix == ".stl":
        data = b"solid " + tag + data[data.index(b"\n") :]
    elif suffix == ".obj":
        data = b"# " + tag + b"\n" + data
    tmp.write_bytes(data)


def _save_with_vtk(data, tmp: Path) -> None:
    """``data.save(tmp)``; VTK's writers take UTF-8 file names only, so under a name that is not
    (bytes held as surrogate escapes) VTK writes into a scratch folder and Python copies the bytes."""
    import shutil

    if _utf8(str(tmp)):
        data.save(tmp)
        return
    with tempfile.TemporaryDirectory() as scratch:
        written = Path(scratch) / f"mesh{tmp.suffix}"
        data.save(written)
        shutil.copyfile(written, tmp)


def save_polydata(data, path) -> None:
    """Write pyvista ``PolyData`` (or an ``UnstructuredGrid`` as ``.vtu``) atomically, checked before the rename.

    VTK's writers report a full disk only in their log and leave a short file: an error VTK logs,
    an empty file, a ``.vtp`` or ``.vtu`` without its closing tag or a binary ``.ply`` shorter than
    its points and faces is an error, and ``path`` keeps what it held.

    Parameters
    ----------
    data : pyvista.PolyData or pyvista.UnstructuredGrid
    path : str or Path
        ``.vtp``, ``.vtk``, ``.ply``, ``.stl`` or ``.obj``; ``.vtu`` for a grid.

    Raises
    ------
    OutputError
    """
    import numpy as np
    import pyvista as pv
    from pyvista.core.utilities.observers import VtkErrorCatcher

    def verify(tmp: Path) -> None:
        size = tmp.stat().st_size
        suffix = tmp.suffix.lower()
        with open(tmp, "rb") as handle:
            head = handle.read(4096)
            handle.seek(max(0, size - 64))
            tail = handle.read()
        short = size == 0 or suffix in (".vtp", ".vtu") and b"</VTKFile>" not in tail
        if suffix == ".ply" and b"binary" in head[:200] and b"end_header" in head:
            header = head.index(b"end_header") + len(b"end_header\n")
            short = short or size < header + 12 * data.n_points + 13 * data.n_cells  # float xyz; uchar + 3 int
        if short:
            raise OutputError(f"cannot write {path}: the file written is incomplete ({size} bytes; a full disk?)")

    if synthetic_output():  # said in the file: a mesh travels without its report
        data = data.copy(deep=False)
        data.field_data[SYNTHETIC_COLUMN] = np.array([1], dtype=np.int8)
    with atomic_path(path, verify=verify) as tmp:
        with pv.vtk_verbosity("off"), VtkErrorCatcher(send_to_logging=False) as caught:
            if tmp.suffix.lower() in (".vtp", ".vtu"):
                # VTK's XML writer crashes (SIGSEGV) on a full disk: it writes into memory (base64,
                # zlib), and Python writes the file, so a full disk is an OSError like any other.
                from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter, vtkXMLUnstructuredGridWriter

                writer = vtkXMLPolyDataWriter() if tmp.suffix.lower() == ".vtp" else vtkXMLUnstructuredGridWriter()
                writer.SetInputData(data)
                writer.SetDataModeToBinary()
                writer.WriteToOutputStringOn()
                writer.Write()
                # UTF-8, as XML is: names of groups and arrays in any script
                tmp.write_text(writer.GetOutputString(), encoding="utf-8", errors="surrogateescape")
            else:
                _save_with_vtk(data, tmp)
                tag = data.field_data.get("SPACE")
                tags = [f"SPACE={tag[0]}"] if tag is not None and len(tag) else []
                if tags or synthetic_output():
                    _tag_header(tmp, " ".join(tags + (["SYNTHETIC"] if synthetic_output() else [])))
        errors = [e.alert.strip().splitlines()[-1] for e in caught.events if e.kind == "ERROR" and e.alert.strip()]
        if errors:
            raise OutputError(f"cannot write {path}: {errors[0]}")
