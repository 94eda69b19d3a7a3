"""The figure of ``carpalspec operators``: the isotropic and anisotropic operators side by side.

Like every plot here it draws on a given Figure (or a new one outside pyplot), returns the Figure, and
writes a file only when given a ``path``. matplotlib is imported inside the function."""

from __future__ import annotations

import numpy as np

from .figure import _canvas, _finish


def plot_operators(summary, nmse, path=None, *, title: str = "", fig=None):
    """Four panels: the median reconstruction NMSE against the number of eigenfunctions per operator;
    the eigenfunctions each needs for 1% NMSE; how well its GPS separates the labels; and how far the
    curvature estimator's settings move ``lambda * A`` beside the within-label spread.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`carpalspec.sensitivity.operators.summarise`.
    nmse : pandas.DataFrame
        Columns ``mesh, operator, eigenfunctions, nmse``.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, atomically).
    title : str
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, new = _canvas(fig, figsize=(13, 8.5), dpi=110)
    (curves, needed), (separated, shifted) = fig.subplots(2, 2)
    names = list(summary["operator"])
    colours = {name: f"C{i % 10}" for i, name in enumerate(names)}
    for name in names:
        median = nmse[nmse["operator"] == name].groupby("eigenfunctions")["nmse"].median()
        curves.semilogy(median.index, median.to_numpy(), color=colours[name], label=name, lw=1.2)
    curves.axhline(0.01, color="0.4", ls=":", lw=1)
    curves.set_xlabel("eigenfunctions (the constant included)")
    curves.set_ylabel("reconstruction NMSE (median over meshes)")
    curves.legend(fontsize=7, ncol=2)
    curves.grid(True, which="both", alpha=0.3)
    y = np.arange(len(names))
    needed.barh(y, summary["eigenfunctions_for_1pct_median"], color=[colours[n] for n in names])
    needed.set_yticks(y, names, fontsize=8)
    needed.invert_yaxis()
    needed.set_xlabel("eigenfunctions for 1% NMSE (median)")
    separated.barh(y, summary["separation_ratio"], color=[colours[n] for n in names])
    separated.set_yticks(y, names, fontsize=8)
    separated.invert_yaxis()
    separated.axvline(1.0, color="0.4", ls=":", lw=1)
    separated.set_xlabel("GPS distance between labels / within a label")
    shifted.barh(y - 0.2, 100 * summary["within_label_spread"], height=0.4, color="0.6", label="within-label spread")
    shifted.barh(y + 0.2, 100 * summary["estimator_shift"], height=0.4, color="C3", label="estimator's settings")
    shifted.set_yticks(y, names, fontsize=8)
    shifted.invert_yaxis()
    shifted.set_xlabel("change of lambda*A (median, %)")
    shifted.legend(fontsize=7)
    fig.suptitle(title or "Isotropic and anisotropic Laplace-Beltrami operators", fontsize=10)
    return _finish(fig, path, new, tight=True)
