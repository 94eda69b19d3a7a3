"""Power of the per-vertex maps on real bones: TFCE against max-t, the default of ``study --local``'s
conclusion chosen by it.

Each replicate: ``--subjects`` + ``--subjects`` copies of a real MyoSim bone (../shared/meshes, in mm),
each stretched along its axes by 3% (log-normal: the subjects' variation), the second group's with a
Gaussian bump of ``--height`` x sqrt(area) and SD ``--width`` x sqrt(area) along the normals, each
remeshed (decimated 10-40%), turned and moved; then what ``study --local`` computes of a cell (two
correspondences, resistant Procrustes, normal displacements, :func:`vertex_tests` with
``--permutations`` relabellings). A replicate detects the bump when a vertex within its half-height
is at p_FWE < 0.05; a false positive is a vertex at p_FWE < 0.05 where the bump is below a tenth of
its height.

    python benchmarks/local_power.py [--bones scaphoid,trapezium,lunate] [--replicates 20]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"


def replicate(mesh, rng, *, n: int, height: float, width: float, variation: float = 0.03):
    """``(meshes, code, the bump's profile on the first mesh's vertices)``: the first mesh is the first
    template, so its vertices are the mean bone's."""
    import fast_simplification

    from carpalspec.mesh import Mesh, repair, surface_area, vertex_normals

    V0, F0 = np.array(mesh.vertices, float), np.array(mesh.faces)
    size = np.sqrt(surface_area(mesh))
    centre = V0[np.argmax(V0[:, 0])]
    profile = np.exp(-np.sum((V0 - centre) ** 2, axis=1) / (2 * (width * size) ** 2))
    meshes, code = [], np.repeat([0, 1], n)
    for i, g in enumerate(code):
        mid = V0.mean(axis=0)
        V = mid + (V0 - mid) * np.exp(variation * rng.standard_normal(3))
        if g:
            V = V + height * size * profile[:, None] * vertex_normals(V, F0)
        Vd, Fd = fast_simplification.simplify(V, F0, target_reduction=rng.uniform(0.1, 0.4))
        remeshed = repair(Mesh(Vd, Fd, f"s{i}")).mesh
        q = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        R = q * np.sign(np.linalg.det(q))
        t = 5 * rng.standard_normal(3)
        meshes.append(Mesh(remeshed.vertices @ R.T + t, remeshed.faces, f"s{i}"))
        if i == 0:  # the first copy (no bump) carries the profile from its nearest original vertex
            first = profile[np.argmin(((remeshed.vertices[:, None] - V[None]) ** 2).sum(-1), axis=1)]
    return meshes, code, first


def maps(meshes, code, permutations: int, seed: int):
    from carpalspec.correspondence import local
    from carpalspec.mesh import Mesh, vertex_areas

    cohort = local.on_template(meshes[0], meshes)
    # The first template is the first copy, so its vertices carry the bump's profile to the mean bone.
    mean = local.procrustes(cohort.positions).mean
    cohort = local.on_template(Mesh(mean, cohort.faces, "mean"), meshes)
    shape = local.procrustes(cohort.positions)
    D = local.normal_displacement(shape, cohort.faces)
    areas = vertex_areas(shape.mean, cohort.faces)
    return local.vertex_tests(
        D, shape.aligned - shape.mean, code, cohort.faces, areas, n_permutations=permutations, seed=seed
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bones", default="scaphoid,trapezium,lunate")
    parser.add_argument("--subjects", type=int, default=6, help="per group")
    parser.add_argument("--height", type=float, default=0.02, help="of the bump, x sqrt(area)")
    parser.add_argument("--width", type=float, default=0.08, help="SD of the bump, x sqrt(area)")
    parser.add_argument("--replicates", type=int, default=20)
    parser.add_argument("--permutations", type=int, default=200)
    args = parser.parse_args()
    if not SHARED.is_dir():
        raise SystemExit(f"the real meshes are not at {SHARED}")
    from carpalspec.io import load_mesh
    from carpalspec.mesh import Mesh

    print(f"{args.subjects} + {args.subjects} copies, bump {args.height} x sqrt(area) high, SD {args.width}")
    print(f"{'bone':10s} {'TFCE power':>11s} {'max-t power':>12s} {'TFCE false':>11s} {'max-t false':>12s} {'s':>6s}")
    for bone in args.bones.split(","):
        real = load_mesh(SHARED / f"{bone}.stl")
        mesh = Mesh(real.vertices * 1000, real.faces, bone)
        rng = np.random.default_rng(0)
        found = {"tfce": [], "max-t": []}
        false = {"tfce": [], "max-t": []}
        start = time.perf_counter()
        for r in range(args.replicates):
            meshes, code, profile = replicate(mesh, rng, n=args.subjects, height=args.height, width=args.width)
            tests = maps(meshes, code, args.permutations, seed=r)
            for name, p in (("tfce", tests.p_tfce), ("max-t", tests.p_fwe)):
                significant = p < 0.05
                found[name].append(bool(np.any(significant & (profile > 0.5))))
                false[name].append(bool(np.any(significant & (profile < 0.1))))
        seconds = time.perf_counter() - start
        print(
            f"{bone:10s} {np.mean(found['tfce']):11.2f} {np.mean(found['max-t']):12.2f} "
            f"{np.mean(false['tfce']):11.2f} {np.mean(false['max-t']):12.2f} {seconds:6.0f}"
        )


if __name__ == "__main__":
    main()
