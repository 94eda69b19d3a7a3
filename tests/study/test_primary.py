"""One primary test per cell, declared before the data, Holm-adjusted across the study (issue #25, 5).

Each cell had six p-values, none marked primary and none adjusted across bones and sides: under the
null at least one rejected in 15.4% of cells. Now ``--primary`` (default the standardised permutation
test) names the one whose p answers the study's question, ``primary_p_holm`` adjusts it across every
bone and side (checked against statsmodels' Holm), and the report calls every other p secondary.
"""

import numpy as np
import pytest
from statsmodels.stats.multitest import multipletests

from carpalspec.cli import main
from carpalspec.study import read_study
from carpalspec.study.analysis import PRIMARY_TESTS, StudyOptions
from carpalspec.study.table1 import group_tests

ARGV = ["study", "--subjects", "4", "--bones", "lunate,scaphoid", "--coordinates", "3", "--permutations", "99",
        "--classifier-permutations", "2", "--no-figures", "--no-cache", "-q"]  # fmt: skip


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("primary") / "out"
    assert main([*ARGV, "-o", str(out)]) == 0
    return out


def test_the_primary_p_is_the_declared_tests_and_holm_spans_the_study(study):
    t1 = read_study(study).table1
    assert set(t1["primary_test"]) == {"standardized"}
    np.testing.assert_array_equal(t1["primary_p"], t1["standardized_p"])
    expected = multipletests(t1["primary_p"], method="holm")[1]  # one family: all 4 bones and sides
    np.testing.assert_allclose(t1["primary_p_holm"], expected, rtol=1e-12)
    report = (study / "report.md").read_text()
    assert "## Primary test" in report and "every other p in this report is" in report
    assert "## Table 1: group differences per bone and side (secondary)" in report


# "adjusted" needs a study with covariates: tests/study/test_study.py::test_covariates_adjust_the_group_tests.
@pytest.mark.parametrize("primary", sorted(set(PRIMARY_TESTS) - {"adjusted"}))
def test_each_declared_test_is_the_primary(study, primary):
    from carpalspec.study.table1 import _primary

    rows = read_study(study).table1.to_dict("records")
    _primary(rows, primary, [2] * len(rows))  # the study's own Table 1 (two groups), the primary declared otherwise
    assert [r["primary_p"] for r in rows] == [r[PRIMARY_TESTS[primary]] for r in rows]
    expected = multipletests([r["primary_p"] for r in rows], method="holm")[1]
    np.testing.assert_allclose([r["primary_p_holm"] for r in rows], expected, rtol=1e-12)


def test_an_unknown_primary_is_refused_before_any_work(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main([*ARGV, "--primary", "t-test", "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and "invalid choice: 't-test'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_auto_coordinates_says_when_no_coordinate_is_reliable():
    """With segmentation noise near the population's spread in every coordinate, ``--coordinates auto``
    tests one and says that none is reliable (once: it called GPS_1, at 0.94 of the spread, one "whose
    segmentation noise stays below a tenth of the population's spread")."""
    import pandas as pd

    from carpalspec.study.noise import auto_coordinates

    rng = np.random.default_rng(9)
    rows = [{"subject": f"{g}{i}", "bone": "lunate", "side": "right", "group": g,
             **{f"gps_{j + 1}": 0.1 * (1 + 0.05 * rng.standard_normal()) for j in range(3)}}
            for g in "ab" for i in range(8)]  # fmt: skip
    noise = pd.DataFrame([{"mesh": "x [lunate]", "bone": "lunate", "perturbation": "dilate", "level": 1.0,
                           "rel_err_1": 0.05, "rel_err_2": 0.05, "rel_err_3": 0.05}])  # fmt: skip
    chosen, why = auto_coordinates(rows, noise)
    assert chosen == 1 and "no coordinate's segmentation noise stays below a tenth" in why
    assert "; 1: the leading coordinates whose" not in why


def test_the_report_states_the_verdict_on_the_segmentation_claim():
    """The segmentation section says, per bone and side, whether the paper's claim holds for this
    cohort (once: ratios of 0.44-2.02 on real masks, and no verdict)."""
    from carpalspec.study.report_sections import _noise_section

    noise = [
        {"bone": b, "side": "right", "coordinate": j, "ratio": r, "reliable": r < 0.1, "perturbation": "dilate 1",
         "variance_share": r**2 / (1 + r**2), "size_test_ratio": r / 2 if b == "scaphoid" else float("nan")}
        for b, ratios in (("lunate", (0.02, 0.05, 0.08)), ("scaphoid", (0.03, 0.94, 0.2)))
        for j, r in enumerate(ratios, 1)
    ]  # fmt: skip
    text = "\n".join(_noise_section(noise, StudyOptions(n_coordinates=3)))
    assert "it holds for lunate right" in text and "it does not for scaphoid right" in text
    # It leads with the noise in population SDs and its share of the variance, then the size test.
    row = "| scaphoid | right | 0.94 (GPS 2, dilate 1; 47% of its variance) | 0.47 (GPS 2) | not in the noise table |"
    assert row + " 1 of 3 | 2, 3 |" in text  # no coarser acquisition in this noise table
    assert "| lunate | right | 0.08 (GPS 3, dilate 1; 1% of its variance) | not in the noise table |" in text


def test_three_groups_take_the_permutation_test_as_primary():
    """The standardised test compares two groups: a cell of three takes the paper's permutation test
    (its between-group statistic) as primary, and says so in ``primary_test``."""
    rng = np.random.default_rng(5)
    rows = [{"subject": f"{g}{i}", "bone": "lunate", "side": "right", "group": g,
             **{f"gps_{j + 1}": 0.1 + 0.005 * rng.standard_normal() for j in range(3)},
             **{f"gps_raw_{j + 1}": 0.1 + 0.005 * rng.standard_normal() for j in range(3)}}
            for g in "abc" for i in range(4)]  # fmt: skip
    t1, _ = group_tests(rows, StudyOptions(n_coordinates=3, n_permutations=99, classifier_permutations=2))
    assert t1["primary_test"].tolist() == ["permutation"]
    np.testing.assert_array_equal(t1["primary_p"], t1["permutation_p"])
    assert np.isfinite(t1["primary_p"]).all()


def test_the_reviewer_section_prints_this_studys_degrees_of_freedom_not_canned_numbers():
    """Once it carried numbers from the phantom cohort into every study ("below 1 of them it is
    valid", "32-57% on the phantom cells"); now its only numbers are the study's own."""
    from carpalspec.study.analysis import StudyOptions
    from carpalspec.study.report_sections import _reviewer_section

    rows = [{"bone": "lunate", "side": s, "n": n, "standardized_p": 0.5} for s, n in (("right", 10), ("left", 8))]
    text = "\n".join(_reviewer_section(rows, StudyOptions(n_coordinates=3)))
    assert "error degrees of freedom, 4 to 6 in this study's cells" in text
    assert "phantom" not in text and "independent check" not in text
    one = "\n".join(_reviewer_section(rows[:1], StudyOptions(n_coordinates=1)))
    assert "error degrees of freedom, 8 in this study's cells" in one and "below 1 of them" not in one
