"""An honest repair: what can be fixed without inventing surface, and a refusal past that."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._repr import summarised
from ..errors import RepairError
from .check import MeshReport, check_mesh
from .core import Mesh, as_mesh
from .geometry import _areas_and_zero_area, enclosed_volume, face_areas
from .topology import _n_components, _nonmanifold_vertices, undirected_edges, unique_rows


@summarised
@dataclass(frozen=True, eq=False)
class RepairResult:
    """The repaired mesh and what :func:`repair` did to it.

    Parameters
    ----------
    mesh : Mesh
        The repaired mesh.
    changes : tuple of str
        One line per change made, in the order made.
    report : MeshReport
        :func:`check_mesh` of the repaired mesh: what remains.
    area_removed : float
        The share (0 to 1) of the surface removed, of the area the file's valid, distinct faces
        describe.
    """

    mesh: Mesh
    changes: tuple[str, ...]
    report: MeshReport
    area_removed: float = 0.0


# A repair removing more than this share of the area is worth telling; more than REPAIR_REFUSED
# means what is left is a fragment (a truncated file, a bone fused to another), not the bone.
REPAIR_NOTABLE = 0.01


REPAIR_REFUSED = 0.5


def repair(
    mesh,
    *,
    merge_tolerance: float = 0.0,
    remove_nonmanifold: bool = True,
    keep_largest_component: bool = True,
    orient: bool = True,
    max_area_removed: float | None = None,
) -> RepairResult:
    """Fix what can be fixed without inventing geometry, and say what changed.

    In order: drop faces with out-of-range indices or non-finite vertices; merge vertices closer
    than ``merge_tolerance`` (0: identical coordinates); drop faces with a repeated index, zero
    area, or duplicating another face; drop every face on a non-manifold edge (this opens small
    holes, which the Neumann condition then treats as boundary); keep the component with the
    largest area; drop unreferenced vertices; orient faces consistently, outward for a closed
    surface. Holes are not filled: that would invent surface.

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
        Anything :func:`as_mesh` takes.
    merge_tolerance : float
        Vertices closer than this (``[length units]``) are merged; 0 merges identical ones only.
    remove_nonmanifold : bool
        Drop the faces on non-manifold edges and at non-manifold vertices.
    keep_largest_component : bool
        Keep only the component of the largest area.
    orient : bool
        Orient the faces consistently (outward when closed).
    max_area_removed : float, optional
        A share (e.g. :data:`REPAIR_REFUSED`): refuse a repair that would remove more of the area.

    Returns
    -------
    RepairResult
        ``result.report`` says what remains.

    Raises
    ------
    RepairError
        When the repair would remove more than ``max_area_removed`` of the area (a fragment, not
        the bone).
    """
    mesh = as_mesh(mesh)
    V = np.array(mesh.vertices)
    F = np.array(mesh.faces)
    changes = []

    def drop(mask, why):
        nonlocal F
        if np.any(mask):
            changes.append(f"dropped {int(mask.sum())} faces: {why}")
            F = F[~mask]

    drop(~((F >= 0) & (F < len(V))).all(axis=1), "out-of-range vertex indices")
    drop(~np.isfinite(V[F]).all(axis=(1, 2)) if len(F) else np.zeros(0, bool), "non-finite vertex")

    if len(V):
        if merge_tolerance > 0:
            keys = np.round(V / merge_tolerance).astype(np.int64)
        else:
            keys = V
        _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
        inverse = inverse.reshape(-1)
        n_merged = len(V) - len(first)
        if n_merged:
            referenced_before = len(np.unique(F))
            F = first[inverse][F]
            merged = referenced_before - len(np.unique(F))
            if merged:
                changes.append(f"merged {merged} duplicate vertices")

    drop((F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0]), "repeated vertex index")
    if len(F):
        drop(_areas_and_zero_area(V, F)[1], "zero area")
        keep = unique_rows(np.sort(F, axis=1))[1]
        dup = np.ones(len(F), dtype=bool)
        dup[keep] = False
        drop(dup, "duplicate of another face")
    area_before = float(face_areas(V, F).sum()) if len(F) else 0.0

    if remove_nonmanifold and len(F):
        topology = undirected_edges(F)
        on_nm_edge = (topology.counts[topology.inverse] > 2).reshape(3, -1).any(axis=0)
        drop(on_nm_edge, "on a non-manifold edge")
        if len(F):
            bad = np.isin(F, _nonmanifold_vertices(F, undirected_edges(F))).any(axis=1)
            drop(bad, "at a non-manifold vertex")

    if keep_largest_component and len(F):
        _, label = _n_components(len(V), undirected_edges(F).edges)
        face_label = label[F[:, 0]]
        area_per = np.bincount(face_label, weights=face_areas(V, F))
        if np.count_nonzero(area_per) > 1:
            drop(face_label != np.argmax(area_per), "not in the largest connected component")

    used = np.unique(F)
    if len(used) < len(V):
        changes.append(f"removed {len(V) - len(used)} unreferenced vertices")
        remap = np.full(len(V), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        V, F = V[used], remap[F]

    if orient and len(F):
        F = _orient(V, F, changes)

    repaired = Mesh(V, F, mesh.name)
    removed = 1.0 - float(face_areas(V, F).sum()) / area_before if area_before > 0 else 0.0
    if max_area_removed is not None and removed > max_area_removed:
        raise RepairError(
            f"{mesh.name}: repair refused: it would remove {removed:.0%} of the surface area "
            f"({'; '.join(changes)}), leaving a fragment, not the bone (a truncated file? "
            "several bones in one file?)"
        )
    if not changes:
        changes.append("nothing to repair")
    return RepairResult(repaired, tuple(changes), check_mesh(repaired), max(removed, 0.0))


def _orient(V: np.ndarray, F: np.ndarray, changes: list) -> np.ndarray:
    """Consistent orientation per component (libigl BFS); outward when closed."""
    import igl

    out, _ = igl.bfs_orient(np.ascontiguousarray(F))
    if np.all(undirected_edges(out).counts == 2):  # closed: make the signed volume positive
        if enclosed_volume((V, out)) < 0:
            out = out[:, ::-1]
    # Count faces whose vertex cycle was reversed relative to the input.
    kept = np.zeros(len(F), dtype=bool)
    for shift in range(3):
        kept |= np.all(np.roll(out, shift, axis=1) == F, axis=1)
    flipped = int(np.sum(~kept))
    if flipped:
        changes.append(f"flipped {flipped} faces for a consistent (outward) orientation")
    return np.ascontiguousarray(out, dtype=np.int64)


def simplify(mesh, reduction: float) -> Mesh:
    """Quadric decimation removing ``reduction`` of the faces, then :func:`repair` (decimation can pinch).

    Parameters
    ----------
    mesh : Mesh, pyvista.PolyData or (V, F)
    reduction : float
        The share of the faces to remove, in (0, 1).

    Returns
    -------
    Mesh
    """
    import fast_simplification

    mesh = as_mesh(mesh)
    if not 0.0 < reduction < 1.0:
        raise ValueError(f"reduction must be in (0, 1), got {reduction!r}")
    V, F = fast_simplification.simplify(
        np.array(mesh.vertices),
        np.array(mesh.faces),  # writable copies
        target_reduction=reduction,
    )
    return repair(Mesh(V, F, f"{mesh.name} @{reduction:g}")).mesh
