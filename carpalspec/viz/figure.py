"""The canvas every carpalspec figure is drawn on: a matplotlib Figure made outside pyplot, laid
out, written atomically in the format its suffix names, marked when its data are synthetic.

Nothing here changes matplotlib's global state (no backend chosen, no current figure), so a
notebook's inline figures and a user's ``plt`` calls go on as before.
"""

from __future__ import annotations

import io
from functools import lru_cache
from pathlib import Path

from .._files import atomic_path, readable, synthetic_output


def _figure(**figure):
    """A new Figure of its own, outside pyplot: no backend chosen, no current figure changed, so a
    notebook's inline figures and a user's ``plt`` calls go on as before. It shows as the value of
    a notebook cell (its PNG) and writes any format matplotlib knows."""
    return _shown_figure()(**figure)


@lru_cache(maxsize=1)
def _shown_figure():
    """The Figure class of :func:`_figure` (made once: matplotlib is imported when first needed)."""
    from matplotlib.figure import Figure

    class ShownFigure(Figure):
        """A matplotlib Figure that Jupyter shows as its PNG, pyplot or not."""

        def _repr_png_(self) -> bytes:
            buffer = io.BytesIO()
            self.savefig(buffer, format="png")
            return buffer.getvalue()

    return ShownFigure


def _axes(ax, **figure):
    """``(fig, ax)``: the given Axes and its Figure, or a new pair; and whether it is new."""
    if ax is not None:
        return ax.figure, ax, False
    fig = _figure(**figure)
    return fig, fig.add_subplot(), True


def _canvas(fig, **figure):
    """The given Figure, or a new one; and whether it is new."""
    return (fig, False) if fig is not None else (_figure(**figure), True)


def _finish(fig, path, new: bool, *, tight: bool = False):
    """Make every text of ``fig`` one its fonts can draw, lay a new figure out (``tight``), then
    write it to ``path`` (atomically, its format from the suffix, at ``DEFAULT_DPI``) when there is
    one (a figure made here is not pyplot's, so a batch of studies piles nothing up there). Names come from the data
    (groups, subjects, file names): the bytes of a file name that is not UTF-8 (surrogate escapes)
    crash the font renderer, so every text is shown through :func:`readable`, here, once, for every
    plot, before anything measures a text."""
    from matplotlib.category import StrCategoryFormatter
    from matplotlib.text import Text
    from matplotlib.ticker import FixedFormatter, FuncFormatter

    for text in fig.findobj(Text):
        shown = readable(text.get_text())
        if shown != text.get_text():
            text.set_text(shown)
    for axis in (axis for ax in fig.axes for axis in (ax.xaxis, ax.yaxis)):  # tick labels are made when drawn
        formatter = axis.get_major_formatter()
        text_given = isinstance(formatter, (FixedFormatter, FuncFormatter, StrCategoryFormatter))  # not numbers
        if text_given and not getattr(formatter, "readable", False):  # once: a figure may be finished again
            shown = FuncFormatter(lambda x, pos, given=formatter: readable(given(x, pos)))
            shown.readable = True
            axis.set_major_formatter(shown)
    if tight and new:
        fig.tight_layout()
    if path is not None:
        save_figure(fig, path, dpi=DEFAULT_DPI)
    return fig


FIGURE_FORMATS = ("png", "pdf", "svg")  # raster for reports and slides, vector for papers
DEFAULT_DPI = 300  # journals' resolution for line art and halftones; the figures are drawn at ~100
MIN_DPI, MAX_DPI = 50, 1200  # below 50 text is unreadable; above 1200 a cohort sheet is gigapixels
# A raster's pixels at most: matplotlib draws it whole in memory (4 bytes a pixel, and as much again
# to encode the PNG), so 50 Mpx is ~0.4 GB at the peak. A page-wide figure (7 in) at 1200 dpi is 8400
# px wide: 50 Mpx holds it at any height a page has; a wider figure is drawn at the dpi that fits.
MAX_PIXELS = 50e6


def raster_dpi(fig, dpi: float) -> float:
    """``dpi``, or the largest at which ``fig`` stays within :data:`MAX_PIXELS`."""
    width, height = fig.get_size_inches()
    return min(dpi, (MAX_PIXELS / (width * height)) ** 0.5)


def save_figure(fig, path, *, dpi: float | None = None) -> float:
    """Write a figure atomically, its format from the suffix (which the temporary file keeps).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        ``.png``, ``.pdf``, ``.svg`` or any other format matplotlib writes.
    dpi : float, optional
        The resolution of a PNG (and of the images inside a PDF or SVG); None: the figure's own. At
        most the resolution at which the raster holds :data:`MAX_PIXELS`.

    Returns
    -------
    float
        The resolution written.

    Notes
    -----
    Inside a block writing synthetic results (a study of phantoms), the figure is marked on its face
    (:func:`mark_synthetic`) and in the file's metadata, whatever drew it.
    """
    metadata = None
    if synthetic_output():
        if not getattr(fig, "marked_synthetic", False):
            mark_synthetic(fig)
        key = {".png": "Description", ".pdf": "Subject", ".svg": "Description"}.get(Path(path).suffix.lower())
        metadata = {key: SYNTHETIC_MARK} if key else None
    dpi = raster_dpi(fig, fig.get_dpi() if dpi is None else dpi)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, metadata=metadata)
    return dpi


SYNTHETIC_MARK = "SYNTHETIC DATA (phantom cohort)"
MARK_STRIP = 0.22  # inches added below a marked figure for the mark, which then covers nothing of it


def mark_synthetic(fig) -> None:
    """Say on the figure itself that its data are synthetic (a PNG travels without its report): in a
    strip added below it (the figure grows by :data:`MARK_STRIP`), so that the mark covers no label.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    """
    width, height = fig.get_size_inches()
    fig.set_size_inches(width, height + MARK_STRIP)
    below = MARK_STRIP / (height + MARK_STRIP)  # the strip, as a share of the new height
    from matplotlib.layout_engine import ConstrainedLayoutEngine, TightLayoutEngine

    engine = fig.get_layout_engine()
    if isinstance(engine, ConstrainedLayoutEngine):  # laid out above the strip when drawn
        engine.set(rect=(0, below, 1, 1 - below))  # left, bottom, width, height
    elif isinstance(engine, TightLayoutEngine):
        engine.set(rect=(0, below, 1, 1))  # left, bottom, right, top
    else:  # laid out already: everything on the figure moves up by the strip, at its own size
        for ax in fig.axes:
            box = ax.get_position()
            ax.set_position([box.x0, below + box.y0 * (1 - below), box.width, box.height * (1 - below)])
        from matplotlib.text import Text

        for text in fig.findobj(Text):  # the figure's own texts (a suptitle), placed in its fractions
            if text.axes is None and text.get_transform() == fig.transSubfigure:
                x, y = text.get_position()
                text.set_position((x, below + y * (1 - below)))
    fig.text(0.995, below / 2, SYNTHETIC_MARK, ha="right", va="center", color="tab:red", fontsize=9, weight="bold")
    fig.marked_synthetic = True
