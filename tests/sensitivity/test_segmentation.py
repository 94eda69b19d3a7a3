"""Segmentation sensitivity: each perturbation of a mask does what it says, and the study and
its command line report them beside decimation."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from conftest import oblique_affine, write_nifti
from scipy import ndimage

from carpalspec.cli import main
from carpalspec.sensitivity.segmentation import PERTURBATIONS, perturbed, segmentation_study
from carpalspec.volumes.read import LabelVolume


def ellipsoid_mask(axes=(7.0, 5.0, 4.0), voxel=0.5, label=1):
    n = [int(np.ceil(2 * a / voxel)) + 8 for a in axes]
    grids = np.meshgrid(*(np.arange(m) - (m - 1) / 2 for m in n), indexing="ij")
    inside = sum((g * voxel / a) ** 2 for g, a in zip(grids, axes)) <= 1.0
    return (inside * label).astype(np.uint8), oblique_affine(voxel)


@pytest.fixture(scope="module")
def ellipsoid():
    return ellipsoid_mask()


def test_boundary_moves(ellipsoid):
    labels, affine = ellipsoid
    mask = labels > 0
    grown, a = perturbed(mask, affine, "dilate", 1)
    assert grown.sum() == mask.sum() + (ndimage.binary_dilation(mask) ^ mask).sum()
    # Padded by one voxel: the same physical place (the voxel at index p is at p - 1 there).
    np.testing.assert_allclose(a[:3, :3] @ np.ones(3) + a[:3, 3], affine[:3, 3])
    shrunk, _ = perturbed(mask, affine, "erode", 1)
    assert shrunk.sum() == ndimage.binary_erosion(mask).sum()
    low, _ = perturbed(mask, affine, "smooth", 0.4)
    high, _ = perturbed(mask, affine, "smooth", 0.6)
    assert high.sum() < mask.sum() < low.sum()  # the staircase's corners: between erode and dilate
    assert shrunk.sum() < high.sum() and low.sum() < grown.sum()


def test_smoothing_leaves_a_flat_boundary_and_moves_corners():
    """``smooth`` does what its name says: a box's flat faces stay where they are (a binary mask
    holds no finer position; the perturbation was called ``threshold`` and said it moved them by a
    quarter voxel), 0.6 cuts the box's edges and corners and 0.4 fills a groove."""
    box = np.zeros((20, 20, 20), bool)
    box[5:15, 5:15, 5:15] = True
    affine = np.eye(4)
    faces = np.zeros_like(box)
    faces[6:14, 6:14, 5:15] = faces[6:14, 5:15, 6:14] = faces[5:15, 6:14, 6:14] = True
    cut = {}
    for level in (0.4, 0.6):
        smoothed, a = perturbed(box, affine, "smooth", level)
        smoothed = smoothed[3:-3, 3:-3, 3:-3]  # padded by 3 voxels: back on the box's grid
        np.testing.assert_allclose(a[:3, 3], -3.0)
        assert np.array_equal(smoothed & faces, faces) and not np.any(smoothed & ~box)
        assert not smoothed[5, 5, 5]  # a corner is cut
        cut[level] = int(box.sum() - smoothed.sum())
    assert cut == {0.4: 8, 0.6: 104}  # 0.4: the 8 corners; 0.6: the edges as well (12 x 8)
    grooved = box.copy()
    grooved[9:11, 9:11, 10:15] = False  # a groove of 2 x 2 voxels into the top
    filled, _ = perturbed(grooved, affine, "smooth", 0.4)
    assert filled[3:-3, 3:-3, 3:-3].sum() > grooved.sum()


