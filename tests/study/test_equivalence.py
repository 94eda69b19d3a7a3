"""The left/right equivalence test keeps its level at its default margin (issue #25, 2).

The study's paired TOST is run, with the margin the study itself takes (``_equivalence_margins``),
on 10,000 simulated 10-subject cohorts whose true right-left difference lies exactly on that margin
as the population defines it: the test may say "equivalent" in at most about 5% of them. Once the
default margin was 0.5 between-subject SDs of the very subjects tested: an estimate from the data
it tests, it said "equivalent" in 22-24% of studies at a side-to-side noise of 0.1 between-subject
SD (the phantom cohort's ratio), 8.5% at 0.33, 6.3% at 0.5.
"""

import re

import numpy as np
import pytest

from carpalspec.stats import paired_equivalence_test
from carpalspec.study.analysis import StudyOptions
from carpalspec.study.left_right import _equivalence_margins

DRAWS = 10_000  # the rate's standard error at 5%: 0.22%, so [3.5%, 6.5%] is 6.8 SE either side
MEAN, SPREAD = 0.1, 0.005  # a GPS coordinate and its between-subject SD (5%, as on the phantom cells)


def true_margin(margin_from: str) -> float:
    """The margin the study names, evaluated on the population instead of the sample."""
    share = float(re.match(r"[\d.e-]+", margin_from)[0])
    return share * (MEAN if "mean" in margin_from else SPREAD)


@pytest.mark.parametrize("ratio", [0.1, 0.33, 0.5])
def test_the_default_margin_keeps_the_level_at_the_margin(ratio):
    rng = np.random.default_rng(25)
    n, hits, options = 10, 0, StudyOptions(n_coordinates=1)
    _, margin_from = _equivalence_margins(np.full((n, 1), MEAN), "lunate", 1, options, None)
    difference = true_margin(margin_from)
    for _ in range(DRAWS):
        subject = MEAN + SPREAD * rng.standard_normal(n)
        right = subject + ratio * SPREAD * rng.standard_normal(n)
        left = subject + ratio * SPREAD * rng.standard_normal(n) - difference  # exactly on the margin
        margins, _ = _equivalence_margins(right[:, None], "lunate", 1, options, None)
        hits += paired_equivalence_test(right, left, margins[0]).p_value < 0.05
    rate = hits / DRAWS
    assert rate <= 0.065, (margin_from, rate)  # never liberal
    # At the phantom's ratio the margin is several standard errors wide and the TOST is at its level;
    # with noisier sides (a margin of 1-2 SE) it is conservative, as a TOST is: valid, and weak.
    assert rate >= 0.035 or ratio > 0.1, (margin_from, rate)


def test_the_margin_is_reported_in_between_subject_sds(tmp_path):
    """``equivalence_margin_sd`` is the margin over the right sides' SD, and the report gives its range."""
    import numpy as np

    from carpalspec import read_study
    from carpalspec.cli import main

    out = tmp_path / "out"
    argv = ["study", "-q", "-o", str(out), "--no-cache", "--no-figures", "--subjects", "3", "--bones", "lunate"]
    assert main([*argv, "--permutations", "50", "--classifier-permutations", "5"]) == 0
    study = read_study(out)
    row = study.left_right[(study.left_right["group"] == "all") & (study.left_right["coordinate"] == 2)].iloc[0]
    right = study.gps[(study.gps["bone"] == "lunate") & (study.gps["side"] == "right")]["gps_2"].to_numpy(float)
    assert row["equivalence_margin_sd"] == pytest.approx(row["equivalence_margin"] / np.std(right, ddof=1), rel=1e-12)
    first = study.left_right[study.left_right["coordinate"] <= 17]["equivalence_margin_sd"]
    assert f"the margins are {first.min():.2g}-{first.max():.2g} between-subject SDs" in (out / "report.md").read_text()
