"""Progress bars for the Python API: ``run_study(progress=True)``.

``tqdm.auto`` draws a widget in a notebook and a text bar on a terminal's stderr. The bars are
driven by the same callbacks the command line prints from (``on_mesh``, ``on_step``), so the
library itself stays silent unless asked.
"""

from __future__ import annotations

import sys


class StudyBars:
    """Two bars: the meshes, then the cells of Table 1 (with the cell being tested); the steps
    before Table 1 (left and right, the atlas) are written above them with their seconds."""

    def __init__(self) -> None:
        self._bars: dict = {}

    def _bar(self, name: str, total: int, unit: str):
        from tqdm.auto import tqdm

        if name not in self._bars:
            self._bars[name] = tqdm(total=total, desc=name, unit=unit, file=sys.stderr, dynamic_ncols=True)
        return self._bars[name]

    def on_mesh(self, done: int, total: int, result) -> None:
        bar = self._bar("meshes", total, "mesh")
        bar.update(done - bar.n)
        if done == total:  # finished: the statistics' bar comes below it, not through it
            bar.close()

    def on_step(self, what: str, done: int, total: int, seconds: float) -> None:
        if total > 1 or what.startswith("Table 1"):
            bar = self._bar("Table 1", total, "cell")
            bar.set_postfix_str(what.removeprefix("Table 1: "), refresh=False)
            bar.update(done - bar.n)
        else:
            from tqdm.auto import tqdm

            tqdm.write(f"statistics: {what} ({seconds:.1f} s)", file=sys.stderr)  # where the bars are

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()


def chained(*callbacks):
    """One callback calling each given one (None skipped) in turn; None when none is given."""
    given = [c for c in callbacks if c is not None]
    if not given:
        return None

    def call(*args):
        for callback in given:
            callback(*args)

    return call
