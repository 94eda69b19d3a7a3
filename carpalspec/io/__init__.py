"""Mesh files: one module per format, dispatched by :func:`load_mesh` and :func:`save_mesh`.

``load_mesh`` reads STL, OFF, OBJ (:mod:`~.text_formats`), PLY (:mod:`~.ply`), Open Inventor and
VRML 1.0/2.0 (:mod:`~.vrml`), legacy VTK POLYDATA (:mod:`~.vtk_legacy`) and VTP (:mod:`~.vtp`) with
own readers (VTK's crash or abort on damaged files), other legacy VTK datasets through pyvista.
A file whose first bytes declare its format is read as that format, whatever its suffix. Every
failure is a :class:`~carpalspec.errors.MeshReadError` naming the file.
"""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .meshes import FORMATS, find_mesh_files, load_mesh, mesh_file_bytes, save_mesh, save_polydata, sniff_format
    from .text_formats import merge_identical_vertices, parse_obj, parse_off
    from .vrml import format_iv, parse_scene

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "FORMATS",
    "find_mesh_files",
    "format_iv",
    "load_mesh",
    "mesh_file_bytes",
    "merge_identical_vertices",
    "parse_obj",
    "parse_off",
    "parse_scene",
    "save_mesh",
    "save_polydata",
    "sniff_format",
]
