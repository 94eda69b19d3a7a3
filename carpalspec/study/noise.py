"""Segmentation noise against the population's spread: the robustness table read in, the ratio per
coordinate, and the coordinates that can be tested (``--coordinates auto``).
"""

from __future__ import annotations

import re

import numpy as np

from ..tables import coordinate_count, gps_matrix, present, records
from .analysis import _frame, cells


def read_noise(path):
    """A ``robustness.csv`` of ``carpalspec robustness --segmentation`` as a DataFrame.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    DataFrame
        With a ``bone`` column (canonical names, from the ``[bone]`` at the end of each ``mesh``).

    Raises
    ------
    ValueError
        Naming the file when it is not one.
    """
    import pandas as pd

    from .cohort import CohortError, canonical_bone

    try:
        frame = pd.read_csv(path, keep_default_na=False, na_values=[""])
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV ({exc})") from None
    if not {"mesh", "perturbation", "rel_err_1"} <= set(frame.columns):
        raise ValueError(
            f"{path}: not a robustness.csv of 'carpalspec robustness --segmentation' "
            "(needs columns mesh, perturbation, rel_err_1, ...)"
        )
    frame = frame[~frame["perturbation"].isin(["none", "decimate"])].copy()
    errors = [c for c in frame.columns if re.fullmatch(r"rel_err_\d+", str(c))]
    # A relative error is a finite number >= 0: an inf or a text would make every coordinate "equivalent".
    for column in errors:
        values = pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)
        with np.errstate(invalid="ignore"):  # NaN is refused below, not warned about
            bad = np.flatnonzero(~(np.isfinite(values) & (values >= 0)))
        if len(bad):
            line, text = int(frame.index[bad[0]]) + 2, frame[column].iloc[bad[0]]  # line 1 is the header
            raise ValueError(
                f"{path}: line {line}, column {column}: {text!s} is not a relative error (a finite number >= 0)"
            )
        frame[column] = values
    if not len(frame):
        raise ValueError(f"{path}: holds no segmentation perturbation (only decimation?)")

    def bone(mesh):
        match = re.search(r"\[([^\]]+)\]$", str(mesh))
        try:
            return canonical_bone(match[1]) if match else ""
        except CohortError:
            return ""

    frame["bone"] = frame["mesh"].map(bone)
    return frame


def segmentation_noise(rows, noise, n_coordinates: int):
    """Per bone and side and per GPS coordinate: the segmentation noise against the population's spread.

    The noise of a coordinate is its largest relative error over the re-segmentations of that bone's
    mask (scale-free, so it carries over to every subject); a coarser acquisition (``voxel`` rows) is
    another image, reported apart (``coarser_acquisition``, ``coarser_ratio``) and not in the verdict;
    every perturbation is named with its size in mm where the table has ``voxel_mm``. The spread is its
    between-subject SD over the mean (both groups pooled); ``ratio`` the two's quotient,
    ``variance_share`` the share of the coordinate's variance such noise takes; ``size_test_ratio``
    the same ratio for the fixed-voxel size test alone (``scale`` rows; NaN without them).
    ``reliable``: ratio below
    ``RELIABLE_RATIO`` (the noise then adds at most 1% to the coordinate's variance).

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table.
    noise : DataFrame
        :func:`read_noise`.
    n_coordinates : int

    Returns
    -------
    DataFrame
        Bones of the study without noise rows get none.
    """
    from ..sensitivity.segmentation import COARSER
    from ..sensitivity.tessellation import RELIABLE_RATIO, variance_share

    out = []
    for (bone, side), members in cells(rows).items():
        mine = noise[noise["bone"] == bone]
        if not len(mine) or len(members) < 3:
            continue
        values = gps_matrix(members, "gps", n_coordinates)
        spread = values.std(axis=0, ddof=1) / values.mean(axis=0)
        # Re-segmentations of this acquisition decide; a coarser acquisition is another image, said apart.
        fine, coarse = mine[mine["perturbation"] != COARSER], mine[mine["perturbation"] == COARSER]
        for i in range(values.shape[1]):
            column = f"rel_err_{i + 1}"
            if column not in mine:
                break

            worst, ratio = _worst(fine if len(fine) else mine, column, spread[i])
            coarser, coarser_ratio = _worst(coarse, column, spread[i])
            sized = mine[mine["perturbation"] == "scale"]
            size_ratio = float(sized[column].max() / spread[i]) if len(sized) and spread[i] > 0 else float("nan")
            out.append(
                {
                    "bone": bone,
                    "side": side,
                    "coordinate": i + 1,
                    "noise": float(worst[column]),
                    "perturbation": _label(worst),
                    "spread": float(spread[i]),
                    "ratio": ratio,
                    "variance_share": float(variance_share(ratio)),
                    "size_test_ratio": size_ratio,
                    "reliable": bool(ratio < RELIABLE_RATIO),
                    "coarser_acquisition": "" if coarser is None else _label(coarser),
                    "coarser_ratio": coarser_ratio,
                }
            )
    return _frame(out)


