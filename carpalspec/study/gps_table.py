"""The GPS table read back (a study's ``gps.csv``, or one a user made): its schema checked on reading,
so that a column that means something else is refused with a sentence instead of counted."""

from __future__ import annotations

import csv
import io
import re

import numpy as np
import pandas as pd

from .._files import SYNTHETIC_COLUMN, read_regular, truthy
from ..errors import CohortError
from .cohort import canonical_bone, canonical_side

__all__ = ["read_gps_table"]

# A GPS coordinate is 1/sqrt(lambda_i A) > 0. One of 1e6 would mean lambda A = 1e-12: a surface a
# million times longer than wide, no bone; beyond it a cell is a typo or another quantity (and its
# square overflows the statistics' covariance long before the largest float).
GPS_CEILING = 1e6


def read_gps_table(path, *, required=("bone", "side", "group")):
    """A GPS table (a study's ``gps.csv``) read with its schema checked, and whether it is synthetic.

    Checked, each refusal a ``ValueError`` naming the file, the line and the column: a readable CSV
    with no column named twice and the ``required`` ones present; coordinates ``gps_1 .. gps_k`` with
    none missing between them (a ``gps_7`` beside ``gps_1 .. gps_5`` is not a coordinate of the same
    solve), every one a number in (0, :data:`GPS_CEILING`); bones and sides in the vocabulary
    (``RIGHT``, ``R`` and ``right`` are one side); no subject with two rows of one bone and side.

    Parameters
    ----------
    path : str or Path
    required : tuple of str
        Columns besides the coordinates.

    Returns
    -------
    table : DataFrame
        Bones and sides in their canonical names.
    synthetic : bool
        A row says ``synthetic`` (the table derives from phantoms).
    """

    try:
        text = read_regular(path, what="the GPS table").decode("utf-8-sig")
        header = next(csv.reader(io.StringIO(text)), [])
        table = pd.read_csv(io.StringIO(text), dtype={"subject": str}, keep_default_na=False, na_values=[""])
        cells = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False)  # each cell's own text
    except (OSError, ValueError, UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{path}: not a readable CSV table ({getattr(exc, 'strerror', None) or exc})") from None
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise ValueError(f"{path}: the column {', '.join(twice)} is named twice; keep one")
    missing = [c for c in (*required, "gps_1") if c not in table.columns]
    if missing:
        raise ValueError(f"{path}: needs the columns of a study's gps.csv (missing {', '.join(missing)})")
    numbers = sorted(int(m[1]) for c in table.columns if (m := re.fullmatch(r"gps_(\d+)", str(c))))
    if numbers != list(range(1, len(numbers) + 1)):
        gap = next(i for i, n in enumerate(numbers, 1) if n != i)
        raise ValueError(f"{path}: gps_{numbers[gap - 1]} without gps_{gap}: the coordinates must be gps_1 .. gps_k")
    for i in numbers:
        column = f"gps_{i}"
        values = pd.to_numeric(cells[column], errors="coerce").to_numpy(dtype=float)
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(~(np.isfinite(values) & (values > 0) & (values < GPS_CEILING)))
        if len(bad):
            text = cells[column].iloc[bad[0]]
            what = f"{text!r} is" if text.strip() else "an empty cell is"
            line, allowed = bad[0] + 2, f"a number in (0, {GPS_CEILING:g})"  # line 1 is the header
            raise ValueError(f"{path}: line {line}, column {column}: {what} not a GPS coordinate ({allowed})")
        table[column] = values
    for column, canonical in (("bone", canonical_bone), ("side", canonical_side)):
        if column not in table.columns:
            continue
        names = {}
        for line, value in enumerate(table[column].astype(str), 2):
            try:
                names.setdefault(value, canonical(value))
            except CohortError as exc:
                raise ValueError(f"{path}: line {line}, column {column}: {exc}") from None
        table[column] = table[column].astype(str).map(names)
    keys = [c for c in ("subject", "side", "bone") if c in table.columns]
    if "subject" in keys:
        repeated = table.duplicated(keys, keep=False)
        if repeated.any():
            lines = [str(i + 2) for i in np.flatnonzero(repeated)]
            raise ValueError(
                f"{path}: lines {', '.join(lines)} are one subject's {' and '.join(keys[1:]) or 'row'} twice; keep one"
            )
    synthetic = SYNTHETIC_COLUMN in table.columns and any(truthy(v) for v in table[SYNTHETIC_COLUMN])
    return table, synthetic
