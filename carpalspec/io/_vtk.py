"""Legacy VTK datasets other than POLYDATA, read through pyvista with VTK's errors caught."""

from __future__ import annotations

import contextlib
import logging
import warnings
from pathlib import Path

import numpy as np

from ..errors import MeshReadError


@contextlib.contextmanager
def _no_logging():
    """pyvista.read logs VTK's errors through ``logging`` as well: ours say them instead."""
    previous = logging.root.manager.disable
    logging.disable(logging.CRITICAL)
    try:
        yield
    finally:
        logging.disable(previous)


def _read_with_pyvista(path: Path, label=None):
    """Legacy VTK datasets other than POLYDATA (unstructured grids, ...), through pyvista."""
    import pyvista as pv
    from pyvista.core.utilities.observers import VtkErrorCatcher

    label = path if label is None else label
    try:  # VTK's own messages are caught here and said in ours
        with (
            pv.vtk_verbosity("off"),
            warnings.catch_warnings(),
            _no_logging(),
            VtkErrorCatcher(send_to_logging=False) as caught,
        ):
            warnings.simplefilter("ignore")
            data = pv.read(path)
    except Exception as exc:  # pyvista raises bare Exception subclasses of many kinds
        raise MeshReadError(f"{label}: could not be read as {path.suffix} ({exc})") from None
    errors = [
        e.alert.strip().splitlines()[-1]
        for e in caught.events
        if e.alert.strip() and (e.kind == "ERROR" or "error" in e.alert.lower())
    ]
    if errors:  # VTK reads what it can of a damaged file and says so only in its log
        raise MeshReadError(f"{label}: truncated or corrupt {path.suffix} file (VTK: {errors[0]})")
    if isinstance(data, pv.MultiBlock):
        data = data.combine()
    if not isinstance(data, pv.PolyData):
        data = data.extract_surface(algorithm="dataset_surface")
    if data.n_points == 0 or data.n_cells == 0:
        raise MeshReadError(f"{label}: no triangles could be read (empty or not a {path.suffix} file)")
    if data.n_strips or not data.is_all_triangles:  # strips and quads: every 2-D cell is read
        with warnings.catch_warnings():  # pyvista's checks of cell data we do not use
            warnings.simplefilter("ignore")
            data = data.triangulate()
    faces = data.faces
    if faces.size == 0:
        raise MeshReadError(f"{label}: the file holds no polygons (only points or lines)")
    F = faces.reshape(-1, 4)[:, 1:]
    return np.asarray(data.points, dtype=np.float64), np.asarray(F, dtype=np.int64)
