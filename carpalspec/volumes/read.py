"""Label volumes (segmentations from CT or MRI) with their physical geometry.

A :class:`LabelVolume` holds the integer label of every voxel and the affine map from voxel
indices ``(i, j, k)`` to physical coordinates in **LPS millimetres** (x to the patient's
left, y to posterior, z to superior: the DICOM / ITK / 3D Slicer file convention), whatever
the file stored:

- NIfTI (``.nii``, ``.nii.gz``) through nibabel: its best affine (sform, else qform), which
  is RAS (the file's own frame, :attr:`LabelVolume.space`), turned to LPS by negating x and y;
  lengths in the header's unit (metres and microns converted to mm). pyvista's NIfTI reader
  drops the affine's offset, so it is not used.
- NRRD (``.nrrd``, ``.nhdr``, Slicer's ``.seg.nrrd``) through pynrrd: ``space directions``
  and ``space origin``, in the file's ``space`` (RAS or LPS, turned to LPS). A Slicer
  segmentation names its segments (``SegmentN_Name`` / ``SegmentN_LabelValue``).
- MetaImage (``.mha``, ``.mhd`` + raw) by an own reader: ``Offset``, ``ElementSpacing`` and
  ``TransformMatrix`` (each consecutive triple the direction of one image axis), which ITK
  writes in LPS; raw or zlib-compressed data.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._files import beside, inflate, read_regular, regular
from .._repr import summarised
from ..errors import VolumeReadError

VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".seg.nrrd", ".mha", ".mhd")
# Flips RAS to LPS (and back): x and y change sign.
RAS_TO_LPS = np.diag([-1.0, -1.0, 1.0, 1.0])
# Voxels a header may announce before anything is read: a wrist CT of 10 x 10 x 20 cm at 0.1 mm is
# 2e9. A 4 MB file that announces 2048^3 would otherwise be read into memory, or inflated, whole.
MAX_VOXELS = 2_000_000_000


def _announced(path, dims, max_voxels: int) -> int:
    count = int(np.prod([int(d) for d in dims], dtype=object))
    if count > max_voxels:
        raise VolumeReadError(
            f"{path}: the header announces {count:,} voxels ({' x '.join(map(str, dims))}), more than the "
            f"{max_voxels:,} carpalspec reads (max_voxels raises it)"
        )
    return count


@summarised
@dataclass(frozen=True, eq=False)
class LabelVolume:
    """Integer labels on a voxel grid and where the grid lies.

    Parameters
    ----------
    labels : (ni, nj, nk) integer array
        The label of each voxel (0: background).
    affine : (4, 4) float64 array
        Voxel index ``(i, j, k, 1)`` to LPS millimetres (voxel centres), whatever ``space`` is.
    names : dict of int to str
        Segment names the file stores (Slicer), else empty.
    source : str
        The file, named in every message.
    data_file : str
        The detached data file a ``.mhd`` or ``.nhdr`` header names, else empty.
    space : {"RAS", "LPS"}
        The world frame the file itself uses: ``"RAS"`` (NIfTI, as nibabel gives it; NRRD in a
        right-anterior-superior space) or ``"LPS"`` (MetaImage; NRRD in LPS). Surfaces are written
        in it by default (:func:`carpalspec.volumes.label_surfaces`).
    """

    labels: np.ndarray
    affine: np.ndarray
    names: dict = field(default_factory=dict)
    source: str = "volume"
    data_file: str = ""
    space: str = "LPS"

    @property
    def spacing(self) -> np.ndarray:
        """Voxel edge lengths along i, j, k [mm]."""
        return np.linalg.norm(self.affine[:3, :3], axis=0)

    @property
    def voxel_volume(self) -> float:
        """[mm^3]"""
        return float(abs(np.linalg.det(self.affine[:3, :3])))


def is_volume_path(path) -> bool:
    """Whether a file name ends in a label volume's suffix (:data:`VOLUME_SUFFIXES`, any case).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    bool
    """
    name = Path(path).name.lower()
    return any(name.endswith(s) for s in VOLUME_SUFFIXES)


def volume_files(path) -> tuple[Path, ...]:
    """The files a label volume is read from: the file, then the detached data file its header names.

    The data file (MetaImage ``ElementDataFile``, NRRD ``data file``) must lie beside the header.
    What a study hashes for its cache and sends to workers.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    tuple of Path

    Raises
    ------
    VolumeReadError
        As :func:`read_label_volume` does.
    """
    path = Path(path)
    try:
        detached = _detached(path)
    except VolumeReadError:
        raise
    except OSError as exc:
        raise VolumeReadError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except Exception as exc:  # noqa: BLE001 - a damaged header: one sentence
        raise VolumeReadError(f"{path}: not a readable {path.suffix} header ({type(exc).__name__}: {exc})") from None
    return (path,) if detached is None else (path, detached)


def _detached(path: Path) -> Path | None:
    name = path.name.lower()
    if name.endswith((".nrrd", ".nhdr")):
        import nrrd

        with open(regular(path, what="label volume"), "rb") as handle:
            return _nrrd_data_file(path, nrrd.read_header(handle))
    if name.endswith((".mha", ".mhd")):
        with open(regular(path, what="label volume"), "rb") as handle:  # the header, not the voxels after it
            header = _metaimage_header(path, handle.read(METAIMAGE_HEADER_LIMIT))[0]
        if "ElementDataFile" not in header:
            raise VolumeReadError(f"{path}: no ElementDataFile in the first {METAIMAGE_HEADER_LIMIT:,} bytes")
        source = header["ElementDataFile"]
        return None if source == "LOCAL" else beside(path, source, what="ElementDataFile")
    return None


# A MetaImage header is a few hundred bytes of text; a study reads this much to find its data file.
METAIMAGE_HEADER_LIMIT = 1 << 20


def read_label_volume(path, *, max_voxels: int = MAX_VOXELS) -> LabelVolume:
    """Read a label volume by its suffix (see the module docstring).

    Parameters
    ----------
    path : str or Path
        ``.nii``, ``.nii.gz``, ``.nrrd``, ``.nhdr``, ``.seg.nrrd``, ``.mha`` or ``.mhd``.
    max_voxels : int
        A header announcing more is refused before any voxel is read.

    Returns
    -------
    LabelVolume

    Raises
    ------
    VolumeReadError
        Naming the file and the problem: unreadable or truncated, labels that are not integers,
        more than three dimensions, a singular or non-finite geometry, too many voxels, compressed
        data that inflates beyond what the header announces, a detached data file anywhere but
        beside the header, a FIFO or device in place of a file.
    """
    path = Path(path)
    name = path.name.lower()
    try:
        with np.errstate(invalid="ignore", over="ignore"):  # a damaged header's NaN sizes: refused below, not warned
            labels, affine, names, data_file, space = _read_by_suffix(path, name, max_voxels)
    except VolumeReadError:
        raise
    except OSError as exc:
        raise VolumeReadError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except Exception as exc:  # the readers' own errors on damaged files: one sentence
        raise VolumeReadError(f"{path}: not a readable {path.suffix} volume ({type(exc).__name__}: {exc})") from None
    return _validated(labels, affine, names, path, data_file, space)


def as_label_volume(source, *, max_voxels: int = MAX_VOXELS) -> LabelVolume:
    """A :class:`LabelVolume` from what a user holds, path or memory.

    The frame rules are those of the files: surfaces come in the volume's own frame unless another
    is asked; the same checks (integer labels, 3-D, a non-singular geometry, at most ``max_voxels``)
    with the source named in every message.

    Parameters
    ----------
    source : str, Path, LabelVolume, nibabel image, (labels, affine) or (labels, affine, "LPS")
        A path (:func:`read_label_volume`); a LabelVolume; a nibabel image (its affine RAS, as
        nibabel gives it, in the header's units); ``(labels, affine)`` with ``labels`` a 3-D
        (ni, nj, nk) integer array and ``affine`` a (4, 4) RAS affine as nibabel's
        (``(image.get_fdata(), image.affine)``); or ``(labels, affine, "LPS")`` with an LPS one
        (ITK's, or scikit-image's ``np.diag([*spacing, 1])``).
    max_voxels : int
        Larger volumes are refused.

    Returns
    -------
    LabelVolume

    Raises
    ------
    TypeError
        For anything else, saying what is accepted.
    VolumeReadError
        For a volume that cannot be used, saying why.
    """
    if isinstance(source, LabelVolume):
        return source
    if isinstance(source, (str, Path)):
        return read_label_volume(source, max_voxels=max_voxels)
    if hasattr(source, "affine") and hasattr(source, "dataobj") and hasattr(source, "header"):  # nibabel
        name = (source.get_filename() if hasattr(source, "get_filename") else None) or "nibabel image"
        _announced(name, source.shape, max_voxels)
        return _validated(np.asanyarray(source.dataobj), _nifti_affine(source), {}, name, None, "RAS")
    if isinstance(source, tuple) and len(source) in (2, 3):
        frame = str(source[2]).upper() if len(source) == 3 else "RAS"
        if frame not in ("RAS", "LPS"):
            raise ValueError(f"the frame of (labels, affine, frame) must be 'RAS' or 'LPS', got {source[2]!r}")
        labels = np.asarray(source[0])
        _announced("(labels, affine)", labels.shape, max_voxels)
        affine = np.asarray(source[1], float)
        affine = RAS_TO_LPS @ affine if frame == "RAS" and affine.shape == (4, 4) else affine
        return _validated(labels, affine, {}, "(labels, affine)", None, frame)
    raise TypeError(
        f"a label volume is a path, a LabelVolume, a nibabel image or (labels, affine[, frame]), "
        f"not {type(source).__name__}"
    )


def _read_by_suffix(path: Path, name: str, max_voxels: int):
    if name.endswith((".nii", ".nii.gz")):
        return _read_nifti(path, max_voxels)
    if name.endswith((".nrrd", ".nhdr")):
        return _read_nrrd(path, max_voxels)
    if name.endswith((".mha", ".mhd")):
        return _read_metaimage(path, max_voxels)
    raise VolumeReadError(f"{path}: not a label volume (expected one of {', '.join(VOLUME_SUFFIXES)})")


def _validated(labels, affine, names, path, data_file: Path | None, space: str) -> LabelVolume:
    labels = np.asarray(labels)
    if labels.ndim == 4 and labels.shape[3] == 1:
        labels = labels[..., 0]
    if labels.ndim != 3:
        raise VolumeReadError(f"{path}: a label volume must be 3-D, got shape {labels.shape}")
    if not np.issubdtype(labels.dtype, np.integer):
        if not (np.all(np.isfinite(labels)) and np.all(labels == np.round(labels))):
            raise VolumeReadError(
                f"{path}: voxel values are not integer labels ({labels.dtype}, e.g. "
                f"{labels[np.nonzero(labels != np.round(labels))][:1]}): an image, not a segmentation?"
            )
        if labels.size and np.max(np.abs(labels)) >= 2**31:  # beyond int32 a float label is not a label
            raise VolumeReadError(
                f"{path}: a voxel value of {np.max(np.abs(labels)):.6g} is no label (labels are integers "
                "below 2^31): an image, not a segmentation?"
            )
        labels = labels.astype(np.int64)
    if np.issubdtype(labels.dtype, np.unsignedinteger) and labels.size and labels.max() >= 2**63:
        raise VolumeReadError(f"{path}: a voxel value of {labels.max()} is no label (labels fit in int64)")
    affine = np.asarray(affine, dtype=np.float64)
    if affine.shape != (4, 4) or not np.all(np.isfinite(affine)) or abs(np.linalg.det(affine[:3, :3])) <= 0:
        raise VolumeReadError(f"{path}: the voxel-to-physical geometry is singular or not finite")
    return LabelVolume(np.ascontiguousarray(labels), affine, dict(names), str(path), str(data_file or ""), space)


def _read_nifti(path: Path, max_voxels: int):
    import nibabel

    regular(path, what="label volume")
    image = nibabel.load(str(path))  # the header only: the voxels are read below, and only as many as it says
    _announced(path, image.shape, max_voxels)
    return np.asanyarray(image.dataobj), _nifti_affine(image), {}, None, "RAS"


def _nifti_affine(image) -> np.ndarray:
    """A nibabel image's voxel-to-LPS-mm affine: its RAS affine in the header's units."""
    header = image.header
    unit = header.get_xyzt_units()[0] if hasattr(header, "get_xyzt_units") else "mm"
    scale = {"meter": 1000.0, "micron": 1e-3}.get(unit, 1.0)  # "mm" and "unknown" stay
    return RAS_TO_LPS @ np.diag([scale, scale, scale, 1.0]) @ np.asarray(image.affine, float)


def _read_nrrd(path: Path, max_voxels: int):
    import nrrd

    regular(path, what="label volume")
    with open(path, "rb") as handle:
        header = nrrd.read_header(handle)
        attached = handle.read()
    # What the header needs: its voxels at its type's size (8 bytes, the largest, if pynrrd cannot say).
    itemsize = getattr(nrrd.reader, "_determine_datatype", lambda header: np.dtype("f8"))(header).itemsize
    expected = _announced(path, header["sizes"], max_voxels) * itemsize
    data_file = _nrrd_data_file(path, header)
    if data_file is not None:
        attached = read_regular(data_file, what="the NRRD 'data file'")
    codec = {"gzip": "gzip", "gz": "gzip", "bzip2": "bz2", "bz2": "bz2"}.get(str(header.get("encoding")).lower())
    if codec is not None:  # inflated once, bounded, before pynrrd inflates it without a bound
        _, more = inflate(attached, codec, expected + int(header.get("byte skip", 0) or 0))
        if more:
            raise VolumeReadError(
                f"{path}: the compressed voxels inflate beyond the {expected:,} bytes the header announces"
            )
    data, header = nrrd.read(str(path), index_order="F")
    directions = np.asarray(header.get("space directions", np.eye(3)), dtype=np.float64)
    if data.ndim == 4 and directions.shape[0] == 4 and not np.all(np.isfinite(directions[0])):
        if data.shape[0] != 1:  # Slicer writes overlapping segments as layers on a first axis
            raise VolumeReadError(
                f"{path}: {data.shape[0]} layers of overlapping segments; carpalspec reads "
                "one layer (in Slicer: Segmentations > collapse to one layer, or export a labelmap)"
            )
        data, directions = data[0], directions[1:]
    space = str(header.get("space", "left-posterior-superior")).lower()
    flip = space in ("right-anterior-superior", "ras", "scanner-xyz", "3d-right-handed")
    if space not in (
        "left-posterior-superior",
        "lps",
        "right-anterior-superior",
        "ras",
        "scanner-xyz",
        "3d-right-handed",
    ):
        raise VolumeReadError(f"{path}: NRRD space {space!r} is not RAS or LPS")
    affine = np.eye(4)
    affine[:3, :3] = directions.T  # the rows of 'space directions' are the axes' steps
    affine[:3, 3] = np.asarray(header.get("space origin", np.zeros(3)), dtype=np.float64)
    if flip:
        affine = RAS_TO_LPS @ affine
    names = {}
    for key, value in header.items():
        match = re.fullmatch(r"Segment(\d+)_LabelValue", key)
        if match and f"Segment{match[1]}_Name" in header:
            names[int(value)] = str(header[f"Segment{match[1]}_Name"])
    return data, affine, names, data_file, "RAS" if flip else "LPS"


def _nrrd_data_file(path: Path, header) -> Path | None:
    detached = header.get("data file") or header.get("datafile")
    if not detached:
        return None
    if str(detached).startswith("LIST") or "%" in str(detached):
        raise VolumeReadError(f"{path}: a NRRD 'data file' list or pattern is not supported; give one file")
    return beside(path, str(detached), what="the NRRD 'data file'")


_MET_TYPES = {
    "MET_CHAR": "i1",
    "MET_UCHAR": "u1",
    "MET_SHORT": "i2",
    "MET_USHORT": "u2",
    "MET_INT": "i4",
    "MET_UINT": "u4",
    "MET_LONG": "i4",
    "MET_ULONG": "u4",
    "MET_LONG_LONG": "i8",
    "MET_ULONG_LONG": "u8",
    "MET_FLOAT": "f4",
    "MET_DOUBLE": "f8",
}


def _metaimage_header(path: Path, raw: bytes) -> tuple[dict, int]:
    """The header's keys up to ``ElementDataFile``, and where the data begins in ``raw``."""
    header, at = {}, 0
    while True:
        end = raw.find(b"\n", at)
        line = raw[at:] if end < 0 else raw[at:end]
        at = len(raw) if end < 0 else end + 1
        key, sep, value = line.decode("latin-1").partition("=")
        if not sep:
            if line.strip():
                raise VolumeReadError(f"{path}: not a MetaImage header line: {line[:60]!r}")
            if end < 0:
                break
            continue
        header[key.strip()] = value.strip()
        if key.strip() == "ElementDataFile":
            break
    return header, at


def _read_metaimage(path: Path, max_voxels: int):
    raw = read_regular(path, what="label volume")
    header, at = _metaimage_header(path, raw)
    missing = [k for k in ("NDims", "DimSize", "ElementType", "ElementDataFile") if k not in header]
    if missing:
        raise VolumeReadError(f"{path}: MetaImage header lacks {', '.join(missing)}")
    dims = [int(v) for v in header["DimSize"].split()]
    if int(header["NDims"]) != 3 or len(dims) != 3:
        raise VolumeReadError(f"{path}: a label volume must be 3-D, got NDims = {header['NDims']}")
    if int(header.get("ElementNumberOfChannels", "1")) != 1:
        raise VolumeReadError(f"{path}: {header['ElementNumberOfChannels']} channels per voxel, expected 1")
    kind = _MET_TYPES.get(header["ElementType"])
    if kind is None:
        raise VolumeReadError(f"{path}: unsupported ElementType {header['ElementType']}")
    msb = header.get("ElementByteOrderMSB", header.get("BinaryDataByteOrderMSB", "False")).lower() == "true"
    dtype = np.dtype((">" if msb else "<") + kind)
    count = _announced(path, dims, max_voxels)
    source = header["ElementDataFile"]
    data_file = None if source == "LOCAL" else beside(path, source, what="ElementDataFile")
    body = raw[at:] if data_file is None else read_regular(data_file, what="data file")
    if header.get("CompressedData", "False").lower() == "true":
        body, more = inflate(body, "zlib", count * dtype.itemsize)
        if more:
            raise VolumeReadError(
                f"{path}: the compressed voxels inflate beyond the {count * dtype.itemsize:,} bytes announced"
            )
    if len(body) < count * dtype.itemsize:
        raise VolumeReadError(f"{path}: truncated: {len(body)} bytes of voxel data, expected {count * dtype.itemsize}")
    labels = np.frombuffer(body, dtype=dtype, count=count).reshape(dims, order="F")

    def numbers(*keys, default):
        for key in keys:
            if key in header:
                return np.array([float(v) for v in header[key].split()])
        return np.asarray(default, dtype=np.float64)

    spacing = numbers("ElementSpacing", "ElementSize", default=np.ones(3))
    origin = numbers("Offset", "Origin", "Position", default=np.zeros(3))
    axes = numbers("TransformMatrix", "Rotation", "Orientation", default=np.eye(3).ravel()).reshape(3, 3)
    affine = np.eye(4)
    affine[:3, :3] = axes.T * spacing  # column a: the direction of axis a times its spacing
    affine[:3, 3] = origin
    return labels, affine, {}, data_file, "LPS"


def volume_stem(path) -> str:
    """The file name without its volume suffix (``a.nii.gz`` gives ``a``, ``b.seg.nrrd`` gives ``b``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str
    """
    name = Path(path).name
    for suffix in sorted(VOLUME_SUFFIXES, key=len, reverse=True):
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return Path(path).stem


def find_volume_files(paths) -> list[Path]:
    """Expand folders to the label volumes inside them (recursively, sorted); keep files as given.

    Parameters
    ----------
    paths : iterable of str or Path

    Returns
    -------
    list of Path
    """
    found = []
    for p in map(Path, paths):
        if p.is_dir():
            found += sorted(f for f in p.rglob("*") if f.is_file() and is_volume_path(f))
        else:
            found.append(p)
    return found
