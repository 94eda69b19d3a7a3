"""Shared fixtures. Real meshes come from ../shared/meshes (never copied here)."""

import contextlib
import os
import re
import shutil
import signal
import subprocess
import zlib
from pathlib import Path

import fast_simplification
import nibabel
import nrrd
import numpy as np
import pytest
from hypothesis import strategies as st
from threadpoolctl import threadpool_limits

from carpalspec import Mesh
from carpalspec.mesh import repair
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.volumes.read import RAS_TO_LPS

# One BLAS thread per test process. The suite runs a worker on each of the two cores (-n 2), so
# more BLAS threads only fight over the cores, and OpenBLAS's spin-waiting threads made the CPU-heavy
# tests 2-3x slower (the statistics tests: 77 s -> 28 s, measured). threadpoolctl limits the BLAS
# libraries loaded by now; the variables, those loaded later and the CLI subprocesses the tests start.
for _variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")
_ONE_THREAD = threadpool_limits(limits=1)  # BLAS and OpenMP pools alike

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "meshes" / "myo_sim"
BONES = ("capitate", "hamate", "lunate", "pisiform", "scaphoid", "trapezium", "trapezoid", "triquetrum", "1mc")
CLEAN_BONES = tuple(b for b in BONES if b != "pisiform")


@pytest.fixture(scope="session")
def shared_meshes() -> Path:
    """The folder of real MyoSim carpal meshes; skips when this checkout has none beside it."""
    if not SHARED.is_dir():
        pytest.skip(f"real meshes not available: {SHARED} is absent (they are not part of the repo)")
    return SHARED


@pytest.fixture(scope="session")
def sphere4() -> Mesh:
    return icosphere(4)


@pytest.fixture(scope="session")
def phantom() -> Mesh:
    return bone_phantom(3)


def tetrahedron(name="tet") -> Mesh:
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return Mesh(V, F, name)


def moved_copy(mesh, rng, *, reduction=0.5, scale=1.3, mirror=False):
    """``(copy, transform)``: ``mesh`` decimated, repaired, rotated, rescaled, translated (mirrored),
    its vertices shuffled; ``transform`` takes the original's points to the copy's frame."""
    V, F = fast_simplification.simplify(np.array(mesh.vertices), np.array(mesh.faces), target_reduction=reduction)
    V, F = repair(Mesh(V, F, "copy")).mesh.vertices, repair(Mesh(V, F, "copy")).mesh.faces
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    R *= np.sign(np.linalg.det(R)) * (-1 if mirror else 1)
    t = rng.standard_normal(3)
    order = rng.permutation(len(V))
    inverse = np.argsort(order)
    return Mesh((scale * V @ R.T + t)[order], inverse[F], "copy"), lambda X: scale * X @ R.T + t


def geomagic_vrml1(V, F, *, newline="\n") -> str:
    """VRML 1.0 as Geomagic Studio exports it (the Brown/Crisco database): header, comments,
    nested Separators, a comma after every entry including the last, 6 decimals."""
    points = "".join(f"        {x:.6f} {y:.6f} {z:.6f},\n" for x, y, z in V)
    index = "".join(f"        {a}, {b}, {c}, -1,\n" for a, b, c in F)
    text = (
        "#VRML V1.0 ascii\n\n# Produced by Geomagic Studio\n# units: mm\n\n"
        "Separator {\n  Separator {\n    Coordinate3 {\n      point [\n" + points + "      ]\n    }\n"
        "    IndexedFaceSet {\n      coordIndex [\n" + index + "      ]\n    }\n  }\n}\n"
    )
    return text.replace("\n", newline)


def oblique_affine(voxel: float, origin=(12.5, -40.0, 7.25)):
    """LPS affine with an offset and a flipped j axis, as scanners write them."""
    affine = np.diag([voxel, -voxel, voxel, 1.0])
    affine[:3, 3] = origin
    return affine


def write_nifti(path, labels, lps_affine, unit="mm"):
    image = nibabel.Nifti1Image(labels, RAS_TO_LPS @ lps_affine)  # NIfTI stores RAS
    image.header.set_xyzt_units(unit)
    nibabel.save(image, str(path))


def write_nrrd(path, labels, lps_affine, **extra):
    """NRRD; a ``.nhdr`` path gets its voxels in a detached data file beside it (pynrrd's choice of name)."""
    header = {
        "space": "left-posterior-superior",
        "space directions": lps_affine[:3, :3].T,
        "space origin": lps_affine[:3, 3],
        "encoding": "gzip",
        **extra,
    }
    nrrd.write(str(path), labels, header, index_order="F", detached_header=str(path).endswith(".nhdr"))


def write_volume(path, labels, lps_affine, *, compressed=False):
    """``labels`` in the format ``path``'s suffix names (``.mhd``: with a ``.raw`` beside it)."""
    name = str(path)
    if name.endswith((".nii", ".nii.gz")):
        write_nifti(path, labels, lps_affine)
    elif name.endswith((".nrrd", ".nhdr")):
        write_nrrd(path, labels, lps_affine)
    else:
        write_mha(
            path,
            labels,
            lps_affine,
            compressed=compressed,
            data_file=path.stem + ".raw" if name.endswith(".mhd") else None,
        )


