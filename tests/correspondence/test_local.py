"""Where on the bone: Procrustes, TFCE, the per-vertex tests against brute force and scipy, their
null calibration, matched modes, and the planted bump found by ``study --local``."""

import csv
import itertools
import json

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats as sps

import carpalspec.correspondence.local as local
from carpalspec.cli import main
from carpalspec.correspondence.dense import correspond, functional_map, unit_area_basis
from carpalspec.correspondence.modes import match_modes, matched_gps
from carpalspec.mesh import undirected_edges, vertex_areas
from carpalspec.phantoms import icosphere, local_bump


def random_rotation(rng):
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    return R * np.sign(np.linalg.det(R))


def test_procrustes_undoes_similarities():
    """Copies of one shape under random similarities superimpose exactly (1e-9 of its size) and
    the mean is the shape at the copies' mean size; without scale the sizes stay."""
    rng = np.random.default_rng(1)
    X = np.array(icosphere(2).vertices) * [3.0, 2.0, 1.0]
    X = X - X.mean(axis=0)
    scales = np.exp(0.2 * rng.standard_normal(5))
    copies = np.array([s * X @ random_rotation(rng).T + rng.standard_normal(3) for s in scales])
    shape = local.procrustes(copies)
    size = np.sqrt(np.sum(X**2)) * scales.mean()
    # Exact copies superimpose in one step, so only rounding remains (1e-9 of the size).
    assert np.sqrt(np.sum(shape.mean**2)) == pytest.approx(size, rel=1e-9)
    np.testing.assert_allclose(shape.aligned, np.broadcast_to(shape.mean, shape.aligned.shape), atol=1e-9 * size)
    _, R, _ = local._similarity(X, shape.mean)
    np.testing.assert_allclose(shape.mean, X @ R.T * size / np.sqrt(np.sum(X**2)), atol=1e-9 * size)
    sized = local.procrustes(copies, scale=False)
    np.testing.assert_allclose(
        np.sqrt(np.sum(sized.aligned**2, axis=(1, 2))), np.sqrt(np.sum(X**2)) * scales, rtol=1e-9
    )


def test_a_local_bump_does_not_move_the_rest():
    """The resistant superimposition: one copy with a bump (20% of the radius on 5% of the
    vertices) is fitted on the rest, so away from the bump it lies on the mean to 2% of the
    bump's height (a least-squares fit would shift the whole copy towards the bump)."""
    X = np.array(icosphere(3).vertices)
    profile = local_bump("scaphoid", X)
    bumped = X * (1 + 0.2 * profile)[:, None]
    moved = local._resistant_fit(bumped, X, scale=True)
    far = profile < 0.01
    assert np.abs(moved - X)[far].max() < 0.02 * 0.2
    s, R, t = local._similarity(bumped, X)
    assert np.abs(s * bumped @ R.T + t - X)[far].max() > 0.1 * 0.2  # what plain least squares does


def brute_tfce(values, edges, areas, dh):
    """TFCE by its definition, one threshold and one vertex's region at a time."""
    n = len(values)
    out = np.zeros(n)
    for sign in (1, -1):
        v = sign * values
        h = dh
        while h <= v.max() * (1 + 1e-12):
            above = v >= h
            keep = above[edges[:, 0]] & above[edges[:, 1]]
            graph = sp.coo_matrix((np.ones(keep.sum()), (edges[keep, 0], edges[keep, 1])), shape=(n, n))
            _, label = sp.csgraph.connected_components(graph, directed=False)
            for i in np.flatnonzero(above):
                out[i] += sign * areas[label == label[i]][above[label == label[i]]].sum() * h**2 * dh
            h += dh
    return out


