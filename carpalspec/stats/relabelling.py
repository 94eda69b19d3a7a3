"""The relabelling engine: the relabellings of a permutation test, and every statistic of a test
evaluated on one set of them in one pass; the sign flips of a paired test.

Every relabelling is enumerated when there are at most ``MAX_EXACT`` (sign flips:
``MAX_EXACT_FLIPS``), else random ones are drawn from ``seed``.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .._repr import summarised

# Permutation tests enumerate every relabelling when there are at most this
# many (10 vs 10 subjects: 184,756), else draw random ones.
MAX_EXACT = 200_000

# Sign flips of paired tests are enumerated up to this many (20 pairs: 2^20).
MAX_EXACT_FLIPS = 2**20

_CHUNK = 50_000  # relabellings evaluated per vectorised step (memory ~ CHUNK * coordinates)

# A relabelling whose statistic is the observed one's up to rounding counts as reaching it.
TIES = 1 - 1e-12


@lru_cache(maxsize=8)
def _all_splits(n: int, n_first: int) -> np.ndarray:
    """Every relabelling of ``n`` subjects with ``n_first`` in group 0, as (C(n, n_first), n) codes."""
    combos = np.fromiter(
        itertools.chain.from_iterable(itertools.combinations(range(n), n_first)), dtype=np.int64
    ).reshape(-1, n_first)
    codes = np.ones((len(combos), n), dtype=np.int8)
    np.put_along_axis(codes, combos, 0, axis=1)
    codes.flags.writeable = False
    return codes


def relabellings(sizes, n_permutations: int, seed: int, max_exact: int):
    """The relabellings of subjects in groups, as chunks of group codes.

    All of them for two groups when there are at most ``max_exact``, else ``n_permutations``
    seeded random ones. Every test of one cell that takes the same arguments sees the same.

    Parameters
    ----------
    sizes : sequence of int
        The groups' sizes.
    n_permutations : int
    seed : int
    max_exact : int

    Returns
    -------
    chunks : iterator of (b, n) int arrays
        Each row a relabelling: the group code of each subject.
    exact : bool
        Whether every relabelling is enumerated.
    count : int
        How many there are in all.
    """
    n = int(sum(sizes))
    n_total = math.comb(n, sizes[0]) if len(sizes) == 2 else max_exact + 1
    if n_total <= max_exact:
        splits = _all_splits(n, sizes[0])
        return (splits[start : start + _CHUNK] for start in range(0, n_total, _CHUNK)), True, n_total
    observed_codes = np.repeat(np.arange(len(sizes)), sizes)

    def draws():
        rng = np.random.default_rng(seed)
        for start in range(0, n_permutations, _CHUNK):
            m = min(_CHUNK, n_permutations - start)
            yield rng.permuted(np.broadcast_to(observed_codes, (m, n)), axis=1)

    return draws(), False, n_permutations


def mean_difference(codes, Z, counts):
    """Group 0's mean minus group 1's for each relabelling, (m, p)."""
    sum_first = (codes == 0).astype(float) @ Z  # one product for all relabellings
    return sum_first / counts[0] - (Z.sum(axis=0) - sum_first) / counts[1]


@summarised
@dataclass(frozen=True)
class Null:
    """Statistics on the observed labelling and on one set of relabellings (see :func:`relabelled`).

    ``observed[name]``: (q,); ``hits[name]``: (q,) how many of the ``count`` relabellings reach
    the observed (the observed labelling is among them when ``exact``); ``kept[name]``: (rows, q)
    the values, the observed row first when not ``exact``, each row standing for ``weight``
    labellings (2: a labelling and its complement, see :func:`relabelled`).
    """

    observed: dict
    hits: dict
    kept: dict
    exact: bool
    count: int
    weight: int = 1

    def p_values(self, name: str) -> np.ndarray:
        """The permutation p of each column of ``name``: exact, hits over all relabellings; Monte
        Carlo, ``(b + 1) / (m + 1)``; NaN where the observed statistic is."""
        observed = self.observed[name]
        p = self.hits[name] / self.count if self.exact else (self.hits[name] + 1) / (self.count + 1)
        return np.where(np.isnan(observed), np.nan, p)


def relabelled(Z, sizes, statistics: dict, *, keep=(), n_permutations: int, seed: int, max_exact: int) -> Null:
    """Each of ``statistics`` on the observed labelling and on the same relabellings, in one pass.

    ``statistics`` maps a name to ``f(codes, d)``, an (m, q) array for the (m, n) ``codes``;
    ``d`` their (m, p) mean differences (two groups; None for more), computed once for every
    statistic. ``keep``: the names whose every value is returned.

    The ties of exact arithmetic stay ties whatever the rounding (a Hotelling T^2 of an
    ill-conditioned scatter rounds at more than the 1e-12 that a tie is allowed, and a labelling's
    value depends on the block it is computed in): enumerated, the observed statistic is read off
    the observed labelling's own row, so it reaches itself; and two groups of one size, where a
    labelling and its complement (the groups' names swapped) have one statistic, evaluate half
    the labellings (subject 0 in group 0) and count each twice, which also halves the work. So
    the statistics must not change when two groups swap names (none here does).
    """
    counts = np.array(sizes, float)

    def evaluate(codes):
        d = mean_difference(codes, Z, counts) if len(sizes) == 2 else None
        return {name: f(codes, d) for name, f in statistics.items()}

    chunks, exact, count = relabellings(sizes, n_permutations, seed, max_exact)
    weight = 2 if exact and sizes[0] == sizes[1] else 1  # exact: two groups
    if weight == 2:  # combinations list those with subject 0 in group 0 first: the first half
        half = _all_splits(int(sum(sizes)), sizes[0])[: count // 2]
        chunks = (half[start : start + _CHUNK] for start in range(0, len(half), _CHUNK))
    blocks = ((codes, evaluate(codes)) for codes in chunks)
    if exact:  # row 0 of the enumeration is the observed labelling: the first n1 subjects in group 0
        first = next(blocks)
        observed = {name: values[0] for name, values in first[1].items()}
        blocks = itertools.chain([first], blocks)
    else:
        observed = {name: v[0] for name, v in evaluate(np.repeat(np.arange(len(sizes)), sizes)[None]).items()}
    hits = {name: np.zeros(len(values)) for name, values in observed.items()}
    start = 0 if exact else 1  # drawn relabellings: the observed one is the first row kept
    kept = {name: np.empty((start + count // weight, len(observed[name]))) for name in keep}
    for name in kept:
        kept[name][:start] = observed[name]
    for codes, block in blocks:
        for name, values in block.items():
            hits[name] += weight * np.sum(values >= observed[name] * TIES, axis=0)
            if name in kept:
                kept[name][start : start + len(values)] = values
        start += len(codes)
    return Null(observed, hits, kept, exact, count, weight)


def sign_flip_p(statistic, n: int, n_permutations: int, seed: int, max_exact: int, *, even: bool = False):
    """``(observed, p, exact)`` of ``statistic(signs)`` (a value per row of an ``(m, n)`` block of
    +-1) against the all-plus row: over all ``2^n`` sign vectors when at most ``max_exact``, else
    ``n_permutations`` random ones with ``p = (b + 1) / (m + 1)``. ``even``: the statistic of
    ``-s`` is that of ``s`` (bit for bit, e.g. a norm of ``s @ D``), so half the vectors are
    enumerated, those whose last sign is +1, each counted twice."""
    exact = 2**n <= max_exact
    if exact:
        step, total = 2**14, 2 ** (n - 1) if even and n > 1 else 2**n
        chunks = (
            (1.0 - 2.0 * ((np.arange(a, min(a + step, total))[:, None] >> np.arange(n)) & 1))
            for a in range(0, total, step)
        )
    else:
        rng = np.random.default_rng(seed)
        chunks = (
            rng.choice([-1.0, 1.0], size=(min(2000, n_permutations - a), n)) for a in range(0, n_permutations, 2000)
        )
    blocks = ((len(signs), statistic(signs)) for signs in chunks)
    if exact:  # enumerated, row 0 is all +1: the observed value is its own, and reaches itself
        first = next(blocks)
        observed = float(first[1][0])
        blocks = itertools.chain([first], blocks)
    else:
        observed = float(statistic(np.ones((1, n)))[0])
    hits = evaluated = 0
    for size, values in blocks:
        hits += int(np.sum(values >= observed * TIES))
        evaluated += size
    if exact:
        return observed, hits / evaluated, True
    return observed, (hits + 1) / (evaluated + 1), False
