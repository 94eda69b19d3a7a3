"""Distance maps against a brute-force point-triangle distance and the sphere's exact gap; covariate
maps against statsmodels' OLS and calibrated under a confounded null."""

import numpy as np
import pytest
import statsmodels.api as sm

from carpalspec.correspondence.covariate_maps import covariate_map
from carpalspec.correspondence.distance_maps import distances_to_mean, joint_space, surface_distance
from carpalspec.phantoms import icosphere


def point_triangle_distance(p, a, b, c):
    """The distance from p to triangle abc by brute force: inside its projection, the plane's distance,
    else the nearest of its three edges."""
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    q = p - np.dot(p - a, n) * n
    inside = all(np.dot(np.cross(v1 - v0, q - v0), n) >= 0 for v0, v1 in ((a, b), (b, c), (c, a)))
    if inside:
        return abs(np.dot(p - a, n))

    def segment(u, v):
        s = np.clip(np.dot(p - u, v - u) / np.dot(v - u, v - u), 0, 1)
        return np.linalg.norm(p - (u + s * (v - u)))

    return min(segment(a, b), segment(b, c), segment(c, a))


def test_surface_distance_equals_brute_force():
    """Points inside and outside an ellipsoid mesh: |distance| equals the smallest point-triangle
    distance over every face (1e-12: the same geometry), negative exactly inside."""
    mesh = icosphere(2)
    V = np.array(mesh.vertices) * [3.0, 2.0, 1.0]
    F = np.array(mesh.faces)
    rng = np.random.default_rng(0)
    P = rng.uniform(-4, 4, (40, 3))
    d, nearest = surface_distance(P, (V, F))
    for p, di, c in zip(P, d, nearest):
        brute = min(point_triangle_distance(p, *V[f]) for f in F)
        assert abs(di) == pytest.approx(brute, abs=1e-12)
        assert np.linalg.norm(c - p) == pytest.approx(brute, abs=1e-12)
    inside = np.sum((P / [3.0, 2.0, 1.0]) ** 2, axis=1) < 0.9  # well inside the polygonal surface
    outside = np.sum((P / [3.0, 2.0, 1.0]) ** 2, axis=1) > 1.1
    assert np.all(d[inside] < 0) and np.all(d[outside] > 0)


def test_the_joint_space_of_two_spheres_is_their_gap():
    """A unit sphere's vertices against a second one 2.5 apart: the nearest vertex is 0.5 away (the
    other sphere's vertex on the axis is exact), and every distance is at least the gap."""
    mesh = icosphere(3)
    V, F = np.array(mesh.vertices), np.array(mesh.faces)
    other = (V + [2.5, 0, 0], F)
    space = joint_space(V[None], [other], bone="a", to_bone="b", subjects=["s"])
    assert space.distances.shape == (1, len(V))
    assert space.distances.min() == pytest.approx(0.5, abs=1e-12)  # (1, 0, 0) to (1.5, 0, 0)
    assert np.all(space.distances >= 0.5 - 1e-12)
    np.testing.assert_allclose(np.linalg.norm(space.vectors, axis=-1), np.abs(space.distances), atol=1e-12)
    overlapping = joint_space(V[None], [(V + [1.5, 0, 0], F)])
    assert overlapping.distances.min() < 0  # the bones overlap: said by the sign


def test_distances_to_the_mean_of_a_scaled_copy():
    """Copies scaled by 1.1 and 0.9 about the centre of a sphere mesh: the outer one's vertices are 0.1
    outside it, nearest its own vertices (1e-12); the inner one's are inside, nearer a face than 0.1."""
    mesh = icosphere(2)
    V, F = np.array(mesh.vertices), np.array(mesh.faces)
    d = distances_to_mean(np.array([V * 1.1, V * 0.9]), V, F)
    np.testing.assert_allclose(d[0], 0.1, atol=1e-12)
    assert np.all((d[1] < -0.09) & (d[1] > -0.1))


