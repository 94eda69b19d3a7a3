"""Power by simulation: against the noncentral t where the answer is analytic, and the command."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from carpalspec.cli import main
from carpalspec.stats.power import (
    attainable_level,
    cell_model,
    cell_power,
    mahalanobis,
    power_curve,
    standardized_power,
    subjects_needed,
)


def t_test_power(distance: float, n: int, alpha: float = 0.05) -> float:
    """Two-sided two-sample t test, n per group, standardised difference ``distance``."""
    df, ncp = 2 * n - 2, distance * np.sqrt(n / 2)
    crit = sps.t.ppf(1 - alpha / 2, df)
    return float(sps.nct.sf(crit, df, ncp) + sps.nct.cdf(-crit, df, ncp))


def test_one_coordinate_matches_the_noncentral_t():
    """On one coordinate the mean-distance permutation test orders relabellings as |t| does, so
    its power is the t test's (analytic: 0.56 at D = 1 and 10 per group, 0.87 at 20)."""
    curve = power_curve(np.array([1.0]), np.eye(1), (10, 20), tests=("permutation",), simulations=600, seed=3)
    for n, simulated, se in zip(curve.sizes, curve.power["permutation"], curve.stderr["permutation"]):
        # 3 SE of the simulation (~0.06), and 0.01 for the 199 relabellings' coarser p-values.
        assert abs(simulated - t_test_power(1.0, n)) <= 3 * se + 0.01, (n, simulated, t_test_power(1.0, n))
    assert curve.needed["permutation"] == 20 and curve.distance == pytest.approx(1.0)


def test_one_coordinate_standardized_power_is_the_noncentral_t():
    """On one coordinate the standardised statistic is t^2: its power is the two-sided t test's
    (analytic), to the simulation's error (4000 draws: SE <= 0.008; 3 SE asserted)."""
    for n in (10, 20, 40):
        simulated = standardized_power(np.array([0.5]), np.eye(1), (n,))[0]
        assert abs(simulated - t_test_power(0.5, n)) <= 0.025, (n, simulated, t_test_power(0.5, n))


def test_standardized_power_is_the_exact_permutation_tests():
    """Against the exact permutation test run on simulated studies (every relabelling of 4 + 4, 5 + 5
    and 6 + 6; 400 studies each, SE <= 0.025), 5 correlated coordinates shifted by 0.8 SD: within
    3 SE (measured 0.177 / 0.17, 0.42 / 0.39, 0.55 / 0.57). The exact test's p takes multiples of
    2/C(2n, n) (the statistic is symmetric in the groups), so its level at 4 + 4 is 2/70, and so is
    the power's (at 5% it was 0.27 against 0.17). At no effect: measured 5.35% and 5.6%."""
    from carpalspec import stats

    rng = np.random.default_rng(0)
    A = rng.standard_normal((5, 5))
    C = A @ A.T + 5 * np.eye(5)
    delta = 0.8 * np.sqrt(np.diag(C))
    w, V = np.linalg.eigh(C)
    root = V * np.sqrt(w)
    assert attainable_level(4, 4, 0.05) == pytest.approx(2 / 70) and attainable_level(4, 5, 0.05) == 6 / 126
    assert attainable_level(10, 11, 0.05) == 0.05  # 352,716 relabellings: drawn, not enumerated
    for n in (4, 5, 6):
        draws = np.random.default_rng(n)
        hits = 0
        for s in range(400):
            X, Y = draws.standard_normal((n, 5)) @ root.T + delta, draws.standard_normal((n, 5)) @ root.T
            p = stats.permutation_curve([X, Y], statistic="standardized", seed=s, prefixes=False).p_values[-1]
            hits += p <= 0.05
        exact = hits / 400
        se = np.sqrt(exact * (1 - exact) / 400)
        # 3 SE of the 400 permutation studies, and 0.01 for the model's own 4000 draws (SE <= 0.008)
        assert abs(standardized_power(delta, C, (n,))[0] - exact) <= 3 * se + 0.01, (n, exact)
    # At no effect: the attained level, to the simulation's error (SE 0.0035 at 5%).
    for n in (6, 15):  # 3 SE of 4000 draws at 5% (0.0035 each)
        assert abs(standardized_power(np.zeros(5), C, (n,))[0] - attainable_level(n, n, 0.05)) <= 0.011


