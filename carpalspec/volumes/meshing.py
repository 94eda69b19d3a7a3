"""Label volumes to closed bone surfaces, in physical coordinates.

Per label: the largest 6-connected component of its voxels (specks dropped, with a note),
cavities filled, padded by background where it touches the image border; the indicator
blurred by a Gaussian of ``BLUR_VOXELS`` and contoured at 1/2 by marching cubes (no staircase),
in LPS mm through the volume's affine; one offset along the normals restores the label's
volume (the blur moves a curved boundary inward); then decimated (quadric error,
fast-simplification) to the target resolution, and relaxed tangentially on the dense contour,
which removes the sliver triangles of marching cubes and of decimation. The surface is written
in the file's own frame (NIfTI RAS, NRRD its ``space``, MetaImage LPS) or the one asked.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..errors import MeshingError
from ..mesh import FRAMES, Mesh, check_mesh, enclosed_volume, face_areas, repair
from .read import LabelVolume, as_label_volume, read_label_volume

BLUR_VOXELS = 1.0
PAD_VOXELS = 3
# Vertices of each surface unless told otherwise: see the README ("From label volumes to
# meshes") for the tessellation measurement behind it.
DEFAULT_TARGET_VERTICES = 8000
RELAX_STEPS = 8
RELAX_RATE = 0.5


def parse_label_map(text: str) -> dict[int, str]:
    """A label map from its text: ``"2=trapezium,3=scaphoid"`` gives ``{2: "trapezium", 3: "scaphoid"}``.

    Parameters
    ----------
    text : str

    Returns
    -------
    dict of int to str

    Raises
    ------
    ValueError
        For a map that is not ``N=NAME,...`` with non-zero integer labels, each once.
    """
    out = {}
    for item in text.split(","):
        value, sep, bone = item.partition("=")
        bone = bone.strip()
        try:
            number = int(value)
        except ValueError:
            number = None
        if not sep or number is None or not bone:
            raise ValueError(f"not LABEL=BONE: {item.strip()!r} (e.g. 2=trapezium,3=scaphoid)")
        if number == 0:
            raise ValueError("label 0 is the background")
        if number in out:
            raise ValueError(f"label {number} is given twice")
        if bone in out.values():
            raise ValueError(f"bone {bone!r} is given to two labels")
        if not re.fullmatch(r"[\w.-]+", bone):
            raise ValueError(f"bone name {bone!r}: letters, digits, '.', '-' and '_' only (it names files)")
        out[number] = bone
    return out


def read_label_table(path) -> dict[int, str]:
    """A label map from a CSV with columns ``label`` and ``bone``.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict of int to str

    Raises
    ------
    ValueError
        Naming the file and the row.
    """
    import pandas as pd

    try:
        table = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV ({exc})") from None
    if not {"label", "bone"} <= set(table.columns):
        raise ValueError(f"{path}: needs columns 'label' and 'bone', has {', '.join(table.columns)}")
    if not len(table):
        raise ValueError(f"{path}: no rows")
    try:
        return parse_label_map(",".join(f"{a.strip()}={b.strip()}" for a, b in zip(table["label"], table["bone"])))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


@summarised
@dataclass(frozen=True, eq=False)
class LabelSurface:
    """The surface of one label of a label volume.

    Parameters
    ----------
    mesh : Mesh
        Closed, in mm, in the frame its ``space`` names.
    label : int
        The label value.
    bone : str
        The name it was given.
    row : dict
        Its ``meshing.csv`` row (voxels, volumes, area, vertices, smallest angle, genus, ...).
    notes : tuple of str
        What the meshing did that is worth knowing (specks dropped, cavities filled, repairs).
    """

    mesh: Mesh
    label: int
    bone: str
    row: dict
    notes: tuple[str, ...]

    @property
    def space(self) -> str:
        """The frame of the surface (``"RAS"`` or ``"LPS"``): the mesh's own."""
        return self.mesh.space