def test_tfce_equals_its_definition():
    mesh = icosphere(2)
    V, F = np.array(mesh.vertices), np.array(mesh.faces)
    edges, areas = undirected_edges(F).edges, vertex_areas(V, F)
    rng = np.random.default_rng(2)
    maps = np.array([np.sin(3 * V[:, 0]) + V[:, 1] + 0.3 * rng.standard_normal(len(V)) for _ in range(3)])
    dh = np.abs(maps).max() / 10
    batch = local.tfce(maps, edges, areas, dh=dh)
    assert np.any(batch > 0) and np.any(batch < 0)
    for row, got in zip(maps, batch):
        # The same sums in another order: rounding only.
        np.testing.assert_allclose(got, brute_tfce(row, edges, areas, dh), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(local.tfce(row, edges, areas, dh=dh), got, rtol=1e-12)


def test_welch_t_and_hotelling_against_scipy_and_the_definition(monkeypatch):
    rng = np.random.default_rng(3)
    D, A = rng.standard_normal((11, 40)), rng.standard_normal((11, 40, 3))
    code = np.array([0] * 5 + [1] * 6)
    monkeypatch.setattr(local, "SE_FLOOR_QUANTILE", 0.0)
    expected = sps.ttest_ind(D[code == 1], D[code == 0], equal_var=False).statistic
    # Variances from sums of squares here, from centred data in scipy: 1e-10 covers the cancellation.
    np.testing.assert_allclose(local.welch_t(D, code)[0], expected, rtol=1e-10)
    for v in (0, 17, 39):
        x, y = A[code == 1, v], A[code == 0, v]
        d = x.mean(axis=0) - y.mean(axis=0)
        S = ((len(x) - 1) * np.cov(x.T) + (len(y) - 1) * np.cov(y.T)) / (len(x) + len(y) - 2)
        assert local.hotelling_vertices(A, code)[0, v] == pytest.approx(
            len(x) * len(y) / (len(x) + len(y)) * d @ np.linalg.solve(S, d), rel=1e-9
        )  # sums of squares vs centred


def test_family_wise_p_values_against_brute_force():
    """4 + 4 subjects: all 70 relabellings; each vertex's p_fwe is the share of relabellings whose
    largest |t| over the vertices reaches the vertex's |t|."""
    mesh = icosphere(1)
    V, F = np.array(mesh.vertices), np.array(mesh.faces)
    rng = np.random.default_rng(4)
    code = np.array([0, 1, 0, 1, 1, 0, 0, 1])
    D = rng.standard_normal((8, len(V))) + 0.8 * code[:, None] * (V[:, 0] > 0.5)
    A = rng.standard_normal((8, len(V), 3))
    result = local.vertex_tests(D, A, code, F, vertex_areas(V, F), n_permutations=1000)
    assert result.exact and result.relabellings == 70
    order = np.argsort(code, kind="stable")
    maxima = []
    for first in itertools.combinations(range(8), 4):
        c = np.ones(8, int)
        c[list(first)] = 0
        maxima.append(np.abs(local.welch_t(D[order], c)[0]).max())
    expected = np.mean(np.array(maxima)[None, :] >= np.abs(result.t)[:, None] * (1 - 1e-12), axis=1)
    np.testing.assert_allclose(result.p_fwe, expected, rtol=1e-12)  # counts over 70: exact fractions


def test_vertex_tests_are_calibrated_on_null_phantom_cohorts():
    """A null pool of 50 + 50 phantom hamates (no group effect; 162-vertex spheres) put on one
    template as study --local does (the subject nearest the mean, Procrustes, mapped again from the
    mean); 400 seeded replicates draw 5 + 5 of them, 99 random relabellings each (p <= 0.05 then has
    size 5%). Measured family-wise rejection: 5.5% (max t), 6.0% (TFCE), 5.25% (Hotelling), each
    asserted in [3%, 7%] (the issue's band; 1.8 SD of 400 draws)."""
    from carpalspec.mesh import Mesh
    from carpalspec.phantoms import phantom_bone, phantom_subjects

    meshes = [phantom_bone("hamate", s, shape_effect=0.0, level=2) for s in phantom_subjects(50, size_effect=0.0)]
    flat = np.array([m.vertices.ravel() for m in meshes])
    first = int(np.argmin(np.linalg.norm(flat - flat.mean(axis=0), axis=1)))
    cohort = local.on_template(meshes[first], meshes, prealign="none")
    shape = local.procrustes(cohort.positions)
    cohort = local.on_template(Mesh(shape.mean, cohort.faces, "mean"), meshes, prealign="none")
    shape = local.procrustes(cohort.positions)
    D, A = local.normal_displacement(shape, cohort.faces), shape.aligned - shape.mean
    areas = local.vertex_areas(shape.mean, cohort.faces)
    rng = np.random.default_rng(0)
    code = np.repeat([0, 1], 5)
    rejected = np.zeros(3)
    for r in range(400):
        pick = rng.choice(100, 10, replace=False)
        result = local.vertex_tests(D[pick], A[pick], code, cohort.faces, areas, n_permutations=99, seed=r)
        rejected += [p.min() <= 0.05 for p in (result.p_fwe, result.p_tfce, result.p_hotelling)]
    assert np.all((0.03 <= rejected / 400) & (rejected / 400 <= 0.07)), rejected / 400


def test_matched_modes_recover_a_permutation():
    rng = np.random.default_rng(5)
    order = np.array([1, 0, 2, 4, 3])
    C = np.zeros((6, 6))
    C[0, 0] = 1
    C[np.arange(1, 6), order + 1] = rng.choice([-1, 1], 5) * 0.9
    C[1:, 1:] += 0.05 * rng.standard_normal((5, 5))
    match = match_modes(C)
    np.testing.assert_array_equal(match.match, order + 1)
    assert match.swapped == 4 and match.weight.min() > 0.8
    values = np.arange(1.0, 6.0)
    np.testing.assert_allclose(matched_gps(values, 2.0, match), 1 / np.sqrt(values[order] * 2.0))


def test_a_bone_matches_its_own_modes(phantom):
    basis = unit_area_basis(phantom, 10, mass="full")
    match = match_modes(functional_map(correspond(phantom, phantom), basis, basis))
    assert match.swapped == 0 and match.weight.min() > 0.999


@pytest.fixture(scope="module")
def planted(tmp_path_factory):
    """``study --local`` of 10 + 10 phantom hamates whose second group has its first bump 20% of
    the radius higher, and no other shape difference."""
    out = tmp_path_factory.mktemp("planted")
    argv = [
        "study",
        "--subjects",
        "10",
        "--bones",
        "hamate",
        "--shape-effect",
        "0",
        "--local-effect",
        "0.2",
        "--local",
        "--coordinates",
        "5",
        "--permutations",
        "99",
        "--classifier-permutations",
        "2",
        "--local-permutations",
        "200",
        "--continuous",
        "age",
        "-q",
        "-o",
        str(out),
    ]
    assert main(argv) == 0
    return out


def test_study_local_finds_the_planted_bump(planted):
    """Truth: the template's vertices are the phantom sphere's, where the bump's profile exceeds
    1/2. Measured Dice of the TFCE region 0.78 (right) and 0.79 (left), of max-t 0.80 and 0.82, and no significant
    vertex where
    the bump is below a tenth of its height; asserted Dice >= 0.5."""
    import pyvista as pv

    U = np.array(icosphere(4).vertices)
    profile = local_bump("hamate", U)
    truth = profile > 0.5
    for side in ("right", "left"):
        maps = pv.read(planted / "local" / f"hamate_{side}.vtp")
        significant = maps.point_data["p_tfce"] < 0.05
        dice = 2 * np.sum(significant & truth) / (significant.sum() + truth.sum())
        assert dice >= 0.5, (side, dice)
        assert not np.any(significant & (profile < 0.1)), side
        assert maps.point_data["t"][truth].mean() > 2  # the second group's bone is higher there
        assert np.all(maps.point_data["beyond_resolution"][truth & significant] == 1)
    with open(planted / "local" / "regions.csv", newline="") as f:
        regions = list(csv.DictReader(f))
    assert {r["side"] for r in regions} == {"right", "left"}
    assert {r["method"] for r in regions} == {"tfce", "max-t"}  # both tests' regions, each numbered from 1
    assert {r["region"] for r in regions if r["method"] == "max-t" and r["side"] == "right"} >= {"1"}
    assert all(float(r["area"]) > 0 for r in regions)
    for name in (
        "mean_shapes.csv",
        "subjects.csv",
        "gps_matched.csv",
        "table1_matched.csv",
        "hamate_right.png",
        "hamate_right_difference.png",
        "hamate_right_modes.png",
        "hamate_right_mean.ply",
        "hamate_right_female.ply",
        "hamate_right_male.ply",
    ):
        assert (planted / "local" / name).stat().st_size > 0, name
    report = (planted / "report.md").read_text()
    assert "## Where on the bone" in report and "as copies of one bone do" not in report  # subjects vary by 5%
    from carpalspec.study.analysis import StudyOptions

    default = StudyOptions().local_test
    assert f"the conclusion rests on {'TFCE' if default == 'tfce' else 'the maximum |t| (max-t)'}" in report
    with open(planted / "local" / "mean_shapes.csv", newline="") as f:
        for shape in csv.DictReader(f):
            assert float(shape["subject_sd"]) > float(shape["pipeline_resolution"]) > 0
            assert shape["local_test"] == default
            by = {"tfce": "significant_area_tfce", "max-t": "significant_area_max_t"}
            assert shape["significant_area"] == shape[by[default]] and float(shape["significant_area_max_t"]) > 0


def small_cohort(folder, drop=lambda row: False):
    """2 + 2 phantom lunates (42-vertex spheres would be too coarse: 162 vertices), both sides."""
    from carpalspec.phantoms import write_phantom_cohort

    manifest = write_phantom_cohort(
        folder, n_per_group=2, bones=("lunate",), level=2, shape_effect=0.0, local_effect=0.2
    )
    with open(manifest, newline="") as f:
        rows = [r for r in csv.DictReader(f) if not drop(r)]
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    return manifest


ARGV = [
    "--local",
    "--coordinates",
    "3",
    "--permutations",
    "19",
    "--classifier-permutations",
    "2",
    "-k",
    "10",
    "--local-permutations",
    "19",
    "-q",
]


def test_a_cell_that_cannot_be_mapped_is_said_and_the_others_kept(tmp_path):
    manifest = small_cohort(tmp_path / "c", drop=lambda r: r["side"] == "right" and r["subject"] == "S01")
    with open(manifest, newline="") as f:
        rows = [{**r, "grip": "30"} for r in csv.DictReader(f)]  # the same for everyone: nothing to map
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "out"
    argv = ["study", "--manifest", str(manifest), *ARGV, "--shape-modes", "0", "--continuous", "grip"]
    assert main([*argv, "-o", str(out)]) == 0
    with open(out / "local" / "failures.csv", newline="") as f:
        failures = list(csv.DictReader(f))
    assert [(r["bone"], r["side"]) for r in failures] == [("lunate", "right")]
    assert "needs two groups of >= 2 meshes, has [1, 2]" in failures[0]["reason"]
    assert (out / "local" / "lunate_left.vtp").exists() and not (out / "local" / "lunate_right.vtp").exists()
    # The mapped cell has its shape models (4 subjects: 2 = n - 2 numbers of modes); --shape-modes 0 draws none.
    with open(out / "local" / "model_quality.csv", newline="") as f:
        quality = list(csv.DictReader(f))
    assert {(r["side"], r["space"], r["n_modes"]) for r in quality} == {
        ("left", s, m) for s in ("shape", "form") for m in ("1", "2")
    }
    assert not list((out / "local").glob("lunate_*_mode*")) and (out / "local" / "model_quality.png").exists()
    with open(out / "local" / "covariate_maps.csv", newline="") as f:
        [skipped] = list(csv.DictReader(f))
    assert skipped["variable"] == "grip" and skipped["reason"] == "the same for every subject of the cell"
    assert "grip not mapped: the same for every subject of the cell" in (out / "report.md").read_text()
    report = (out / "report.md").read_text()
    assert "not mapped: lunate right: needs two groups" in report
    # A second run without --local removes nothing it should not, and an earlier run's maps are replaced.
    manifest = small_cohort(tmp_path / "d")
    assert main(["study", "--manifest", str(manifest), *ARGV, "-o", str(out)]) == 0
    assert (out / "local" / "lunate_right.vtp").exists()
    with open(out / "local" / "failures.csv", newline="") as f:
        assert list(csv.DictReader(f)) == []
    # A run without --local leaves no maps of an earlier run to be taken for its own (once: kept),
    # and nothing that is not a file of the study's (a hidden file, a subfolder).
    (out / "local" / ".mine").write_text("kept")
    (out / "local" / "notes").mkdir()
    assert main(["study", "--manifest", str(manifest), *ARGV[1:], "--no-figures", "-o", str(out)]) == 0
    assert sorted(p.name for p in (out / "local").iterdir()) == [".mine", "notes"]
    assert not any(f.startswith("local/") for f in json.loads((out / "study.json").read_text())["files"])


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--shape-modes", "2"], "--shape-modes draws the shape modes of --local"),
        (["--joint-space", "scaphoid:lunate"], "--joint-space maps the joint space through --local"),
        (["--local-test", "max-t"], "--local-test chooses the test of --local's maps"),
    ],
)
def test_local_options_without_local_are_refused_before_any_work(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exit_:
        main(["study", "--subjects", "2", "--bones", "lunate", *argv, "-o", str(out)])
    assert exit_.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_interrupted_local_run_keeps_the_finished_cells(tmp_path, monkeypatch):
    import carpalspec.study.local_files as localstudy
    from carpalspec.study.analysis import StudyOptions
    from carpalspec.study.cohort import cohort_from_manifest
    from carpalspec.study.run import run_study

    real, calls = localstudy.local_cell, []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(localstudy, "local_cell", interrupted)
    cohort = cohort_from_manifest(small_cohort(tmp_path / "c"))
    options = StudyOptions(
        n_coordinates=3,
        n_permutations=19,
        classifier_permutations=2,
        local=True,
        local_permutations=19,
        prealign="none",
    )
    with pytest.raises(KeyboardInterrupt):
        run_study(cohort, tmp_path / "out", options=options)
    with open(tmp_path / "out" / "local" / "mean_shapes.csv", newline="") as f:
        assert [(r["bone"], r["side"]) for r in csv.DictReader(f)] == [("lunate", "right")]
    assert (tmp_path / "out" / "local" / "lunate_right.vtp").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--local-permutations", "5"], "--local-permutations"),
        (["--prealign", "pca"], "invalid choice"),
        (["--local-test", "fdr"], "invalid choice"),
        (["--local-effect", "0.9"], "--local-effect"),
        (["--shape-modes", "11"], "--shape-modes"),
        (["--shape-modes", "-1"], "--shape-modes"),
        (["--joint-space", "scaphoid"], "not a pair of bones"),
        (["--joint-space", "scaphoid:scaphoid"], "two different bones"),
        (["--joint-space", "scaphoid:femur"], "femur"),
    ],
)
def test_refused_local_options(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) as info:
        main(["study", "--local", *argv, "-o", str(tmp_path / "out")])
    assert info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_real_bones_give_a_mean_bone(shared_meshes):
    """A "cohort" of 6 decimated, moved, rescaled copies of one real scaphoid (no truth of group
    differences, but a known mean): the mean bone found by the pre-alignment by principal axes,
    the correspondences and Procrustes lies on the first copy's surface to 0.5% of sqrt(area)
    (measured 0.027%), a cycle error is below 0.5% (measured 0.025%), and no vertex differs
    between 3 and 3 (all 20 relabellings)."""
    import igl
    from conftest import moved_copy

    from carpalspec.correspondence.dense import cycle_error
    from carpalspec.io import load_mesh
    from carpalspec.mesh import surface_area

    bone = load_mesh(shared_meshes / "arm_r_scaphoid.stl")
    rng = np.random.default_rng(8)
    copies = [
        moved_copy(bone, rng, reduction=r, scale=s)[0]
        for r, s in zip((0.2, 0.4, 0.5, 0.3, 0.6, 0.45), (1.0, 1.2, 0.8, 1.1, 0.9, 1.3))
    ]
    cohort = local.on_template(copies[0], copies)
    shape = local.procrustes(cohort.positions)
    s, R, t = local._similarity(shape.aligned[0], cohort.positions[0])  # back into the first copy's frame
    mean_in_copy = s * shape.mean @ R.T + t
    d = np.sqrt(igl.point_mesh_squared_distance(mean_in_copy, copies[0].vertices, copies[0].faces)[0])
    assert d.mean() / np.sqrt(surface_area(copies[0])) < 5e-3
    back = correspond(copies[3], copies[0])
    assert cycle_error(cohort.correspondences[3], back, copies[0].vertices, surface_area(copies[0])) < 5e-3
    D = local.normal_displacement(shape, cohort.faces)
    result = local.vertex_tests(
        D,
        shape.aligned - shape.mean,
        np.array([0, 1, 0, 1, 0, 1]),
        cohort.faces,
        local.vertex_areas(shape.mean, cohort.faces),
        n_permutations=100,
    )
    assert result.exact and result.p_fwe.min() > 0.05


