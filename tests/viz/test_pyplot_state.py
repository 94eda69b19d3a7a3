"""carpalspec's figures leave matplotlib's global state alone: no backend chosen, no figure
registered with pyplot, the user's current figure still current (in a notebook, one plot call
used to turn inline figures off for the rest of the session)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np

import carpalspec

PACKAGE = Path(carpalspec.__file__).parent


def test_no_module_imports_pyplot_or_chooses_a_backend():
    """The class at its root: a figure made outside pyplot cannot change pyplot's state."""
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [f"{node.module}.{a.name}" for a in node.names]
                if isinstance(node, ast.ImportFrom) and node.module
                else []
            )
            found += [f"{path.name}: import {n}" for n in names if n.startswith("matplotlib.pyplot")]
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "use":
                if isinstance(node.func.value, ast.Name) and node.func.value.id == "matplotlib":
                    found.append(f"{path.name}: matplotlib.use")
    assert not found, found


SCRIPT = """
import sys
import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from carpalspec.viz import plot_embedding, plot_min_coordinates, plot_reconstruction_curves

mine = plt.figure()
plt.plot([0, 1], [0, 1])
table1 = pd.DataFrame({"bone": ["lunate"], "side": ["right"], "min_coordinates": [3], "permutation_p": [0.01],
                       "raw_min_coordinates": [pd.NA], "raw_permutation_p": [0.3]})
figures = [
    plot_reconstruction_curves({"a": np.geomspace(1, 1e-3, 20)}),
    plot_reconstruction_curves({"a": np.geomspace(1, 1e-3, 20)}, sys.argv[1]),
    plot_min_coordinates(table1, max_k=30),
    plot_embedding({"lunate": (np.arange(8.0).reshape(4, 2), list("ffmm"), ["right"] * 4, (0.6, 0.3))}),
]
plt.plot([0, 1], [1, 0])  # the user's next call
print(matplotlib.get_backend(), plt.get_fignums(), plt.gcf() is mine, len(mine.axes[0].get_lines()),
      all(f.axes and f is not mine for f in figures))
"""


def test_plots_leave_pyplot_as_the_user_had_it(tmp_path):
    """In a fresh interpreter on a backend of the user's (svg), with a figure of the user's current:
    after carpalspec's plots (new figures, with and without a file) the backend is the user's,
    pyplot holds only the user's figure, and the user's next ``plt.plot`` draws into it."""
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(tmp_path / "c.png")],
        capture_output=True,
        text=True,
        env={"MPLBACKEND": "svg", "PATH": "", "HOME": str(tmp_path)},
        check=True,
    )
    assert out.stdout.split() == ["svg", "[1]", "True", "2", "True"], out.stdout + out.stderr
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plots_take_what_read_study_returns(tmp_path):
    """Every study figure drawn again from ``read_study``'s tables as they are, with defaults for
    what the tables hold (Figure 4 without ``max_k``, the embedding from the GPS table, the
    distance matrices as DataFrames): each returns a Figure with as many panels as the study's,
    and the embedding's points are the study's (the same PCA on the same coordinates)."""
    from carpalspec import read_study
    from carpalspec.cli import main
    from carpalspec.stats.atlas import bone_embeddings
    from carpalspec.viz import plots

    argv = ["study", "--subjects", "3", "--bones", "lunate", "--permutations", "19", "--no-figures"]
    assert main([*argv, "--classifier-permutations", "2", "-q", "-o", str(tmp_path / "s")]) == 0
    study = read_study(tmp_path / "s")
    drawn = {
        "figure4": plots.plot_min_coordinates(study.table1),
        "p_curves": plots.plot_p_curves(study.p_curves),
        "effect_sizes": plots.plot_effect_sizes(study.effect_sizes),
        "weyl": plots.plot_weyl(study.gps),
        "atlas_scores": plots.plot_atlas_scores(study.atlas_distances),
        "distance_matrices": plots.plot_distance_matrices(study.distance_matrices),
        "embedding": plots.plot_embedding(study.gps),
    }
    assert all(fig.axes for fig in drawn.values())
    assert sum(len(ax.images) for ax in drawn["distance_matrices"].axes) == len(study.distance_matrices)  # 2 cells
    maps = bone_embeddings(study.gps, 17)
    for ax, bone in zip(drawn["embedding"].axes, maps):
        points = np.vstack([c.get_offsets() for c in ax.collections])
        # the same PCA of the same numbers, drawn: rounding only
        np.testing.assert_allclose(np.sort(points, axis=0), np.sort(maps[bone][0], axis=0), rtol=1e-12)


