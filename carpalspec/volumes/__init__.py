"""Label volumes in, bone surfaces out: :func:`read_label_volume` (NIfTI, NRRD, MetaImage) and
:func:`label_surfaces` (one closed surface per label, in physical millimetres), :func:`label_tetrahedra`
(the solid of one label, from its voxels)."""

from typing import TYPE_CHECKING

from .._lazy import attach

if TYPE_CHECKING:  # imported at first use (carpalspec._lazy)
    from .meshing import (
        DEFAULT_TARGET_VERTICES,
        LabelSurface,
        MeshingError,
        bone_mask,
        cropped,
        default_labels,
        label_file_surface,
        label_surfaces,
        parse_label_map,
        read_label_table,
        surface_of_label,
    )
    from .read import (
        RAS_TO_LPS,
        VOLUME_SUFFIXES,
        LabelVolume,
        as_label_volume,
        find_volume_files,
        is_volume_path,
        read_label_volume,
        volume_files,
        volume_stem,
    )
    from .tetrahedra import kuhn_tetrahedra, label_tetrahedra

__getattr__, __dir__ = attach(__name__, __file__)

__all__ = [
    "DEFAULT_TARGET_VERTICES",
    "RAS_TO_LPS",
    "VOLUME_SUFFIXES",
    "LabelSurface",
    "LabelVolume",
    "MeshingError",
    "bone_mask",
    "as_label_volume",
    "cropped",
    "default_labels",
    "find_volume_files",
    "is_volume_path",
    "label_file_surface",
    "label_surfaces",
    "label_tetrahedra",
    "kuhn_tetrahedra",
    "parse_label_map",
    "read_label_table",
    "read_label_volume",
    "surface_of_label",
    "volume_files",
    "volume_stem",
]
