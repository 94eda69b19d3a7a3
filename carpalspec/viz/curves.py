"""Figures of one mesh or one study of it: reconstruction curves, tessellation and segmentation
sensitivity, power. Each draws on the ``ax`` or ``fig`` it is given (or a new Figure), returns the
Figure, and writes a file only when given a ``path``. matplotlib is imported inside the functions."""

from __future__ import annotations

import numpy as np

from ..spectral.reconstruct import fewest_eigenfunctions
from .figure import _axes, _canvas, _finish


def plot_reconstruction_curves(curves: dict, path=None, *, level: float = 0.01, ax=None):
    """One NMSE-vs-k curve per bone on a log axis (the paper's figure 3), legend ordered by fewest k.

    The legend gives, per bone, the fewest eigenfunctions that bring the NMSE below ``level``, and
    lists the bones in that order.

    Parameters
    ----------
    curves : dict
        A label to NMSE(k), a (K,) array for k = 1..K (``EigenBasis.reconstruction_error()``).
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    level : float
    ax : matplotlib.axes.Axes, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """

    def order(item):
        k = fewest_eigenfunctions(item[1], level)
        return (k is None, k or 0, item[1][-1])

    fig, ax, new = _axes(ax, figsize=(8, 5), dpi=120)
    for label, curve in sorted(curves.items(), key=order):
        k = fewest_eigenfunctions(curve, level)
        note = f"k = {k}" if k else f"k > {len(curve)}"
        ax.semilogy(np.arange(1, len(curve) + 1), curve, label=f"{label} (NMSE < {level:g} at {note})")
    ax.axhline(level, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("number of eigenfunctions k (zero mode included)")
    ax.set_ylabel("NMSE of the reconstructed surface")
    ax.set_title("Reconstruction from the first k Laplace-Beltrami eigenfunctions")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return _finish(fig, path, new, tight=True)


def plot_robustness(rows, path=None, *, title: str = "", fig=None):
    """The tessellation study: GPS NMSE against vertex count, and the error of each coordinate.

    Left: NMSE against vertex count (log-log), one line per operator variant. Right: the relative
    error per GPS coordinate and level (the first variant), log colour scale.

    Parameters
    ----------
    rows : sequence of RobustnessRow
        :func:`carpalspec.sensitivity.robustness_study`.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    title : str
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import LogNorm

    variants = list(dict.fromkeys(r.variant for r in rows))
    fig, new = _canvas(fig, figsize=(13, 4.8), dpi=110)
    ax, hm = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.3]})
    for v in variants:
        pts = sorted((r.n_vertices, r.nmse) for r in rows if r.variant == v and r.reduction > 0)
        if pts:
            ax.loglog(*zip(*pts), marker="o", label=v)
    ax.set_xlabel("vertices after simplification")
    ax.set_ylabel("GPS NMSE vs full resolution")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    levels = sorted((r for r in rows if r.variant == variants[0] and r.reduction > 0), key=lambda r: r.reduction)
    if levels:
        errors = np.array([r.relative_errors for r in levels])
        floor = max(errors[errors > 0].min(), 1e-12) if np.any(errors > 0) else 1e-12
        image = hm.imshow(
            np.maximum(errors, floor),
            aspect="auto",
            cmap="viridis",
            norm=LogNorm(vmin=floor, vmax=max(errors.max(), floor * 10)),
        )
        hm.set_yticks(range(len(levels)), [f"{r.reduction:g} ({r.n_vertices} v)" for r in levels])
        hm.set_xticks(range(0, errors.shape[1], 5), [str(i + 1) for i in range(0, errors.shape[1], 5)])
        hm.set_xlabel("GPS coordinate")
        hm.set_ylabel("reduction")
        hm.set_title(f"relative error per coordinate ({variants[0]})", fontsize=9)
        fig.colorbar(image, ax=hm)
    fig.suptitle(title or "Tessellation sensitivity of the GPS", fontsize=10)
    return _finish(fig, path, new, tight=True)


def plot_perturbations(rows, path=None, *, n_coordinates: int = 17, title: str = "", fig=None):
    """Decimation and segmentation perturbations side by side (``carpalspec robustness``).

    Left: the mean and the largest relative error of the first ``n_coordinates`` GPS coordinates per
    perturbation and level (log scale; decimation in grey, segmentation in colour). Right: the
    relative error of every coordinate per row (log colour scale).

    Parameters
    ----------
    rows : sequence of RobustnessRow
        Of one mesh and variant (:func:`carpalspec.sensitivity.segmentation_study`,
        :func:`carpalspec.sensitivity.robustness_study`).
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    n_coordinates : int
    title : str
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.colors import LogNorm

    shown = [r for r in rows if r.level != 0.0]
    fig, new = _canvas(fig, figsize=(13, 0.9 + 0.32 * max(len(shown), 4)), dpi=110)
    ax, hm = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1, 1.3]})
    if shown:
        errors = np.array([r.relative_errors for r in shown])
        labels = [f"{r.perturbation} {r.level:g} ({r.n_vertices} v)" for r in shown]
        y = np.arange(len(shown))
        lead = errors[:, :n_coordinates]
        floor = max(errors[errors > 0].min(), 1e-12) if np.any(errors > 0) else 1e-12
        colours = ["0.6" if r.perturbation == "decimate" else "tab:red" for r in shown]
        ax.barh(y, np.maximum(lead.max(axis=1), floor), color=colours, alpha=0.45, label="largest")
        ax.scatter(np.maximum(lead.mean(axis=1), floor), y, color=colours, marker="o", zorder=3, label="mean")
        ax.set_xscale("log")
        ax.set_yticks(y, labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(f"relative error of GPS 1-{min(n_coordinates, errors.shape[1])} (bar: largest, dot: mean)")
        ax.grid(True, axis="x", which="both", alpha=0.3)
        image = hm.imshow(
            np.maximum(errors, floor),
            aspect="auto",
            cmap="viridis",
            norm=LogNorm(vmin=floor, vmax=max(errors.max(), floor * 10)),
        )
        hm.set_yticks(y, labels, fontsize=8)
        hm.set_xticks(range(0, errors.shape[1], 5), [str(i + 1) for i in range(0, errors.shape[1], 5)])
        hm.set_xlabel("GPS coordinate")
        fig.colorbar(image, ax=hm)
    fig.suptitle(title or "Decimation (grey) and segmentation (red) sensitivity of the GPS", fontsize=10)
    return _finish(fig, path, new, tight=True)


def plot_power(curve, path=None, *, current: int | None = None, title: str = "", ax=None):
    """Power against subjects per group, one line per test, with +-2 standard errors and the 80% target.

    Parameters
    ----------
    curve : PowerCurve
        :func:`carpalspec.stats.power.power_curve`.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    current : int, optional
        The pilot's subjects per group, marked.
    title : str
    ax : matplotlib.axes.Axes, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..stats.power import TARGET

    fig, ax, new = _axes(ax, figsize=(6.5, 4.2), dpi=110)
    for test, values in curve.power.items():
        values, err = np.array(values), 2 * np.array(curve.stderr[test])
        ax.plot(curve.sizes, values, marker="o", label=test)
        ax.fill_between(curve.sizes, values - err, values + err, alpha=0.15)
    ax.axhline(TARGET, color="0.4", ls="--", lw=1)
    if current is not None:
        ax.axvline(current, color="0.4", ls=":", lw=1, label=f"current n = {current}")
    ax.set_xlabel("subjects per group")
    ax.set_ylabel(f"power (alpha 0.05, {curve.simulations} simulations)")
    ax.set_ylim(0, 1.02)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f"Mahalanobis distance {curve.distance:.2f} on {curve.n_coordinates} coordinates", fontsize=9)
    return _finish(fig, path, new)
