"""Every notebook runs top to bottom (headless, pyvista's static backend) and is committed clean."""

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ is empty"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_without_outputs(path):
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    stale = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and (c.outputs or c.execution_count)]
    assert not stale, f"{path.name}: cells {stale} carry outputs; clear them before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, monkeypatch, tmp_path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    monkeypatch.setenv("CARPALSPEC_PV_BACKEND", "static")
    from nbclient.exceptions import CellTimeoutError

    for attempt in range(2):
        nb = nbformat.read(path, as_version=4)
        # Cells take < 5 s (the first import of matplotlib in a fresh environment
        # builds its font cache, ~20 s); 90 s per cell only catches a hang.
        # IPC (Unix sockets) rather than TCP ports between client and kernel:
        # with TCP the first execution now and then waited forever for a reply.
        from jupyter_client.manager import KernelManager

        km = KernelManager(
            kernel_name="python3",
            transport="ipc",
            connection_file=str(tmp_path / f"kernel-{attempt}.json"),
            ip=str(tmp_path / "ipc"),
        )
        client = nbclient.NotebookClient(
            nb, km=km, timeout=90, startup_timeout=120, resources={"metadata": {"path": str(path.parent)}}
        )
        try:
            client.execute()  # raises CellExecutionError, naming the cell, if any cell fails
            break
        except CellTimeoutError:
            # A lost Jupyter message (kernel idle, client waiting), not a slow
            # cell: a second kernel settles it; a notebook that really hangs
            # fails both times.
            if attempt:
                raise
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count is not None for c in code)  # every cell ran, none skipped
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    # Every figure shows inline: a cell ending in a carpalspec plot and every plt.show() after one
    # (a plot call once chose the Agg backend, and inline figures stopped for the session).
    showing = [
        c for c in code if c.source.strip() and c.source.strip().splitlines()[-1].startswith(("plot_", "plt.show()"))
    ]
    blank = [c.source.splitlines()[-1] for c in showing if not any("image/png" in o.get("data", {}) for o in c.outputs)]
    assert not blank, f"{path.name}: no figure shown by {blank}"
