"""The one guarded layer for files written: atomic writes (a temporary beside the target, renamed
only on success and after a check), confinement to the output folders, CSV tables, safe names.

Every file carpalspec writes goes through :func:`atomic_path` or :func:`atomic_write`, every file it
removes through :func:`remove`. Inside :func:`writing_into` (a study, a command), every target must
lie inside one of the given folders, with no symbolic link between the folder and the file: a link
in an output folder is never followed, for a write, a lock or a removal. Names that come from the
data become file names through :func:`safe_name` (and :func:`unique_names` where they may collide).
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import os
import re
import tempfile
import threading
from pathlib import Path

from .errors import OutputError

_UMASK_LOCK = threading.Lock()


def _file_mode() -> int:
    """``0o666`` less the process's umask: what ``open()`` would have created."""
    with _UMASK_LOCK:  # reading the umask means setting it: one thread at a time
        mask = os.umask(0o022)
        os.umask(mask)
    return 0o666 & ~mask


_ROOTS: contextvars.ContextVar[tuple[Path, ...]] = contextvars.ContextVar("carpalspec_output_roots", default=())


@contextlib.contextmanager
def writing_into(*folders):
    """Confine every write and removal in this block to ``folders`` (and below them, through no link)."""
    token = _ROOTS.set(tuple(Path(os.path.abspath(f)) for f in folders))
    try:
        yield
    finally:
        _ROOTS.reset(token)


def guarded(path) -> Path:
    """``path``, after the checks every write and removal passes: not a link itself, and inside the
    block's output folders (:func:`writing_into`) with no link on the way down from the folder. An
    :class:`~carpalspec.errors.OutputError` names the path and the problem."""
    path = Path(path)
    if path.is_symlink():
        raise OutputError(f"{path}: is a symbolic link; carpalspec does not write or remove through links")
    roots = _ROOTS.get()
    if not roots:
        return path
    absolute = Path(os.path.abspath(path))
    for root in roots:
        if absolute == root or root in absolute.parents:
            # Below the folder the user named (which may itself be a link they made: it is theirs).
            for part in reversed([a for a in absolute.parents if root in a.parents]):
                if part.is_symlink():
                    raise OutputError(f"{path}: {part} is a symbolic link inside the output folder; not followed")
            return path
    raise OutputError(f"{path}: outside the output folders ({', '.join(map(str, roots))}); not written")


def remove(path, *, missing_ok: bool = True) -> None:
    """Remove a file that carpalspec wrote, through the same guard as a write. A link in its place is
    removed itself (unlinking a link leaves its target alone); a link on the way to it is refused."""
    path = Path(path)
    guarded(path.parent)
    with contextlib.suppress(*((FileNotFoundError,) if missing_ok else ())):
        (path if path.is_symlink() else guarded(path)).unlink()


def safe_name(text, *, limit: int = 80) -> str:
    """A name from the data (a group, a subject, a file's stem) as one file-name component: path
    separators, control characters and a leading dot replaced by ``_``, ``..`` impossible, at most
    ``limit`` characters. Letters of any script are kept."""
    name = re.sub(r"[/\\\x00-\x1f\x7f:*?\"<>|]", "_", str(text)).strip()
    name = re.sub(r"^\.+", lambda m: "_" * len(m.group(0)), name)[:limit]
    return name or "_"


def unique_names(names) -> list[str]:
    """:func:`safe_name` of each, made unique with ``-2``, ``-3``, ... in order (case-insensitively,
    as some file systems compare names)."""
    seen, out = set(), []
    for name in names:
        base = safe_name(name)
        candidate, n = base, 1
        while candidate.lower() in seen:
            n += 1
            candidate = f"{base}-{n}"
        seen.add(candidate.lower())
        out.append(candidate)
    return out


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
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        guarded(path)  # the folders just made are real ones, but one may have been a link already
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


