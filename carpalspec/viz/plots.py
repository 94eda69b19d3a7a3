"""The population study's figures: Table 1's figure 4, p-curves, effect sizes, Weyl's law, the atlas,
distance matrices, the shape space and the cohort sheet. Each ``plot_*`` draws on the ``ax`` (one
panel) or ``fig`` (several) it is given, or on a new Figure, returns the Figure, and writes a file
(atomically) only when given a ``path``. matplotlib is imported inside the functions."""

from __future__ import annotations

import numpy as np

from .figure import _axes, _canvas, _finish


def plot_min_coordinates(
    table1, path=None, *, max_k: int | None = None, alpha: float = 0.05, title: str = "", fig=None
):
    """The paper's figure 4: the fewest leading GPS coordinates with permutation ``p < alpha``.

    One panel for the normalised GPS, one for the unnormalised (size-inclusive) GPS; per bone a
    solid bar for the right side and an unfilled bar for the left. A bone that never reaches
    ``p < alpha`` within ``max_k`` coordinates has no bar and is marked ``>max_k``; an untestable
    cell ``n/a``; an unattainable one says so.

    Parameters
    ----------
    table1 : DataFrame
        :func:`carpalspec.study.group_comparison`, ``read_study(folder).table1``, or its
        records.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    max_k : int, optional
        The coordinates searched: the unreached are marked ``>max_k`` (without it, as a Table 1 read
        back holds no count of them, ``not reached``). The axis ends above the highest bar.
    alpha : float
    title : str
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Rectangle
    from matplotlib.ticker import MaxNLocator

    from ..tables import present, records

    table1 = records(table1)
    bones = list(dict.fromkeys(r["bone"] for r in table1))
    fig, new = _canvas(fig, figsize=(12, 4.5), constrained_layout=True)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, prefix, label in (
        (axes[0], "", "normalised GPS (shape)"),
        (axes[1], "raw_", "unnormalised GPS (size and shape)"),
    ):
        for offset, side, fill in ((-0.2, "right", True), (0.2, "left", False)):
            for x, bone in enumerate(bones):
                row = next((r for r in table1 if r["bone"] == bone and r["side"] == side), None)
                if row is None:
                    continue
                k = row.get(f"{prefix}min_coordinates")
                if present(k):
                    ax.bar(
                        x + offset,
                        int(k),
                        width=0.38,
                        color="tab:blue" if fill else "white",
                        edgecolor="tab:blue",
                        linewidth=1.5,
                        label=side if x == 0 else None,
                    )
                else:
                    ax.text(
                        x + offset,
                        0.3,
                        fewest_mark(row, prefix, max_k, alpha),
                        ha="center",
                        va="bottom",
                        rotation=90,
                        fontsize=8,
                        color="0.35",
                    )
        ax.set_xticks(range(len(bones)), bones, rotation=40, ha="right")
        ax.set_xlim(-0.6, len(bones) - 0.4)  # the ">k" and "n/a" marks stay inside, bars or none
        ax.set_title(label)
        # Up to the highest bar (bars of 1-3 on an axis to max_k = 30 were slivers); the unreached say
        # ">max_k" in their own marks.
        ax.set_ylim(0, _highest_bar(table1) + 1)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(f"fewest GPS coordinates with p < {alpha:g}")
    handles = [
        Rectangle((0, 0), 1, 1, color="tab:blue"),
        Rectangle((0, 0), 1, 1, facecolor="white", edgecolor="tab:blue"),
    ]
    axes[1].legend(handles, ["right", "left"], loc="upper right")
    if title:
        fig.suptitle(title)
    return _finish(fig, path, new)


def fewest_mark(row, prefix: str, max_k: int | None, alpha: float) -> str:
    """What Figure 4 says of a cell without a bar: ``n/a`` (untestable), ``unattainable``
    (the subjects allow no p below ``alpha``: 3 vs 3 give 0.1 at best) or ``> max_k``."""
    from ..tables import present

    if not present(row.get(f"{prefix}permutation_p")):
        return "n/a"
    smallest = row.get(f"{prefix}smallest_possible_p")
    if present(smallest) and smallest >= alpha:
        return f"unattainable (p >= {smallest:.2g})"
    return f">{max_k}" if max_k is not None else "not reached"


def _highest_bar(table1) -> int:
    """The largest fewest-coordinates count of a Table 1 (either kind), at least 2."""
    from ..tables import present

    counts = [int(r[c]) for r in table1 for c in ("min_coordinates", "raw_min_coordinates") if present(r.get(c))]
    return max(counts + [2])


def plot_embedding(maps, path=None, *, n_coordinates: int = 17, title: str = "", fig=None):
    """2-D maps of the GPS vectors, one panel per bone, coloured by group, marked by side.

    Parameters
    ----------
    maps : dict or DataFrame
        A bone to ``(xy, groups, sides, explained)``, ``xy`` an (n, 2) array and ``explained`` the
        variance fraction of the two axes; or a GPS table (``gps.csv``, ``read_study(folder).gps``),
        mapped here as the study maps it (:func:`carpalspec.stats.atlas.bone_embeddings`).
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    n_coordinates : int
        Of a GPS table: the coordinates mapped.
    title : str
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import colormaps

    if not isinstance(maps, dict):
        from ..stats.atlas import bone_embeddings

        maps = bone_embeddings(maps, n_coordinates)
    bones = list(maps)
    cols = min(3, len(bones))
    rows = -(-len(bones) // cols)
    fig, new = _canvas(fig, figsize=(4 * cols, 3.6 * rows), constrained_layout=True)
    axes = fig.subplots(rows, cols, squeeze=False)
    names = sorted({g for _, groups, _, _ in maps.values() for g in groups})
    colours = {g: colormaps["tab10"](i % 10) for i, g in enumerate(names)}
    for ax, bone in zip(axes.flat, bones):
        xy, groups, sides, explained = maps[bone]
        for g in names:
            for side, marker in (("right", "o"), ("left", "^")):
                sel = [i for i in range(len(xy)) if groups[i] == g and sides[i] == side]
                if sel:
                    ax.scatter(
                        xy[sel, 0],
                        xy[sel, 1],
                        color=colours[g],
                        marker=marker,
                        s=28,
                        facecolor=colours[g] if side == "right" else "none",
                        label=f"{g}, {side}",
                    )
        ax.set_title(bone)
        ax.set_xlabel(f"PC 1 ({100 * explained[0]:.0f}%)")
        ax.set_ylabel(f"PC 2 ({100 * explained[1]:.0f}%)")
    for ax in list(axes.flat)[len(bones) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    return _finish(fig, path, new)


def plot_effect_sizes(effects, path=None, *, ax=None, kind: str = "hedges_g"):
    """Hedges' g per bone and side (rows) and GPS coordinate (columns), on a diverging scale.

    A cell that cannot be tested (NaN) is hatched grey and labelled "not testable".

    Parameters
    ----------
    effects : DataFrame
        :func:`carpalspec.study.analysis.effect_sizes`, or ``read_study(folder).effect_sizes``.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    ax : matplotlib.axes.Axes, optional
        Draw on it; else on a new Figure made outside pyplot.
    kind : {"hedges_g", "raw_hedges_g"}
        Of the normalised or the unnormalised GPS.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import colormaps
    from matplotlib.patches import Patch, Rectangle

    from ..tables import records

    rows = records(effects)
    cells = list(dict.fromkeys((r["bone"], r["side"]) for r in rows))
    k = max((int(r["coordinate"]) for r in rows), default=0)
    G = np.full((len(cells), k), np.nan)
    for r in rows:
        G[cells.index((r["bone"], r["side"])), int(r["coordinate"]) - 1] = r[kind]
    fig, ax, new = _axes(ax, figsize=(max(6, 0.3 * k + 3), 0.35 * len(cells) + 1.5), dpi=110)
    limit = np.nanmax(np.abs(G)) if np.isfinite(G).any() else 1.0
    # An untestable cell (NaN) is hatched grey: in the diverging map's white it would read as g = 0.
    cmap = colormaps["RdBu_r"].with_extremes(bad="#bdbdbd")
    image = ax.imshow(np.ma.masked_invalid(G), aspect="auto", cmap=cmap, vmin=-limit, vmax=limit)
    missing = np.argwhere(~np.isfinite(G))
    for i, j in missing:
        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="///", edgecolor="#7f7f7f", lw=0))
    if len(missing):
        ax.legend(handles=[Patch(facecolor="#bdbdbd", hatch="///", edgecolor="#7f7f7f", label="not testable")],
                  loc="upper right", fontsize=7, framealpha=0.9)  # fmt: skip
    ax.set_yticks(range(len(cells)), [f"{b} {s}" for b, s in cells])
    ax.set_xticks(range(0, k, 5), [str(i + 1) for i in range(0, k, 5)])
    ax.set_xlabel("GPS coordinate")
    groups = rows[0]["groups"] if rows else ""
    ax.set_title(f"Hedges' g ({groups}{', unnormalised GPS' if kind.startswith('raw') else ''})", fontsize=10)
    fig.colorbar(image, ax=ax)
    return _finish(fig, path, new, tight=True)


def plot_weyl(gps, path=None, *, ax=None):
    """``lambda_i A`` against ``i`` for every mesh, with Weyl's law ``4 pi i``; for a table of solids
    (a ``volume`` column) ``lambda_i V^(2/3)`` with the solid's law ``(6 pi^2 i)^(2/3)``.

    A mesh whose spectrum leaves the band of the others (a defect, a wrong bone) stands out.

    Parameters
    ----------
    gps : DataFrame
        The GPS table (``gps.csv``, ``read_study(folder).gps``, or its records).
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    ax : matplotlib.axes.Axes, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..tables import coordinate_count, records

    rows = records(gps)
    k = coordinate_count(rows, "lambda")
    i = np.arange(1, k + 1)
    fig, ax, new = _axes(ax, figsize=(7, 4.5), dpi=110)
    solid = bool(rows) and all(str(r.get("volume", "")) not in ("", "nan") for r in rows)
    for r in rows:
        size = float(r["volume"]) ** (2 / 3) if solid else float(r["area"])
        ax.plot(i, [float(r[f"lambda_{j}"]) * size for j in i], color="tab:blue", alpha=0.25, lw=0.8)
    if solid:  # Weyl's law in three dimensions: lambda_i ~ (6 pi^2 i / V)^(2/3)
        ax.plot(i, (6 * np.pi**2 * i) ** (2 / 3), color="black", ls="--", lw=1.2, label="Weyl: (6 pi^2 i)^(2/3)")
    else:
        ax.plot(i, 4 * np.pi * i, color="black", ls="--", lw=1.2, label="Weyl: 4 pi i")
    ax.set_xlabel("i")
    ax.set_ylabel("lambda_i V^(2/3)" if solid else "lambda_i A")
    ax.set_title(f"Spectra of {len(rows)} meshes against Weyl's law", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    return _finish(fig, path, new, tight=True)


def plot_atlas_scores(distances, path=None, *, ax=None, threshold: float = 3.5):
    """Each mesh's robust z-score of its distance to its atlas, per bone and side, with the outlier line.

    Outliers are labelled with their subject.

    Parameters
    ----------
    distances : DataFrame
        The second table of :func:`carpalspec.study.analysis.atlas_tables`, or
        ``read_study(folder).atlas_distances``.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    ax : matplotlib.axes.Axes, optional
        Draw on it; else on a new Figure made outside pyplot.
    threshold : float
        The outlier line.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from ..tables import records

    rows = records(distances)
    cells = list(dict.fromkeys((r["bone"], r["side"]) for r in rows))
    fig, ax, new = _axes(ax, figsize=(max(6, 0.6 * len(cells) + 2), 4.5), dpi=110)
    jitter = np.random.default_rng(0)  # a fixed spread of the dots, the same every time
    for x, cell in enumerate(cells):
        z = np.array([float(r["robust_z"]) for r in rows if (r["bone"], r["side"]) == cell])
        ax.scatter(x + jitter.uniform(-0.15, 0.15, len(z)), z, s=14, color="tab:blue", alpha=0.7)
        for r in rows:
            if (r["bone"], r["side"]) == cell and float(r["robust_z"]) > threshold:
                ax.annotate(
                    str(r["subject"]), (x, float(r["robust_z"])), fontsize=7, xytext=(4, 2), textcoords="offset points"
                )
    ax.axhline(threshold, color="tab:red", ls="--", lw=1, label=f"outlier above {threshold:g}")
    ax.set_xticks(range(len(cells)), [f"{b} {s}" for b, s in cells], rotation=40, ha="right")
    ax.set_ylabel("robust z of the distance to the atlas")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    return _finish(fig, path, new, tight=True)


def plot_distance_matrices(matrices: dict, path=None, *, fig=None):
    """Heat maps of the pairwise GPS distances, one panel per bone and side.

    Parameters
    ----------
    matrices : dict
        ``(bone, side)`` to ``(subjects, D)`` with ``D`` an (n, n) array
        (:func:`carpalspec.study.analysis.atlas_tables`), or to a DataFrame indexed and labelled by
        subject (``read_study(folder).distance_matrices``).
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    cells = list(matrices)
    cols = min(4, len(cells))
    rows = -(-len(cells) // cols)
    fig, new = _canvas(fig, figsize=(3.6 * cols, 3.3 * rows))  # constrained layout: 5 s for 18 panels
    axes = fig.subplots(rows, cols, squeeze=False)
    fig.subplots_adjust(left=0.06, right=0.97, bottom=0.06, top=0.95, wspace=0.45, hspace=0.45)
    for ax, (bone, side) in zip(axes.flat, cells):
        cell = matrices[(bone, side)]
        subjects, D = (list(cell.index), cell.to_numpy()) if hasattr(cell, "to_numpy") else cell
        image = ax.imshow(D, cmap="viridis")
        ax.set_title(f"{bone} {side}", fontsize=9)
        ticks = range(0, len(subjects), max(1, len(subjects) // 8))
        ax.set_xticks(ticks, [str(subjects[t]) for t in ticks], rotation=90, fontsize=6)
        ax.set_yticks(ticks, [str(subjects[t]) for t in ticks], fontsize=6)
        fig.colorbar(image, ax=ax, shrink=0.8)
    for ax in list(axes.flat)[len(cells) :]:
        ax.axis("off")
    return _finish(fig, path, new)


def plot_p_curves(curves, path=None, *, alpha: float = 0.05, fig=None):
    """Permutation p against the number of leading coordinates, one line per bone and side.

    Right solid, left dashed (a legend says so), normalised and unnormalised GPS side by side, with
    the ``alpha`` line dotted.

    Parameters
    ----------
    curves : DataFrame
        The second table of :func:`carpalspec.study.group_tests`, or
        ``read_study(folder).p_curves``.
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    alpha : float
    fig : matplotlib.figure.Figure, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib import colormaps
    from matplotlib.lines import Line2D

    from ..tables import present, records

    rows = records(curves)
    bones = list(dict.fromkeys(r["bone"] for r in rows))
    colours = {b: colormaps["tab10"](i % 10) for i, b in enumerate(bones)}
    fig, new = _canvas(fig, figsize=(12, 4.5), constrained_layout=True)
    axes = fig.subplots(1, 2, sharey=True)
    for ax, column, label in (
        (axes[0], "permutation_p", "normalised GPS (shape)"),
        (axes[1], "raw_permutation_p", "unnormalised GPS (size and shape)"),
    ):
        for bone in bones:
            named = False
            for side, style in (("right", "-"), ("left", "--")):
                pts = [(r["coordinates"], r.get(column)) for r in rows if r["bone"] == bone and r["side"] == side]
                pts = [(k, p) for k, p in pts if present(p)]
                if pts:
                    ax.semilogy(*zip(*pts), style, color=colours[bone], lw=1.2, label=None if named else bone)
                    named = True
        ax.axhline(alpha, color="black", lw=0.8, ls=":")
        ax.set_xlabel("leading GPS coordinates tested")
        ax.set_title(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("permutation p")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7, ncol=2, title="bone", title_fontsize=7)
    styles = [Line2D([], [], color="0.3", ls=ls, lw=1.2) for ls in ("-", "--", ":")]
    axes[1].legend(styles, ["right", "left", f"p = {alpha:g}"], fontsize=7, title="line", title_fontsize=7)
    return _finish(fig, path, new)


def plot_cohort_sheet(cells, path=None, *, ax=None):
    """The cohort at a glance: a small shaded view of every mesh, a row per bone and side, a column per subject.

    A mesh that failed is a red cell with its reason. Each mesh is seen along its smallest principal
    axis and scaled to its cell; all cells are one drawing on one Axes (hundreds of Axes would take
    most of a study's time to lay out).

    Parameters
    ----------
    cells : sequence of (bone, side, subject, mesh or None, reason)
        Per cohort row; ``mesh`` a :class:`~carpalspec.mesh.Mesh` (a few thousand triangles draw
        fast; see :func:`carpalspec.study.figures.cohort_sheet_cells`).
    path : str or Path, optional
        Also write the figure there (PNG, PDF or SVG by the suffix, 300 dpi, atomically).
    ax : matplotlib.axes.Axes, optional
        Draw on it; else on a new Figure made outside pyplot.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import textwrap

    from matplotlib.patches import Rectangle
    from matplotlib.tri import Triangulation

    rows = list(dict.fromkeys((c[0], c[1]) for c in cells))
    subjects = sorted({c[2] for c in cells})
    fig, ax, new = _axes(ax, figsize=(0.7 * len(subjects) + 1.4, 0.7 * len(rows) + 0.6), dpi=100)
    points, shades = [], []
    for bone, side, subject, mesh, reason in cells:
        x0, y0 = subjects.index(subject), -rows.index((bone, side))
        if mesh is None:
            ax.add_patch(Rectangle((x0 - 0.45, y0 - 0.45), 0.9, 0.9, color="#f8d7da"))
            ax.text(
                x0,
                y0,
                "failed\n" + textwrap.fill(reason[:60], 16),
                ha="center",
                va="center",
                fontsize=3.5,
                color="#b00020",
            )
            continue
        x, y, shade, order = _projection(mesh)
        scale = 0.9 / max(np.ptp(x), np.ptp(y), 1e-300)
        corners = np.asarray(mesh.faces)[order]  # back to front
        points.append(np.stack([x0 + x[corners] * scale, y0 + y[corners] * scale], axis=-1).reshape(-1, 2))
        shades.append(np.repeat(shade[order], 3))
    if points:
        # Each face its own three corners, all of its shade: Gouraud triangles that look flat. Agg draws
        # them in one call, in order (the painter's), where a face-coloured tripcolor makes a Path per
        # face (the main job's 540k faces: 2.4 s to build, 2.3 s to draw; now 0.7 s in all).
        P = np.vstack(points)
        corner_triangles = Triangulation(P[:, 0], P[:, 1], np.arange(len(P)).reshape(-1, 3))
        ax.tripcolor(corner_triangles, np.concatenate(shades), shading="gouraud", cmap="bone", vmin=0, vmax=1)
    ax.set_xticks(range(len(subjects)), [str(s) for s in subjects], fontsize=6, rotation=90)
    ax.xaxis.set_ticks_position("top")
    ax.set_yticks([-r for r in range(len(rows))], [f"{b} {s}" for b, s in rows], fontsize=6)
    ax.set_xlim(-0.6, len(subjects) - 0.4)
    ax.set_ylim(-len(rows) + 0.4, 0.6)
    ax.set_aspect("equal")
    ax.tick_params(length=0)
    for spine in ax.spines.values():
        spine.set_visible(False)
    return _finish(fig, path, new, tight=True)


def _projection(mesh):
    """Vertices on the two leading principal axes, a Lambert shade per face for light along the
    view (the smallest axis), and the faces in back-to-front order (a painter's algorithm)."""
    V, F = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces)
    centred = V - V.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    P = centred @ axes.T
    a, b, c = P[F[:, 0]], P[F[:, 1]], P[F[:, 2]]
    normal = np.cross(b - a, c - a)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    shade = 0.15 + 0.85 * np.abs(normal[:, 2])
    order = np.argsort(a[:, 2] + b[:, 2] + c[:, 2])  # far (low z) first, near last
    return P[:, 0], P[:, 1], shade, order
