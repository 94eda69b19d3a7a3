"""Offscreen renders: written, sized, not blank, coloured; the scalars fed to them are stable."""

import os
import subprocess
import sys

import numpy as np
import pytest

from carpalspec.cli import main
from carpalspec.io import save_mesh
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral.reconstruct import eigenbasis
from carpalspec.viz.render import mode_scalars, principal_camera, render_bone, scalars_digest


@pytest.fixture(scope="module")
def basis():
    return eigenbasis(bone_phantom(2), 51)


def read_png(path):
    import matplotlib.image

    return matplotlib.image.imread(str(path))[..., :3]  # float RGB in [0, 1]


def test_default_figure(tmp_path, basis):
    path = render_bone(basis, tmp_path / "bone.png")
    image = read_png(path)
    assert image.shape == (800, 1600, 3)  # 2 x 4 panels of 400 x 400
    assert image.std() > 0.05, "blank image"
    r, b = image[..., 0], image[..., 2]
    reds = np.sum((r > 0.6) & (b < 0.4))
    blues = np.sum((b > 0.6) & (r < 0.4))
    # Both ends of the diverging map appear (each mode has both signs).
    assert reds > 1000 and blues > 1000, (reds, blues)


def test_grid_for_more_modes(tmp_path, basis):
    image = read_png(render_bone(basis, tmp_path / "grid.png", modes=range(1, 13), recon=(5,)))
    assert image.shape == (4 * 400, 1600, 3)  # 1 + 1 + 12 panels, 4 per row


def test_modes_normalised_and_checked(basis):
    scalars = mode_scalars(basis, (1, 2, 3))
    for values in scalars.values():
        assert np.abs(values).max() == pytest.approx(1.0)
        assert values.min() < 0 < values.max()
    with pytest.raises(ValueError, match="not available"):
        mode_scalars(basis, (51,))


def test_scalars_are_stable_across_runs(basis):
    again = eigenbasis(bone_phantom(2), 51)
    assert scalars_digest(basis, (1, 2, 3, 4), (5, 20)) == scalars_digest(again, (1, 2, 3, 4), (5, 20))
    assert scalars_digest(basis, (1, 2), ()) != scalars_digest(basis, (1, 3), ())


def test_camera_does_not_depend_on_vertex_order_and_follows_the_bone(basis):
    """The same bone, its vertices shuffled, is seen from the same place (the principal axes'
    arbitrary signs are fixed by the shape's skewness); moved rigidly, the camera moves with it."""
    V = basis.mesh.vertices
    shuffled = V[np.random.default_rng(0).permutation(len(V))]
    # Same sums in another order: the SVD differs by rounding only.
    np.testing.assert_allclose(np.array(principal_camera(shuffled)), np.array(principal_camera(V)), atol=1e-9)
    R = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))  # a rotation, not a reflection
    t = np.array([5.0, -2.0, 7.0])
    position, focus, up = (np.array(x) for x in principal_camera(V))
    moved = [np.array(x) for x in principal_camera(V @ R.T + t)]
    np.testing.assert_allclose(moved[0], R @ position + t, atol=1e-9)
    np.testing.assert_allclose(moved[1], R @ focus + t, atol=1e-9)
    np.testing.assert_allclose(moved[2], R @ up, atol=1e-9)


def test_render_command(tmp_path):
    for seed in (0, 1):
        save_mesh(tmp_path / "in" / f"b{seed}.stl", bone_phantom(seed, level=3))
    (tmp_path / "in" / "bad.stl").write_bytes(b"nope")
    code = main(["render", str(tmp_path / "in"), "--modes", "1-2", "--recon", "5", "-o", str(tmp_path / "out"), "-q"])
    assert code == 1  # one mesh failed; the others were rendered
    assert sorted(p.name for p in (tmp_path / "out").glob("*.png")) == ["b0.png", "b1.png"]
    assert (tmp_path / "out" / "render_failures.csv").is_file()
    assert read_png(tmp_path / "out" / "b0.png").shape == (400, 1600, 3)


def test_render_returns_the_image_or_the_plotter_for_notebooks(basis, tmp_path):
    """Without a path the picture comes back as an array, equal to the PNG written with one;
    with plotter=True the Plotter itself comes back, open."""
    image = render_bone(basis, modes=(1,), recon=(5,))
    render_bone(basis, tmp_path / "b.png", modes=(1,), recon=(5,))
    assert image.shape == (400, 1200, 3) and image.dtype == np.uint8
    # The same picture: PNG stores the same 8-bit values.
    np.testing.assert_allclose(image / 255.0, read_png(tmp_path / "b.png"), atol=1 / 255 + 1e-9)
    scene = render_bone(basis, modes=(1,), recon=(5,), plotter=True)
    try:
        assert scene.shape == (1, 3) and len(scene.renderers) == 3
    finally:
        scene.close()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the headless X warning is VTK's on Linux")
def test_a_render_without_a_display_prints_nothing(tmp_path):
    """Without a display VTK tried X first and printed a red "bad X server connection" line before
    rendering off screen; the render is made, and stderr stays empty (VTK's log restored after)."""
    code = (
        "from carpalspec.phantoms import bone_phantom\n"
        "from carpalspec.viz.render import render_bone\n"
        f"render_bone(bone_phantom(0, level=2), {str(tmp_path / 'bone.png')!r}, modes=(1,), recon=())\n"
        "from vtkmodules.vtkCommonCore import vtkLogger\n"
        "print(vtkLogger.GetCurrentVerbosityCutoff())\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0 and done.stderr == "", done.stderr[-2000:]
    assert done.stdout.strip() == "0"  # VTK's own setting again (INFO), for the user's later renders
    assert (tmp_path / "bone.png").stat().st_size > 10_000


def test_a_mesh_too_small_for_the_default_panels_is_told_which_panels_ask_for_what():
    """render_bone's defaults ask for 50 eigenfunctions: a 42-vertex mesh was refused with "k must be
    ... got 49", a k the caller never gave; now the sentence names the panels and the mesh's limit."""
    from carpalspec.phantoms import icosphere

    with pytest.raises(
        ValueError, match=r"panels need 50 eigenfunctions \(recon=\(5, 20, 50\), modes=\(1, 2, 3, 4\)\)"
    ) as info:
        render_bone(icosphere(1))
    assert "at most 41" in str(info.value) and "k must" not in str(info.value)
    assert render_bone(icosphere(1), recon=(5, 41), modes=(1,)).shape == (400, 1600, 3)  # at the limit: 4 panels
    # A basis given with fewer eigenfunctions than the default panels need: the same sentence, not "k must".
    from carpalspec.spectral import eigenbasis

    with pytest.raises(ValueError, match=r"panels need 50 eigenfunctions .* the basis holds 30") as info:
        render_bone(eigenbasis(icosphere(2), 30))
    assert "k must" not in str(info.value)
