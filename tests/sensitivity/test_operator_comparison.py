"""carpalspec.sensitivity.operators and ``carpalspec operators``: the comparison's numbers and words."""

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import run_cli

from carpalspec import Mesh, save_mesh
from carpalspec.cli.operators import file_label
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.sensitivity.operators import (
    mesh_operators,
    operator_grid,
    primary_test,
    separation,
    verdict,
    within_spread,
)
from carpalspec.spectral.reconstruct import fewest_eigenfunctions


def test_separation_of_clear_clusters_and_its_size_under_the_null():
    """Three far clusters: ratio far above 1, accuracy 1, the smallest p the permutations give. Under
    the null (labels unrelated to the points), p <= 0.05 in 5% of 400 simulated data sets: the bounds
    [1.5%, 9%] are 5% +- 3.2 binomial standard errors (1.1%)."""
    rng = np.random.default_rng(0)
    labels = np.repeat(["a", "b", "c"], 4)
    X = rng.normal(size=(12, 5)) + np.repeat(np.eye(3, 5) * 20, 4, axis=0)
    clear = separation(X, labels, permutations=199)
    assert clear["ratio"] > 5 and clear["nn_accuracy"] == 1.0 and clear["p"] <= 0.02
    rejected = np.mean([separation(rng.normal(size=(12, 5)), labels, permutations=99, seed=s)["p"] <= 0.05
                        for s in range(400)])  # fmt: skip
    assert 0.015 <= rejected <= 0.09


def test_the_primary_test_is_the_studys_and_calibrated():
    """Two labels: the standardised permutation test, the study's default; three: the between-groups
    statistic. Under the null, p <= 0.05 in 5% of 300 data sets (bounds 5% +- 3.1 binomial SEs)."""
    from carpalspec.stats.resampling import permutation_test

    rng = np.random.default_rng(4)
    X, labels = rng.normal(size=(12, 20)), np.repeat(["f", "m"], 6)
    out = primary_test(X, labels)
    reference = permutation_test(X[:6, :17], X[6:, :17], statistic="standardized", n_permutations=999, seed=0)
    assert out == {"primary_test": "standardized permutation, 17 coordinates", "primary_p": reference.p_value}
    assert primary_test(X, np.repeat(["a", "b", "c"], 4))["primary_test"].startswith("between_groups")
    assert math.isnan(primary_test(X, np.arange(12))["primary_p"])
    rejected = np.mean([primary_test(rng.normal(size=(12, 5)), labels)["primary_p"] <= 0.05 for _ in range(300)])
    assert 0.012 <= rejected <= 0.088


def test_no_repeated_label_gives_no_separation_numbers():
    out = separation(np.eye(3), ["a", "b", "c"])
    assert math.isnan(out["ratio"]) and math.isnan(out["p"]) and out["n_repeated"] == 0
    assert math.isnan(within_spread(np.ones((3, 2)), ["a", "b", "c"]))


def test_fewest_eigenfunctions_and_within_spread():
    assert fewest_eigenfunctions([1.0, 0.2, 0.011, 0.009, 0.001]) == 4
    assert fewest_eigenfunctions([1.0, 0.5, 0.02]) is None
    scaled = np.array([[1.0, 2.0], [3.0, 2.0], [5.0, 5.0]])
    # label a: CVs of (1, 3) and (2, 2): sqrt(2) / 2 and 0; the lone c counts for nothing
    assert within_spread(scaled, ["a", "a", "c"]) == pytest.approx(np.median([math.sqrt(2) / 2, 0.0]))


def test_on_a_sphere_every_operator_scales_the_spectrum_by_psi_of_one():
    """A round sphere's estimated curvature is 1 / R in every direction, so each anisotropic
    operator is about psi(c / R) = psi(1) times the isotropic one: 1/(1 + alpha) for the default
    psi. 3%: the estimator's error on a 2562-vertex sphere (observed 0.5-1.5%)."""
    sphere = Mesh(icosphere(4).vertices * 7.0, icosphere(4).faces, "sphere")
    grid = operator_grid((0.5, 2.0))
    result = mesh_operators(sphere, grid, k=8, eigenfunctions=12)
    for name, anisotropy in grid.items():
        if anisotropy is not None:
            ratio = result.scaled[name] / result.scaled["isotropic"]
            assert np.abs(ratio * (1 + anisotropy.alpha) - 1).max() < 0.03, name
    assert set(result.variants) == {(n, v) for n in ("principal alpha=0.5", "principal alpha=2", "mean alpha=0.5",
                                                     "mean alpha=2")
                                    for v in ("smoothing x0.5", "smoothing x2", "rings 3", "rings 7",
                                              "tensor estimator")}  # fmt: skip