def test_coarser_voxels_keep_the_volume_and_the_place(ellipsoid):
    labels, affine = ellipsoid
    mask = labels > 0
    for f in (2, 4):
        coarse, a = perturbed(mask, affine, "voxel", f)
        np.testing.assert_allclose(np.abs(np.diag(a[:3, :3])), 0.5 * f)
        # Partial volume cut at 1/2: the volume within the boundary voxels' share (measured 0.3-2%).
        assert coarse.sum() * (0.5 * f) ** 3 == pytest.approx(mask.sum() * 0.125, rel=0.05)
        centroid = lambda m, A: A[:3, :3] @ np.argwhere(m).mean(axis=0) + A[:3, 3]  # noqa: E731
        # The same place: the centroid within a quarter of a coarse voxel (a misplaced block grid
        # would be off by half a coarse voxel).
        np.testing.assert_allclose(centroid(coarse, a), centroid(mask, affine), atol=0.5 * f * 0.25)


def test_flips_are_seeded_and_counted(ellipsoid):
    labels, affine = ellipsoid
    mask = labels > 0
    one, _ = perturbed(mask, affine, "flip", 0.2, seed=3)
    two, _ = perturbed(mask, affine, "flip", 0.2, seed=3)
    other, _ = perturbed(mask, affine, "flip", 0.2, seed=4)
    np.testing.assert_array_equal(one, two)
    assert not np.array_equal(one, other)
    padded = np.pad(mask, 1)
    boundary = (padded ^ ndimage.binary_erosion(padded)) | (ndimage.binary_dilation(padded) ^ padded)
    assert (one ^ padded).sum() == round(0.2 * boundary.sum())
    assert not np.any((one ^ padded) & ~boundary)


def test_fixed_voxel_scaling(ellipsoid):
    from carpalspec.volumes.meshing import surface_of_label

    labels, affine = ellipsoid
    volume = LabelVolume(labels, affine, {}, "ellipsoid")
    surface = surface_of_label(volume, 1, "e", target_vertices=2000).mesh
    for factor in (0.8, 1.25):
        mask, a = perturbed(labels > 0, affine, "scale", factor, surface=surface)
        np.testing.assert_allclose(a[:3, :3], affine[:3, :3])  # the same voxels
        expected = 4 / 3 * np.pi * 7 * 5 * 4 * factor**3
        assert mask.sum() * 0.125 == pytest.approx(expected, rel=0.03)  # partial volume, measured < 1%


def test_study_rows(ellipsoid):
    labels, affine = ellipsoid
    volume = LabelVolume(labels, affine, {}, "ellipsoid.nii")
    chosen = {"dilate": (1,), "erode": (1,), "scale": (0.8,)}
    rows, failures = segmentation_study(volume, 1, "e", 10, perturbations=chosen, target_vertices=1500)
    assert not failures
    assert [(r.perturbation, r.level) for r in rows] == [("none", 0.0), ("dilate", 1.0), ("erode", 1.0), ("scale", 0.8)]
    assert rows[0].nmse == 0.0 and rows[0].max_relative_error == 0.0
    assert all(r.mesh == "ellipsoid.nii [e]" for r in rows)
    # Offsetting an ellipsoid outward makes it rounder, inward less round: GPS_1 (the longest
    # wavelength, ~ the long axis over sqrt(area)) moves in opposite directions by similar amounts.
    ref, grown, shrunk = (np.array(r.gps) for r in rows[:3])
    d_grow, d_shrink = grown[0] - ref[0], shrunk[0] - ref[0]
    assert d_grow * d_shrink < 0 and 0.5 < abs(d_grow / d_shrink) < 2.0
    # A one-voxel boundary shift moves GPS_1 by more than the 20% size change at a fixed voxel
    # size does (measured 0.5-1% against 0.1-0.3% on bones; here the same order).
    assert rows[1].relative_errors[0] > rows[3].relative_errors[0]