def label_surfaces(
    source,
    labels: dict | None = None,
    *,
    target_vertices: int | None = None,
    edge_length: float | None = None,
    space: str | None = None,
) -> list[LabelSurface]:
    """One closed surface per label of a label volume.

    Each label is meshed alone: its largest component, cavities filled, blurred by a voxel and
    contoured at 1/2, its volume restored, decimated and relaxed (see the module docstring).

    Parameters
    ----------
    source : str, Path, LabelVolume, nibabel image or (labels, affine)
        A path (NIfTI, NRRD, MetaImage; see :mod:`carpalspec.volumes.read`), a
        :class:`~carpalspec.volumes.read.LabelVolume`, a nibabel image, or an (ni, nj, nk) label
        array with its (4, 4) affine (:func:`~carpalspec.volumes.read.as_label_volume`).
    labels : dict of int to str, optional
        ``{label value: bone name}``; by default every non-zero label, named by the file's
        segment names or ``label<N>``.
    target_vertices : int, optional
        Vertices per surface (default :data:`DEFAULT_TARGET_VERTICES`).
    edge_length : float, optional
        Or the resolution as a mean edge length, mm.
    space : {"RAS", "LPS"}, optional
        The frame of the surfaces; by default the file's own (NIfTI RAS, NRRD its ``space``,
        MetaImage LPS), where every tool of that format puts it.

    Returns
    -------
    list of LabelSurface
        In the order of ``labels``.

    Raises
    ------
    MeshingError
        For a label absent from the volume, or a surface that cannot be made closed.
    """
    volume = as_label_volume(source)
    present = [int(v) for v in np.unique(volume.labels) if v != 0]
    labels = default_labels(volume, present) if labels is None else labels
    missing = sorted(set(labels) - set(present))
    if missing:
        raise MeshingError(
            f"{volume.source}: label {', '.join(map(str, missing))} not in the volume "
            f"(it holds {', '.join(map(str, present)) or 'no labels'})"
        )
    surfaces = [
        surface_of_label(volume, value, bone, target_vertices=target_vertices, edge_length=edge_length, space=space)
        for value, bone in labels.items()
    ]
    return _with_overlaps(volume, surfaces)


def _with_overlaps(volume: LabelVolume, surfaces: list[LabelSurface]) -> list[LabelSurface]:
    """Each surface with :func:`overlap_depths` against every other one."""
    for i in range(len(surfaces)):
        for j in range(i + 1, len(surfaces)):
            ij, ji = overlap_depths(volume, surfaces[i], surfaces[j])
            surfaces[i], surfaces[j] = (
                with_overlap(surfaces[i], surfaces[j].bone, ij),
                with_overlap(surfaces[j], surfaces[i].bone, ji),
            )
    return surfaces


def overlap_depths(volume: LabelVolume, a: LabelSurface, b: LabelSurface) -> tuple[float, float]:
    """How deep ``a``'s surface reaches into ``b``'s and ``b``'s into ``a``'s (mm; 0 where it does
    not). Each label is blurred and contoured alone, so two bones whose voxels touch get surfaces
    that cross by a fraction of a voxel where they meet. Surfaces whose boxes, grown by a voxel, do
    not meet are not looked into (a CT volume of 15 bones: 105 pairs, most of them apart)."""
    import igl

    grow = float(np.max(volume.spacing))
    lo = np.maximum(a.mesh.vertices.min(axis=0), b.mesh.vertices.min(axis=0)) - grow
    hi = np.minimum(a.mesh.vertices.max(axis=0), b.mesh.vertices.max(axis=0)) + grow
    if np.any(lo > hi):
        return 0.0, 0.0
    depths = []
    for one, other in ((a, b), (b, a)):
        V, W, G = one.mesh.vertices, other.mesh.vertices, other.mesh.faces
        inside = igl.fast_winding_number(W, G, V) > 0.5
        reach = np.sqrt(igl.point_mesh_squared_distance(V[inside], W, G)[0]) if inside.any() else [0.0]
        depths.append(float(np.max(reach)))
    return depths[0], depths[1]


