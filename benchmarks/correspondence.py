"""Correspondence benchmark: accuracy and time of carpalspec.correspond, its ZoomOut option, and
pyfmaps' ZoomOut (``pip install pyfmaps``, optional), interleaved on the same pairs.

Pairs with known correspondence: phantom bones of two subjects on one 15,000-vertex Fibonacci
sphere (vertex i of one is vertex i of the other; the meshes share a frame: prealign "none"),
and each MyoSim bone (../shared/meshes, when present) against a copy of itself decimated to a
half, rotated, rescaled by 1.3 and vertex-shuffled. Error: mean distance between the mapped and
the true point over sqrt(target area). The ZoomOut rows start from the same aligned
closest-vertex map and use the same eigenbases (40 eigenfunctions, computed once per pair and
not timed; their time is the "eigenbases" column).

    python benchmarks/correspondence.py [--repeats 3] [--pairs 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"


def phantom_pairs(count: int):
    from carpalspec.phantoms import PHANTOM_BONES, phantom_bone, phantom_subjects

    subjects = phantom_subjects(10)
    for bone in list(PHANTOM_BONES)[:count]:
        a, b = (phantom_bone(bone, subjects[i], n_vertices=15000) for i in (0, 10))
        yield f"phantom {bone}", a, b, b.vertices, "none"


def real_pairs():
    import fast_simplification
    import igl

    from carpalspec import Mesh, load_mesh, repair

    rng = np.random.default_rng(0)
    for path in sorted(SHARED.glob("arm_r_*.stl")):
        mesh = repair(load_mesh(path)).mesh  # the pisiform has two non-manifold edges
        V, F = fast_simplification.simplify(np.array(mesh.vertices), np.array(mesh.faces), target_reduction=0.5)
        copy = repair(Mesh(V, F, "copy")).mesh
        R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
        R *= np.sign(np.linalg.det(R))
        order = rng.permutation(copy.n_vertices)
        moved = Mesh((1.3 * copy.vertices @ R.T)[order], np.argsort(order)[copy.faces], "copy")
        truth = igl.point_mesh_squared_distance(1.3 * mesh.vertices @ R.T, moved.vertices, moved.faces)[2]
        yield path.stem, mesh, moved, truth, "axes"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pairs", type=int, default=3, help="phantom pairs (bones)")
    args = parser.parse_args()

    from scipy.spatial import cKDTree

    from carpalspec.correspondence.dense import _on_triangles, align, correspond, unit_area_basis, zoomout
    from carpalspec.mesh import surface_area

    try:
        from pyFM.refine.zoomout import zoomout_refine
    except ImportError:
        zoomout_refine = None
        print("pyfmaps is not installed: its rows are left out (pip install pyfmaps)")
    pairs = list(phantom_pairs(args.pairs)) + (list(real_pairs()) if SHARED.is_dir() else [])
    print(
        f"{'pair':<22} {'n':>6} {'closest err':>11} {'s':>6} {'zoomout err':>11} {'s':>6} "
        f"{'pyfmaps err':>11} {'s':>6} {'eigenbases s':>12}"
    )
    for name, a, b, truth, prealign in pairs:
        scale = np.sqrt(surface_area(b))
        start = time.perf_counter()
        bases = unit_area_basis(a, 40), unit_area_basis(b, 40)
        t_basis = time.perf_counter() - start
        times = {"closest": [], "zoomout": [], "pyfmaps": []}
        errors = {}
        for _ in range(args.repeats):  # interleaved: the three one after the other
            start = time.perf_counter()
            corr = correspond(a, b, prealign=prealign)
            times["closest"].append(time.perf_counter() - start)
            errors["closest"] = np.linalg.norm(corr.points - truth, axis=1).mean() / scale
            alignment = align(a, b, prealign=prealign)
            vertex = cKDTree(b.vertices).query(alignment.apply(a.vertices))[1]
            (Pa, Ma, _), (Pb, _, _) = bases
            start = time.perf_counter()
            samples = np.random.default_rng(0).choice(len(Pa), min(2000, len(Pa)), replace=False)
            C, v = zoomout(Pa, Pb, Ma, vertex, samples=samples)
            triangle, bary = _on_triangles(Pa @ C, Pb, b.faces, v)
            times["zoomout"].append(time.perf_counter() - start)
            points = np.einsum("ij,ijk->ik", bary, b.vertices[b.faces[triangle]])
            errors["zoomout"] = np.linalg.norm(points - truth, axis=1).mean() / scale
            if zoomout_refine is not None:
                # pyfmaps: maps from shape 1 to 2 with p2p from 2 to 1; our source is its shape 2.
                start = time.perf_counter()
                C0 = np.linalg.lstsq(Pa[:, :7], Pb[vertex, :7], rcond=None)[0]  # pyfmaps FM_12, shape 1 = b
                _, p2p = zoomout_refine(C0, Pb, Pa, nit=34, step=1, return_p2p=True, verbose=False)
                times["pyfmaps"].append(time.perf_counter() - start)
                errors["pyfmaps"] = np.linalg.norm(b.vertices[p2p] - truth, axis=1).mean() / scale
        cells = [
            f"{errors[k]:>11.2e} {np.median(times[k]):>6.2f}" if times[k] else f"{'-':>11} {'-':>6}"
            for k in ("closest", "zoomout", "pyfmaps")
        ]
        print(f"{name:<22} {a.n_vertices:>6} {' '.join(cells)} {t_basis:>12.2f}", flush=True)


if __name__ == "__main__":
    main()
