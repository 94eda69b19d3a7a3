"""Property-based fuzzing of the label-volume readers and of the study's cache reader, as the mesh
readers are fuzzed (tests/io/test_fuzz.py): about 4,100 generated files per run, derandomised.

Each case starts from a valid file (NIfTI plain and gzip, NRRD raw and gzip with its header attached
or detached, MetaImage raw and zlib, attached or detached; a cache entry) and damages it as files are
damaged: cut short, bytes flipped, runs deleted, inserted or repeated, numbers of the header replaced
by hostile ones (-1, 0, nan, 1e308, huge sizes). The property: a volume is read whole (3-D integer
labels, a finite non-singular affine) or the reader raises VolumeReadError; a cache entry is used
only when it holds a valid spectrum, and is otherwise refused with a reason. Never another
exception, never more memory than the bound (a ceiling of 10^6 voxels here).
"""

import functools
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import damaged, oblique_affine, write_volume
from hypothesis import HealthCheck, given, settings

from carpalspec.errors import VolumeReadError
from carpalspec.volumes import read_label_volume

HOSTILE_NUMBERS = [b"-1", b"0", b"nan", b"inf", b"1e308", b"4294967295", b"99999999999999999999", b"3.5", b""]
LABELS = np.zeros((9, 8, 7), dtype=np.int16)
LABELS[2:6, 2:6, 2:5] = 3
CEILING = 10**6  # voxels: a damaged size announcing more is refused before anything is read


@functools.lru_cache
def valid(kind: str) -> dict[str, bytes]:
    """The files of a valid volume of ``kind`` (a suffix, ``-zlib`` for MetaImage's compressed
    variant), by name: the header first."""
    suffix, _, variant = kind.partition("-")
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"v{suffix}"
        write_volume(path, LABELS, oblique_affine(0.5), compressed=variant == "zlib")
        names = [path.name] + sorted(p.name for p in Path(folder).iterdir() if p != path)
        return {name: (Path(folder) / name).read_bytes() for name in names}


def _check_volume(folder: Path, files: dict[str, bytes]) -> None:
    for name, data in files.items():
        (folder / name).write_bytes(data)
    try:
        volume = read_label_volume(folder / next(iter(files)), max_voxels=CEILING)
    except VolumeReadError as exc:
        assert str(folder / next(iter(files))) in str(exc)  # the message names the file
        return
    assert volume.labels.ndim == 3 and np.issubdtype(volume.labels.dtype, np.integer)
    assert volume.labels.size <= CEILING
    assert np.all(np.isfinite(volume.affine)) and abs(np.linalg.det(volume.affine[:3, :3])) > 0


# Examples per kind (file damaged): 3,300 in all, ~8 s.
CASES = {
    ".nii": 300,
    ".nii.gz": 500,
    ".nrrd": 500,
    ".nhdr": 400,
    ".nhdr+data": 200,
    ".mha": 500,
    ".mha-zlib": 400,
    ".mhd": 300,
    ".mhd+data": 200,
}


@pytest.mark.filterwarnings("error::RuntimeWarning")  # a damaged header is refused, not warned about
@pytest.mark.parametrize("case", CASES)
def test_volume_readers_survive_damaged_files(case, tmp_path):
    kind, _, part = case.partition("+")
    files = valid(kind)
    target = list(files)[1] if part else list(files)[0]  # the header, or the detached data file
    header_end = files[target].find(b"\n\n") if kind in (".nrrd", ".nhdr") else files[target].find(b"LOCAL")

    @settings(
        max_examples=CASES[case],
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.function_scoped_fixture],
    )
    @given(
        damaged(
            files[target], HOSTILE_NUMBERS, numbers_only_in=header_end if header_end > 0 else None, binary_fields=True
        )
    )
    def run(data):
        _check_volume(tmp_path, {**files, target: data})

    run()


def test_the_undamaged_volumes_read_back(tmp_path):
    """The starting points are valid: every damaged case is a damaged *volume*."""
    for kind in dict.fromkeys(c.partition("+")[0] for c in CASES):
        folder = tmp_path / kind.strip(".")
        folder.mkdir()
        for name, data in valid(kind).items():
            (folder / name).write_bytes(data)
        volume = read_label_volume(folder / next(iter(valid(kind))))
        np.testing.assert_array_equal(volume.labels, LABELS, err_msg=kind)


def test_cache_reader_uses_only_a_valid_spectrum(tmp_path):
    """A cache entry damaged in every way: either the reader returns a spectrum (k finite, positive,
    ascending eigenvalues, a positive area) or it returns none with a reason; it never raises."""
    from carpalspec.study.batch import GpsParameters, MeshGps
    from carpalspec.study.cache import read_entry, write_entry

    k = 6
    good = MeshGps(0, {"path": "m.stl"}, np.linspace(0.1, 0.6, k), 12.5, 642, backend="dense")
    entry = tmp_path / "entry.npz"
    write_entry(entry, good, GpsParameters(k=k))
    valid_entry = entry.read_bytes()
    assert read_entry(entry, k)[0] is not None  # the starting point is a hit

    @settings(max_examples=800, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
    @given(damaged(valid_entry, HOSTILE_NUMBERS))
    def run(data):
        entry.write_bytes(data)
        hit, problem = read_entry(entry, k)
        if hit is None:
            assert problem.startswith(f"cache entry {entry}") and problem.endswith("recomputed")
            return
        lam = hit["eigenvalues"]
        assert lam.shape == (k,) and np.all(np.isfinite(lam)) and np.all(lam > 0) and np.all(np.diff(lam) >= 0)
        assert np.isfinite(hit["area"]) and hit["area"] > 0

    run()


def test_a_cache_member_of_another_type_is_refused(tmp_path):
    """Members of the right names but of text, objects' absence or other shapes (an entry written
    by something else): refused with a reason (once: text eigenvalues raised a TypeError)."""
    from carpalspec.study.cache import read_entry

    entry = tmp_path / "e.npz"
    for eigenvalues, area in [(np.array(list("abcdef")), 1.0), (np.ones((2, 3)), 1.0), (np.arange(1.0, 7), "x"),
                              (np.arange(1.0, 7), np.ones(3)), (np.array(7.0), 1.0)]:  # fmt: skip
        np.savez(entry, eigenvalues=eigenvalues, area=area, n_vertices=100)
        hit, problem = read_entry(entry, 6)
        assert hit is None and "recomputed" in problem, (eigenvalues, area)
