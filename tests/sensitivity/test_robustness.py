"""Tessellation sensitivity study."""

import csv

import numpy as np
import pytest

from carpalspec import laplace_beltrami, load_mesh, save_signatures
from carpalspec.cli import main
from carpalspec.io import save_mesh
from carpalspec.phantoms import bone_phantom, icosphere
from carpalspec.sensitivity.tessellation import (
    jitter,
    leading_within,
    noise_to_population,
    population_spread,
    robustness_study,
    simplify,
)
from carpalspec.spectral.gps import gps_signature
from carpalspec.spectral.surface import spectrum

COTAN = {"cotan, consistent mass": {"stiffness": "cotan", "mass": "full"}}


def assert_error_grows(rows):
    errors = [r.nmse for r in sorted(rows, key=lambda r: r.reduction)]
    assert errors[0] == 0.0  # the full-resolution mesh against itself
    # Every level errs more than the previous one. Measured growth is 3-16x
    # per level, so a drop would be a real inversion, not noise.
    assert all(b > a for a, b in zip(errors[1:], errors[2:])), errors


def test_error_grows_with_reduction_on_a_sphere():
    rows, failures = robustness_study(icosphere(5), 30, variants=COTAN)
    assert not failures
    assert_error_grows(rows)
    # Measured: 1.1e-6 at 50% ... 2.6e-3 at 99% (104 vertices).
    by = {r.reduction: r for r in rows}
    assert by[0.5].nmse < 1e-5 and 1e-4 < by[0.99].nmse < 1e-1


def test_error_grows_on_a_refined_real_bone(shared_meshes):
    import igl

    from carpalspec import Mesh

    bone = load_mesh(shared_meshes / "scaphoid.stl")
    V, F = igl.loop(bone.vertices, bone.faces, 1)  # 7.3k vertices
    rows, _ = robustness_study(Mesh(V, F, "scaphoid-loop"), 30, reductions=(0.5, 0.8, 0.9, 0.95))
    for variant in {r.variant for r in rows}:
        assert_error_grows([r for r in rows if r.variant == variant])
    # The area shrinks a little as decimation cuts corners: < 2% at 95%.
    assert all(abs(r.area_change) < 0.02 for r in rows)


def test_intrinsic_delaunay_removes_negative_weights_of_a_decimated_mesh():
    coarse = simplify(bone_phantom(0, level=5), 0.9)  # decimation leaves obtuse triangles

    def positive_offdiagonal(stiffness):
        L = laplace_beltrami(coarse.vertices, coarse.faces, stiffness=stiffness).stiffness.tocoo()
        off = L.row != L.col
        return int(np.sum(L.data[off] > 1e-12 * np.abs(L.data).max()))

    assert positive_offdiagonal("cotan") > 100  # measured 582 negative cotan weights
    assert positive_offdiagonal("intrinsic_delaunay") == 0


def test_deterministic_for_a_seed(phantom):
    a = robustness_study(phantom, 10, reductions=(0.5,), variants=COTAN, jitter_fraction=0.1, seed=3)[0]
    b = robustness_study(phantom, 10, reductions=(0.5,), variants=COTAN, jitter_fraction=0.1, seed=3)[0]
    c = robustness_study(phantom, 10, reductions=(0.5,), variants=COTAN, jitter_fraction=0.1, seed=4)[0]
    assert [r.as_row() for r in a] == [r.as_row() for r in b]
    assert a[1].nmse != c[1].nmse


def test_jitter_size(phantom):
    from carpalspec.sensitivity.tessellation import mean_edge_length

    moved = jitter(phantom, 0.2, seed=0)
    rms = np.sqrt(np.mean(np.sum((moved.vertices - phantom.vertices) ** 2, axis=1)))
    # RMS displacement = 0.2 mean edge lengths, up to sampling error (~1% at 2.5k vertices).
    assert rms == pytest.approx(0.2 * mean_edge_length(phantom), rel=0.05)


def test_too_few_vertices_is_a_reported_failure(phantom):
    rows, failures = robustness_study(phantom, 30, reductions=(0.995,), variants=COTAN)
    assert [r.reduction for r in rows] == [0.0]
    assert failures and "k must be" in failures[0][2]


def test_noise_to_population():
    population = [gps_signature(spectrum(bone_phantom(s), 20, vectors=False)) for s in range(5)]
    spread = population_spread(population)
    rows, _ = robustness_study(bone_phantom(7, level=5), 20, reductions=(0.5, 0.9, 0.99), variants=COTAN)
    ratios = noise_to_population(rows, spread)
    reliable = [r["reliable_leading"] for r in sorted(ratios, key=lambda r: r["reduction"])]
    assert reliable[0] == 20  # the full mesh against itself
    assert reliable == sorted(reliable, reverse=True), reliable  # fewer as the mesh coarsens
    with pytest.raises(ValueError, match="at least 3"):
        population_spread(population[:2])


def test_leading_within():
    assert leading_within([1e-4, 2e-4, 5e-3, 1e-4], 1e-3) == 2
    assert leading_within([1e-4], 1e-3) == 1
    assert leading_within([], 1e-3) == 0


