"""Why the report calls the paper's rank-sum test conservative on paired sides: simulated."""

import numpy as np

from carpalspec.stats import rank_sum_test, signed_rank_test


def test_rank_sum_is_conservative_on_paired_sides_and_the_signed_rank_is_not():
    """Right and left of one subject differ by a tenth of the between-subject spread and by no side
    effect. The rank-sum test, which sees two independent samples, almost never rejects; the
    signed-rank test, which pairs them, rejects at its level."""
    rng = np.random.default_rng(7)
    studies, pairs = 600, 12
    rank_sum = signed_rank = 0
    for _ in range(studies):
        subject = rng.standard_normal(pairs)
        right = subject + 0.1 * rng.standard_normal(pairs)
        left = subject + 0.1 * rng.standard_normal(pairs)
        rank_sum += rank_sum_test(right, left).p_value < 0.05
        signed_rank += signed_rank_test(right, left).p_value < 0.05
    # Binomial SE of a 5% rate over 600 studies: 0.9 points, so [2, 8]% is beyond 3 SE either way;
    # observed: signed-rank 4.8%, rank-sum 0.0%.
    assert rank_sum / studies < 0.01
    assert 0.02 < signed_rank / studies < 0.08
