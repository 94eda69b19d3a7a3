"""The figure of a shape model's quality: compactness of the vertex and GPS spaces, generalisation and
specificity, with their spread (:mod:`carpalspec.correspondence.shape_model`).

Like every plot here it draws on a given Figure (or a new one outside pyplot), returns the Figure, and
writes a file only when given a ``path``. matplotlib is imported inside the function."""

from __future__ import annotations

from .figure import _canvas, _finish

_STYLE = {"shape": "-", "form": "--", "gps": ":"}


def plot_model_quality(quality, modes=None, path=None, *, title: str = "", fig=None):
    """Three panels, a line per bone and side: the share of the variance in the first modes (the
    vertex model's, and with ``modes`` the GPS space's dotted beside it), the generalisation and the
    specificity in mm, each with its spread as a band.

    Parameters
    ----------
    quality : pandas.DataFrame
        ``model_quality.csv`` (or :meth:`ModelQuality.to_frame` with ``bone``, ``side`` and ``space``
        columns added).
    modes : pandas.DataFrame, optional
        ``shape_modes.csv``: its ``gps`` rows give the GPS space's compactness.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, atomically).
    title : str
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    missing = {"bone", "side", "space", "n_modes", "compactness", "generalisation_mm", "specificity_mm"} - set(
        getattr(quality, "columns", ())
    )
    if missing:
        raise ValueError(f"plot_model_quality needs a model_quality table; it has no {sorted(missing)}")
    fig, new = _canvas(fig, figsize=(13, 4.2), dpi=110)
    compact, general, specific = fig.subplots(1, 3)
    cells = list(dict.fromkeys(zip(quality["bone"], quality["side"])))
    for i, (bone, side) in enumerate(cells):
        colour = f"C{i % 10}"
        for space, rows in quality[(quality["bone"] == bone) & (quality["side"] == side)].groupby("space"):
            style = _STYLE.get(space, "-")
            label = f"{bone} {side}" if space == "shape" else None
            x = rows["n_modes"].to_numpy()
            compact.plot(x, rows["compactness"], style, color=colour, lw=1.1, label=label)
            for axes, column in ((general, "generalisation_mm"), (specific, "specificity_mm")):
                y, sd = rows[column].to_numpy(), rows[column.replace("_mm", "_sd")].to_numpy()
                axes.plot(x, y, style, color=colour, lw=1.1)
                axes.fill_between(x, y - sd, y + sd, color=colour, alpha=0.12, lw=0)
        if modes is not None:
            gps = modes[(modes["bone"] == bone) & (modes["side"] == side) & (modes["space"] == "gps")]
            compact.plot(gps["mode"], gps["cumulative"], _STYLE["gps"], color=colour, lw=1.1)
    compact.axhline(0.9, color="0.4", ls=":", lw=0.8)
    from matplotlib.ticker import MaxNLocator

    compact.set_ylabel("compactness (share of the variance)")
    compact.set_ylim(0, 1.02)
    general.set_ylabel("generalisation (RMS mm, band: SD)")
    general.set_title("a left-out subject to its reconstruction", fontsize=8)
    specific.set_ylabel("specificity (RMS mm, band: SD)")
    specific.set_title("a model sample to its nearest subject", fontsize=8)
    for axes in (compact, general, specific):
        axes.set_xlabel("modes")
        axes.xaxis.set_major_locator(MaxNLocator(integer=True))
    if cells:
        compact.legend(fontsize=6, ncol=2)
    note = "solid: size removed, dashed: size kept" + (", dotted: GPS space" if modes is not None else "")
    fig.suptitle(f"{title or 'Shape model quality'} ({note})", fontsize=10)
    return _finish(fig, path, new, tight=True)