def with_overlap(surface: LabelSurface, other: str, depth: float) -> LabelSurface:
    """``surface`` with its reach into bone ``other`` (``depth`` mm, from :func:`overlap_depths`) in
    its ``meshing.csv`` row (``overlap_depth``: the deepest, ``overlap_with``) and notes."""
    row = {"overlap_depth": 0.0, "overlap_with": "", **surface.row}
    if depth <= 0:
        return dataclasses.replace(surface, row=row)
    row["overlap_depth"] = max(float(row["overlap_depth"]), depth)
    row["overlap_with"] = "; ".join(filter(None, [row["overlap_with"], f"{other} {depth:.3g} mm"]))
    notes = (*surface.notes, f"reaches {depth:.3g} mm into {other} where the labels touch (each label is meshed alone)")
    return dataclasses.replace(surface, row={**row, "notes": "; ".join(notes)}, notes=notes)


def default_labels(volume: LabelVolume, present=None) -> dict[int, str]:
    """Every non-zero label, named by the file's segment names (made safe for file names) or ``label<N>``.

    Parameters
    ----------
    volume : LabelVolume
    present : iterable of int, optional
        The labels present, when the caller has listed them already.

    Returns
    -------
    dict of int to str
    """
    if present is None:
        present = [int(v) for v in np.unique(volume.labels) if v != 0]
    return {v: re.sub(r"[^\w.-]+", "_", volume.names.get(v, "")).strip("_") or f"label{v}" for v in present}


def surface_of_label(
    volume: LabelVolume,
    value: int,
    bone: str,
    *,
    target_vertices: int | None = None,
    edge_length: float | None = None,
    space: str | None = None,
) -> LabelSurface:
    """The surface of the voxels labelled ``value`` (see the module docstring).

    Parameters
    ----------
    volume : LabelVolume
    value : int
        The label.
    bone : str
        Its name, in the surface's name and messages.
    target_vertices : int, optional
    edge_length : float, optional
    space : {"RAS", "LPS"}, optional
        As in :func:`label_surfaces`.

    Returns
    -------
    LabelSurface

    Raises
    ------
    MeshingError
    """
    frame = _frame(volume, space)
    name = f"{volume.source} [{bone}]"
    mask, offset, notes, dropped = bone_mask(volume, value, name)
    n_voxels = int(mask.sum())
    if n_voxels < 8:
        raise MeshingError(f"{name}: {n_voxels} voxels, too few for a surface")
    label_volume = n_voxels * volume.voxel_volume
    dense = _contour(mask, volume.affine, offset, label_volume, name)
    target = _target(dense, target_vertices, edge_length)
    mesh = _decimated(dense, target, name)
    mesh = _relaxed(mesh, dense)
    if mesh.n_vertices < 0.9 * target:  # the voxels are too coarse for the resolution asked: say so
        notes.append(
            f"{mesh.n_vertices} vertices, fewer than the {target} asked: voxels of "
            f"{' x '.join(f'{s:.3g}' for s in volume.spacing)} mm give no finer contour, and the GPS's "
            "tessellation error is larger than at the target (README: 0.5% at 2000 vertices)"
        )
    report = check_mesh(mesh)
    if not (report.ok and report.closed):
        fixed = repair(mesh, max_area_removed=0.01)
        mesh, report = fixed.mesh, fixed.report
        notes.append("decimation left defects, repaired: " + "; ".join(fixed.changes))
        if not (report.ok and report.closed):
            raise MeshingError(f"{name}: the surface is not a closed manifold ({'; '.join(report.problems)})")
    # Built in LPS (the affine's frame); RAS negates x and y, a rotation about z: faces keep their turn.
    mesh = Mesh(mesh.vertices * ([-1.0, -1.0, 1.0] if frame == "RAS" else 1.0), mesh.faces, mesh.name, frame)
    row = {
        "image": volume.source,
        "data_file": volume.data_file,
        "space": frame,
        "label": value,
        "bone": bone,
        "voxel_size": " ".join(f"{s:.6g}" for s in volume.spacing),
        "voxels": n_voxels,
        "label_volume": label_volume,
        "mesh_volume": enclosed_volume(mesh),
        "area": report.area,
        "vertices": mesh.n_vertices,
        "faces": mesh.n_faces,
        "smallest_angle": report.min_angle_degrees,
        "genus": report.genus,
        "components_dropped": dropped,
        "overlap_depth": 0.0,
        "overlap_with": "",
        "notes": "; ".join(notes),
    }
    return LabelSurface(mesh, value, bone, row, tuple(notes))


