"""How many vertices a surface made from a label volume needs: tessellation noise against
segmentation noise, on MyoSim bones voxelised at 0.25 mm (../shared/meshes; skipped without).

For each bone: the mask meshed at each --targets vertex count, its GPS (k = 30, cotan +
consistent mass) compared with the GPS at the largest target (the tessellation error), and the
GPS of the mask dilated and eroded by one voxel (6-neighbourhood) at the default target (the
smallest segmentation difference there is). Printed per bone and target: the largest relative
error over the first 17 coordinates (the paper's count) and the mean over them.

    python benchmarks/meshing_resolution.py [--bones scaphoid,lunate,capitate] [--targets 2000,4000,8000,15000,30000]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"


def voxelised(bone: str, voxel: float = 0.25):
    import igl

    from carpalspec import load_mesh
    from carpalspec.volumes.read import LabelVolume

    mesh = load_mesh(SHARED / f"{bone}.stl")
    V, F = mesh.vertices * 1000.0, mesh.faces  # metres to mm
    lo, hi = V.min(axis=0) - 2 * voxel, V.max(axis=0) + 2 * voxel
    axes = [np.arange(a, b, voxel) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    inside = igl.fast_winding_number(V, F, grid).reshape([len(a) for a in axes]) > 0.5
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = lo
    return LabelVolume(inside.astype(np.uint8), affine, {1: bone}, f"{bone} at {voxel} mm")


def gps_of(volume, target):
    from carpalspec import gps_signature, spectrum
    from carpalspec.volumes.meshing import surface_of_label

    surface = surface_of_label(volume, 1, "bone", target_vertices=target)
    return np.asarray(gps_signature(spectrum(surface.mesh, 30, vectors=False)).values)


def main():
    from scipy import ndimage

    from carpalspec.volumes.meshing import DEFAULT_TARGET_VERTICES
    from carpalspec.volumes.read import LabelVolume

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bones", default="scaphoid,lunate,capitate")
    parser.add_argument("--targets", default="2000,4000,8000,15000,30000")
    args = parser.parse_args()
    targets = sorted(map(int, args.targets.split(",")))
    print(f"{'bone':<10} {'what':<22} {'max rel err (17)':>17} {'mean rel err (17)':>18}")
    for bone in args.bones.split(","):
        volume = voxelised(bone)
        gps = {t: gps_of(volume, t) for t in targets}
        ref = gps[targets[-1]]
        rows = [(f"{t} vertices", gps[t]) for t in targets[:-1]]
        for label, op in (("dilated 1 voxel", ndimage.binary_dilation), ("eroded 1 voxel", ndimage.binary_erosion)):
            moved = LabelVolume(op(volume.labels > 0).astype(np.uint8), volume.affine, {}, volume.source)
            rows.append((label, gps_of(moved, DEFAULT_TARGET_VERTICES)))
        for label, g in rows:
            err = np.abs(g[:17] - ref[:17]) / ref[:17]
            print(f"{bone:<10} {label:<22} {err.max():>17.2e} {err.mean():>18.2e}", flush=True)


if __name__ == "__main__":
    main()
