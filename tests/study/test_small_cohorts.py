"""Small real cohorts are printed as what they are (issue #25, 6): a p the relabellings cannot make
small is marked unattainable, no 95% point is read off fewer than 20 relabellings, the max-T
coordinate is the largest |t| (not the first of 17 tied p), a bone with no left/right pairs has no
equivalence count, and an untestable effect-size cell is drawn as such, not as g = 0."""

import numpy as np
import pytest

from carpalspec import stats
from carpalspec.study.analysis import StudyOptions
from carpalspec.study.table1 import _defensible


def two_vs_two(seed=0, p=5):
    rng = np.random.default_rng(seed)
    X = 0.1 + 0.005 * rng.standard_normal((2, p))
    Y = 0.1 + 0.005 * rng.standard_normal((2, p))
    X[:, 2] += 0.05  # coordinate 3 differs most
    return X, Y


def test_no_95_point_from_six_relabellings():
    X, Y = two_vs_two()
    sel = stats.selection_adjusted(X, Y, prefixes=False)
    assert np.isnan(sel.max_abs_g_null95) and "6 relabellings: too few" in sel.reason  # once: 20.56
    rng = np.random.default_rng(1)
    big = stats.selection_adjusted(rng.standard_normal((8, 5)), rng.standard_normal((8, 5)), prefixes=False)
    assert np.isfinite(big.max_abs_g_null95) and big.reason == ""


def test_the_max_t_coordinate_is_the_largest_t_not_the_first_tie():
    X, Y = two_vs_two()
    sel = stats.selection_adjusted(X, Y, prefixes=False)
    smallest = np.flatnonzero(sel.max_t_p == sel.max_t_p.min())
    assert len(smallest) > 1 and smallest[0] == 0  # at 2 vs 2 the smallest adjusted p ties, GPS 1 among them
    row = _defensible(X, Y, 5, StudyOptions(n_coordinates=5, n_permutations=99))
    assert row["max_t_coordinate"] == 3  # once: GPS 1, the first of the ties
    assert np.isnan(row["max_abs_hedges_g_null95"]) and np.isnan(row["max_t_hedges_g_ci_low"])


def test_an_unattainable_p_is_marked():
    from carpalspec.study.report_sections import permutation_p

    assert permutation_p(1.0, 1 / 3, 0.05) == "1.0000 (unattainable: p >= 0.33)"
    assert permutation_p(0.2, 0.001, 0.05) == "0.2000"
    assert permutation_p(float("nan"), 1 / 3, 0.05) == "n/a"


def test_a_bone_without_pairs_has_no_equivalence_count():
    from carpalspec.study.left_right import left_right

    rows = []
    for i in range(4):
        for side in ("right", "left"):
            if side == "left" and i < 3:
                continue  # one subject with both sides: no paired test
            rows.append({"subject": f"s{i}", "bone": "lunate", "side": side, "group": "all",
                         **{f"gps_{j + 1}": 0.1 + 0.001 * (i + j) for j in range(3)},
                         **{f"gps_raw_{j + 1}": 0.1 for j in range(3)}})  # fmt: skip
    _, summary = left_right(rows, StudyOptions(n_coordinates=3))
    assert np.isnan(summary["equivalent_coordinates"].iloc[0])  # once: 0, read as "none equivalent"


@pytest.mark.filterwarnings("error::UserWarning")
def test_an_untestable_effect_size_is_drawn_as_such():
    import pandas as pd

    from carpalspec.viz import plot_effect_sizes

    effects = pd.DataFrame([{"bone": "lunate", "side": side, "coordinate": j, "hedges_g": g, "groups": "a vs b"}
                            for side, g in (("right", np.nan), ("left", 0.4)) for j in (1, 2, 3)])  # fmt: skip
    fig = plot_effect_sizes(effects)
    image = fig.axes[0].images[0]
    assert np.ma.getmaskarray(image.get_array())[0].all()  # the NaN row is masked, not coloured white
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["not testable"]
