"""Offscreen pyvista renders of a bone, its reconstructions and its eigenfunctions (paper fig. 2).

pyvista is imported inside the functions that draw, so ``import carpalspec``
stays light. Rendering is offscreen: it works without a display (VTK falls
back to a headless OpenGL context), on servers and in CI.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
from pathlib import Path

import numpy as np

from .._files import atomic_path, readable, synthetic_output
from ..mesh import to_polydata
from ..spectral.reconstruct import EigenBasis, eigenbasis

CMAP = "coolwarm"  # diverging: negative blue, zero white, positive red
BONE_COLOUR = "#e3dac9"
PANEL_SIZE = (400, 400)


@contextlib.contextmanager
def _offscreen_scene(*, keep: bool = False, **options):
    """An off-screen ``pyvista.Plotter``, closed at the end unless ``keep``. On Linux without a
    display VTK first tries X and prints a red "bad X server connection" line before it renders off
    screen without it: its log to stderr is off meanwhile there (and only there, where that line
    says nothing)."""
    import pyvista as pv
    from vtkmodules.vtkCommonCore import vtkLogger

    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    before = vtkLogger.GetCurrentVerbosityCutoff()
    if headless:
        vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    scene = pv.Plotter(off_screen=True, **options)
    try:
        yield scene
    finally:
        if not keep:
            scene.close()
        if headless:
            vtkLogger.SetStderrVerbosity(before)


def mode_scalars(basis: EigenBasis, modes) -> dict[int, np.ndarray]:
    """Eigenfunction ``i`` (1-based, as lambda_i) on the vertices, normalised to [-1, 1]."""
    out = {}
    for i in modes:
        if not 1 <= i <= basis.n_modes:
            raise ValueError(f"mode {i} is not available: the basis has modes 1..{basis.n_modes}")
        phi = basis.spectrum.vectors[:, i - 1]
        out[i] = phi / np.abs(phi).max()
    return out


def scalars_digest(basis: EigenBasis, modes, recon) -> str:
    """SHA-256 of everything fed to the renderer: equal digests give equal pictures."""
    h = hashlib.sha256()
    for i, values in mode_scalars(basis, modes).items():
        h.update(np.int64(i).tobytes() + np.round(values, 6).tobytes())
    for k in recon:
        h.update(np.int64(k).tobytes() + np.round(basis.reconstruct_mesh(k).vertices, 9).tobytes())
    return h.hexdigest()


def principal_camera(vertices: np.ndarray):
    """Camera (position, focal point, view-up) looking along the bone's smallest principal axis."""
    centre = vertices.mean(axis=0)
    _, _, axes = np.linalg.svd(vertices - centre, full_matrices=False)
    # Deterministic axis signs: the principal axes' signs are arbitrary.
    skew = np.einsum("ij,kj->k", (vertices - centre) ** 3, axes)
    axes = axes * np.where(skew < 0, -1.0, 1.0)[:, None]
    extent = np.ptp(vertices @ axes.T, axis=0).max()
    position = centre + 2.6 * extent * axes[2]
    return [tuple(position), tuple(centre), tuple(axes[1])]