def write_mha(path, labels, lps_affine, *, compressed=False, data_file=None):
    """MetaImage; ``data_file``: the voxels go to that file beside the header (``.mhd`` + ``.raw``)."""
    spacing = np.linalg.norm(lps_affine[:3, :3], axis=0)
    directions = (lps_affine[:3, :3] / spacing).T.ravel()  # triple a: the direction of axis a
    body = np.asfortranarray(labels.astype("<i2")).tobytes(order="F")
    body = zlib.compress(body) if compressed else body
    header = (
        f"ObjectType = Image\nNDims = 3\nDimSize = {' '.join(map(str, labels.shape))}\n"
        f"ElementType = MET_SHORT\nElementSpacing = {' '.join(repr(float(x)) for x in spacing)}\n"
        f"Offset = {' '.join(repr(float(x)) for x in lps_affine[:3, 3])}\n"
        f"TransformMatrix = {' '.join(repr(float(x)) for x in directions)}\n"
        f"CompressedData = {'True' if compressed else 'False'}\nElementDataFile = {data_file or 'LOCAL'}\n"
    )
    path.write_bytes(header.encode() + (b"" if data_file else body))
    if data_file:
        (path.parent / data_file).write_bytes(body)


def run_cli(argv, capsys) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of the command line run in this process (argparse's usage
    errors are exit 2)."""
    from carpalspec.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def read_until(stream, done) -> list[str]:
    """Lines of a child's text ``stream`` up to the first one for which ``done(line)`` holds (an
    event to wait for instead of a clock); the child ending first is a failure saying what it wrote."""
    lines = []
    for line in stream:
        lines.append(line)
        if done(line):
            return lines
    raise AssertionError("the process ended before the awaited line; it wrote:\n" + "".join(lines))


def wait_for_exit(pid: int, guard: float = 120.0) -> bool:
    """Whether process ``pid`` (not necessarily a child) has ended, waiting for the event itself
    (a pidfd becomes readable at exit); ``guard`` seconds only turn a hang into a failure."""
    import select

    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([fd], [], [], guard)[0])
    finally:
        os.close(fd)


@contextlib.contextmanager
def hang_guard(seconds: int):
    """Turn a hang into a test failure after ``seconds`` (SIGALRM): a guard, not a timing check."""

    def fail(signum, frame):
        raise AssertionError(f"still running after {seconds} s: a hang")

    previous = signal.signal(signal.SIGALRM, fail)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@st.composite
def damaged(draw, data: bytes, numbers, *, numbers_only_in: int | None = None, binary_fields: bool = False) -> bytes:
    """``data`` damaged as files are damaged (the fuzz tests' strategy): one case in 20 arbitrary bytes,
    else 1-4 of: cut short, a byte flipped, a run deleted, inserted or repeated, a number replaced by
    one of ``numbers`` (within the first ``numbers_only_in`` bytes, a text header, when given). With
    ``binary_fields``, a file without numbers to replace gets 4 hostile bytes in its first 348 (a
    binary header such as NIfTI's) instead."""
    if draw(st.integers(0, 19)) == 0:  # one case in 20: bytes with no structure at all
        return draw(st.binary(max_size=400))
    data = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        op = draw(st.sampled_from(["cut", "flip", "delete", "insert", "repeat", "number"]))
        if op == "cut":
            del data[i:]
        elif op == "flip":
            data[i] = draw(st.integers(0, 255))
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 64))]
        elif op == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=16))
        elif op == "repeat":
            data[i:i] = data[i : i + draw(st.integers(1, 256))]
        else:
            found = [
                m.span() for m in re.finditer(rb"-?\d+(\.\d+)?(e-?\d+)?", bytes(data[: numbers_only_in or len(data)]))
            ]
            if found:
                a, b = found[draw(st.integers(0, len(found) - 1))]
                data[a:b] = draw(st.sampled_from(numbers))
            elif binary_fields and len(data) >= 4:
                at = draw(st.integers(0, min(len(data), 348) - 4))
                data[at : at + 4] = draw(st.sampled_from([b"\xff" * 4, b"\x00" * 4, b"\x7f\xff\xff\xff"]))
    return bytes(data)


@pytest.fixture
def chromium():
    """Run headless Chromium (Debian's package) with these arguments; skips, with the reason, where
    it is not installed, and fails in CI, where ``.ci/run`` installs it. The flags keep it off the
    network this machine does not have (background updates, sync) and off a sandbox root lacks."""
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    if binary is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is missing: .ci/run installs Debian's chromium package")
        pytest.skip("chromium is not installed (Debian: apt-get install chromium; .ci/run installs it in CI)")

    def run(*args, timeout=120):
        flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-logging=stderr", "--v=0"]  # fmt: skip
        return subprocess.run([binary, *flags, *args], capture_output=True, text=True, timeout=timeout)

    return run
