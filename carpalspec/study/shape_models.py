"""``study --local``'s shape models: per bone and side, the modes of the superimposed cohort (size
removed: ``shape``; size kept: ``form``) and of its GPS vectors (``gps``), and the vertex models'
quality (:mod:`carpalspec.correspondence.shape_model`).

Files under ``OUTPUT/local/``: ``shape_modes.csv`` (per space and mode: variance, share, running
share, RMS per vertex at one SD), ``shape_scores.csv`` (each subject's score on each mode),
``model_quality.csv`` (per space and number of modes: compactness, generalisation and specificity with
their spread), ``model_quality.png``, and for the first ``--shape-modes`` modes of the shape and form
spaces ``<bone>_<side>_mode<i>_<s>sd.vtp`` and ``<bone>_<side>_form_mode<i>_<s>sd.vtp`` (the mean moved
by ``s`` SD, its displacement as point arrays), and the shape modes' strip ``<bone>_<side>_modes.png``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..correspondence.shape_model import MODE_SDS, ModelQuality, ShapeModes, model_quality, shape_modes

SPACES = ("shape", "form", "gps")  # size removed, size kept, the GPS vectors
SHARE = 0.9  # the share of the variance whose number of modes compares the spaces


@summarised
@dataclass(frozen=True)
class CellModels:
    """One cell's models: ``models[space]`` a ShapeModes per space of :data:`SPACES`, ``quality[space]``
    a ModelQuality for ``shape`` and ``form``."""

    bone: str
    side: str
    groups: tuple
    subject_groups: tuple
    models: dict
    quality: dict


def cell_models(cell, gps: np.ndarray, *, seed: int = 0) -> CellModels:
    """The shape models of a :class:`~carpalspec.study.local.LocalCell`, ``gps`` its subjects' GPS
    vectors (n, k) in the cell's order."""
    models = {
        "shape": shape_modes(cell.shape.aligned, subjects=cell.subjects),
        "form": shape_modes(cell.sized.aligned, subjects=cell.subjects),
        "gps": shape_modes(gps, subjects=cell.subjects),
    }
    quality: dict[str, ModelQuality] = {
        space: model_quality(getattr(cell, attribute).aligned, seed=seed)
        for space, attribute in (("shape", "shape"), ("form", "sized"))
    }
    return CellModels(cell.bone, cell.side, cell.groups, cell.subject_groups, models, quality)


def model_rows(cm: CellModels) -> tuple[list, list, list]:
    """``(modes, scores, quality)`` rows for ``shape_modes.csv``, ``shape_scores.csv`` and
    ``model_quality.csv``."""
    who = {"bone": cm.bone, "side": cm.side}
    modes, scores, quality = [], [], []
    for space, model in cm.models.items():
        for i, (v, f, c, sd) in enumerate(zip(model.variances, model.fractions, model.cumulative, model.sd_per_entry)):
            modes.append(
                {**who, "space": space, "mode": i + 1, "variance": v, "fraction": f, "cumulative": c, "sd_rms": sd}
            )
        for subject, group, row in zip(model.subjects, cm.subject_groups, model.scores):
            scores += [
                {**who, "space": space, "subject": subject, "group": group, "mode": i + 1, "score": s}
                for i, s in enumerate(row)
            ]
    for space, q in cm.quality.items():
        quality += [{**who, "space": space, **r} for r in q.to_frame().to_dict("records")]
    return modes, scores, quality


def modes_for_share(cm: CellModels) -> dict:
    """The fewest modes carrying :data:`SHARE` of each space's variance (``shape_modes_90``, ...)."""
    return {f"{space}_modes_{round(100 * SHARE)}": cm.models[space].modes_for(SHARE) for space in SPACES}


def mode_polydata(model: ShapeModes, faces, mode: int, sd: float, *, space: str = ""):
    """The mean moved by ``sd`` SD along ``mode``, its displacement from the mean as point arrays, in
    the frame ``space`` of the cohort's meshes."""
    from ..mesh import Mesh, to_polydata, vertex_normals

    shape = model.shapes(mode, [sd])[0]
    surface = to_polydata(Mesh(shape, faces, f"mode {mode} {sd:+g} SD", space=space))
    displacement = shape - model.mean
    surface.point_data["displacement"] = np.ascontiguousarray(displacement)
    surface.point_data["normal_displacement"] = np.einsum("mk,mk->m", displacement, vertex_normals(model.mean, faces))
    surface.field_data["mode"] = np.array([mode])
    surface.field_data["sd"] = np.array([sd])
    surface.field_data["variance_fraction"] = np.array([model.fractions[mode - 1]])
    return surface


def write_mode_files(folder, cm: CellModels, faces, n_modes: int, *, space: str = "") -> None:
    """The first ``n_modes`` modes of the shape and form spaces as meshes at each of :data:`MODE_SDS`
    (``<bone>_<side>_mode<i>_<s>sd.vtp``, ``<bone>_<side>_form_mode<i>_<s>sd.vtp``), and the shape
    modes' strip."""
    from .._files import save_polydata
    from ..viz.render import render_shape_modes

    stem = f"{cm.bone}_{cm.side}"
    for kind, prefix in (("shape", stem), ("form", f"{stem}_form")):
        model = cm.models[kind]
        for mode in range(1, min(n_modes, len(model.variances)) + 1):
            for sd in MODE_SDS:
                surface = mode_polydata(model, faces, mode, sd, space=space)
                save_polydata(surface, folder / f"{prefix}_mode{mode}_{sd:+g}sd.vtp")
    shown = min(n_modes, len(cm.models["shape"].variances))
    if shown:
        title = f"{cm.bone} {cm.side}: shape modes"
        render_shape_modes(cm.models["shape"], faces, folder / f"{stem}_modes.png", modes=shown, title=title)
