"""What a re-segmentation does to the GPS, on MyoSim bones voxelised at 0.25 mm
(../shared/meshes; see meshing_resolution.py for the voxelisation).

Per bone: every perturbation of carpalspec.sensitivity.segmentation at its default levels, meshed at the
default resolution, against the unperturbed mask; printed: the largest and the mean relative
error over GPS 1-17, and the same for the tessellation error of the default resolution
(8000 against 30000 vertices) as the yardstick.

    python benchmarks/segmentation_noise.py [--bones capitate,hamate,...] [--voxel 0.5] [--perturbations dilate,scale]
"""

from __future__ import annotations

import argparse

import numpy as np
from meshing_resolution import gps_of, voxelised


def main():
    from carpalspec.sensitivity.segmentation import PERTURBATIONS, segmentation_study

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bones", default="capitate,hamate,lunate,scaphoid,trapezium,trapezoid,triquetrum")
    parser.add_argument("--voxel", type=float, default=0.25, help="voxel size of the masks, mm (default 0.25)")
    parser.add_argument("--perturbations", default=",".join(PERTURBATIONS))
    args = parser.parse_args()
    chosen = {p: PERTURBATIONS[p] for p in args.perturbations.split(",")}
    print(f"{'bone':<11} {'perturbation':<16} {'max rel (1-17)':>15} {'mean rel (1-17)':>16}")
    for bone in args.bones.split(","):
        volume = voxelised(bone, args.voxel)
        rows, failures = segmentation_study(volume, 1, bone, 30, perturbations=chosen)
        fine, default = gps_of(volume, 30000), gps_of(volume, 8000)
        tess = np.abs(default[:17] - fine[:17]) / fine[:17]
        print(f"{bone:<11} {'8000 vs 30000 v':<16} {tess.max():>15.2e} {tess.mean():>16.2e}")
        for r in rows[1:]:
            e = np.array(r.relative_errors[:17])
            print(
                f"{bone:<11} {r.perturbation + ' ' + format(r.level, 'g'):<16} {e.max():>15.2e} {e.mean():>16.2e}",
                flush=True,
            )
        for f in failures:
            print(bone, "failed:", f)


if __name__ == "__main__":
    main()