def test_covariate_map_slope_and_t_equal_statsmodels():
    """At each vertex the slope and its t equal statsmodels' OLS of ``D ~ 1 + group + x`` (1e-10)."""
    rng = np.random.default_rng(1)
    n, m = 14, 6
    group = np.repeat([0, 1], 7)
    x = rng.standard_normal(n) + group
    D = rng.standard_normal((n, m)) + 0.5 * x[:, None]
    result = covariate_map(D, x, group=group, variable="age", n_permutations=19)
    design = sm.add_constant(np.column_stack([group, x]))
    for v in range(m):
        fit = sm.OLS(D[:, v], design).fit()
        assert result.slope[v] == pytest.approx(fit.params[2], abs=1e-10)
        assert result.t[v] == pytest.approx(fit.tvalues[2], abs=1e-10)


def test_covariate_map_fwe_is_calibrated_on_a_confounded_null():
    """1,000 null cohorts of 10 + 10 whose second group is older and larger at every vertex, the map
    of 30 correlated vertices unrelated to age within the groups, 19 relabellings: the share with any
    vertex at p_FWE <= 0.05 is in [3.5, 6.5]% (Freedman-Lane is exact for one nuisance factor only
    approximately; the band is 2.2 binomial SEs of 1,000 cohorts). Without adjusting for the group the
    map would find age everywhere: checked too."""
    rng = np.random.default_rng(2)
    group = np.repeat([0, 1], 10)
    mixing = np.linalg.cholesky(0.6 * np.ones((30, 30)) + 0.4 * np.eye(30))
    rejected, unadjusted = [], []
    for s in range(1000):
        age = rng.standard_normal(20) + 1.5 * group
        D = rng.standard_normal((20, 30)) @ mixing.T + 1.0 * group[:, None]
        rejected.append(covariate_map(D, age, group=group, n_permutations=19, seed=s).p_fwe.min() <= 0.05)
        if s < 300:
            unadjusted.append(covariate_map(D, age, n_permutations=19, seed=s).p_fwe.min() <= 0.05)
    assert 0.035 <= np.mean(rejected) <= 0.065, np.mean(rejected)
    assert np.mean(unadjusted) > 0.1, np.mean(unadjusted)  # the confounding is real: twice the nominal rate


def test_covariate_map_finds_a_planted_slope_where_it_is():
    rng = np.random.default_rng(3)
    n, m = 24, 50
    x = rng.standard_normal(n)
    D = 0.3 * rng.standard_normal((n, m))
    D[:, :10] += 0.5 * x[:, None]  # 0.5 mm per unit on the first ten vertices
    P = rng.standard_normal((n, m, 3))
    result = covariate_map(D, x, positions=P, variable="height", n_permutations=199)
    assert np.all(result.p_fwe[:10] <= 0.05) and np.mean(result.p_fwe[10:] <= 0.05) <= 0.05
    np.testing.assert_allclose(result.slope[:10], 0.5, atol=0.15)  # 0.15: 3 SEs of a slope from 24 subjects
    assert result.direction.shape == (m, 3) and not result.adjusted_for_group


@pytest.mark.parametrize(
    "D, values, options, message",
    [
        (np.zeros((5, 3)), np.ones(5), {}, "constant"),
        (np.zeros((5, 3)), np.ones(4), {}, "n values"),
        (np.zeros((5, 3)), np.arange(5.0), {"n_permutations": 3}, ">= 19"),
        (np.zeros((3, 3)), np.arange(3.0), {"group": [0, 1, 1]}, "cannot fit"),
    ],
)
def test_covariate_map_refusals(D, values, options, message):
    with pytest.raises(ValueError, match=message):
        covariate_map(D, values, **options)


def test_surface_distance_refuses_bad_points():
    with pytest.raises(ValueError, match=r"\(p, 3\)"):
        surface_distance(np.zeros((3, 2)), icosphere(1))