def _frame(volume: LabelVolume, space: str | None) -> str:
    frame = (space or volume.space).upper()
    if frame not in FRAMES:
        raise ValueError(f"space must be one of {', '.join(FRAMES)}, got {space!r}")
    return frame


def bone_mask(volume: LabelVolume, value: int, name: str):
    """The voxels of one bone: the label's largest 6-connected component, its cavities filled.

    Parameters
    ----------
    volume : LabelVolume
    value : int
        The label.
    name : str
        The bone, in the notes.

    Returns
    -------
    mask : (bi, bj, bk) bool array
        Within the label's bounding box grown by ``PAD_VOXELS`` (see :func:`cropped`).
    offset : (3,) float64 array
        The index in the volume of the box's first voxel.
    notes : list of str
        Specks dropped, cavities filled.
    dropped : int
        Components dropped.
    """
    from scipy import ndimage

    notes = []
    mask, offset = cropped(volume.labels == value, PAD_VOXELS)
    components, n = ndimage.label(mask)
    if n > 1:
        sizes = np.bincount(components.ravel())[1:]
        keep = int(np.argmax(sizes)) + 1
        notes.append(
            f"{n - 1} specks dropped ({int(sizes.sum() - sizes.max())} voxels, "
            f"{(sizes.sum() - sizes.max()) / sizes.sum():.2%} of the label)"
        )
        mask = components == keep
    filled = ndimage.binary_fill_holes(mask)
    if filled.sum() > mask.sum():
        notes.append(f"{int(filled.sum() - mask.sum())} voxels of cavities filled")
        mask = filled
    return mask, offset, notes, max(n - 1, 0)


def label_file_surface(
    path, label, bone: str = "", *, target_vertices: int | None = None, files: dict[str, bytes] | None = None
) -> LabelSurface:
    """The surface of one label of the label volume at ``path`` (a cohort row of a study).

    Parameters
    ----------
    path : str or Path
        The volume, named in every message.
    label : int
    bone : str
    target_vertices : int, optional
        Default :data:`DEFAULT_TARGET_VERTICES`.
    files : dict of str to bytes, optional
        The bytes of the volume and of its detached data file, by file name (a worker was sent
        them); read from private copies, since the readers need files.

    Returns
    -------
    LabelSurface

    Raises
    ------
    VolumeReadError, MeshingError
    """
    import tempfile
    from pathlib import Path

    from ..errors import VolumeReadError

    path = Path(path)
    try:
        value = int(label)
    except ValueError:
        raise MeshingError(f"{path}: label {label!r} is not an integer") from None
    if files is None:
        volume = read_label_volume(path)
    else:
        with tempfile.TemporaryDirectory() as folder:
            for name, data in files.items():
                if name in ("", ".", "..") or Path(name).name != name:  # volume_files gives plain names
                    raise VolumeReadError(f"{path}: {name!r} is not a plain file name")
                (Path(folder) / name).write_bytes(data)
            copy = Path(folder) / path.name
            try:
                volume = read_label_volume(copy)
            except VolumeReadError as exc:
                raise VolumeReadError(str(exc).replace(str(copy), str(path))) from None
        data_file = str(path.parent / Path(volume.data_file).name) if volume.data_file else ""
        volume = dataclasses.replace(volume, source=str(path), data_file=data_file)
    if not np.any(volume.labels == value):
        raise MeshingError(
            f"{path}: label {value}{f' ({bone})' if bone else ''} is not in the volume "
            f"(it holds {', '.join(str(v) for v in np.unique(volume.labels) if v) or 'no labels'})"
        )
    return surface_of_label(volume, value, bone or f"label{value}", target_vertices=target_vertices)


