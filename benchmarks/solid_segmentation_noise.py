"""Is the solid's spectrum less sensitive to segmentation than the surface's? On MyoSim bones
voxelised at 0.25 mm (../shared/meshes; see meshing_resolution.py), every perturbation of
carpalspec.sensitivity.segmentation on the same masks, each perturbed mask meshed by the same
pipeline and then solved twice: the surface's GPS 1/sqrt(lambda A) and the solid's volume
signature 1/sqrt(lambda V^(2/3)) (the surface filled by gmsh). Printed per bone and perturbation:
the largest relative change over coordinates 1-17 in each domain and their ratio (solid / surface);
and the solid's own yardstick: the unperturbed surface filled at the default edge against 2/3 of it
(what the tetrahedra alone move).

    python benchmarks/solid_segmentation_noise.py [--bones lunate,scaphoid] [--perturbations dilate,voxel]
"""

from __future__ import annotations

import argparse

import numpy as np
from meshing_resolution import voxelised


def main():
    from carpalspec.mesh.tetrahedra import EDGE_FRACTION
    from carpalspec.sensitivity.segmentation import PERTURBATIONS, segmentation_study
    from carpalspec.spectral import gps_signature, solid_spectrum
    from carpalspec.volumes.meshing import surface_of_label

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--bones", default="capitate,lunate,scaphoid,trapezium")
    parser.add_argument("--voxel", type=float, default=0.25, help="voxel size of the masks, mm (default 0.25)")
    parser.add_argument("--perturbations", default=",".join(PERTURBATIONS))
    parser.add_argument("--target-vertices", type=int, default=None, help="of every surface (default the pipeline's)")
    args = parser.parse_args()
    chosen = {p: PERTURBATIONS[p] for p in args.perturbations.split(",")}
    print(f"{'bone':<11} {'perturbation':<14} {'surface':>9} {'solid':>9} {'solid/surface':>14}")
    ratios = []
    for bone in args.bones.split(","):
        volume = voxelised(bone, args.voxel)
        base = surface_of_label(volume, 1, bone, target_vertices=args.target_vertices).mesh
        default, finer = (
            gps_signature(solid_spectrum(base, 30, vectors=False, edge_fraction=f)).values[:17]
            for f in (EDGE_FRACTION, EDGE_FRACTION * 2 / 3)
        )
        tets = np.abs(default - finer) / finer
        print(f"{bone:<11} {'tetrahedra':<14} {'':>9} {tets.max():>9.2e}", flush=True)
        results = {}
        for domain in ("surface", "solid"):
            rows, failures = segmentation_study(
                volume,
                1,
                bone,
                30,
                perturbations=chosen,
                base=base,
                domain=domain,
                target_vertices=args.target_vertices,
            )
            results[domain] = {(r.perturbation, r.level): max(r.relative_errors[:17]) for r in rows[1:]}
            for f in failures:
                print(bone, domain, "failed:", f)
        for key, surface in results["surface"].items():
            solid = results["solid"].get(key)
            if solid is None:
                continue
            ratios.append(solid / surface)
            label = f"{key[0]} {key[1]:g}"
            print(f"{bone:<11} {label:<14} {surface:>9.2e} {solid:>9.2e} {solid / surface:>14.2f}", flush=True)
    if ratios:
        print(f"solid / surface over all: median {np.median(ratios):.2f}, range {min(ratios):.2f}-{max(ratios):.2f}")


if __name__ == "__main__":
    main()
