"""The synthetic cohort generator: determinism, the size effect is pure scale, effects are detected,
and the tests are calibrated on null cohorts."""

import numpy as np
import pytest

from carpalspec import gps_signature, nmse, spectrum
from carpalspec.phantoms import PHANTOM_BONES, phantom_bone, phantom_subjects, write_phantom_cohort
from carpalspec.stats import (
    hotelling_t2,
    paired_sign_flip_test,
    permutation_curve,
    permutation_test,
    rank_sum_test,
    signed_rank_test,
)
from carpalspec.study.cohort import cohort_from_manifest

LEVEL = 3  # 642 vertices: the tests need many phantoms, not fine ones


def gps(bone, subjects, *, normalize=True, k=17, level=LEVEL, **kwargs):
    meshes = [phantom_bone(bone, s, level=level, **kwargs) for s in subjects]
    return np.array([gps_signature(spectrum(m, k, vectors=False), normalize=normalize).values for m in meshes])


def test_deterministic_and_labelled():
    subject = phantom_subjects(2)[3]
    a, b = phantom_bone("lunate", subject), phantom_bone("lunate", subject)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    assert a.name == "synthetic-S04-right-lunate" and subject.group == "male"
    assert not np.array_equal(phantom_bone("lunate", subject, "left").vertices, a.vertices)
    assert not np.array_equal(phantom_bone("lunate", subject, seed=1).vertices, a.vertices)
    with pytest.raises(ValueError, match="unknown phantom bone 'femur'"):
        phantom_bone("femur", subject)


def test_size_effect_is_pure_scale():
    """The size effect scales the second group's meshes: normalised GPS unchanged (exact invariance),
    unnormalised GPS separates the groups on its first coordinate."""
    null = phantom_subjects(10, size_effect=0.0)
    sized = phantom_subjects(10, size_effect=0.10)
    for a, b in zip(null[10:], sized[10:]):
        assert b.scale / a.scale == pytest.approx(1.10, rel=1e-14)
    X0, X1 = gps("trapezium", null, shape_effect=0.0), gps("trapezium", sized, shape_effect=0.0)
    # Scaling is exact in the FEM spectrum; only the solver's rounding remains (cf. test_invariance).
    assert max(nmse(a, b) for a, b in zip(X0, X1)) < 1e-12
    raw = gps("trapezium", sized, normalize=False, shape_effect=0.0)
    curve = permutation_curve([raw[:10], raw[10:]])
    # 10% size against 7% size and 5% axis spread between subjects: 10 vs 10 separate on
    # 1-2 coordinates, as in the paper's section 3.3.
    assert curve.min_coordinates() in (1, 2), curve.p_values[:3]


def test_shape_effect_is_detected():
    subjects = phantom_subjects(10)
    X = gps("capitate", subjects)
    assert permutation_test(X[:10], X[10:]).p_value < 0.05


@pytest.fixture(scope="module")
def null_pool():
    """GPS of 200 null subjects (no group, size or side effect), both sides of one bone.

    162-vertex meshes: coarse, but calibration needs many subjects, not fine ones. The pool
    must be large against the 20 drawn each time: paired tests on 12 of only 60 subjects
    rejected at 2.2-2.7%, as sampling a quarter of a fixed finite set of differences is less
    variable than sampling a population.
    """
    subjects = phantom_subjects(200, groups=("all",), size_effect=0.0, seed=7)
    right = gps("scaphoid", subjects, k=8, shape_effect=0.0, level=2)
    left = gps("scaphoid", subjects, k=8, shape_effect=0.0, side="left", level=2)
    return right, left


