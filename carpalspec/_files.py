"""The one guarded layer for files written: atomic writes (a temporary beside the target, renamed
only on success), CSV tables, and names fit for messages.

Every file carpalspec writes goes through :func:`atomic_path` or :func:`atomic_write`.
"""

from __future__ import annotations

import contextlib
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
