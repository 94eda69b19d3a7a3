"""Solid spectra against LaPy's tetrahedral solver on the same tetrahedra, interleaved.

Each real MyoSim bone (../shared/meshes, in mm) is filled once by ``carpalspec.mesh.tetrahedralize``
at ``--edge`` of its size; then, ``--repeats`` times in turn, ``solid_spectrum(tetrahedra=..., k)`` and
``lapy.Solver(lapy.TetMesh(points, cells), lump=False).eigs(k + 1)`` (the same linear FEM: stiffness
and consistent mass). Reported: the median wall time of each, their ratio per bone, and the largest
eigenvalue difference over the largest eigenvalue.

    python benchmarks/bench_solid.py [--bones lunate,scaphoid,capitate] [--edge 0.0125] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bones", default="lunate,scaphoid,capitate,hamate")
    parser.add_argument("--edge", type=float, default=1 / 80, help="edge length over the bone's size")
    parser.add_argument("-k", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    if not SHARED.is_dir():
        raise SystemExit(f"the real meshes are not at {SHARED}")
    import lapy

    from carpalspec import solid_spectrum
    from carpalspec.io import load_mesh
    from carpalspec.mesh import Mesh, tetrahedralize

    print(f"k = {args.k}, edge {args.edge:g} of the size, median of {args.repeats} runs each, interleaved")
    print(f"{'bone':10s} {'points':>7s} {'cells':>7s} {'ours s':>7s} {'LaPy s':>7s} {'LaPy/ours':>9s} {'max diff':>9s}")
    for bone in args.bones.split(","):
        real = load_mesh(SHARED / f"{bone}.stl")
        solid = tetrahedralize(Mesh(real.vertices * 1000, real.faces, bone), edge_fraction=args.edge)
        points, cells = np.array(solid.points), np.array(solid.tetrahedra)
        ours, theirs, values = [], [], {}
        for _ in range(args.repeats):
            start = time.perf_counter()
            values["ours"] = solid_spectrum(tetrahedra=solid, k=args.k).values
            ours.append(time.perf_counter() - start)
            start = time.perf_counter()
            values["lapy"] = lapy.Solver(lapy.TetMesh(points, cells), lump=False).eigs(k=args.k + 1)[0][1:]
            theirs.append(time.perf_counter() - start)
        a, b = statistics.median(ours), statistics.median(theirs)
        diff = np.abs(values["ours"] - values["lapy"]).max() / values["ours"].max()
        print(f"{bone:10s} {len(points):7d} {len(cells):7d} {a:7.2f} {b:7.2f} {b / a:9.2f} {diff:9.1e}")


if __name__ == "__main__":
    main()
