"""Every volume read is bounded by what its header says it needs (issue #24): an announced size beyond
the ceiling is refused before a voxel is read, a compressed stream that inflates past the announced
bytes is refused, a detached data file must sit beside its header, a FIFO is not a file. Each case
asserts the error names the file and the problem; generated over the formats and codecs."""

import bz2
import gzip
import lzma
import os
import zlib

import nibabel
import numpy as np
import pytest

from carpalspec._files import inflate
from carpalspec.errors import VolumeReadError
from carpalspec.volumes import read_label_volume

BOMB = 16 << 20  # 16 MB of zeros: compresses to ~16 kB (zlib), 16,000 times what the headers below announce


@pytest.mark.parametrize(
    "codec, compress",
    [("zlib", zlib.compress), ("gzip", gzip.compress), ("bz2", bz2.compress), ("lzma", lzma.compress)],
)
def test_inflate_never_makes_more_than_asked(codec, compress):
    stream = compress(bytes(BOMB))
    out, more = inflate(stream, codec, 1000)
    assert len(out) == 1000 and more
    out, more = inflate(compress(b"abc" * 10), codec, 30)
    assert out == b"abc" * 10 and not more


def _mha(path, dims, body, *, compressed, data_file="LOCAL"):
    header = (
        f"ObjectType = Image\nNDims = 3\nDimSize = {' '.join(map(str, dims))}\nElementType = MET_UCHAR\n"
        f"CompressedData = {'True' if compressed else 'False'}\nElementDataFile = {data_file}\n"
    )
    path.write_bytes(header.encode() + (body if data_file == "LOCAL" else b""))
    return path


def test_a_header_announcing_too_many_voxels_is_refused_before_reading(tmp_path):
    header = nibabel.Nifti1Header()
    header.set_data_shape((2048, 2048, 2048))
    header.set_data_dtype(np.uint8)
    path = tmp_path / "huge.nii.gz"
    with gzip.open(path, "wb") as f:
        f.write(header.binaryblock + b"\0" * 4 + bytes(4 << 20))  # 4 MB of the 8.6 GB it announces
    with pytest.raises(VolumeReadError, match=r"announces 8,589,934,592 voxels .* more than the 2,000,000,000"):
        read_label_volume(path)


@pytest.mark.parametrize("fmt", ["mha", "nrrd"])
def test_the_ceiling_applies_to_every_format(tmp_path, fmt):
    labels = np.zeros((20, 20, 20), dtype=np.uint8)
    labels[5:15, 5:15, 5:15] = 1
    if fmt == "mha":
        path = _mha(tmp_path / "v.mha", labels.shape, labels.tobytes(order="F"), compressed=False)
    else:
        import nrrd

        path = tmp_path / "v.nrrd"
        nrrd.write(str(path), labels, {"encoding": "gzip"}, index_order="F")
    with pytest.raises(VolumeReadError, match="announces 8,000 voxels"):
        read_label_volume(path, max_voxels=1000)
    assert read_label_volume(path).labels.sum() == 1000  # under the default ceiling it reads


def test_a_metaimage_stream_that_inflates_past_its_size_is_refused(tmp_path):
    path = _mha(tmp_path / "bomb.mha", (10, 10, 10), zlib.compress(bytes(BOMB)), compressed=True)
    with pytest.raises(VolumeReadError, match="inflate beyond the 1,000 bytes announced"):
        read_label_volume(path)


@pytest.mark.parametrize("encoding", ["gzip", "bzip2"])
def test_a_nrrd_stream_that_inflates_past_its_size_is_refused(tmp_path, encoding):
    body = (gzip.compress if encoding == "gzip" else bz2.compress)(bytes(BOMB))
    header = f"NRRD0004\ntype: uint8\ndimension: 3\nsizes: 10 10 10\nencoding: {encoding}\n\n"
    path = tmp_path / "bomb.nrrd"
    path.write_bytes(header.encode() + body)
    with pytest.raises(VolumeReadError, match="inflate beyond the 1,000 bytes the header announces"):
        read_label_volume(path)


@pytest.mark.parametrize("name", ["../private.raw", "/etc/hostname", "sub/x.raw", "."])
def test_a_detached_data_file_must_be_beside_its_header(tmp_path, name):
    (tmp_path / "private.raw").write_bytes(bytes(1000))
    header = tmp_path / "h" / "v.mhd"
    header.parent.mkdir()
    _mha(header, (10, 10, 10), b"", compressed=False, data_file=name)
    with pytest.raises(VolumeReadError, match="is not a file beside v.mhd"):
        read_label_volume(header)


def test_a_fifo_is_not_read(tmp_path):
    fifo = tmp_path / "pipe.mhd"
    os.mkfifo(fifo)
    with pytest.raises(VolumeReadError, match="a FIFO"):  # once: blocked for ever
        read_label_volume(fifo)
    header = tmp_path / "v.mhd"
    _mha(header, (10, 10, 10), b"", compressed=False, data_file="data.raw")
    os.mkfifo(tmp_path / "data.raw")
    with pytest.raises(VolumeReadError, match="a FIFO"):
        read_label_volume(header)


@pytest.mark.parametrize("value, dtype", [(1e20, np.float64), (3e9, np.float32), (2**63 + 5, np.uint64)])
def test_a_value_beyond_any_label_is_refused(tmp_path, value, dtype):
    """Once: a float label beyond int64 wrapped to a negative label name, exit 0."""
    from conftest import oblique_affine, write_nifti

    labels = np.zeros((8, 8, 8), dtype=dtype)
    labels[2:6, 2:6, 2:6] = value
    if dtype is np.uint64:  # nibabel wants it asked for by name
        nibabel.save(nibabel.Nifti1Image(labels, np.eye(4), dtype=np.uint64), str(tmp_path / "v.nii"))
    else:
        write_nifti(tmp_path / "v.nii", labels, oblique_affine(1.0))
    with pytest.raises(VolumeReadError, match="is no label"):
        read_label_volume(tmp_path / "v.nii")
