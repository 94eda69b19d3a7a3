"""Kernel signatures and ShapeDNA against the functional-maps toolkit (pyFM), LaPy and identities."""

import numpy as np
import pytest

from carpalspec import Mesh, spectrum
from carpalspec.mesh import enclosed_volume
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import (
    heat_kernel_signature,
    hks_times,
    scale_invariant_hks,
    shapedna,
    shapedna_distance,
    wave_kernel_signature,
    wks_energies,
)

# Every comparison with a peer: the same sums of the same products in another order (observed 1e-15).
PEER_RTOL = 1e-10


@pytest.fixture(scope="module")
def bone():
    mesh = bone_phantom(3, level=3)
    return mesh, spectrum(mesh, 40, tol=1e-10)


def with_constant(spec):
    """The eigenpairs as the toolkits hold them: the zero mode first, its vector the constant 1/sqrt(A)."""
    values = np.concatenate([[0.0], spec.values])
    vectors = np.column_stack([np.full(len(spec.vectors), 1 / np.sqrt(spec.area)), spec.vectors])
    return values, vectors


def close(a, b):
    return np.abs(a - b).max() <= PEER_RTOL * np.abs(b).max()


def test_hks_equals_pyfm_and_lapy(bone):
    pytest.importorskip("pyFM")
    from lapy import heat
    from pyFM.signatures.HKS_functions import HKS, auto_HKS

    _, spec = bone
    values, vectors = with_constant(spec)
    times = hks_times(spec, 30)
    for scaled in (False, True):
        assert close(heat_kernel_signature(spec, times, scaled=scaled), HKS(values, vectors, times, scaled=scaled))
    assert close(heat_kernel_signature(spec, n_times=25, scaled=True), auto_HKS(values, vectors, 25, scaled=True))
    lapy_diag = heat.diagonal(times[None, :], np.arange(len(vectors)), vectors, values[:, None], len(values))
    assert close(heat_kernel_signature(spec, times), lapy_diag)


def test_wks_equals_pyfm(bone):
    pytest.importorskip("pyFM")
    from pyFM.signatures.WKS_functions import WKS, auto_WKS

    _, spec = bone
    values, vectors = with_constant(spec)
    energies, sigma = wks_energies(spec, 40)
    assert close(wave_kernel_signature(spec, energies, sigma), WKS(values, vectors, energies, sigma, scaled=True))
    assert close(wave_kernel_signature(spec, n_energies=40), auto_WKS(values, vectors, 40, scaled=True))


def test_the_hks_integrates_to_the_heat_trace(bone):
    """With a lumped (diagonal) mass, sum_x M_xx phi_i(x)^2 = phi_i^T M phi_i = 1, so the integral of
    the HKS is the heat trace, the constant mode's 1 included. 1e-10: the eigenvectors'
    M-orthonormality (1e-12) summed over the pairs."""
    from carpalspec.spectral import laplace_beltrami

    mesh, _ = bone
    spec = spectrum(mesh, 40, tol=1e-10, mass="voronoi")
    M = laplace_beltrami(mesh.vertices, mesh.faces, mass="voronoi").mass
    times = hks_times(spec, 12)
    integral = M.diagonal() @ heat_kernel_signature(spec, times)
    trace = 1 + np.exp(-np.outer(times, spec.values)).sum(axis=1)
    assert np.abs(integral / trace - 1).max() < 1e-10


def test_scale_invariant_hks_is_invariant_under_scaling_and_rotation(bone):
    """On the grid that follows the spectrum: 1e-9 of its largest value (the log of HKS values that
    span many decades; observed 1e-12)."""
    mesh, spec = bone
    R = np.linalg.qr(np.random.default_rng(2).standard_normal((3, 3)))[0]
    other = spectrum(Mesh(3.7 * mesh.vertices @ R.T + 5.0, mesh.faces, "moved"), 40, tol=1e-10)
    a, b = scale_invariant_hks(spec), scale_invariant_hks(other)
    assert a.shape == (len(mesh.vertices), 16)
    assert np.abs(a - b).max() < 1e-9 * np.abs(a).max()
    # The plain HKS is not: scaling by s divides it by s^2 on the matching grid.
    assert np.abs(heat_kernel_signature(other) * 3.7**2 / heat_kernel_signature(spec) - 1).max() < 1e-9


def test_shapedna_equals_lapy(bone):
    from lapy import TriaMesh
    from lapy.shapedna import compute_distance, normalize_ev, reweight_ev

    mesh, spec = bone
    tria = TriaMesh(mesh.vertices, mesh.faces)
    assert close(shapedna(spec, "area"), normalize_ev(tria, spec.values, "surface"))
    assert close(shapedna(spec, "area", reweight=True), reweight_ev(normalize_ev(tria, spec.values, "surface")))
    volume = enclosed_volume(mesh)
    assert close(shapedna(spec, "volume", volume=volume), normalize_ev(tria, spec.values, "volume"))
    assert np.array_equal(shapedna(spec, None), spec.values)
    a, b = shapedna(spec), shapedna(spectrum(bone_phantom(4, level=3), 40))
    assert shapedna_distance(a, b) == pytest.approx(compute_distance(a, b), rel=1e-15)


def test_bad_arguments_are_refused_by_name(bone):
    mesh, spec = bone
    no_vectors = spectrum(mesh, 5, vectors=False)
    with pytest.raises(ValueError, match="needs the eigenvectors"):
        heat_kernel_signature(no_vectors)
    with pytest.raises(TypeError, match="takes a Spectrum"):
        wave_kernel_signature(mesh)
    with pytest.raises(ValueError, match="times must be finite and positive"):
        heat_kernel_signature(spec, [1.0, -2.0])
    with pytest.raises(ValueError, match="sigma must be a finite number > 0"):
        wave_kernel_signature(spec, [0.0, 1.0], 0.0)
    with pytest.raises(ValueError, match="n_frequencies must be an integer in"):
        scale_invariant_hks(spec, n_times=20, n_frequencies=11)
    with pytest.raises(ValueError, match="n must be an integer >= 2"):
        hks_times(spec, 1)
    with pytest.raises(ValueError, match="needs the enclosed volume"):
        shapedna(spec, "volume")
    with pytest.raises(ValueError, match="normalization must be one of"):
        shapedna(spec, "mass")
    with pytest.raises(ValueError, match="different lengths"):
        shapedna_distance([1.0, 2.0], [1.0])


def test_signatures_go_into_the_vtp(bone, tmp_path):
    import pyvista as pv

    from carpalspec.spectral import write_vtp

    mesh, spec = bone
    hks = heat_kernel_signature(spec, hks_times(spec, 3))
    path = write_vtp(tmp_path / "bone.vtp", mesh, spec, signatures={"hks": hks, "wks": wave_kernel_signature(spec)})
    data = pv.read(path)
    assert np.array_equal(data.point_data["hks_3"], hks[:, 2]) and "wks_100" in data.point_data
    with pytest.raises(ValueError, match="signature 'bad name' must be named like a variable"):
        write_vtp(tmp_path / "x.vtp", mesh, spec, signatures={"bad name": hks})
    with pytest.raises(ValueError, match=r"must be .* an array of \(642, T\) values, got shape \(3,\)"):
        write_vtp(tmp_path / "x.vtp", mesh, spec, signatures={"hks": hks[0]})
    assert not (tmp_path / "x.vtp").exists()