def test_command_line(tmp_path, capsys, ellipsoid):
    labels, affine = ellipsoid
    write_nifti(tmp_path / "e.nii.gz", labels * 3, affine)
    gps = tmp_path / "cohort.csv"
    # Four subjects (area 1): eigenvalues 10 j^2 spread by 5% steps.
    cohort = pd.DataFrame(
        {
            "mesh": [f"m{i}" for i in range(4)],
            "area": 1.0,
            **{f"lambda_{j}": 10.0 * j**2 * (1 + 0.05 * np.arange(4)) for j in range(1, 11)},
        }
    )
    cohort.to_csv(gps, index=False)
    out = tmp_path / "rob"
    argv = ["robustness", "--segmentation", str(tmp_path / "e.nii.gz"), "-k", "10", "--reductions", "0.5",
            "--target-vertices", "1200", "-q"]  # fmt: skip
    code = main([*argv, "--perturbations", "erode,voxel", "--cohort", str(gps), "-o", str(out)])
    assert code == 0, capsys.readouterr().err
    table = pd.read_csv(out / "robustness.csv")
    assert list(zip(table["perturbation"], table["level"])) == [
        ("none", 0),
        ("erode", 1),
        ("voxel", 2),
        ("voxel", 4),
        ("decimate", 0.5),
    ]
    assert (out / "e_label3_robustness.png").stat().st_size > 10_000
    ratios = pd.read_csv(out / "noise_to_population.csv")
    assert len(ratios) == 5 and ratios["reliable_leading"].iloc[0] == 10  # the reference against itself
    each = ratios[[f"ratio_{i}" for i in range(1, 11)]].to_numpy()
    np.testing.assert_array_equal(ratios["worst_ratio"], each.max(axis=1))
    np.testing.assert_array_equal(ratios["worst_coordinate"], each.argmax(axis=1) + 1)
    r = ratios["worst_ratio"].to_numpy()
    np.testing.assert_allclose(ratios["worst_variance_share"], r**2 / (1 + r**2), rtol=1e-12)
    # Each perturbation with its size in mm (the volume's 0.5 mm voxels; blocks of 2 and 4 are 1 and 2 mm).
    np.testing.assert_allclose(table["voxel_mm"].iloc[:4], [0.5, 0.5, 1.0, 2.0])
    # The noise is said in population SDs first, then the verdict for this cohort: on the
    # re-segmentations of this acquisition (erode), the coarser acquisitions apart.
    printed = capsys.readouterr().out
    erode = ratios[ratios["perturbation"] == "erode"].iloc[0]
    said = f"erode by 1 voxel (0.5 mm) -> moves GPS {erode['worst_coordinate']} by {erode['worst_ratio']:.2g}"
    assert said in printed
    assert "a coarser acquisition at 2 mm voxels (blocks of 4 of 0.5 mm) ->" in printed
    verdict = printed.strip().splitlines()[-1]
    assert ("the GPS is robust" if erode["worst_ratio"] < 0.1 else "the GPS is not robust") in verdict
    assert "; apart, a coarser acquisition at" in verdict
    assert not any(f"voxel {level}" in printed for level in (2, 4))  # never by its block size alone
    # The verdict is on the coordinates a study tests: with 3, no coordinate beyond GPS 3 is cited.
    assert main([*argv, "--perturbations", "erode,voxel", "--cohort", str(gps), "--coordinates", "3",
                 "-o", str(tmp_path / "three")]) == 0  # fmt: skip
    cited = [int(g) for g in re.findall(r"GPS (\d+)", capsys.readouterr().out)]
    assert cited and max(cited) <= 3
    # Without a cohort: the relative changes, and what they lack.
    assert main([*argv, "--perturbations", "erode", "-o", str(tmp_path / "alone")]) == 0
    printed = capsys.readouterr().out
    assert "erode by 1 voxel (0.5 mm) -> largest relative error of GPS 1-10" in printed  # -k 10: no 17
    assert "give --cohort GPS_CSV" in printed
    assert not (tmp_path / "alone" / "noise_to_population.csv").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        ([], "needs meshes, or label volumes with --segmentation"),
        (["--segmentation", "x.nii", "--perturbations", "blur"], "unknown perturbation 'blur'"),
        (["--segmentation", "x.nii", "--perturbations", "threshold"], "'threshold' is now called 'smooth'"),
        (["--segmentation", "x.txt"], "not a label volume"),
        (["--segmentation", "x.nii", "--target-vertices", "10"], "must be in [100, 2000000]"),
    ],
)
def test_refused_options(tmp_path, capsys, argv, message):
    (tmp_path / "x.txt").write_text("x")
    argv = [a if not a.startswith("x.") else str(tmp_path / a) for a in argv]
    with pytest.raises(SystemExit) as info:
        main(["robustness", *argv, "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_bad_volume_is_a_failure_row(tmp_path, capsys):
    (tmp_path / "bad.nrrd").write_bytes(b"NRRD0004\ntype: what\n\n")
    code = main(["robustness", "--segmentation", str(tmp_path / "bad.nrrd"), "-o", str(tmp_path / "out"), "-q"])
    assert code == 1
    assert "bad.nrrd: not a readable .nrrd volume" in capsys.readouterr().err
    failures = pd.read_csv(tmp_path / "out" / "robustness_failures.csv")
    assert failures["mesh"][0].endswith("bad.nrrd")


def test_every_perturbation_has_default_levels():
    assert set(PERTURBATIONS) == {"dilate", "erode", "smooth", "voxel", "flip", "scale"}
    assert all(len(levels) for levels in PERTURBATIONS.values())


def test_study_marks_noisy_coordinates(tmp_path, capsys):
    from carpalspec import read_study

    noise = pd.DataFrame(
        {
            "mesh": ["m.nii [lunate]"] * 5 + ["m.nii [Scaphoid]"],
            "perturbation": ["none", "dilate", "erode", "scale", "voxel", "dilate"],
            "level": [0, 1, 1, 0.8, 4, 1],
            "voxel_mm": [0.5, 0.5, 0.5, 0.5, 2.0, 0.5],
            **{f"rel_err_{i}": [0.0, 1e-4 * i, 2e-4 * i, 5e-5 * i, 0.3, 0.5] for i in range(1, 31)},
        }
    )
    noise.to_csv(tmp_path / "robustness.csv", index=False)
    out = tmp_path / "study"
    code = main(
        [
            "study",
            "--subjects",
            "4",
            "--bones",
            "lunate,hamate",
            "--permutations",
            "20",
            "--classifier-permutations",
            "2",
            "--segmentation-noise",
            str(tmp_path / "robustness.csv"),
            "-o",
            str(out),
            "-q",
        ]
    )
    assert code == 0, capsys.readouterr().err
    study = read_study(out)
    table = study.segmentation_noise
    assert set(table["bone"]) == {"lunate"} and set(table["side"]) == {"left", "right"}  # no hamate rows
    gps = study.gps[(study.gps["bone"] == "lunate") & (study.gps["side"] == "right")]
    row = table[(table["side"] == "right") & (table["coordinate"] == 5)].iloc[0]
    spread = gps["gps_5"].std(ddof=1) / gps["gps_5"].mean()
    # The larger of the two re-segmentations, named with its size; the coarser acquisition (0.3, far
    # larger) is another image: apart, and not in the ratio nor the verdict.
    assert row["noise"] == 1e-3 and row["perturbation"] == "erode by 1 voxel (0.5 mm)"
    assert row["coarser_acquisition"] == "a coarser acquisition at 2 mm voxels (blocks of 4 of 0.5 mm)"
    assert row["coarser_ratio"] == pytest.approx(0.3 / spread, rel=1e-12)
    assert row["ratio"] == pytest.approx(1e-3 / spread, rel=1e-12)
    assert row["reliable"] == (row["ratio"] < 0.1)
    assert row["variance_share"] == pytest.approx(row["ratio"] ** 2 / (1 + row["ratio"] ** 2), rel=1e-12)
    assert row["size_test_ratio"] == pytest.approx(2.5e-4 / spread, rel=1e-12)  # the scale row alone (5e-5 x 5)
    report = (out / "report.md").read_text()
    assert "## Segmentation noise against the population's spread" in report
    worst = table[table["side"] == "right"]["size_test_ratio"].idxmax()
    assert f"{table.loc[worst, 'size_test_ratio']:.2g} (GPS {table.loc[worst, 'coordinate']})" in report
    right = table[table["side"] == "right"].sort_values("coordinate")
    noisy = ", ".join(str(c) for c in right[~right["reliable"]]["coordinate"]) or "none"
    leading = int(np.argmin(right["reliable"].to_numpy())) if not right["reliable"].all() else len(right)
    assert f"| {leading} of {len(right)} | {noisy} |" in report
    assert ("it does not for lunate right" if noisy != "none" else "it holds for lunate right") in report
    assert "a coarser acquisition (apart), largest" in report and "blocks of 4 of 0.5 mm" in report
    # A rerun without the option removes the table, which would no longer describe the study.
    assert (
        main(
            [
                "study",
                "--subjects",
                "4",
                "--bones",
                "lunate,hamate",
                "--permutations",
                "20",
                "--classifier-permutations",
                "2",
                "-o",
                str(out),
                "-q",
            ]
        )
        == 0
    )
    assert not (out / "segmentation_noise.csv").exists()
    assert "Segmentation noise" not in (out / "report.md").read_text()


@pytest.mark.parametrize(
    "content, message",
    [
        ("a,b\n1,2\n", "needs columns mesh, perturbation, rel_err_1"),
        ("mesh,perturbation,level,rel_err_1\nx [lunate],decimate,0.5,0.1\n", "holds no segmentation perturbation"),
    ],
)
def test_study_refuses_a_wrong_noise_table(tmp_path, capsys, content, message):
    (tmp_path / "r.csv").write_text(content)
    with pytest.raises(SystemExit) as info:
        main(["study", "--segmentation-noise", str(tmp_path / "r.csv"), "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_big_volume_studies_like_the_bone_box(ellipsoid):
    """The study works in the label's box: the same mask inside a volume five times larger (a CT
    field of view; its offset a multiple of 4 voxels, where the coarser voxel blocks fall alike)
    gives the same rows."""
    labels, affine = ellipsoid
    big = np.zeros((80, 64, 60), np.uint8)
    big[8 : 8 + labels.shape[0], 12 : 12 + labels.shape[1], 4 : 4 + labels.shape[2]] = labels
    moved = affine.copy()
    moved[:3, 3] = affine[:3, 3] - affine[:3, :3] @ np.array([8.0, 12.0, 4.0])
    chosen = {"voxel": (2,), "flip": (0.2,), "smooth": (0.4,)}
    small_rows, _ = segmentation_study(
        LabelVolume(labels, affine, {}, "e"), 1, "e", 8, perturbations=chosen, target_vertices=800
    )
    big_rows, _ = segmentation_study(
        LabelVolume(big, moved, {}, "e"), 1, "e", 8, perturbations=chosen, target_vertices=800
    )
    for a, b in zip(small_rows, big_rows):
        np.testing.assert_allclose(b.gps, a.gps, rtol=1e-12)


def test_study_of_the_solid_domain(ellipsoid):
    """The same masks and surfaces, solved as solids: the volume signature against its own reference."""
    pytest.importorskip("gmsh")
    from carpalspec.spectral import domain_spectrum, gps_signature
    from carpalspec.volumes.meshing import surface_of_label

    labels, affine = ellipsoid
    volume = LabelVolume(labels, affine, {}, "ellipsoid.nii")
    chosen = {"dilate": (1,)}
    rows, failures = segmentation_study(
        volume, 1, "e", 6, perturbations=chosen, target_vertices=600, domain="solid", edge_fraction=0.1
    )
    assert not failures and [r.variant for r in rows] == ["tetrahedral, consistent mass"] * 2
    base = surface_of_label(volume, 1, "e", target_vertices=600).mesh
    reference = gps_signature(domain_spectrum(base, 6, domain="solid", edge_fraction=0.1, vectors=False))
    assert np.allclose(rows[0].gps, reference.values, rtol=1e-12)  # the solid's signature, not the surface's
    surface = gps_signature(domain_spectrum(base, 6, vectors=False))
    assert not np.allclose(rows[0].gps, surface.values, rtol=1e-2)
    assert 0 < rows[1].max_relative_error < 0.2  # one voxel out moves the solid too
