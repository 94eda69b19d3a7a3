"""The outcome of a test: :class:`TestResult` (``p_value`` None with a reason when it cannot be computed)."""

from __future__ import annotations

from dataclasses import dataclass

from .._repr import summarised


@summarised
@dataclass(frozen=True)
class TestResult:
    """A test's outcome, or why it could not be computed (``p_value`` is then None)."""

    statistic: float | None
    p_value: float | None
    df: tuple = ()
    method: str = ""
    reason: str = ""


def _not_computable(method: str, reason: str) -> TestResult:
    return TestResult(None, None, (), method, reason)