def test_robustness_command(tmp_path):
    save_mesh(tmp_path / "bone.stl", bone_phantom(1))
    cohort = tmp_path / "cohort.csv"
    save_signatures(cohort, [gps_signature(spectrum(bone_phantom(s), 10, vectors=False)) for s in range(4)])
    code = main(
        [
            "robustness",
            str(tmp_path / "bone.stl"),
            "-k",
            "10",
            "--reductions",
            "0.5,0.9",
            "--cohort",
            str(cohort),
            "-o",
            str(tmp_path / "out"),
            "-q",
        ]
    )
    assert code == 0
    with open(tmp_path / "out" / "robustness.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 3  # three variants x (full, 0.5, 0.9)
    assert (tmp_path / "out" / "bone_robustness.png").stat().st_size > 10_000
    assert (tmp_path / "out" / "noise_to_population.csv").is_file()


def test_every_plot_draws_on_the_axes_it_is_given(tmp_path):
    """Each plot_* draws on a given Axes / Figure and returns that Figure; it writes a file
    only when given a path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from carpalspec.viz import plot_embedding, plot_min_coordinates, plot_reconstruction_curves, plot_robustness

    curves = {"a": np.geomspace(1, 1e-3, 20), "b": np.geomspace(1, 1e-1, 20)}
    fig, ax = plt.subplots()
    assert plot_reconstruction_curves(curves, ax=ax) is fig and len(ax.get_lines()) == 3  # 2 curves, 1 level
    table1 = pd.DataFrame(
        {
            "bone": ["lunate", "lunate"],
            "side": ["right", "left"],
            "min_coordinates": [3, pd.NA],
            "permutation_p": [0.01, 0.2],
            "raw_min_coordinates": [pd.NA, pd.NA],
            "raw_permutation_p": [float("nan"), 0.3],
        }
    )
    for draw in (
        lambda f: plot_min_coordinates(table1, max_k=30, fig=f),
        lambda f: plot_embedding(
            {"lunate": (np.random.default_rng(0).normal(size=(4, 2)), ["f", "f", "m", "m"], ["right"] * 4, (0.6, 0.3))},
            fig=f,
        ),
        lambda f: plot_robustness(robustness_study(bone_phantom(0, level=2), 5, reductions=(0.5,))[0], fig=f),
    ):
        fig = plt.figure()
        assert draw(fig) is fig and fig.axes
    assert not list(tmp_path.iterdir())  # no path, no file
    fig = plot_reconstruction_curves(curves, tmp_path / "c.png")
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and len(fig.axes[0].get_lines()) == 3


def test_the_study_figures_draw_what_their_tables_hold(tmp_path):
    """Effect-size heat map, spectra against Weyl's law, atlas scores, distance matrices: each
    on the Axes / Figure given, from the study's own tables."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from carpalspec.study.analysis import atlas_tables, effect_sizes
    from carpalspec.viz import plot_atlas_scores, plot_distance_matrices, plot_effect_sizes, plot_weyl

    rows = []
    for i in range(8):
        spec = spectrum(bone_phantom(i, level=2), 6, vectors=False)
        row = {
            "subject": f"S{i}",
            "group": "ab"[i % 2],
            "side": "right",
            "bone": "lunate",
            **{k: v for k, v in gps_signature_row(spec).items()},
        }
        rows.append(row)
    fig, ax = plt.subplots()
    assert plot_weyl(rows, ax=ax) is fig and len(ax.get_lines()) == 8 + 1  # a line per mesh, and Weyl's
    np.testing.assert_array_equal(ax.get_lines()[-1].get_ydata(), 4 * np.pi * np.arange(1, 7))  # drawn as given
    effects = effect_sizes(rows)
    fig, ax = plt.subplots()
    plot_effect_sizes(effects, ax=ax)
    np.testing.assert_array_equal(ax.images[0].get_array()[0], effects["hedges_g"].to_numpy())
    atlas, distances, matrices = atlas_tables(rows)
    fig, ax = plt.subplots()
    plot_atlas_scores(distances, ax=ax)
    np.testing.assert_array_equal(np.sort(ax.collections[0].get_offsets()[:, 1]), np.sort(distances["robust_z"]))
    fig = plt.figure()
    assert plot_distance_matrices(matrices, fig=fig) is fig
    np.testing.assert_array_equal(fig.axes[0].images[0].get_array(), matrices[("lunate", "right")][1])


def gps_signature_row(spec):
    from carpalspec.spectral.signature_files import signature_row

    return signature_row(gps_signature(spec))


def test_cohort_sheet_draws_every_mesh_and_marks_failures():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from carpalspec.viz import plot_cohort_sheet

    a, b = bone_phantom(0, level=2), bone_phantom(1, level=2)
    cells = [
        ("lunate", "right", "S1", a, ""),
        ("lunate", "right", "S2", b, ""),
        ("lunate", "left", "S1", None, "ASCII STL without its closing 'endsolid' line: truncated?"),
    ]
    fig, ax = plt.subplots()
    assert plot_cohort_sheet(cells, ax=ax) is fig
    (mesh,) = ax.collections  # one drawing of every triangle, each face its own three corners
    assert len(mesh.get_array()) == 3 * (a.n_faces + b.n_faces)
    assert len(ax.patches) == 1 and any(t.get_text().startswith("failed\nASCII STL") for t in ax.texts)
    assert [t.get_text() for t in ax.get_yticklabels()] == ["lunate right", "lunate left"]