def _summary(ratios, needed, shifts, spread=0.01):
    names = ["isotropic", "principal alpha=1", "mean alpha=1"]
    return pd.DataFrame({
        "operator": names, "eigenfunctions_for_1pct_median": needed,
        "meshes_needing_fewer": [0, 9, 0], "meshes_needing_more": [0, 0, 4], "fewer_sign_test_p": [1.0, 0.004, 0.125],
        "separation_ratio": ratios, "separation_nn_accuracy": [1.0] * 3, "separation_p": [0.01] * 3,
        "primary_test": ["standardized permutation, 17 coordinates"] * 3, "primary_p": [0.02] * 3,
        "within_label_spread": [spread] * 3, "estimator_shift": shifts,
        "estimator_shift_over_spread": [s / spread for s in shifts],
    })  # fmt: skip


def test_the_verdict_says_what_is_supported_and_what_rests_on_the_estimator():
    text = verdict(_summary([2.0, 3.0, 1.5], [9, 7, 11], [math.nan, 0.002, 0.001]), n_meshes=6, label_kind="bones")
    assert "Fewer eigenfunctions: supported for principal alpha=1 (" in text
    assert "Better separation: supported for principal alpha=1" in text
    shaky = verdict(_summary([2.0, 3.0, 1.5], [9, 9, 11], [math.nan, 0.05, 0.001]), n_meshes=6, label_kind="bones")
    assert "Fewer eigenfunctions: not supported" in shaky
    assert "Better separation: not supported" in shaky and "its numbers rest on the estimator" in shaky


def test_without_a_spread_the_estimator_shift_is_not_called_larger():
    table = _summary([2.0, 3.0, 1.5], [9, 9, 11], [math.nan, 0.05, 0.001], spread=math.nan)
    text = verdict(table, n_meshes=3, label_kind="files")
    assert "no within-label spread to compare it with" in text and "rest on the estimator" not in text
    assert "Better separation: not supported" in text  # an unmeasured shift is not a small one


def test_fewer_on_a_few_more_meshes_is_not_enough():
    """A lower median from 5 meshes against 3 (sign test p = 0.73) supports nothing."""
    table = _summary([2.0, 1.0, 1.0], [9, 8, 11], [math.nan, 0.001, 0.001])
    table.loc[1, ["meshes_needing_fewer", "meshes_needing_more", "fewer_sign_test_p"]] = [5, 3, 0.727]
    assert "Fewer eigenfunctions: not supported" in verdict(table, n_meshes=8, label_kind="bones")


def test_file_labels_are_the_bone_a_name_names():
    assert file_label(Path("arm_r_capitate.stl")) == "capitate"
    assert file_label(Path("S01-Lun_L.ply")) == "lunate"
    assert file_label(Path("femur head.stl")) == "femur head"


@pytest.fixture
def folder(tmp_path):
    for name, seed in (("s1_lunate", 1), ("s2_lunate", 2), ("s1_scaphoid", 3), ("s2_scaphoid", 4)):
        save_mesh(tmp_path / "in" / f"{name}.stl", bone_phantom(seed, level=2))
    return tmp_path / "in"


def test_the_command_writes_its_tables_figure_and_verdict(folder, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = run_cli(["operators", folder, "-k", "5", "--eigenfunctions", "10", "--alphas", "1",
                                 "-o", out, "--jobs", "1"], capsys)  # fmt: skip
    assert code == 0, err
    summary = pd.read_csv(out / "operators_summary.csv")
    assert list(summary["operator"]) == ["isotropic", "principal alpha=1", "mean alpha=1"]
    assert summary["separation_n_repeated"].tolist() == [4, 4, 4]
    nmse = pd.read_csv(out / "operators_nmse.csv")
    assert len(nmse) == 4 * 3 * 10 and nmse["nmse"].between(0, 1 + 1e-12).all()
    assert (out / "operators.png").stat().st_size > 10_000
    assert "## What the numbers support" in (out / "verdict.md").read_text() and "What the numbers support" in stdout


@pytest.mark.parametrize(
    "table, message",
    [("mesh,label\ns1_lunate,a\n", "needs the columns mesh and group"),
     ("mesh,group\ns1_lunate,a\n", "gives no group for")],
)  # fmt: skip
def test_a_bad_groups_table_is_refused_by_name_before_any_work(folder, tmp_path, capsys, table, message):
    groups = tmp_path / "groups.csv"
    groups.write_text(table)
    code, _, err = run_cli(["operators", folder, "--groups", groups, "-o", tmp_path / "out"], capsys)
    assert code == 2 and f"--groups {groups}" in err and message in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("alphas", ["0", "-1", "nan", "inf", "1,1", "1,,2"])
def test_alphas_out_of_range_are_refused_by_the_parser(folder, tmp_path, capsys, alphas):
    code, _, err = run_cli(["operators", folder, "--alphas", alphas, "-o", tmp_path / "out"], capsys)
    assert code == 2 and "--alphas" in err
    assert not (tmp_path / "out").exists()