def test_subjects_needed_is_the_first_size_that_reaches_80_percent():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((17, 17))
    C = A @ A.T + 17 * np.eye(17)
    for g in (0.3, 0.5, 0.8):
        delta = g * np.sqrt(np.diag(C))
        n = int(subjects_needed(delta, C))
        assert standardized_power(delta, C, (n - 1,))[0] < 0.8 <= standardized_power(delta, C, (n,))[0]
    assert np.isnan(subjects_needed(np.zeros(17), C))  # no effect: no n reaches it


def test_the_null_has_power_alpha_and_the_model_is_the_cell():
    rng = np.random.default_rng(4)
    X, Y = rng.standard_normal((12, 3)) + [0.5, 0, 0], rng.standard_normal((9, 3))
    delta, covariance = cell_model(X, Y)
    np.testing.assert_allclose(delta, X.mean(axis=0) - Y.mean(axis=0), rtol=1e-14)
    pooled = ((len(X) - 1) * np.cov(X, rowvar=False) + (len(Y) - 1) * np.cov(Y, rowvar=False)) / (len(X) + len(Y) - 2)
    np.testing.assert_allclose(covariance, pooled, rtol=1e-12)
    assert mahalanobis(delta, covariance) == pytest.approx(np.sqrt(delta @ np.linalg.solve(pooled, delta)), rel=1e-10)
    null = power_curve(
        np.zeros(3), covariance, (8,), tests=("permutation", "shrinkage_hotelling"), simulations=400, seed=5
    )
    for test in null.power:  # size 5% exactly (199 relabellings, p <= 0.05); 3 SE = 0.033
        assert abs(null.power[test][0] - 0.05) <= 0.033


def test_phantom_studies_reject_as_often_as_simulated():
    """The power predicted from a pilot (400 + 400 phantom lunates, their pooled covariance and mean
    difference: Mahalanobis 1.59 on 5 coordinates) is the rate at which 300 independent 5 + 5
    phantom studies of the same population reject (measured: standardised 0.50 predicted, 0.52
    observed; the paper's permutation 0.42, 0.43). Bound: 3 SE of the two binomial rates, both
    ~0.03. One seed for all subjects, so pilot and studies share the bones' base shape."""
    from carpalspec.phantoms import phantom_bone, phantom_subjects
    from carpalspec.spectral.gps import gps_signature
    from carpalspec.spectral.surface import spectrum
    from carpalspec.stats import permutation_curve

    pilot, n, studies = 400, 5, 300
    by_group = ([], [])
    for subject in phantom_subjects(pilot + n * studies, size_effect=0.0):  # 42-vertex bones: ~3 ms each
        mesh = phantom_bone("lunate", subject, shape_effect=0.06, level=1)
        by_group[subject.group_index].append(gps_signature(spectrum(mesh, 5, vectors=False)).values)
    first, second = (np.array(g) for g in by_group)
    delta, covariance = cell_model(second[:pilot], first[:pilot])
    predicted = power_curve(delta, covariance, (n,), tests=("standardized", "permutation"), simulations=400, seed=3)
    first, second = first[pilot:], second[pilot:]
    for test, statistic in (("standardized", "standardized"), ("permutation", "mean_distance")):
        rejected = np.mean(
            [
                permutation_curve(
                    [second[n * r : n * r + n], first[n * r : n * r + n]],
                    statistic=statistic,
                    n_permutations=199,
                    seed=r,
                    max_exact=0,
                    prefixes=False,
                ).p_values[-1]
                <= 0.05
                for r in range(studies)
            ]
        )
        expected, se = predicted.power[test][0], predicted.stderr[test][0]
        assert 0.25 < expected < 0.75  # a rate the comparison can tell apart from 0 and 1
        assert abs(rejected - expected) <= 3 * np.hypot(se, np.sqrt(rejected * (1 - rejected) / studies)), (
            test,
            rejected,
            expected,
        )


