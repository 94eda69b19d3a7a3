"""The tables' schema: the GPS table's columns, and reading rows and cells of any study table.

A GPS table has ``mesh``, ``area``, ``lambda_1 .. lambda_k``, ``gps_1 .. gps_k`` (normalised,
``1/sqrt(lambda A)``) and ``gps_raw_1 .. gps_raw_k`` (``1/sqrt(lambda)``) columns; a study's adds
``path, subject, group, side, bone`` (and ``label`` for label volumes) before them. Tables are
pandas DataFrames or lists of dicts; these helpers take both.
"""

from __future__ import annotations

import re

import numpy as np

KINDS = {"gps": "normalised GPS 1/sqrt(lambda A)", "gps_raw": "unnormalised GPS 1/sqrt(lambda)"}

OPERATOR_FIELDS = ("stiffness", "mass", "boundary", "operator")


def signature_columns(k: int) -> list[str]:
    """Column names of a GPS table with ``k`` coordinates."""
    return (
        ["mesh", "area"]
        + [f"lambda_{i}" for i in range(1, k + 1)]
        + [f"gps_{i}" for i in range(1, k + 1)]
        + [f"gps_raw_{i}" for i in range(1, k + 1)]
    )


_COMPUTED = re.compile(r"(lambda|gps|gps_raw)_\d+|area|n_vertices|backend")


def computed_column(name: str) -> bool:
    """Whether ``name`` is a column carpalspec computes for each mesh (``gps_3``, ``lambda_1``, ``area``):
    one that an input table must not bring in."""
    return _COMPUTED.fullmatch(name) is not None


def records(table) -> list[dict]:
    """A GPS table as a list of dicts: a DataFrame's rows, or the records as given."""
    if hasattr(table, "to_dict"):
        return table.to_dict("records")
    return list(table)


def present(value) -> bool:
    """Whether a table cell holds a value: not None, NaN, pandas' NA or an empty string."""
    import pandas as pd

    return not (value is None or pd.isna(value) or value == "")


# Columns of whole numbers that can be missing, besides the n_* counts.
COUNT_COLUMNS = (
    "min_coordinates",
    "min_coordinates_manova",
    "raw_min_coordinates",
    "raw_min_coordinates_manova",
    "max_abs_hedges_g_coordinate",
    "rank_sum_min_p_coordinate",
    "signed_rank_min_p_coordinate",
)


def typed(frame, counts=COUNT_COLUMNS):
    """Counts as pandas' nullable integers (a missing count stays missing, not 3.0 or NaN) and
    ``reason`` as text: the same types whether a table was just computed or read from CSV."""
    for c in frame.columns:
        numeric = frame[c].dtype.kind in "iuf"
        if numeric and (c in counts or c.startswith("n_")):
            frame[c] = frame[c].astype("Int64")
    if "reason" in frame:
        frame["reason"] = frame["reason"].fillna("").astype(str)
    return frame


def coordinate_count(rows, kind: str = "gps") -> int:
    """How many ``kind_i`` columns the table has."""
    return sum(1 for c in rows[0] if c.startswith(kind + "_") and c[len(kind) + 1 :].isdigit())


def gps_matrix(rows, kind: str = "gps", n: int | None = None) -> np.ndarray:
    """``(len(rows), n)`` matrix of the first ``n`` coordinates of ``kind`` (``gps`` or ``gps_raw``)."""
    n = coordinate_count(rows, kind) if n is None else n
    return np.array([[float(r[f"{kind}_{i}"]) for i in range(1, n + 1)] for r in rows]).reshape(len(rows), n)
