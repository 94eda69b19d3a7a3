"""
Segmentation sensitivity: a label volume, its surface, its error bars
=====================================================================

A bone's mask on a 0.25 mm grid (a phantom voxelised by its winding number) is meshed as
``carpalspec labels-to-mesh`` meshes it, then segmented differently: the boundary moved out and in
by a voxel, smoothed, resampled, a few boundary voxels flipped. Each perturbation's relative change
of the first GPS coordinates is set beside the tessellation error of the same surface (grey).
"""

import igl
import numpy as np

from carpalspec.phantoms import bone_phantom
from carpalspec.sensitivity import robustness_study, segmentation_study
from carpalspec.viz import plot_perturbations
from carpalspec.volumes import as_label_volume, label_surfaces

bone = bone_phantom(seed=0, size=10.0)  # mm
voxel = 0.25
lo = bone.vertices.min(axis=0) - 2 * voxel
shape = np.ceil((bone.vertices.max(axis=0) + 2 * voxel - lo) / voxel).astype(int)
centres = np.stack(np.meshgrid(*(np.arange(s) for s in shape), indexing="ij"), axis=-1).reshape(-1, 3)
inside = igl.fast_winding_number(bone.vertices, bone.faces, lo + voxel * centres).reshape(shape) > 0.5
affine = np.diag([voxel, voxel, voxel, 1.0])
affine[:3, 3] = lo
volume = as_label_volume((inside.astype(np.uint8) * 2, affine, "LPS"))  # label 2, as real masks often are

[surface] = label_surfaces(volume, {2: "scaphoid"}, target_vertices=4000)
print({key: surface.row[key] for key in ("voxels", "label_volume", "mesh_volume", "area", "vertices")})

# %%
# The perturbations, and the decimations of the same surface for scale.

rows, failures = segmentation_study(volume, 2, "scaphoid", 30, target_vertices=4000)
decimated, _ = robustness_study(surface.mesh, 30, reductions=(0.5, 0.8), variants={"cotan, consistent mass": {}})
fig = plot_perturbations(rows + [r for r in decimated if r.level], title="phantom mask, 0.25 mm voxels")