def test_study_local_on_real_bone_copies(shared_meshes, tmp_path):
    """study --local from a manifest of real meshes: 3 + 3 decimated, moved, rescaled copies of the
    MyoSim lunate (scanner-like frames, so the default principal-axes pre-alignment): the mean
    bone, its maps and the tables are written, the correspondences are close (measured: mean
    0.030%, largest 0.057% of sqrt(area); cycle errors up to 0.093%; asserted < 0.5%), and nothing
    differs between the two "groups" of copies (all 20 relabellings)."""
    from conftest import moved_copy

    from carpalspec.io import load_mesh, save_mesh

    bone = load_mesh(shared_meshes / "arm_r_lunate.stl")
    rng = np.random.default_rng(9)
    rows = []
    for i, (reduction, scale) in enumerate(zip((0.2, 0.4, 0.5, 0.3, 0.6, 0.45), (1.0, 1.2, 0.8, 1.1, 0.9, 1.3))):
        path = tmp_path / f"copy{i}.ply"
        save_mesh(path, moved_copy(bone, rng, reduction=reduction, scale=scale * 1000)[0])  # metres to mm
        rows.append({"path": str(path), "subject": f"C{i}", "group": "ab"[i % 2], "side": "right", "bone": "lunate"})
    manifest = tmp_path / "manifest.csv"
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "out"
    assert (
        main(
            [
                "study",
                "--manifest",
                str(manifest),
                "--local",
                "--coordinates",
                "3",
                "--permutations",
                "19",
                "--classifier-permutations",
                "2",
                "-k",
                "10",
                "--local-permutations",
                "100",
                "-q",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    with open(out / "local" / "mean_shapes.csv", newline="") as f:
        [shape] = list(csv.DictReader(f))
    assert float(shape["correspondence_distance_max"]) < 5e-3 and float(shape["cycle_error_max"]) < 5e-3
    assert float(shape["significant_area"]) == 0.0
    # The shape models of copies of one bone measure the pipeline's own floor: measured, the whole shape
    # variance is 0.014 mm RMS per vertex (0.05% of sqrt(area)), the form's first mode is the copies'
    # sizes (99.99%), and the discriminant finds nothing (p 0.35). Asserted: 0.1%, 99.9%, p > 0.05.
    import pandas as pd

    modes = pd.read_csv(out / "local" / "shape_modes.csv")
    shape_variance = modes[modes["space"] == "shape"]["variance"].sum()
    assert np.sqrt(shape_variance / int(shape["n_vertices"])) < 1e-3 * np.sqrt(float(shape["area"]))
    assert modes[(modes["space"] == "form") & (modes["mode"] == 1)]["fraction"].iloc[0] > 0.999
    assert float(shape["discriminant_p"]) > 0.05 and float(shape["distance_significant_area"]) == 0.0
    assert (out / "local" / "lunate_right.vtp").exists() and (out / "local" / "lunate_right_mean.ply").exists()
    # Copies of one bone vary by the pipeline's own changes only: said.
    assert float(shape["subject_sd"]) < float(shape["pipeline_resolution"])
    assert "as copies of one bone do" in (out / "report.md").read_text()


def planted_cohort(mesh, *, n=4, height=0.1, width=0.05, variation=0.01, seed=0, surface=None):
    """``(meshes, code, apex, height_mm)``: 2n copies of ``mesh`` (mm), each stretched along its
    axes by ``variation`` (log-normal), the second group's with a Gaussian bump of ``height`` x
    sqrt(area) and SD ``width`` x sqrt(area) raised along the normals at the vertex farthest along
    x; then each remeshed (``surface`` given: made into it, e.g. a CT-like surface; else decimated
    10-40%), turned and moved. ``apex``: the vertex of ``meshes[0]`` at the bump's centre."""
    from carpalspec.mesh import Mesh, repair, surface_area, vertex_normals

    V0, F0 = np.array(mesh.vertices, float), np.array(mesh.faces)  # writable copies: fast_simplification
    size = np.sqrt(surface_area(mesh))
    centre = V0[np.argmax(V0[:, 0])]
    profile = np.exp(-np.sum((V0 - centre) ** 2, axis=1) / (2 * (width * size) ** 2))
    rng = np.random.default_rng(seed)
    meshes, code = [], np.tile([0, 1], n)
    for i, g in enumerate(code):
        mid = V0.mean(axis=0)
        V = mid + (V0 - mid) * np.exp(variation * rng.standard_normal(3))
        if g:
            V = V + height * size * profile[:, None] * vertex_normals(V, F0)
        if surface is None:
            import fast_simplification

            Vd, Fd = fast_simplification.simplify(V, F0, target_reduction=rng.uniform(0.1, 0.4))
            remeshed = repair(Mesh(Vd, Fd, f"s{i}")).mesh
        else:
            remeshed = surface(Mesh(V, F0, f"s{i}"))
        R = random_rotation(rng)
        t = 5 * rng.standard_normal(3)
        meshes.append(Mesh(remeshed.vertices @ R.T + t, remeshed.faces, f"s{i}"))
        if i == 0:
            apex = int(np.argmin(np.linalg.norm(meshes[0].vertices - (centre @ R.T + t), axis=1)))
    return meshes, code, apex, height * size


def local_maps(meshes):
    """What ``study --local`` computes of a cell, with the first mesh as the first template."""
    from carpalspec.mesh import Mesh

    cohort = local.on_template(meshes[0], meshes)
    cohort = local.on_template(Mesh(local.procrustes(cohort.positions).mean, cohort.faces, "mean"), meshes)
    shape = local.procrustes(cohort.positions)
    return shape, cohort.faces, local.normal_displacement(shape, cohort.faces)


@pytest.mark.parametrize("bone", ["scaphoid", "trapezium", "ct-like hamate"])
def test_a_planted_bump_keeps_its_height(bone, request):
    """A narrow, high bump (a tenth of sqrt(area) high, SD a twentieth) on 4 of 8 remeshed copies of
    a real bone (MyoSim, in mm) or of a CT-like phantom hamate: the groups' mean difference at the
    bump's centre is its planted height within 20%. Measured 0.95 (scaphoid), 0.96 (trapezium);
    closest points (the map before) slid off the bump and kept 0.38 and 0.29 of it."""
    from carpalspec.io import load_mesh
    from carpalspec.mesh import Mesh
    from carpalspec.phantoms import ct_like_surface, phantom_bone, phantom_subjects

    if bone == "ct-like hamate":
        mesh = phantom_bone("hamate", phantom_subjects(1)[0], level=4)
        meshes, code, apex, height = planted_cohort(mesh, surface=lambda m: ct_like_surface(m, voxel=0.5))
    else:
        real = load_mesh(request.getfixturevalue("shared_meshes") / f"{bone}.stl")
        meshes, code, apex, height = planted_cohort(Mesh(real.vertices * 1000, real.faces, bone))
    shape, faces, D = local_maps(meshes)
    difference = D[code == 1].mean(axis=0) - D[code == 0].mean(axis=0)
    assert 0.8 <= difference[apex] / height <= 1.2, difference[apex] / height


def test_a_cohort_of_one_bone_is_said_to_mark_the_pipeline(shared_meshes):
    """Copies of one real capitate (decimated to half), remeshed, half with a bump: with no other
    variation the subjects vary less than the pipeline reproduces the mean bone (measured median
    SD 0.005 mm, resolution 0.031 mm) and TFCE marks 43% of the bone outside the bump, all of it
    within the resolution: the report says so. With 3% variation (SD 0.067 mm, 2.2 resolutions)
    nothing outside the bump is significant and nothing is said."""
    from carpalspec.io import load_mesh
    from carpalspec.mesh import Mesh, simplify
    from carpalspec.study.report_sections import _one_base_lines

    real = load_mesh(shared_meshes / "capitate.stl")
    mesh = simplify(Mesh(real.vertices * 1000, real.faces, "capitate"), 0.5)  # half the faces: TFCE's time
    said = {}
    for variation in (0.0, 0.03):
        meshes, code, apex, height = planted_cohort(mesh, height=0.05, width=0.06, variation=variation)
        shape, faces, D = local_maps(meshes)
        resolution = local.pipeline_resolution(shape.mean, faces)
        sd = float(np.median(local.within_group_sd(D, code)))
        areas = local.vertex_areas(shape.mean, faces)
        tests = local.vertex_tests(D, shape.aligned - shape.mean, code, faces, areas, n_permutations=70)
        outside = np.linalg.norm(shape.mean - shape.mean[apex], axis=1) > 3 * 0.06 * np.sqrt(areas.sum())
        marked = (tests.p_tfce < 0.05) & outside
        within = areas[marked & (np.abs(tests.mean_difference) <= resolution)].sum()
        row = {"bone": "capitate", "side": "right", "subject_sd": sd, "pipeline_resolution": resolution}
        said[variation] = _one_base_lines([{**row, "significant_area_within_resolution": within}])
        if variation == 0.0:  # the fault is there to be said: a fifth of the bone marked (measured 43%)
            assert sd < resolution and areas[marked].sum() > 0.2 * areas.sum()
        else:
            assert sd > resolution and not marked.any()
    assert "as copies of one bone do" in said[0.0][0] and said[0.03] == []


def test_study_local_writes_the_shape_models(planted):
    """The planted study's shape models: the tables read back by read_study agree with the modes of
    the mean bone's superimposition recomputed here from the mode meshes (the +1 SD mesh is the mean
    moved by one SD of its variance), the running share ends at 1, the quality table has n - 2 rows
    per space, and the report states the modes for 90%."""
    import pandas as pd
    import pyvista as pv

    from carpalspec.study import read_study

    study = read_study(planted)
    modes, scores, quality = study.shape_modes, study.shape_scores, study.model_quality
    assert set(modes["space"]) == {"shape", "form", "gps"}
    for (side, space), rows in modes.groupby(["side", "space"]):
        assert rows["cumulative"].iloc[-1] == pytest.approx(1.0, abs=1e-12)  # a running sum: rounding only
        assert np.all(np.diff(rows["variance"]) <= 0)
        cell = scores[(scores["side"] == side) & (scores["space"] == space)]
        # the scores' sample variance is the mode's variance (1e-9: the CSV's 17 digits and the sum)
        by_mode = cell.groupby("mode")["score"].var(ddof=1)
        np.testing.assert_allclose(by_mode.to_numpy(), rows["variance"].to_numpy(), rtol=1e-9)
    assert len(quality) == 2 * 2 * (20 - 2)  # two sides, shape and form, 1..n-2 modes
    right = modes[(modes["side"] == "right") & (modes["space"] == "shape")]
    mean = pv.read(planted / "local" / "hamate_right_mode1_+0sd.vtp")
    plus = pv.read(planted / "local" / "hamate_right_mode1_+1sd.vtp")
    step = np.asarray(plus.point_data["displacement"])
    np.testing.assert_allclose(plus.points - mean.points, step, atol=1e-5)  # float32 points in the file
    # float64 in both files (the CSV's 17 digits, the .vtp's binary), the mode of unit norm: rounding only
    assert np.sqrt(np.sum(step**2)) == pytest.approx(np.sqrt(right["variance"].iloc[0]), rel=1e-12)
    assert float(plus.field_data["sd"][0]) == 1.0 and int(plus.field_data["mode"][0]) == 1
    assert (planted / "local" / "hamate_right_modes.png").stat().st_size > 0
    assert (planted / "local" / "model_quality.png").stat().st_size > 0
    form = modes[(modes["side"] == "right") & (modes["space"] == "form")]
    plus = pv.read(planted / "local" / "hamate_right_form_mode1_+1sd.vtp")  # size kept: its own modes
    step = np.asarray(plus.point_data["displacement"])
    assert np.sqrt(np.sum(step**2)) == pytest.approx(np.sqrt(form["variance"].iloc[0]), rel=1e-12)
    shapes = pd.read_csv(planted / "local" / "mean_shapes.csv")
    n90 = int(shapes[shapes["side"] == "right"]["shape_modes_90"].iloc[0])
    assert n90 == int(np.searchsorted(right["cumulative"].to_numpy(), 0.9 - 1e-12) + 1)
    assert "### Shape modes" in (planted / "report.md").read_text()
    page = (planted / "report.html").read_text()
    assert '<img alt="Shape model quality' in page and "was not written" not in page


def test_study_local_writes_the_group_differences(planted):
    """The planted bump (the second group's bone higher in one place): the cross-validated discriminant
    separates the groups (p <= 0.01 of 200 relabellings), its direction and the groups' mean difference point
    outwards on the bump; the subjects' distances to the mean bone find the bump as the normal
    displacement does; the age of the phantoms (drawn apart from their shapes) has its map."""
    import pandas as pd
    import pyvista as pv

    U = np.array(icosphere(4).vertices)
    bump = local_bump("hamate", U) > 0.5
    shapes = pd.read_csv(planted / "local" / "mean_shapes.csv")
    assert np.all(shapes["discriminant_p"] <= 0.01)
    assert np.all(shapes["discriminant_separation"] > 3) and np.all(shapes["distance_significant_area"] > 0)
    projections = pd.read_csv(planted / "local" / "discriminant.csv")
    for _, rows in projections.groupby("side"):
        assert rows[rows["group"] == "male"]["projection"].mean() > rows[rows["group"] == "female"]["projection"].mean()
    for side in ("right", "left"):
        maps = pv.read(planted / "local" / f"hamate_{side}.vtp")
        assert maps.point_data["discriminant_normal"][bump].mean() > 0
        normals = maps.point_normals
        difference = np.einsum("mk,mk->m", maps.point_data["group_difference"], normals)
        assert difference[bump].mean() > 5 * np.abs(difference[~bump]).mean()
        found = maps.point_data["distance_p_fwe"] < 0.05
        assert found[bump].mean() > 0.5 and not np.any(found & (local_bump("hamate", U) < 0.1))
        assert {"age_t", "age_p_fwe", "age_slope", "age_direction"} <= set(maps.point_data.keys())
        distances = pv.read(planted / "local" / f"hamate_{side}_distances.vtp")
        assert len(distances.point_data.keys()) == 20  # one per subject
    covariates = pd.read_csv(planted / "local" / "covariate_maps.csv")
    assert list(covariates["variable"]) == ["age", "age"] and covariates["adjusted_for_group"].all()


def joint_cohort(folder, gaps=(2.0, 1.5), n=5, seed=0):
    """``n`` subjects per group, each a scaphoid (an ellipsoid at the origin) and a lunate (a sphere of
    radius 8 beside it along x) ``gaps[g]`` mm apart in group g, in one frame as segmented; the last
    subject of the second group has no lunate."""
    from carpalspec.io import save_mesh
    from carpalspec.mesh import Mesh

    rng = np.random.default_rng(seed)
    U, F = np.array(icosphere(3).vertices), np.array(icosphere(3).faces)
    rows = []
    for g, gap in zip(("f", "m"), gaps):
        for i in range(n):
            axes = np.array([10.0, 8.0, 6.0]) * (1 + 0.01 * rng.standard_normal(3))
            lunate = U * 8.0 + [axes[0] + gap + 8.0, 0, 0]
            for bone, V in (("scaphoid", U * axes), ("lunate", lunate)):
                if (g, i, bone) == ("m", n - 1, "lunate"):
                    continue  # one subject without the neighbouring bone: left out of the joint space, said
                path = folder / f"{g}{i}_{bone}.ply"
                save_mesh(path, Mesh(V, F, bone, space="LPS"))
                rows.append({"subject": f"{g}{i}", "group": g, "side": "right", "bone": bone, "path": path.name})
    import pandas as pd

    pd.DataFrame(rows).to_csv(folder / "manifest.csv", index=False)
    return folder / "manifest.csv"


def test_study_joint_space_finds_a_narrower_joint(tmp_path):
    """Scaphoid to lunate, 2 mm apart in one group and 1.5 mm in the other: each subject's smallest joint
    space is its gap (to 0.05 mm: the nearest template vertex lies within the sagitta of the lunate's
    facets), the narrower joint is found between the groups where the bones face each other, and the
    meshes written say the cohort's frame."""
    import pandas as pd
    import pyvista as pv

    folder = tmp_path / "cohort"
    folder.mkdir()
    manifest = joint_cohort(folder)
    out = tmp_path / "out"
    argv = ["study", "--manifest", str(manifest), "--local", "--joint-space", "scaphoid:lunate", "--prealign",
            "none", "--coordinates", "3", "-k", "10", "--permutations", "19", "--classifier-permutations", "2",
            "--local-permutations", "99", "--shape-modes", "1", "--no-figures", "-q", "-o", str(out)]  # fmt: skip
    assert main(argv) == 0
    space = pd.read_csv(out / "local" / "joint_space.csv")
    assert set(space["bone"]) == {"scaphoid"} and set(space["to_bone"]) == {"lunate"} and len(space) == 9
    gap = np.where(space["group"] == "f", 2.0, 1.5)
    assert np.all(space["min_mm"] >= gap - 1e-6) and np.all(space["min_mm"] <= gap + 0.05)
    assert np.all(space["overlap_area"] == 0)
    tests = pd.read_csv(out / "local" / "joint_space_tests.csv")
    assert len(tests) == 1 and tests["min_p_fwe"].iloc[0] <= 0.05
    assert tests["n_subjects"].iloc[0] == 9 and tests["left_out"].iloc[0] == 1 and tests["overlapping"].iloc[0] == 0
    assert "the two bones overlap" not in (out / "report.md").read_text()
    assert "9 subjects (1 without a readable lunate left out)" in (out / "report.md").read_text()
    maps = pv.read(out / "local" / "scaphoid_right_joint_lunate.vtp")
    facing = maps.points[:, 0] > 0.9 * maps.points[:, 0].max()  # the scaphoid's side towards the lunate
    assert np.all(maps.point_data["mean_difference"][facing] < 0)  # m - f: narrower
    assert np.mean(maps.point_data["p_fwe"][facing] <= 0.05) > 0.5
    # 0.15 mm: the facing vertices lie up to a tenth of the scaphoid back from its tip, where the distance
    # adds the scaphoid's curvature, which its 1% size variation changes from subject to subject.
    np.testing.assert_allclose(
        maps.point_data["joint_space_m"][facing] - maps.point_data["joint_space_f"][facing], -0.5, atol=0.15
    )
    # Every mesh written carries the frame of the cohort's meshes (the superimposition keeps their
    # orientation), as 3D Slicer reads it.
    from carpalspec.io import load_mesh

    written = sorted((out / "local").glob("*.vtp")) + sorted((out / "local").glob("*.ply"))
    assert len(written) >= 10
    for path in written:
        assert load_mesh(path).space == "LPS", path.name


def test_the_report_says_when_a_joint_space_has_overlapping_bones():
    """Bones that overlap (a negative joint space: two segmentations in different frames, or a bad one)
    are said before the map is read; bones that do not are not."""
    from types import SimpleNamespace

    import pandas as pd

    from carpalspec.study.analysis import StudyOptions
    from carpalspec.study.report_sections import _difference_lines

    shape = {"bone": "scaphoid", "side": "right", "discriminant_separation": 1.0, "discriminant_p": 0.2,
             "discriminant_shrinkage": 0.3, "mean_difference_max_mm": 0.1,
             "distance_significant_area": 0.0}  # fmt: skip
    test = {"bone": "scaphoid", "side": "right", "to_bone": "lunate", "n_subjects": 8, "left_out": 0,
            "min_p_fwe": 0.5, "min_p_tfce": 0.6, "max_abs_difference_mm": 0.2}  # fmt: skip
    for overlapping, said in ((3, True), (0, False)):
        local = SimpleNamespace(
            mean_shapes=pd.DataFrame([shape]),
            covariate_maps=pd.DataFrame(),
            joint_space_tests=pd.DataFrame([{**test, "overlapping": overlapping}]),
        )
        text = "\n".join(_difference_lines(local, StudyOptions()))
        assert ("in 3 of 8 subjects the two bones overlap" in text) == said
        assert "joint space scaphoid to lunate, right, 8 subjects" in text
