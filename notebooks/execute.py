"""Run every notebook top to bottom and store it with its outputs, so that a viewer shows its figures.

    python notebooks/execute.py [NOTEBOOK ...]

Each notebook runs in a fresh kernel, headless (pyvista's static backend: its 3D views are stored
as pictures), in its own folder. The stored notebook records the SHA-256 of its code cells'
sources (``metadata.carpalspec.sources``): ``tests/test_notebooks.py`` refuses a notebook whose code
changed since it was run, and runs each again to check that it still shows the figures it stores.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent


def sources_digest(nb) -> str:
    """The SHA-256 of a notebook's code cells, in order: what its stored outputs were made from."""
    digest = hashlib.sha256()
    for cell in nb.cells:
        if cell.cell_type == "code":
            digest.update(cell.source.encode() + b"\0")
    return digest.hexdigest()


def execute(path: Path, scratch: Path):
    """The notebook at ``path`` run top to bottom in a fresh kernel (``scratch``: the kernel's
    connection files); raises ``CellExecutionError``, naming the cell, if one fails."""
    import nbclient
    import nbformat
    from jupyter_client.manager import KernelManager
    from nbclient.exceptions import CellTimeoutError

    os.environ["CARPALSPEC_PV_BACKEND"] = "static"  # 3D views stored as pictures, no display needed
    for attempt in range(2):
        nb = nbformat.read(path, as_version=4)
        # Cells take < 5 s (the first import of matplotlib in a fresh environment builds its font
        # cache, ~20 s); 90 s per cell only catches a hang. IPC (Unix sockets) rather than TCP ports
        # between client and kernel: with TCP the first execution now and then waited forever.
        km = KernelManager(
            kernel_name="python3",
            transport="ipc",
            connection_file=str(scratch / f"kernel-{attempt}.json"),
            ip=str(scratch / "ipc"),
        )
        client = nbclient.NotebookClient(
            nb,
            km=km,
            timeout=90,
            startup_timeout=120,
            record_timing=False,  # no timestamps: a rerun that changes nothing stores the same file
            resources={"metadata": {"path": str(path.parent)}},
        )
        try:
            client.execute()
            return nb
        except CellTimeoutError:
            # A lost Jupyter message (kernel idle, client waiting), not a slow cell: a second kernel
            # settles it; a notebook that really hangs fails both times.
            if attempt:
                raise
    raise AssertionError("unreachable")


def store(path: Path) -> None:
    """Run ``path`` and write it back with its outputs and the digest of the sources they came from."""
    import nbformat

    with tempfile.TemporaryDirectory(prefix="carpalspec-notebook-") as scratch:
        nb = execute(path, Path(scratch))
    nb.metadata.setdefault("carpalspec", {})["sources"] = sources_digest(nb)
    text = nbformat.writes(nb)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)  # a half-written notebook never replaces the stored one


def main(argv) -> int:
    paths = [Path(a) for a in argv] or sorted(HERE.glob("*.ipynb"))
    for path in paths:
        print(f"running {path.name}", file=sys.stderr, flush=True)
        store(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