def test_type_one_error_on_null_cohorts(null_pool):
    """Draw 10 vs 10 subjects (and 12 pairs) from the null pool 800 times, seeded: every test
    rejects at the nominal 5%."""
    right, left = null_pool
    rng = np.random.default_rng(0)
    replicates = 800
    rejected = dict.fromkeys(("permutation", "hotelling", "rank_sum", "signed_rank", "sign_flip"), 0)
    for i in range(replicates):
        pick = rng.permutation(len(right))[:20]
        X, Y = right[pick[:10]], right[pick[10:]]
        rejected["permutation"] += permutation_test(X, Y, max_exact=0, n_permutations=199, seed=i).p_value < 0.05
        rejected["hotelling"] += hotelling_t2(X[:, :5], Y[:, :5]).p_value < 0.05
        rejected["rank_sum"] += rank_sum_test(X[:, 0], Y[:, 0]).p_value < 0.05
        pairs = pick[:12]
        rejected["signed_rank"] += signed_rank_test(right[pairs, 0], left[pairs, 0]).p_value < 0.05
        rejected["sign_flip"] += paired_sign_flip_test(right[pairs], left[pairs]).p_value < 0.05
    for name, count in rejected.items():
        # Binomial(800, 0.05) has SD 0.77%: [3%, 7%] is +-2.6 SD. Seeded, so the outcome is
        # fixed. Measured: permutation 5.4%, Hotelling 5.1%, rank-sum 4.5% and signed-rank 4.1%
        # (both exact, so discrete and a little below 5%), sign-flip 5.0%.
        assert 0.03 <= count / replicates <= 0.07, (name, count)


def test_write_phantom_cohort(tmp_path):
    manifest = write_phantom_cohort(tmp_path, n_per_group=2, bones=("lunate", "pisiform"), level=1)
    cohort = cohort_from_manifest(manifest)
    assert len(cohort.rows) == 2 * 2 * 2 * 2
    assert {r["synthetic"] for r in cohort.rows} == {"True"} and cohort.synthetic
    assert cohort.summary()[("lunate", "left", "female")] == 2
    assert set(PHANTOM_BONES) >= {r["bone"] for r in cohort.rows}


def test_fibonacci_sphere():
    from carpalspec import check_mesh
    from carpalspec.phantoms import fibonacci_sphere

    sphere = fibonacci_sphere(5000)
    report = check_mesh(sphere)
    assert sphere.n_vertices == 5000 and report.ok and report.closed and report.genus == 0
    V, F = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    volume = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6
    assert volume > 0  # faces oriented outward
    values = spectrum(sphere, 15, vectors=False).values
    degree = np.repeat([1, 2, 3], [3, 5, 7])
    # Unit sphere: l(l+1); 5000 near-uniform vertices give ~0.2% (cf. the icosphere tests).
    np.testing.assert_allclose(values, degree * (degree + 1), rtol=5e-3)
    with pytest.raises(ValueError, match="n_vertices"):
        fibonacci_sphere(5)


def test_a_cohort_is_written_once_and_again_when_it_changed(tmp_path, monkeypatch):
    """A rerun of the main job finds its phantom cohort as written and does not generate or write
    it again; other parameters, an edited or a missing file, or a torn stamp write it again."""
    import carpalspec.phantoms as phantoms

    kwargs = dict(n_per_group=2, bones=("lunate",), level=2)
    manifest = write_phantom_cohort(tmp_path, **kwargs)
    first = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    generated = []
    real = phantoms.phantom_bone
    monkeypatch.setattr(phantoms, "phantom_bone", lambda *a, **k: generated.append(a) or real(*a, **k))
    changes = {
        "another seed": lambda: write_phantom_cohort(tmp_path, **kwargs, seed=1),
        "an edited mesh": lambda: (tmp_path / "S01_left_lunate.vtp").write_bytes(b"edited"),
        "a missing mesh": lambda: (tmp_path / "S02_right_lunate.vtp").unlink(),
        "an edited manifest": lambda: (tmp_path / "manifest.csv").write_text("path\n"),
        "a torn stamp": lambda: (tmp_path / phantoms.COHORT_STAMP).write_text('{"parameters": '),
    }
    for what, change in changes.items():
        generated.clear()
        assert write_phantom_cohort(tmp_path, **kwargs) == manifest and generated == [], what  # as written
        assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == first
        change()
        generated.clear()
        write_phantom_cohort(tmp_path, **kwargs)
        assert len(generated) == 8, what  # 4 subjects x 2 sides, generated and written again
        assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == first  # the same bytes as the first time