def texts_under_the_mark(fig) -> list[str]:
    """The texts of a figure (tick labels, axis labels, titles, legends) that its synthetic mark's box
    overlaps, as drawn."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.text import Text

    from carpalspec.viz.figure import SYNTHETIC_MARK

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
    marks = [t.get_window_extent(renderer) for t in texts if t.get_text() == SYNTHETIC_MARK]
    return [t.get_text() for t in texts if t.get_text() != SYNTHETIC_MARK
            for box in marks if box.overlaps(t.get_window_extent(renderer))]  # fmt: skip


def test_synthetic_figures_say_so_on_themselves(tmp_path, monkeypatch):
    """A PNG travels without its report: every figure of a study of the built-in phantoms carries
    the synthetic mark, in a strip of its own that covers none of the figure's texts, and the p-curves
    say which line is which side; a study of a manifest's meshes (the same phantoms, not listed as
    synthetic) carries no mark."""
    import pandas as pd

    from carpalspec import load_mesh, save_mesh
    from carpalspec.cli import main
    from carpalspec.phantoms import write_phantom_cohort
    from carpalspec.viz import figure

    saved = {}
    real = figure.save_figure

    def recording(fig, path, **options):
        dpi = real(fig, path, **options)  # which marks a figure of synthetic data, whatever drew it
        saved[Path(path).name] = [t.get_text() for t in fig.texts]
        saved[f"{Path(path).name} covered"] = texts_under_the_mark(fig)
        if Path(path).name == "p_curves.png":
            saved["p_curves legends"] = [
                t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()
            ]
        return dpi

    monkeypatch.setattr(figure, "save_figure", recording)
    # --jobs 1: the figures drawn in this process, where save_figure is recorded (not on workers)
    argv = ["--subjects", "3", "--bones", "lunate", "--permutations", "19", "--classifier-permutations", "2", "-q"]
    argv += ["--jobs", "1"]
    assert main(["study", *argv, "-o", str(tmp_path / "phantoms")]) == 0
    pngs = sorted(p.name for p in (tmp_path / "phantoms").glob("*.png"))
    assert pngs and sorted(k for k in saved if k.endswith(".png")) == pngs
    assert all(figure.SYNTHETIC_MARK in saved[name] for name in pngs)
    assert {name: saved[f"{name} covered"] for name in pngs} == dict.fromkeys(pngs, [])  # the mark covers no text
    assert {"right", "left", "p = 0.05"} <= set(saved["p_curves legends"])
    saved.clear()
    manifest = write_phantom_cohort(tmp_path / "meshes", n_per_group=3, bones=("lunate",), level=2)
    table = pd.read_csv(manifest)
    table.drop(columns="synthetic").to_csv(manifest, index=False)
    for name in table["path"]:  # the same shapes saved as a user's own meshes: no mark in the files either
        path = tmp_path / "meshes" / name
        save_mesh(path, load_mesh(path))
    assert main(["study", "--manifest", str(manifest), *argv[4:], "-o", str(tmp_path / "manifest")]) == 0
    assert saved and not any(figure.SYNTHETIC_MARK in texts for name, texts in saved.items() if name.endswith(".png"))
    # and the phantoms' own files keep the mark whatever table lists them
    saved.clear()
    phantoms = write_phantom_cohort(tmp_path / "again", n_per_group=3, bones=("lunate",), level=2)
    pd.read_csv(phantoms).drop(columns="synthetic").to_csv(phantoms, index=False)
    assert main(["study", "--manifest", str(phantoms), *argv[4:], "-o", str(tmp_path / "laundered")]) == 0
    assert all(figure.SYNTHETIC_MARK in saved[name] for name in saved if name.endswith(".png"))


def test_figure_4s_axis_ends_above_its_highest_bar_whatever_was_searched():
    """Bars of 1-3 coordinates on an axis to max_k = 30 were slivers: the axis ends one above the
    highest bar, with whole-number ticks, and an unreached cell says ">30" in its own mark."""
    import pandas as pd

    from carpalspec.viz import plot_min_coordinates

    table1 = pd.DataFrame({"bone": ["lunate", "scaphoid"], "side": ["right", "right"], "min_coordinates": [3, pd.NA],
                           "permutation_p": [0.01, 0.2], "raw_min_coordinates": [1, 2],
                           "raw_permutation_p": [0.01, 0.02]})  # fmt: skip
    fig = plot_min_coordinates(table1, max_k=30)
    fig.draw_without_rendering()
    for ax in fig.axes:
        assert ax.get_ylim() == (0, 4)
        assert all(float(t).is_integer() for t in ax.get_yticks())
    assert ">30" in [t.get_text() for t in fig.axes[0].texts]