@contextlib.contextmanager
def folder_lock(folder: Path, name: str, what: str):
    """Hold ``folder`` while a ``what`` ("study", "labels-to-mesh run") writes there: a second one is
    refused with a sentence (it would overwrite and remove this one's files). The lock is the
    kernel's (``flock``), so a killed run leaves no stale lock; a link in place of the lock file is
    refused, never followed and truncated."""
    import fcntl

    from .errors import StudyBusyError

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle = os.fdopen(os.open(guarded(folder / name), os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644), "a+")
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


# -- the bounded input layer ------------------------------------------------------------------------


def regular(path, *, what: str = "file") -> Path:
    """``path``, if it is a regular file (a FIFO, a device or a folder would block a reader or never
    end); otherwise an ``OSError`` saying what it is. Checked before any reader opens it."""
    import stat

    path = Path(path)
    mode = os.stat(path).st_mode
    if not stat.S_ISREG(mode):
        kind = "a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else "not a regular file"
        raise OSError(errno.EINVAL, f"{what} {path} is {kind}")
    return path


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


def _tag_space(tmp: Path, space: str) -> None:
    """Name the frame where 3D Slicer reads it (``vtkMRMLModelStorageNode``): ``SPACE=RAS`` in a legacy
    VTK file's title line, a PLY comment, the STL header, an OBJ comment (a ``.vtp`` has field data)."""
    suffix, tag = tmp.suffix.lower(), f"SPACE={space}".encode()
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


def save_polydata(data, path) -> None:
    """Write pyvista ``PolyData`` atomically, checked before the rename.

    VTK's writers report a full disk only in their log and leave a short file: an error VTK logs,
    an empty file, a ``.vtp`` without its closing tag or a binary ``.ply`` shorter than its points
    and faces is an error, and ``path`` keeps what it held.

    Parameters
    ----------
    data : pyvista.PolyData
    path : str or Path
        ``.vtp``, ``.vtk``, ``.ply``, ``.stl`` or ``.obj``.

    Raises
    ------
    OutputError
    """
    import pyvista as pv
    from pyvista.core.utilities.observers import VtkErrorCatcher

    def verify(tmp: Path) -> None:
        size = tmp.stat().st_size
        suffix = tmp.suffix.lower()
        with open(tmp, "rb") as handle:
            head = handle.read(4096)
            handle.seek(max(0, size - 64))
            tail = handle.read()
        short = size == 0 or suffix == ".vtp" and b"</VTKFile>" not in tail
        if suffix == ".ply" and b"binary" in head[:200] and b"end_header" in head:
            header = head.index(b"end_header") + len(b"end_header\n")
            short = short or size < header + 12 * data.n_points + 13 * data.n_cells  # float xyz; uchar + 3 int
        if short:
            raise OutputError(f"cannot write {path}: the file written is incomplete ({size} bytes; a full disk?)")

    with atomic_path(path, verify=verify) as tmp:
        with pv.vtk_verbosity("off"), VtkErrorCatcher(send_to_logging=False) as caught:
            if tmp.suffix.lower() == ".vtp":
                # VTK's XML writer crashes (SIGSEGV) on a full disk: it writes into memory (base64,
                # zlib), and Python writes the file, so a full disk is an OSError like any other.
                from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

                writer = vtkXMLPolyDataWriter()
                writer.SetInputData(data)
                writer.SetDataModeToBinary()
                writer.WriteToOutputStringOn()
                writer.Write()
                tmp.write_text(writer.GetOutputString(), encoding="ascii")
            else:
                data.save(tmp)
                tag = data.field_data.get("SPACE")
                if tag is not None and len(tag):
                    _tag_space(tmp, str(tag[0]))
        errors = [e.alert.strip().splitlines()[-1] for e in caught.events if e.kind == "ERROR" and e.alert.strip()]
        if errors:
            raise OutputError(f"cannot write {path}: {errors[0]}")
