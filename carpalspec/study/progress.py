"""Progress bars for the Python API: ``run_study(progress=True)``.

``tqdm.auto`` draws a widget in a notebook and a text bar on a terminal's stderr. The bars are
driven by the same callbacks the command line prints from (``on_mesh``, ``on_step``), so the
library itself stays silent unless asked.
"""

from __future__ import annotations

import sys
import time


class StudyBars:
    """A bar for the meshes, the cells of Table 1 (with the cell being tested) and the figures; the
    single steps (left and right, the atlas, the effect sizes, the report) are written above them
    with their seconds."""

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
        phase, _, step = what.rpartition(": ")
        if total > 1:  # the cells of Table 1, the figures: a bar each
            bar = self._bar(phase.removeprefix("statistics: "), total, "cell" if "Table 1" in phase else "figure")
            bar.set_postfix_str(step, refresh=False)
            bar.update(done - bar.n)
            if done == total:
                bar.close()
        else:
            from tqdm.auto import tqdm

            tqdm.write(f"{what} ({seconds:.1f} s)", file=sys.stderr)  # where the bars are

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


def step_timer(on_step):
    """``step(what, done, total, seconds=None)``: ``on_step`` told of a step and the seconds since the
    previous one (or those given); nothing when ``on_step`` is None."""
    clock = [time.perf_counter()]

    def step(what, done, total, seconds=None):
        now = time.perf_counter()
        if on_step is not None:
            on_step(what, done, total, now - clock[0] if seconds is None else seconds)
        clock[0] = now

    return step
