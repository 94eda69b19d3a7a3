"""Every notebook runs top to bottom (headless, pyvista's static backend) and is stored executed, with its
figures, from its current code (``python notebooks/execute.py`` runs and stores them)."""

from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert NOTEBOOKS, "notebooks/ is empty"


def _runner():
    """notebooks/execute.py, the one way the notebooks are run (stored, and here)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("notebook_runner", NOTEBOOKS[0].parent / "execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _has_figure(cell) -> bool:
    return any("image/png" in o.get("data", {}) for o in cell.outputs)


def _showing(code):
    """The cells that end in a carpalspec plot or a plt.show(): each must show a figure inline (a
    plot call once chose the Agg backend, and inline figures stopped for the session)."""
    last = [c.source.strip().splitlines()[-1] if c.source.strip() else "" for c in code]
    return [c for c, line in zip(code, last) if line.startswith(("plot_", "plt.show()"))]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_stored_executed_and_current(path):
    """A viewer (GitHub, the docs) shows a notebook as stored: every code cell ran, in order, with no
    error, each figure is there, and the code is the code the outputs came from."""
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert [c.execution_count for c in code] == list(range(1, len(code) + 1)), f"{path.name}: run it top to bottom"
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    blank = [c.source.splitlines()[-1] for c in _showing(code) if not _has_figure(c)]
    assert not blank, f"{path.name}: stored without the figure of {blank}"
    stored = nb.metadata.get("carpalspec", {}).get("sources")
    rerun = f"{path.name}: its code changed since it ran: python notebooks/execute.py"
    assert stored == _runner().sources_digest(nb), rerun


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path, tmp_path):
    """Run again, it still works and shows a figure in each cell that stores one, and in no other."""
    pytest.importorskip("nbclient")
    nbformat = pytest.importorskip("nbformat")
    nb = _runner().execute(path, tmp_path)  # raises CellExecutionError, naming the cell, if any cell fails
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code and all(c.execution_count is not None for c in code)  # every cell ran, none skipped
    assert not [o for c in code for o in c.outputs if o.output_type == "error"]
    blank = [c.source.splitlines()[-1] for c in _showing(code) if not _has_figure(c)]
    assert not blank, f"{path.name}: no figure shown by {blank}"
    stored = [c for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
    rerun = f"{path.name} shows other figures than it stores: python notebooks/execute.py"
    assert [_has_figure(c) for c in code] == [_has_figure(c) for c in stored], rerun