def render_bone(
    basis,
    path=None,
    *,
    modes=(1, 2, 3, 4),
    recon=(5, 20, 50),
    columns: int = 4,
    title: str | None = None,
    plotter: bool = False,
):
    """One picture: the bone, its reconstructions from ``recon`` eigenfunctions, and its ``modes``.

    Panels of 400 x 400 pixels, ``columns`` per row (default layout 2 x 4 at 1600 x 800 for the
    paper's figure 2), all seen by the same camera from the bone's principal axes. Each mode is
    normalised to [-1, 1] on one diverging colour map, with a colour bar. Rendered off screen.

    Parameters
    ----------
    basis : EigenBasis, Mesh, pyvista.PolyData or (V, F)
        An :class:`~carpalspec.spectral.reconstruct.EigenBasis`, or a mesh whose basis is then
        computed with as many eigenfunctions as the panels need.
    path : str or Path, optional
        Write the PNG there (atomically) and return the path.
    modes : sequence of int
        Eigenfunctions shown.
    recon : sequence of int
        Reconstructions shown, by their number of eigenfunctions.
    columns : int
    title : str, optional
    plotter : bool
        Return the (offscreen) ``pyvista.Plotter`` itself, not closed, for a notebook to show
        (``.show()`` with a Jupyter backend); closing it is then the caller's.

    Returns
    -------
    Path, (height, width, 3) uint8 array, or pyvista.Plotter
        The path with ``path``; else the image (``ax.imshow`` shows it); the plotter with
        ``plotter=True``.
    """

    if not isinstance(basis, EigenBasis):
        from ..mesh import as_mesh

        mesh, needed = as_mesh(basis), max([2, *recon, *(i + 1 for i in modes)])
        if needed > mesh.n_vertices - 1:  # say which panels ask for more than the mesh has
            raise ValueError(
                f"{mesh.name}: the panels need {needed} eigenfunctions (recon={tuple(recon)}, modes={tuple(modes)}), "
                f"and a mesh of {mesh.n_vertices} vertices has at most {mesh.n_vertices - 1}: ask for fewer"
            )
        basis = eigenbasis(mesh, K=needed)
    needed = max([1, *recon, *(i + 1 for i in modes)])
    if needed > basis.K:  # name the panels that ask for more, not a k the caller never gave
        raise ValueError(
            f"{basis.mesh.name}: the panels need {needed} eigenfunctions (recon={tuple(recon)}, "
            f"modes={tuple(modes)}), the basis holds {basis.K}: pass fewer, or an eigenbasis(mesh, K={needed})"
        )
    for k in recon:
        basis._check_k(k)
    scalars = mode_scalars(basis, modes)
    panels = [("bone", None, None)] + [(f"{k} eigenfunctions", k, None) for k in recon]
    panels += [(f"eigenfunction {i}", None, i) for i in modes]
    rows = -(-len(panels) // columns)
    shape = (rows, min(columns, len(panels)))
    size = (PANEL_SIZE[0] * shape[1], PANEL_SIZE[1] * rows)
    camera = principal_camera(basis.mesh.vertices)

    with _offscreen_scene(keep=plotter, shape=shape, window_size=size, border=False) as scene:
        for index, (label, k, mode) in enumerate(panels):
            scene.subplot(index // shape[1], index % shape[1])
            points = basis.reconstruct_mesh(k).vertices if k else basis.mesh.vertices
            surface = to_polydata(basis.mesh, points)
            if mode is None:
                scene.add_mesh(surface, color=BONE_COLOUR, smooth_shading=True)
            else:
                surface.point_data["phi"] = scalars[mode]
                scene.add_mesh(
                    surface, scalars="phi", cmap=CMAP, clim=(-1.0, 1.0), smooth_shading=True, show_scalar_bar=False
                )
                if mode == modes[0]:
                    scene.add_scalar_bar(
                        "eigenfunction / its max",
                        n_labels=3,
                        fmt="%.0f",
                        position_x=0.2,
                        width=0.6,
                        title_font_size=14,
                        label_font_size=12,
                    )
            scene.add_text(label, font_size=10, position="upper_edge")
            scene.camera_position = camera
        if title:
            scene.subplot(0, 0)
            scene.add_text(readable(title), font_size=9, position="lower_left")
        if plotter:
            return scene
        if path is None:
            return np.asarray(scene.screenshot(return_img=True))[..., :3]
        _write_png(scene, path)
    return Path(path)


def render_map(mesh, values, path=None, *, significant=None, label: str = "t", title: str | None = None):
    """A per-vertex map on a bone from two opposite sides, with the significant region outlined.

    Seen facing its largest ``|value|`` and from the opposite side, on a diverging colour map
    symmetric about 0; the ``significant`` vertices' region outlined in black.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    values : (n,) float array
        One value per vertex.
    path : str or Path, optional
        Write the PNG there (atomically) and return the path.
    significant : (n,) bool array, optional
    label : str
        Of the colour bar.
    title : str, optional

    Returns
    -------
    Path or (height, width, 3) uint8 array
    """

    from ..mesh import as_mesh

    mesh = as_mesh(mesh)
    surface = to_polydata(mesh)
    surface.point_data[label] = np.ascontiguousarray(values, dtype=float)
    limit = float(np.max(np.abs(values))) or 1.0
    # Seen from the side of the largest |value| and from the opposite side.
    centre = mesh.vertices.mean(axis=0)
    peak = mesh.vertices[int(np.argmax(np.abs(values)))] - centre
    direction = peak / (np.linalg.norm(peak) or 1.0)
    distance = 2.6 * np.ptp(mesh.vertices, axis=0).max()
    up = np.cross(direction, np.eye(3)[int(np.argmin(np.abs(direction)))])
    position, behind = tuple(centre + distance * direction), tuple(centre - distance * direction)
    centre, up = tuple(centre), tuple(up / np.linalg.norm(up))
    outline = None
    if significant is not None and np.any(significant) and not np.all(significant):
        surface.point_data["significant"] = np.asarray(significant, dtype=float)
        outline = surface.contour([0.5], scalars="significant")
    with _offscreen_scene(shape=(1, 2), window_size=(2 * PANEL_SIZE[0], PANEL_SIZE[1]), border=False) as scene:
        for column, eye in enumerate((position, behind)):
            scene.subplot(0, column)
            scene.add_mesh(
                surface.copy(),
                scalars=label,
                cmap=CMAP,
                clim=(-limit, limit),
                smooth_shading=True,
                show_scalar_bar=column == 0,
                scalar_bar_args={"title": label, "n_labels": 3, "fmt": "%.1f"},
            )
            if outline is not None and outline.n_points:
                scene.add_mesh(outline, color="black", line_width=3)
            scene.camera_position = [eye, centre, up]
        if title:
            scene.subplot(0, 0)
            scene.add_text(readable(title), font_size=8, position="upper_left")
        if path is None:
            return np.asarray(scene.screenshot(return_img=True))[..., :3]
        _write_png(scene, path)
    return Path(path)


def render_shape_modes(model, faces, path=None, *, modes: int = 3, sds=(-2.0, -1.0, 0.0, 1.0, 2.0), title=None):
    """The paper strip of a shape model: a row per mode, the mean moved by each of ``sds`` standard
    deviations, coloured by the normal displacement from the mean (blue in, red out; one symmetric
    scale per row, its end in mm written on the mean), every panel seen from the same side.

    Parameters
    ----------
    model : ShapeModes
        Of ``(n, m, 3)`` positions (:func:`carpalspec.correspondence.shape_modes`).
    faces : (f, 3) int array
        The template's faces.
    path : str or Path, optional
        Write the PNG there (atomically) and return the path.
    modes : int
        The first ``modes`` modes (at most the model's).
    sds : sequence of float
    title : str, optional

    Returns
    -------
    Path or (height, width, 3) uint8 array
    """
    from ..mesh import vertex_normals

    if model.mean.ndim != 2 or model.mean.shape[1] != 3:
        raise ValueError(f"render_shape_modes draws vertex positions, not a model of shape {model.mean.shape}")
    if isinstance(modes, bool) or not isinstance(modes, (int, np.integer)) or not 1 <= modes <= len(model.variances):
        raise ValueError(f"modes must be an integer in [1, {len(model.variances)}], got {modes!r}")
    normals = vertex_normals(model.mean, faces)
    camera = principal_camera(model.mean)
    rows, columns = int(modes), len(sds)
    size = (columns * PANEL_SIZE[0] // 2, rows * PANEL_SIZE[1] // 2)
    with _offscreen_scene(shape=(rows, columns), window_size=size, border=False) as scene:
        for row in range(rows):
            shapes = model.shapes(row + 1, sds)
            heights = [np.einsum("mk,mk->m", s - model.mean, normals) for s in shapes]
            limit = max(float(np.abs(h).max()) for h in heights) or 1.0
            for column, (shape, height) in enumerate(zip(shapes, heights)):
                scene.subplot(row, column)
                surface = to_polydata((shape, faces))
                surface.point_data["mm"] = np.ascontiguousarray(height)
                scene.add_mesh(
                    surface, scalars="mm", cmap=CMAP, clim=(-limit, limit), smooth_shading=True, show_scalar_bar=False
                )
                scene.camera_position = camera
                label = f"mode {row + 1}, {sds[column]:+g} SD" if sds[column] else f"mode {row + 1}: +-{limit:.2g} mm"
                scene.add_text(label, font_size=7, position="upper_left")
        if title:
            scene.subplot(0, columns - 1)
            scene.add_text(readable(title), font_size=7, position="lower_right")
        if path is None:
            return np.asarray(scene.screenshot(return_img=True))[..., :3]
        _write_png(scene, path)
    return Path(path)


def _write_png(scene, path) -> None:
    """The scene's picture as a PNG, atomically. Python writes the file (VTK's writers take UTF-8
    names only); a render of synthetic data says so on its face and in the PNG's metadata."""
    from matplotlib.image import imsave

    from ..viz.figure import SYNTHETIC_MARK

    metadata = None
    if synthetic_output():
        scene.subplot(0, 0)
        scene.add_text(SYNTHETIC_MARK, font_size=9, color="red", position="lower_right")
        metadata = {"Description": SYNTHETIC_MARK}
    image = np.asarray(scene.screenshot(return_img=True))[..., :3]
    with atomic_path(path) as tmp:
        imsave(tmp, image, format="png", metadata=metadata)