def test_command_line(tmp_path, capsys):
    rng = np.random.default_rng(6)
    rows = []
    for group, shift in (("f", 0.0), ("m", 0.8)):
        for i in range(6):
            gps = 0.1 * (1 + 0.05 * rng.standard_normal(5)) + 0.005 * shift * np.eye(5)[0]
            rows.append(
                {
                    "subject": f"{group}{i}",
                    "bone": "lunate",
                    "side": "right",
                    "group": group,
                    **{f"gps_{j + 1}": v for j, v in enumerate(gps)},
                }
            )
    pd.DataFrame(rows).to_csv(tmp_path / "gps.csv", index=False)
    out = tmp_path / "power"
    code = main(
        [
            "power",
            str(tmp_path / "gps.csv"),
            "--bone",
            "lun",
            "--effect",
            "1.5",
            "--coordinates",
            "3",
            "--sizes",
            "5,10",
            "--simulations",
            "20",
            "--method",
            "permutation",
            "-o",
            str(out),
            "-q",
        ]
    )
    assert code == 0
    table = pd.read_csv(out / "power.csv")
    assert set(table["test"]) == {"permutation", "shrinkage_hotelling", "classifier"}
    assert sorted(table["n_per_group"].unique()) == [5, 6, 10]  # the current 6 per group added
    assert table["mahalanobis"].iloc[0] == pytest.approx(1.5)
    assert (out / "power.png").stat().st_size > 10_000
    assert "permutation: power" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--bone", "femur"], "unknown bone"),
        (["--bone", "lunate", "--effect", "-1"], "must be in (0, 100]"),
        (["--bone", "lunate", "--effect", "g=0"], "must be in (0, 10]"),
        (["--bone", "lunate", "--effect", "g=x"], "not a number: 'x'"),
        (["--bone", "lunate", "--sizes", "2,10"], "must be in [3, 10000]"),
        (["--bone", "lunate", "--simulations", "5"], "must be in [20, 1000000]"),
        (["--bone", "lunate", "--side", "up"], "unknown side"),
    ],
)
def test_refused_options(tmp_path, capsys, argv, message):
    (tmp_path / "gps.csv").write_text("bone,side,group,gps_1\\nlunate,right,a,0.1\\n")
    with pytest.raises(SystemExit) as info:
        main(["power", str(tmp_path / "gps.csv"), *argv, "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_table_with_one_group_is_refused(tmp_path, capsys):
    (tmp_path / "gps.csv").write_text("bone,side,group,gps_1\nlunate,right,a,0.1\nlunate,right,a,0.2\n")
    with pytest.raises(SystemExit) as info:
        main(["power", str(tmp_path / "gps.csv"), "--bone", "lunate", "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and "has 1 groups (a); power compares two" in capsys.readouterr().err


def _table(tmp_path, edit):
    rng = np.random.default_rng(3)
    rows = [
        {"subject": f"{g}{i}", "bone": "lunate", "side": "right", "group": g,
         **{f"gps_{j + 1}": float(v) for j, v in enumerate(0.1 + 0.01 * rng.standard_normal(4))}}
        for g in ("f", "m") for i in range(5)
    ]  # fmt: skip
    rows = edit(rows)
    pd.DataFrame(rows).to_csv(tmp_path / "gps.csv", index=False)
    return str(tmp_path / "gps.csv")


@pytest.mark.parametrize(
    "edit, said",
    [
        (
            lambda rows: [{**r, "gps_2": "n/a"} if i == 3 else r for i, r in enumerate(rows)],
            "column gps_2: 'n/a' is not a GPS coordinate",
        ),
        (
            lambda rows: [{**r, "gps_2": ""} if i == 3 else r for i, r in enumerate(rows)],
            "line 5, column gps_2: an empty cell is not",
        ),
        (
            lambda rows: [{**r, "gps_1": float("inf")} if i == 0 else r for i, r in enumerate(rows)],
            "line 2, column gps_1: 'inf' is not a GPS coordinate",
        ),
        (lambda rows: [{**r, **{f"gps_{j}": 0.1 for j in range(1, 5)}} for r in rows], "covariance of the 3"),
        (lambda rows: [{**rows[0], "subject": r["subject"], "group": r["group"]} for r in rows], "is singular"),
        (lambda rows: [{k: v for k, v in r.items() if k != "group"} for r in rows], "missing group"),
    ],
    ids=["text", "empty", "inf", "constant", "identical", "no-group-column"],
)
def test_a_degenerate_table_gets_a_sentence_and_no_number(edit, said, tmp_path, capsys):
    """Once: tracebacks, or power 0.00 / 0.05 printed from a zero covariance."""
    argv = ["power", _table(tmp_path, edit), "--bone", "lunate", "--coordinates", "3", "--sizes", "5"]
    with pytest.raises(SystemExit) as info:
        main(argv + ["--simulations", "20", "-o", str(tmp_path / "p"), "-q"])
    captured = capsys.readouterr()
    assert info.value.code == 2 and said in captured.err and "Traceback" not in captured.err
    assert "power" not in captured.out and not (tmp_path / "p" / "power.csv").exists()


def test_power_is_planned_at_a_stated_effect_by_default(tmp_path, capsys, monkeypatch):
    """The default effect is stated (0.8 SDs along the most variable direction), not the observed one
    ("observed power" restates the p: under the null it averaged 16%); asking for the observed one
    says so. The simulation itself is cut to one quick test: the effect handed to it is under test."""
    import carpalspec.stats.power as power_module
    from carpalspec.stats.power import cell_model, cell_power, mahalanobis

    real, handed = power_module.power_curve, []

    def quick(delta, covariance, sizes, **kwargs):
        handed.append(np.asarray(delta))
        return real(delta, covariance, sizes, tests=("standardized",), simulations=20, n_permutations=19)

    monkeypatch.setattr(power_module, "power_curve", quick)
    rng = np.random.default_rng(3)
    rows = [{"subject": f"{g}{i}", "bone": "lunate", "side": "right", "group": g,
             **{f"gps_{j + 1}": v for j, v in enumerate(0.1 + 0.005 * rng.standard_normal(3))}}
            for g in "ab" for i in range(6)]  # fmt: skip
    table = pd.DataFrame(rows)
    result = cell_power(table, "lunate", "right", n_coordinates=3, sizes=(5,), simulations=20, method="permutation")
    X, Y = (table[table["group"] == g][["gps_1", "gps_2", "gps_3"]].to_numpy() for g in "ab")
    delta, covariance = cell_model(X, Y)
    values, vectors = np.linalg.eigh(covariance)
    principal = 0.8 * np.sqrt(values[-1]) * vectors[:, -1]
    np.testing.assert_allclose(np.abs(handed[0]), np.abs(principal), rtol=1e-12)  # the eigenvector's sign is free
    assert result.curve.distance == pytest.approx(mahalanobis(handed[0], covariance), rel=1e-12)
    assert not np.allclose(handed[0], delta)  # not the observed difference
    table.to_csv(tmp_path / "gps.csv", index=False)
    argv = ["power", str(tmp_path / "gps.csv"), "--bone", "lunate", "--coordinates", "3", "--sizes", "5"]
    argv += ["--method", "permutation"]
    assert main([*argv, "--simulations", "20", "--effect", "observed", "-q", "-o", str(tmp_path / "p")]) == 0
    np.testing.assert_allclose(handed[-1], delta, rtol=1e-12)  # observed: the observed difference, and said
    assert "only restates the p" in capsys.readouterr().err


def test_power_by_default_is_table_1s_normal_model_with_its_numbers(tmp_path, capsys):
    """``carpalspec power`` at g = 0.8 gives, at the cell's own n, the power and the subjects needed that
    Table 1 reports for that cell (the same model, the same draws), for every size of its grid, and the
    power grows with n."""
    from carpalspec.study.analysis import StudyOptions
    from carpalspec.study.table1 import group_tests

    rng = np.random.default_rng(5)
    rows = [{"subject": f"{g}{i}", "bone": "lunate", "side": "right", "group": g,
             **{f"gps_{j + 1}": float(v) for j, v in enumerate(0.1 + 0.01 * rng.standard_normal(4))}}
            for g in ("f", "m") for i in range(7)]  # fmt: skip
    rows = [{**r, **{f"gps_raw_{j}": 20 * r[f"gps_{j}"] for j in range(1, 5)}} for r in rows]  # with size
    pd.DataFrame(rows).to_csv(tmp_path / "gps.csv", index=False)
    table1, _ = group_tests(
        pd.DataFrame(rows), StudyOptions(n_coordinates=4, n_permutations=50, classifier_permutations=5)
    )
    argv = ["power", str(tmp_path / "gps.csv"), "--bone", "lunate", "--coordinates", "4", "--effect", "g=0.8"]
    assert main([*argv, "-o", str(tmp_path / "p")]) == 0
    power = pd.read_csv(tmp_path / "p" / "power.csv")
    assert set(power["test"]) == {"standardized"} and set(power["simulations"]) == {4000}
    at_n = power.loc[power["n_per_group"] == 7, "power"].item()
    assert at_n == table1["power_standardized_g0.8"].item()  # the same draws: equal, not close
    needed = int(table1["n_for_80_g0.8"].item())
    assert f"80% from {needed} per group" in capsys.readouterr().out
    assert power["power"].is_monotonic_increasing and power["n_per_group"].is_monotonic_increasing


def test_the_default_effect_is_a_stated_distance_along_the_most_variable_direction(tmp_path, capsys):
    """pc=0.8 (the default) is 0.8 within-group SDs along the pooled covariance's first eigenvector: a
    Mahalanobis distance of 0.8 exactly (1e-12), printed with the power; g=0.8 on every one of four
    correlated coordinates is a far larger distance. Along one coordinate, pc=D, g=D and a distance D
    are the same effect: the same numbers."""
    path = _table(tmp_path, lambda rows: rows)
    table = pd.read_csv(path)
    default = cell_power(table, "lunate", "right", n_coordinates=4, sizes=(5, 20))
    assert default.curve.distance == pytest.approx(0.8, rel=1e-12)  # an eigendecomposition's rounding
    every = cell_power(table, "lunate", "right", n_coordinates=4, sizes=(5, 20), effect="g=0.8")
    assert every.curve.distance > 0.8
    one = [cell_power(table, "lunate", "right", n_coordinates=1, sizes=(5, 20), effect=e) for e in ("pc=1", "g=1", 1.0)]
    for other in one[1:]:
        assert other.curve.distance == pytest.approx(one[0].curve.distance, rel=1e-12)  # one SD, three ways
        assert other.curve.power == one[0].curve.power
    assert (
        main(["power", path, "--bone", "lunate", "--coordinates", "4", "--sizes", "5", "-o", str(tmp_path / "o")]) == 0
    )
    assert "(Mahalanobis distance 0.8)" in capsys.readouterr().out


@pytest.mark.parametrize("effect", ["pc=0", "pc=11", "pc=x"])
def test_a_principal_effect_out_of_range_is_refused(tmp_path, capsys, effect):
    path = _table(tmp_path, lambda rows: rows)
    with pytest.raises(SystemExit) as info:
        main(["power", path, "--bone", "lunate", "--effect", effect, "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and "--effect" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
