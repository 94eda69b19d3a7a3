"""The study's tables are the numbers stored in ``tests/study/regression/`` (issues #23, #26).

They were byte-identical hashes until the machine changed: another CPU's OpenBLAS kernels round
differently in the last bits, and the GPS and every statistic moved by up to 5e-11 while no
permutation p moved at all. So the stored tables are numbers, with the tolerance beside them, and
text, counts and flags compared exactly. A change that is meant to change a number regenerates
them in its own commit (``python tests/study/test_regression.py``) and says why. Changed since
the hashes: table1.csv (#25: power at stated effects, simultaneous intervals, the primary test's
columns; #26: the observed statistic read off its own row of the enumeration, 2e-14 relative).
"""

import math
import sys
from pathlib import Path

import pandas as pd

from carpalspec.cli import main

STORED = Path(__file__).parent / "regression"
ARGV = ["study", "-q", "-o", "out", "--no-cache", "--no-figures", "--subjects", "3", "--bones", "lunate,scaphoid"]
TABLES = (
    "atlas.csv",
    "atlas_distances.csv",
    "effect_sizes.csv",
    "failures.csv",
    "gps.csv",
    "left_right.csv",
    "left_right_summary.csv",
    "p_curves.csv",
    "table1.csv",
    "distance_matrices/lunate_left.csv",
    "distance_matrices/lunate_right.csv",
    "distance_matrices/scaphoid_left.csv",
    "distance_matrices/scaphoid_right.csv",
)
# Relative tolerances. Measured on one machine under four OpenBLAS kernels (OPENBLAS_CORETYPE
# Haswell, SkylakeX, Sandybridge, Zen): the GPS moved by at most 8e-15, the statistics by at most
# 5e-11 (a TOST p of left/right); no permutation p moved (each is a count: one relabelling more
# moves it by 1/20 here). 100x and 20x those, far below any change of the method.
GPS_RTOL = 1e-12
STATISTICS_RTOL = 1e-9


def numbers_differ(found: pd.DataFrame, stored: pd.DataFrame, rtol: float) -> list[str]:
    """Where two tables differ: columns, text, counts and flags exactly, floats within ``rtol``
    (of the larger magnitude; NaN where the other is NaN)."""
    if list(found.columns) != list(stored.columns) or len(found) != len(stored):
        return [f"shape or columns: {list(found.columns)} x {len(found)} != {list(stored.columns)} x {len(stored)}"]
    out = []
    for column in stored.columns:
        for i, (a, b) in enumerate(zip(found[column], stored[column])):
            if isinstance(a, float) and isinstance(b, float):
                same = (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=rtol, abs_tol=1e-300)
            else:
                same = a == b
            if not same:
                out.append(f"{column}[{i}]: {a!r} != {b!r}")
    return out


def as_values(path: Path) -> pd.DataFrame:
    """A table with every cell as Python text, int or float (floats where the text is one)."""

    def value(text):
        if not isinstance(text, str):
            return float("nan")
        try:
            return int(text)
        except ValueError:
            pass
        try:
            return float(text)
        except ValueError:
            return text

    return pd.read_csv(path, dtype=str, keep_default_na=False).map(lambda t: value(t) if t != "" else float("nan"))


def test_tables_are_the_stored_numbers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the gps.csv paths are relative: out/phantom_cohort/...
    assert main(ARGV) == 0
    for name in TABLES:
        rtol = GPS_RTOL if name == "gps.csv" else STATISTICS_RTOL
        computed = as_values(tmp_path / "out" / name)
        # The phantoms' tables carry the synthetic mark on every row; the stored numbers predate it.
        assert (computed.pop("synthetic") == "True").all(), name
        differences = numbers_differ(
            computed, as_values(STORED / name).drop(columns="synthetic", errors="ignore"), rtol
        )
        assert not differences, f"{name}: " + "; ".join(differences[:5])
    assert not list((tmp_path / "out").glob("*.png"))  # --no-figures drew none


def test_the_comparison_sees_a_change():
    stored = as_values(STORED / "table1.csv")
    moved = stored.copy()
    column = "permutation_statistic"
    moved.loc[0, column] = stored.loc[0, column] * (1 + 10 * STATISTICS_RTOL)
    assert numbers_differ(moved, stored, STATISTICS_RTOL) and not numbers_differ(stored.copy(), stored, STATISTICS_RTOL)
    moved = stored.copy()
    moved.loc[0, "bone"] = "hamate"
    assert numbers_differ(moved, stored, STATISTICS_RTOL)


def test_relative_paths_hold_after_the_process_changes_folder(tmp_path, monkeypatch):
    """joblib reuses its workers, which keep the folder they were started in: a second study with
    relative paths from another folder must read and write in that folder (once: every mesh
    'No such file')."""
    argv = ["study", "-q", "-o", "out", "--no-cache", "--no-figures", "--subjects", "2", "--bones", "lunate"]
    argv += ["--jobs", "2", "--classifier-permutations", "5"]
    for folder in ("first", "second"):
        (tmp_path / folder).mkdir()
        monkeypatch.chdir(tmp_path / folder)
        assert main(argv) == 0
        assert len((tmp_path / folder / "out" / "gps.csv").read_text().splitlines()) == 1 + 8


if __name__ == "__main__":  # regenerate the stored tables (a change meant to change numbers)
    import shutil
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        import os

        os.chdir(folder)
        assert main(ARGV) == 0
        for name in TABLES:
            (STORED / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(Path(folder) / "out" / name, STORED / name)
    sys.exit(0)
