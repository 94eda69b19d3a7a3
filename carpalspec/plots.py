"""matplotlib figures, written atomically as PNG. matplotlib is imported inside the functions."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def fewest_eigenfunctions(curve: np.ndarray, level: float = 0.01) -> int | None:
    """The smallest k with NMSE(k) below ``level`` (None if never)."""
    below = np.flatnonzero(np.asarray(curve) < level)
    return int(below[0]) + 1 if below.size else None


def plot_reconstruction_curves(curves: dict, path, *, level: float = 0.01) -> Path:
    """One NMSE-vs-k curve per bone on a log axis (paper fig. 3), legend ordered by fewest k.

    ``curves`` maps a label to NMSE(k) for k = 1..K. The legend gives, per
    bone, the fewest eigenfunctions that bring the NMSE below ``level``, and
    lists the bones in that order.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def order(item):
        k = fewest_eigenfunctions(item[1], level)
        return (k is None, k or 0, item[1][-1])

    fig, ax = plt.subplots(figsize=(8, 5), dpi=120)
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
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    os.replace(tmp, path)
    return path
