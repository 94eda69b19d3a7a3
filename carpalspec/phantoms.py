"""Generated (synthetic) shapes: spheres for analytic tests, seeded bone-like phantoms.

Everything here is synthetic and named so (``synthetic-...``) wherever it
appears in results.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ._repr import summarised
from .mesh import Mesh

__all__ = [
    "PHANTOM_BONES",
    "PhantomSubject",
    "bone_phantom",
    "ct_like_surface",
    "fibonacci_sphere",
    "icosphere",
    "local_bump",
    "marching_cubes_ellipsoid",
    "needle_icosphere",
    "phantom_bone",
    "phantom_subjects",
    "unit_square",
    "write_phantom_cohort",
]


def icosphere(level: int = 4, *, radius: float = 1.0) -> Mesh:
    """An icosphere: an icosahedron split ``level`` times, projected to the sphere.

    Parameters
    ----------
    level : int
        ``10 * 4**level + 2`` vertices (level 5: 10242).
    radius : float

    Returns
    -------
    Mesh
    """
    if not (isinstance(level, (int, np.integer)) and 0 <= level <= 8):
        raise ValueError(f"level must be an integer in [0, 8], got {level!r}")
    V, F = _unit_icosphere(int(level))
    return Mesh(radius * V, F, f"synthetic-icosphere-{level}")


def fibonacci_sphere(n_vertices: int) -> Mesh:
    """Unit sphere with exactly ``n_vertices`` near-uniform vertices (Fibonacci lattice, convex hull).

    For phantoms of any size (the icosphere only has ``10 * 4**level + 2``); faces are oriented
    outward.

    Parameters
    ----------
    n_vertices : int

    Returns
    -------
    Mesh
    """
    if not (isinstance(n_vertices, (int, np.integer)) and n_vertices >= 12):
        raise ValueError(f"n_vertices must be an integer >= 12, got {n_vertices!r}")
    V, F = _unit_fibonacci(int(n_vertices))
    return Mesh(V, F, f"synthetic-fibonacci-sphere-{n_vertices}")


def unit_square(m: int) -> Mesh:
    """The unit square in the plane z = 0 as an (m + 1) x (m + 1) grid, each cell cut into two triangles.

    An open surface whose spectra are known: ``pi^2 (i^2 + j^2)``, i, j >= 1 under a Dirichlet
    condition, i, j >= 0 under the natural one.

    Parameters
    ----------
    m : int
        Cells per side.

    Returns
    -------
    Mesh
    """
    x, y = np.meshgrid(np.linspace(0, 1, m + 1), np.linspace(0, 1, m + 1), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    idx = np.arange((m + 1) ** 2).reshape(m + 1, m + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return Mesh(V, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]), f"unit_square_{m}")


def needle_icosphere(level: int = 3, *, split: float = 1e-8) -> Mesh:
    """An icosphere one of whose edges is split very near one end: two needle triangles.

    The same surface (the new vertex lies on the old edge), whose cotangent weights reach
    ~1/split; its spectrum equals the icosphere's up to rounding.

    Parameters
    ----------
    level : int
    split : float
        Where the edge is split, as a share of its length from one end.

    Returns
    -------
    Mesh
    """
    V, F = (np.array(a) for a in _unit_icosphere(int(level)))
    a, b = F[0, 0], F[0, 1]
    new = len(V)
    V = np.vstack([V, V[a] + split * (V[b] - V[a])])
    out = []
    for face in F:
        for j in range(3):
            u, w, x = face[j], face[(j + 1) % 3], face[(j + 2) % 3]
            if {u, w} == {a, b}:  # the two faces on the edge, each cut in two, orientation kept
                out += [(u, new, x), (new, w, x)]
                break
        else:
            out.append(tuple(face))
    return Mesh(V, np.array(out, dtype=np.int64), f"synthetic-needle-icosphere-{level}")


def marching_cubes_ellipsoid(
    n: int = 56, *, level: float = 0.65, blur: float = 0.8, axes=(1.0, 1.2**-0.5, 0.8**-0.5)
) -> Mesh:
    """The marching-cubes surface of a blurred voxelised ellipsoid, as segmented CT masks give.

    The ellipsoid (semi-axes ``axes``) is voxelised on an ``n``-cubed grid spanning [-1.3, 1.3],
    smoothed by a Gaussian of ``blur`` voxels and contoured at ``level`` (off 0.5, as a threshold
    between bone and background is). Where the surface passes close to a voxel centre, marching
    cubes leaves sliver triangles: at the defaults, smallest angle 6e-4 degrees and stiffness
    entries of 5e4.

    Parameters
    ----------
    n : int
    level : float
    blur : float
    axes : (3,) tuple of float

    Returns
    -------
    Mesh
    """
    x = np.linspace(-1.3, 1.3, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    inside = (X / axes[0]) ** 2 + (Y / axes[1]) ** 2 + (Z / axes[2]) ** 2 < 1.0
    return _contour(
        inside,
        x[1] - x[0],
        (x[0],) * 3,
        level=level,
        blur=blur,
        name=f"synthetic-marching-cubes-{n}-{level:g}-{blur:g}",
    )


def ct_like_surface(mesh: Mesh, *, voxel: float = 0.25, level: float = 0.4, blur: float = 1.0) -> Mesh:
    """What a CT segmentation of a mesh gives, sliver triangles included.

    Its inside (winding number > 1/2) on a grid of ``voxel``, blurred by ``blur`` voxels, contoured
    at ``level`` by marching cubes, as in real marching-cubes surfaces of CT masks.

    Parameters
    ----------
    mesh : Mesh
    voxel : float
        [mesh units].
    level : float
    blur : float
        Voxels.

    Returns
    -------
    Mesh
    """
    import igl

    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    lo, hi = V.min(axis=0) - 3 * voxel, V.max(axis=0) + 3 * voxel  # padded: a closed surface
    axes = [np.arange(a, b, voxel) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = igl.fast_winding_number(V, F, grid).reshape([len(a) for a in axes]) > 0.5
    return _contour(
        inside, voxel, lo, level=level, blur=blur, name=f"{mesh.name} (CT-like, {voxel:g} voxels, level {level:g})"
    )


def _contour(inside: np.ndarray, spacing: float, origin, *, level: float, blur: float, name: str) -> Mesh:
    import pyvista as pv
    from scipy.ndimage import gaussian_filter

    volume = gaussian_filter(inside.astype(float), blur)
    grid = pv.ImageData(dimensions=volume.shape, spacing=(spacing,) * 3, origin=tuple(origin))
    grid.point_data["mask"] = volume.ravel(order="F")
    surface = grid.contour([level], scalars="mask", method="marching_cubes").clean()
    return Mesh(np.asarray(surface.points, dtype=np.float64), surface.faces.reshape(-1, 4)[:, 1:], name)


@lru_cache(maxsize=4)
def _unit_fibonacci(n: int):
    from scipy.spatial import ConvexHull

    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    theta = np.pi * (1.0 + np.sqrt(5.0)) * i
    r = np.sqrt(1.0 - z * z)
    V = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    F = ConvexHull(V).simplices.astype(np.int64)
    normals = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    inward = np.einsum("ij,ij->i", normals, V[F].mean(axis=1)) < 0
    F[inward] = F[inward][:, ::-1]
    V.flags.writeable = F.flags.writeable = False
    return V, F


@lru_cache(maxsize=4)
def _unit_icosphere(level: int):
    import igl

    V, F = igl.icosahedron()
    for _ in range(level):
        V, F = igl.upsample(V, F, 1)
        V /= np.linalg.norm(V, axis=1, keepdims=True)
    V.flags.writeable = F.flags.writeable = False
    return V, F


def bone_phantom(
    seed: int = 0,
    *,
    level: int = 4,
    axes=(1.4, 1.0, 0.8),
    roughness: float = 0.12,
    n_bumps: int = 6,
    size: float = 10.0,
) -> Mesh:
    """A seeded bone-like closed surface without symmetries.

    An ellipsoid with semi-axes ``size * axes`` [mm], its radius modulated by ``n_bumps`` smooth
    Gaussian bumps of relative height up to ``roughness`` at random directions. Genus 0.

    Parameters
    ----------
    seed : int
    level : int
        Of the icosphere it is made from (2562 vertices at 4).
    axes : (3,) tuple of float
    roughness : float
    n_bumps : int
    size : float
        mm.

    Returns
    -------
    Mesh
    """
    rng = np.random.default_rng(seed)
    sphere = icosphere(level)
    U = np.array(sphere.vertices)
    centres = rng.standard_normal((n_bumps, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    heights = roughness * rng.uniform(-1.0, 1.0, n_bumps)
    widths = rng.uniform(0.3, 0.7, n_bumps)
    cosines = U @ centres.T
    radius = 1.0 + (heights * np.exp(-(1.0 - cosines) / widths**2)).sum(axis=1)
    V = size * U * radius[:, None] * np.asarray(axes, dtype=float)
    return Mesh(V, sphere.faces, f"synthetic-bone-{seed}")


# Bone-like semi-axes [mm] (half of typical length, width, height) of the nine
# bones of the paper's study. Proportions only: these are not anatomy.
PHANTOM_BONES = {
    "capitate": (12.5, 7.5, 9.0),
    "hamate": (11.0, 8.5, 7.0),
    "lunate": (9.0, 7.5, 7.0),
    "pisiform": (6.0, 5.0, 4.5),
    "scaphoid": (13.5, 6.5, 6.0),
    "trapezium": (10.0, 8.5, 6.5),
    "trapezoid": (7.5, 6.0, 5.0),
    "triquetrum": (8.5, 6.5, 5.5),
    "metacarpal1": (20.0, 6.0, 5.5),
}
_N_BUMPS = 8


@summarised
@dataclass(frozen=True)
class PhantomSubject:
    """One synthetic subject.

    Parameters
    ----------
    subject : str
        ``S01``, ``S02``, ...
    group : str
    group_index : int
        The group's position (0: the first group, whose bones carry no effect).
    age : int
    scale : float
        The overall scale shared by the subject's bones.
    index : int
        The subject's position, which seeds its bones.
    """

    subject: str
    group: str
    group_index: int
    age: int
    scale: float
    index: int


def phantom_subjects(
    n_per_group: int = 10, *, groups=("female", "male"), size_effect: float = 0.10, seed: int = 0
) -> list[PhantomSubject]:
    """Subjects ``S01, S02, ...``, ``n_per_group`` in each group.

    Each subject's bones share one overall scale, log-normal with 7% spread; every group after the
    first is ``1 + size_effect`` times larger on average (``size_effect=0.10``: 10% larger linear
    size, 21% larger area).

    Parameters
    ----------
    n_per_group : int
    groups : sequence of str
    size_effect : float
    seed : int

    Returns
    -------
    list of PhantomSubject
    """
    if n_per_group < 1:
        raise ValueError(f"n_per_group must be at least 1, got {n_per_group}")
    out = []
    for g, group in enumerate(groups):
        for j in range(n_per_group):
            index = g * n_per_group + j
            rng = np.random.default_rng([seed, index])
            scale = float(np.exp(0.07 * rng.standard_normal())) * (1.0 + size_effect * (g > 0))
            out.append(PhantomSubject(f"S{index + 1:02d}", group, g, int(rng.integers(20, 30)), scale, index))
    return out


def _bumps(b: int, seed: int):
    """``(centres, heights, widths)`` of the bumps of bone number ``b``, the same for everyone."""
    base = np.random.default_rng([seed, 1000 + b])
    centres = base.standard_normal((_N_BUMPS, 3))
    centres /= np.linalg.norm(centres, axis=1, keepdims=True)
    return centres, 0.12 * base.uniform(-1.0, 1.0, _N_BUMPS), base.uniform(0.35, 0.7, _N_BUMPS)


def local_bump(bone: str, directions: np.ndarray, seed: int = 0) -> np.ndarray:
    """The profile (0 to 1) of the bump that ``local_effect`` raises on a phantom bone.

    Where it exceeds 1/2 is the region a local test should find.

    Parameters
    ----------
    bone : str
    directions : (n, 3) float array
        Unit-sphere directions: the template sphere's vertices of a phantom mesh.
    seed : int

    Returns
    -------
    (n,) float64 array
    """
    centres, _, widths = _bumps(list(PHANTOM_BONES).index(bone), seed)
    return np.exp(-(1.0 - directions @ centres[0]) / widths[0] ** 2)


def phantom_bone(
    bone: str,
    subject: PhantomSubject,
    side: str = "right",
    *,
    shape_effect: float = 0.05,
    side_effect: float = 0.0,
    local_effect: float = 0.0,
    level: int = 4,
    n_vertices: int | None = None,
    seed: int = 0,
) -> Mesh:
    """One synthetic bone of one subject: a bone-typical ellipsoid deformed by a smooth field.

    The base shape of ``bone`` is an ellipsoid with :data:`PHANTOM_BONES` semi-axes whose radius
    carries 8 Gaussian bumps at bone-specific directions. Each subject varies each semi-axis (5%
    log-normal) and each bump height (0.03 of the radius); the two sides of one subject differ by a
    tenth of that (left bones are generated as already mirrored, like the Moore et al. database).
    Deterministic in ``(seed, subject, bone, side)``.

    Parameters
    ----------
    bone : str
    subject : PhantomSubject
    side : {"right", "left"}
    shape_effect : float
        Every group after the first has its semi-axes stretched by
        ``(1 + shape_effect, 1, 1 / (1 + shape_effect))``: a shape effect, unlike the subject's
        overall scale.
    side_effect : float
        Stretches the left bones the same way.
    local_effect : float
        Raises the first bump of every group after the first by this fraction of the radius (a
        difference in one place; :func:`local_bump` says where).
    level : int
        Of the icosphere (2562 vertices at 4).
    n_vertices : int, optional
        A Fibonacci sphere of this many vertices instead.
    seed : int

    Returns
    -------
    Mesh
    """
    names = list(PHANTOM_BONES)
    if bone not in PHANTOM_BONES:
        raise ValueError(f"unknown phantom bone {bone!r} (known: {', '.join(names)})")
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    b = names.index(bone)
    centres, heights, widths = _bumps(b, seed)

    person = np.random.default_rng([seed, subject.index, b])
    log_axes = 0.05 * person.standard_normal(3)
    heights = heights + 0.03 * person.standard_normal(_N_BUMPS)
    if side == "left":
        noise = np.random.default_rng([seed, subject.index, b, 1])
        log_axes = log_axes + 0.005 * noise.standard_normal(3)
        heights = heights + 0.003 * noise.standard_normal(_N_BUMPS)
    if subject.group_index > 0:
        heights[0] += local_effect
    direction = np.array([1.0, 0.0, -1.0])
    stretch = np.log1p(shape_effect) * direction * (subject.group_index > 0)
    if side == "left":
        stretch = stretch + np.log1p(side_effect) * direction
    axes = np.asarray(PHANTOM_BONES[bone]) * np.exp(log_axes + stretch) * subject.scale

    sphere = icosphere(level) if n_vertices is None else fibonacci_sphere(n_vertices)
    U = np.array(sphere.vertices)
    radius = 1.0 + (heights * np.exp(-(1.0 - U @ centres.T) / widths**2)).sum(axis=1)
    name = f"synthetic-{subject.subject}-{side}-{bone}"
    return Mesh(U * radius[:, None] * axes, sphere.faces, name)


def write_phantom_cohort(
    folder,
    *,
    n_per_group: int = 10,
    groups=("female", "male"),
    size_effect: float = 0.10,
    shape_effect: float = 0.05,
    side_effect: float = 0.0,
    local_effect: float = 0.0,
    bones=tuple(PHANTOM_BONES),
    sides=("right", "left"),
    level: int = 4,
    n_vertices: int | None = None,
    seed: int = 0,
) -> Path:
    """Write a synthetic cohort (``<subject>_<side>_<bone>.vtp``) and its ``manifest.csv``.

    The manifest has ``path, subject, group, side, bone, age, synthetic`` (``synthetic`` is ``True``
    on every row), and every file written carries the mark. ``size_effect=0, shape_effect=0`` gives a
    null cohort.

    Parameters
    ----------
    folder : str or Path
    n_per_group : int
    groups : sequence of str
    size_effect, shape_effect, side_effect, local_effect : float
        See :func:`phantom_subjects` and :func:`phantom_bone`.
    bones : sequence of str
    sides : sequence of {"right", "left"}
    level : int
    n_vertices : int, optional
    seed : int

    Returns
    -------
    Path
        The manifest.
    """
    from ._files import atomic_write, marked_synthetic, write_csv
    from .io import save_mesh

    folder = Path(folder)
    parameters = dict(n_per_group=n_per_group, groups=list(groups), size_effect=size_effect, shape_effect=shape_effect,
                      side_effect=side_effect, local_effect=local_effect, bones=list(bones), sides=list(sides),
                      level=level, n_vertices=n_vertices, seed=seed, generator=PHANTOM_VERSION)  # fmt: skip
    with marked_synthetic():  # every mesh, the manifest and the stamp say synthetic
        if _written_before(folder, parameters):
            return folder / "manifest.csv"
        rows = []
        for subject in phantom_subjects(n_per_group, groups=groups, size_effect=size_effect, seed=seed):
            for bone in bones:
                for side in sides:
                    mesh = phantom_bone(
                        bone,
                        subject,
                        side,
                        shape_effect=shape_effect,
                        side_effect=side_effect,
                        local_effect=local_effect,
                        level=level,
                        n_vertices=n_vertices,
                        seed=seed,
                    )
                    name = f"{subject.subject}_{side}_{bone}.vtp"
                    save_mesh(folder / name, mesh)
                    rows.append(
                        {
                            "path": name,
                            "subject": subject.subject,
                            "group": subject.group,
                            "side": side,
                            "bone": bone,
                            "age": subject.age,
                            "synthetic": True,
                        }
                    )
        manifest = folder / "manifest.csv"
        write_csv(manifest, rows)
        names = [r["path"] for r in rows] + ["manifest.csv"]
        with atomic_write(folder / COHORT_STAMP) as handle:  # last: a cohort cut short has no stamp
            json.dump({"synthetic": True, "parameters": parameters, "files": {n: _sha256(folder / n) for n in names}},
                      handle)  # fmt: skip
        return manifest


# Bumped whenever phantom_bone or phantom_subjects change what they generate: a cohort written by
# another generator is written again.
PHANTOM_VERSION = 2  # 2: every file carries the synthetic mark
COHORT_STAMP = ".phantom_cohort.json"


def _sha256(path: Path) -> str:
    from ._files import read_regular

    return hashlib.sha256(read_regular(path)).hexdigest()


def _written_before(folder: Path, parameters: dict) -> bool:
    """Whether ``folder`` holds the cohort of ``parameters`` as written, every file unchanged
    (a rerun of the main job need not generate and write 360 meshes again)."""
    from ._files import read_regular

    try:
        stamp = json.loads(read_regular(folder / COHORT_STAMP))
        files = stamp["files"]
        return (
            stamp["parameters"] == parameters
            and all(Path(name).name == name for name in files)  # names in the folder, nothing beyond it
            and all(_sha256(folder / name) == digest for name, digest in files.items())
        )
    except (OSError, ValueError, KeyError, TypeError):  # no stamp, another run's, a file gone or edited
        return False