def _worst(rows, column: str, spread: float):
    """The row of ``rows`` with the largest ``column`` and its ratio to ``spread`` (``(None, NaN)``: no row)."""
    if not len(rows):
        return None, float("nan")
    row = rows.loc[rows[column].idxmax()]
    return row, float(row[column] / spread) if spread > 0 else float("inf")


def _label(row) -> str:
    """A noise table row's perturbation with its size in mm (older tables, without ``voxel_mm``: as named)."""
    from ..sensitivity.segmentation import perturbation_label

    voxel = row.get("voxel_mm", float("nan"))
    return perturbation_label(
        str(row["perturbation"]), float(row["level"]), float(voxel) if present(voxel) else float("nan")
    )


def auto_coordinates(rows, noise=None) -> tuple[int, str]:
    """The coordinates to test, chosen before testing.

    The largest N at which Hotelling's test on N coordinates has at least N error degrees of freedom
    (``n - N - 1 >= N``, ``n`` the subjects of the smallest two-group cell), and, with ``noise``, no
    more than the leading coordinates whose segmentation noise is below a tenth of the population's
    spread in every bone and side it covers.

    Parameters
    ----------
    rows : sequence of dict or DataFrame
        The GPS table.
    noise : DataFrame, optional
        :func:`read_noise`.

    Returns
    -------
    n : int
    why : str
        The reason, as the report says it.
    """
    rows = records(rows)
    k = coordinate_count(rows)
    sizes = [len(c) for c in cells(rows).values() if len({r["group"] for r in c}) >= 2]
    n = min(sizes) if sizes else len(rows)
    well = max(1, min(k, (n - 1) // 2))
    why = (
        f"auto: {well} of {k}, the most at which Hotelling's test has as many error degrees of freedom "
        f"as coordinates with the {n} subjects of the smallest cell"
    )
    if noise is not None:
        table = segmentation_noise(rows, noise, k)
        leading = []
        for _, cell in table.groupby(["bone", "side"], sort=False):
            bad = np.flatnonzero(~cell.sort_values("coordinate")["reliable"].to_numpy())
            leading.append(int(bad[0]) if len(bad) else len(cell))
        if leading and min(leading) == 0:  # not even GPS_1 is reliable somewhere: say so, test one
            worst = float(table[table["coordinate"] == 1]["ratio"].max())
            well = 1
            why += (
                "; 1: no coordinate's segmentation noise stays below a tenth of the population's spread in "
                f"every bone and side (GPS_1's reaches {worst:.2f} of it): these tests read segmentation "
                "noise along with shape"
            )
        elif leading and min(leading) < well:
            well = min(leading)
            why += (
                f"; {well}: the leading coordinates whose segmentation noise stays below a tenth of the "
                "population's spread in every bone and side"
            )
    return well, why