def cropped(mask: np.ndarray, pad: int, multiple: int = 1):
    """The mask within its bounding box grown by ``pad`` voxels (zeros beyond the image border).

    Parameters
    ----------
    mask : (ni, nj, nk) bool array
    pad : int
        Voxels of background around the mask.
    multiple : int
        The box's first voxel is a multiple of this in every index.

    Returns
    -------
    box : (bi, bj, bk) bool array
        One empty voxel for an empty mask.
    first : (3,) float64 array
        The index in the volume of the box's first voxel (float, for the affine).
    """
    hit = np.argwhere(mask)
    if not len(hit):
        return np.zeros((1, 1, 1), dtype=bool), np.zeros(3)
    lo = (hit.min(axis=0) - pad) // multiple * multiple
    hi = hit.max(axis=0) + 1 + pad
    box = np.zeros(tuple(hi - lo), dtype=bool)
    src_lo, src_hi = np.maximum(lo, 0), np.minimum(hi, mask.shape)
    box[tuple(slice(a - b, c - b) for a, b, c in zip(src_lo, lo, src_hi))] = mask[
        tuple(slice(a, c) for a, c in zip(src_lo, src_hi))
    ]
    return box, lo.astype(np.float64)


def _contour(mask: np.ndarray, affine: np.ndarray, offset: np.ndarray, label_volume: float, name: str) -> Mesh:
    import igl
    from scipy.ndimage import gaussian_filter

    field = gaussian_filter(mask.astype(np.float64), BLUR_VOXELS)
    nx, ny, nz = field.shape
    # libigl indexes the grid x fastest: S[x + nx*(y + ny*z)].
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), axis=-1)
    grid = grid.reshape(-1, 3, order="F").astype(np.float64)
    V, F, _ = igl.marching_cubes(np.ascontiguousarray(field.ravel(order="F")), grid, nx, ny, nz, 0.5)
    if not len(F):
        raise MeshingError(f"{name}: the blurred label has no level 1/2 (a label of a few voxels?)")
    V = (V + offset) @ affine[:3, :3].T + affine[:3, 3]
    mesh = repair(Mesh(V, F, name), max_area_removed=0.05).mesh  # merge marching cubes' seams, one component
    # Blurring moves a curved boundary inward by ~sigma^2 / (2 R) at level 1/2 (-1% of the volume
    # of a 10 mm ball at 0.5 mm voxels): one offset along the normals gives the label's volume back.
    V, F = np.array(mesh.vertices), mesh.faces
    shift = (label_volume - enclosed_volume(mesh)) / float(face_areas(V, F).sum())
    return Mesh(V + shift * igl.per_vertex_normals(V, F), F, name)


def _target(dense: Mesh, target_vertices, edge_length) -> int:
    if edge_length is not None:
        # Equilateral triangles of side h: area sqrt(3)/4 h^2 each, two faces per vertex.
        area = float(face_areas(dense.vertices, dense.faces).sum())
        return max(int(round(area / (np.sqrt(3) / 4 * edge_length**2) / 2)), 100)
    return DEFAULT_TARGET_VERTICES if target_vertices is None else int(target_vertices)


def _decimated(dense: Mesh, target: int, name: str) -> Mesh:
    import fast_simplification

    if dense.n_vertices <= target:
        return dense
    V, F = fast_simplification.simplify(
        np.array(dense.vertices, dtype=np.float64),
        np.array(dense.faces, dtype=np.int64),
        target_reduction=1.0 - target / dense.n_vertices,
    )
    return Mesh(V, F, name)


def _relaxed(mesh: Mesh, dense: Mesh) -> Mesh:
    """Tangential Laplacian relaxation, each step projected back onto the dense contour:
    the triangles even out (no slivers) and the surface stays where it was."""
    import igl
    import scipy.sparse as sp

    V, F = np.array(mesh.vertices), mesh.faces
    n = len(V)
    i, j = np.concatenate([F[:, 0], F[:, 1], F[:, 2]]), np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    adjacency = sp.coo_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
    adjacency.data[:] = 1.0
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    DV, DF = np.asarray(dense.vertices), np.asarray(dense.faces)
    for _ in range(RELAX_STEPS):
        normals = igl.per_vertex_normals(V, F)
        move = adjacency @ V / degree[:, None] - V
        move -= np.einsum("ij,ij->i", move, normals)[:, None] * normals  # tangential part only
        _, _, V = igl.point_mesh_squared_distance(V + RELAX_RATE * move, DV, DF)
    return Mesh(V, F, mesh.name)
