"""The outcome of a test: :class:`TestResult` (``p_value`` None with a reason when it cannot be computed)."""

from __future__ import annotations

from dataclasses import dataclass

from .._repr import summarised


@summarised
@dataclass(frozen=True)
class TestResult:
    """A test's outcome, or why it could not be computed.

    Parameters
    ----------
    statistic : float or None
    p_value : float or None
        None when the test could not be computed (``reason`` says why).
    df : tuple
        Degrees of freedom, where the test has them.
    method : str
        What was computed (e.g. ``"permutation, 184756 relabellings (exact)"``).
    reason : str
        Why the test could not be computed, else "".
    """

    statistic: float | None
    p_value: float | None
    df: tuple = ()
    method: str = ""
    reason: str = ""


def _not_computable(method: str, reason: str) -> TestResult:
    return TestResult(None, None, (), method, reason)
