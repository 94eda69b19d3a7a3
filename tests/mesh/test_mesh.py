"""check_mesh finds each defect; spectral functions refuse them; repair fixes what it can."""

import numpy as np
import pytest
from conftest import tetrahedron
from hypothesis import given, settings
from hypothesis import strategies as st

from carpalspec import Mesh, MeshDefectError, check_mesh, load_mesh, repair, spectrum, surface_area
from carpalspec.phantoms import icosphere


def torus(n=24, m=12, R=2.0, r=0.7) -> Mesh:
    u, v = np.meshgrid(np.arange(n), np.arange(m), indexing="ij")
    a, b = 2 * np.pi * u / n, 2 * np.pi * v / m
    V = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], -1)
    idx = lambda i, j: (i % n) * m + (j % m)  # noqa: E731
    F = []
    for i in range(n):
        for j in range(m):
            F += [(idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)), (idx(i, j), idx(i + 1, j + 1), idx(i, j + 1))]
    return Mesh(V.reshape(-1, 3), np.array(F), "torus")


def test_clean_sphere(sphere4):
    r = check_mesh(sphere4)
    assert r.ok and r.closed
    assert (r.n_vertices, r.n_faces) == (2562, 5120)
    assert r.euler_characteristic == 2 and r.genus == 0 and r.n_components == 1
    # The icosphere's area is below the sphere's 4 pi (flat faces); 1% at level 4.
    assert 0.99 * 4 * np.pi < r.area < 4 * np.pi
    assert r.unit_guess == "unknown"  # 2 units across: neither a bone in m nor in mm


def test_torus_genus_one():
    r = check_mesh(torus())
    assert r.ok and r.genus == 1 and r.euler_characteristic == 0
    assert any("genus 1" in n for n in r.notes)


def test_open_surface_is_allowed_and_reported(sphere4):
    keep = sphere4.vertices[sphere4.faces].mean(axis=1)[:, 2] > 0.0
    cap = repair(Mesh(sphere4.vertices, sphere4.faces[keep], "cap")).mesh
    r = check_mesh(cap)
    assert r.ok and not r.closed
    assert r.n_boundary_loops == 1 and r.genus == 0
    assert any("Neumann" in n for n in r.notes)
    spec = spectrum(cap, 5)  # an open surface gets the natural Neumann condition
    assert spec.values[0] > 0


def defect(kind):
    """A small mesh with exactly one kind of defect, and the word its report must use."""
    tet = tetrahedron(kind)
    V, F = np.array(tet.vertices), np.array(tet.faces)
    if kind == "nan":
        V[1, 0] = np.nan
        return Mesh(V, F, kind), "NaN"
    if kind == "range":
        F[0, 0] = 9
        return Mesh(V, F, kind), "out-of-range"
    if kind == "negative":
        F[0, 0] = -1
        return Mesh(V, F, kind), "out-of-range"
    if kind == "repeated":
        return Mesh(V, np.vstack([F, [[0, 0, 1]]]), kind), "repeated vertex index"
    if kind == "zero_area":
        V = np.vstack([V, [[0.5, 0.5, 0.0]]])  # on the segment 1-2
        F = np.vstack([F[[0, 1, 2]], [[1, 2, 3]]])  # stay closed: split face 1-2-3 at the new vertex
        F = np.vstack([F[:3], [[1, 4, 3], [4, 2, 3], [1, 2, 4]]])
        return Mesh(V, F, kind), "zero-area"
    if kind == "duplicate_face":
        return Mesh(V, np.vstack([F, F[:1]]), kind), "duplicate faces"
    if kind == "duplicate_vertex":
        V = np.vstack([V, V[:1]])
        F[0, 0] = 4
        return Mesh(V, F, kind), "duplicate vertices"
    if kind == "unreferenced":
        return Mesh(np.vstack([V, [[5, 5, 5]]]), F, kind), "unreferenced"
    if kind == "nonmanifold_edge":
        V = np.vstack([V, [[1, 1, -1]]])
        return Mesh(V, np.vstack([F, [[0, 1, 4]]]), kind), "non-manifold edges"
    if kind == "nonmanifold_vertex":
        other = tet.vertices + [2.0, 0, 0]  # a second tetrahedron ...
        V = np.vstack([V, other[1:]])
        F2 = np.where(F == 0, 1, F + 3)  # ... touching the first at vertex 1 only
        return Mesh(V, np.vstack([F, F2]), kind), "non-manifold vertices"
    if kind == "components":
        V = np.vstack([V, V + 3.0])
        return Mesh(V, np.vstack([F, F + 4]), kind), "2 connected components"
    if kind == "empty":
        return Mesh(np.zeros((0, 3)), np.zeros((0, 3), int), kind), "empty"
    raise AssertionError(kind)


KINDS = [
    "nan",
    "range",
    "negative",
    "repeated",
    "zero_area",
    "duplicate_face",
    "duplicate_vertex",
    "unreferenced",
    "nonmanifold_edge",
    "nonmanifold_vertex",
    "components",
    "empty",
]


@pytest.mark.parametrize("kind", KINDS)
def test_each_defect_is_reported_and_refused(kind):
    mesh, word = defect(kind)
    report = check_mesh(mesh)
    assert not report.ok
    assert any(word in p for p in report.problems), report.problems
    with pytest.raises(MeshDefectError, match=word) as info:
        spectrum(mesh, 1)
    assert str(info.value).startswith(f"{kind}: ")


def test_nonmanifold_vertex_alone(sphere4):
    # Exactly one defect: the bow-tie vertex is the only problem reported.
    mesh, _ = defect("nonmanifold_vertex")
    assert check_mesh(mesh).problems == ("1 non-manifold vertices",)


def test_inconsistent_orientation_is_a_note(sphere4):
    F = np.array(sphere4.faces)
    F[:10] = F[:10, ::-1]
    r = check_mesh(Mesh(sphere4.vertices, F, "flipped"))
    assert r.ok and r.n_inconsistent_edges > 0
    assert any("orientation" in n for n in r.notes)
    fixed = repair(Mesh(sphere4.vertices, F, "flipped"))
    assert fixed.report.n_inconsistent_edges == 0
    assert "flipped 10 faces" in " ".join(fixed.changes)


def test_unit_guess(shared_meshes):
    bone = load_mesh(shared_meshes / "lunate.stl")
    assert check_mesh(bone).unit_guess == "m"
    assert check_mesh(bone.with_vertices(bone.vertices * 1000)).unit_guess == "mm"


@pytest.mark.parametrize("kind", [k for k in KINDS if k not in ("empty",)])
def test_repair_fixes_each_defect(kind):
    mesh, _ = defect(kind)
    fixed = repair(mesh)
    assert fixed.report.ok, (kind, fixed.report.problems, fixed.changes)
    assert fixed.changes != ("nothing to repair",)
    assert fixed.report.n_faces > 0


def test_repair_leaves_a_clean_mesh_alone(phantom):
    fixed = repair(phantom)
    assert fixed.changes == ("nothing to repair",)
    np.testing.assert_array_equal(fixed.mesh.vertices, phantom.vertices)
    np.testing.assert_array_equal(fixed.mesh.faces, phantom.faces)


def test_real_pisiform_defect_named(shared_meshes):
    path = shared_meshes / "pisiform.stl"
    mesh = load_mesh(path)
    report = check_mesh(mesh)
    # Facts from ../shared/meshes/README.md.
    assert (report.n_vertices, report.n_faces) == (3523, 7056)
    assert report.n_boundary_edges == 48 and report.euler_characteristic == -28
    assert report.n_nonmanifold_edges == 2
    with pytest.raises(MeshDefectError) as info:
        spectrum(mesh)
    message = str(info.value)
    assert str(path) in message and "non-manifold edges" in message and "48 boundary edges" in message


def test_real_pisiform_repair(shared_meshes):
    fixed = repair(load_mesh(shared_meshes / "pisiform.stl"))
    assert fixed.report.ok
    assert any("non-manifold edge" in c for c in fixed.changes)
    # Dropping the faces around the defects removes < 1% of the surface.
    assert surface_area(fixed.mesh) > 0.99 * surface_area(load_mesh(shared_meshes / "pisiform.stl"))
    assert spectrum(fixed.mesh, 5).values[0] > 0


@pytest.mark.parametrize("name", ["capitate", "1mc", "arm_r_hamate"])
def test_real_bones_are_clean(shared_meshes, name):
    r = check_mesh(load_mesh(shared_meshes / f"{name}.stl"))
    assert r.ok and r.closed and r.genus == 0 and r.euler_characteristic == 2


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_validator_on_random_face_subsets(data):
    """On any subset of a closed sphere's faces the counts obey their identities."""
    sphere = icosphere(1)
    keep = np.array(data.draw(st.lists(st.booleans(), min_size=sphere.n_faces, max_size=sphere.n_faces)))
    F = sphere.faces[keep]
    r = check_mesh(Mesh(sphere.vertices, F, "subset"))
    E = {tuple(sorted(e)) for f in F for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    count = {e: 0 for e in E}
    for f in F:
        for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            count[tuple(sorted(e))] += 1
    assert r.n_boundary_edges == sum(c == 1 for c in count.values())
    assert r.n_nonmanifold_edges == 0 and r.n_inconsistent_edges == 0
    referenced = len(np.unique(F)) if len(F) else 0
    assert r.n_unreferenced_vertices == sphere.n_vertices - referenced
    assert r.euler_characteristic == (referenced - len(E) + len(F) if len(F) else 0)


def _fans_and_inconsistent_edges_brute_force(F):
    """Reference counts by plain loops: non-manifold vertices (more than one fan of faces
    joined through edges at the vertex) and manifold edges whose two faces run the same way."""
    directed = {}
    for f in F:
        for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0])):
            directed.setdefault(tuple(sorted((a, b))), []).append((a, b))
    inconsistent = sum(len(d) == 2 and d[0] == d[1] for d in directed.values())
    nonmanifold = 0
    for v in np.unique(F):
        star = [set(f) for f in F if v in f]
        fans, todo = 0, list(range(len(star)))
        while todo:
            fans += 1
            stack = [todo.pop()]
            while stack:
                s = star[stack.pop()]
                joined = [t for t in todo if len(star[t] & s) >= 2]  # share an edge at v
                todo = [t for t in todo if t not in joined]
                stack += joined
        nonmanifold += fans > 1
    return nonmanifold, inconsistent


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_fans_and_orientation_match_brute_force(data):
    """Random face subsets of a sphere (with pinched vertices) and random flips."""
    sphere = icosphere(1)
    keep = np.array(data.draw(st.lists(st.booleans(), min_size=sphere.n_faces, max_size=sphere.n_faces)))
    flip = np.array(data.draw(st.lists(st.booleans(), min_size=sphere.n_faces, max_size=sphere.n_faces)))
    F = np.where(flip[:, None], sphere.faces[:, ::-1], sphere.faces)[keep]
    r = check_mesh(Mesh(sphere.vertices, F, "subset"))
    assert (r.n_nonmanifold_vertices, r.n_inconsistent_edges) == _fans_and_inconsistent_edges_brute_force(F)


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_fans_of_closed_meshes_match_brute_force(data):
    """Closed, consistently oriented surfaces pinched at vertices (the fast path of the fan count):
    two to four spheres, each glued to an earlier one at a random vertex, some turned inside out;
    half of the draws also flip one face (the general path)."""
    sphere = icosphere(1)
    n, parts = sphere.n_vertices, data.draw(st.integers(2, 4))
    F = []
    for i in range(parts):
        faces = sphere.faces + i * n
        if data.draw(st.booleans()):
            faces = faces[:, ::-1]
        if i:
            ours, theirs = data.draw(st.integers(0, n - 1)), data.draw(st.integers(0, i * n - 1))
            faces = np.where(faces == i * n + ours, theirs, faces)
        F.append(faces)
    F = np.vstack(F)
    if data.draw(st.booleans()):
        F[0] = F[0, ::-1]
    used = np.unique(F)
    remap = np.zeros(parts * n, dtype=np.int64)
    remap[used] = np.arange(len(used))
    V = np.vstack([sphere.vertices + 3.0 * i for i in range(parts)])[used]
    r = check_mesh(Mesh(V, remap[F], "pinched"))
    assert r.n_nonmanifold_vertices >= 1
    assert (r.n_nonmanifold_vertices, r.n_inconsistent_edges) == _fans_and_inconsistent_edges_brute_force(remap[F])


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_duplicate_faces_and_points_match_brute_force(data):
    """Faces repeated in any vertex order (also a lone pair of faces on one triangle, whose edges
    each have two faces) and points repeated, with -0.0 for 0.0 and NaN (never equal)."""
    sphere = icosphere(1)
    rows = data.draw(st.lists(st.integers(0, sphere.n_faces - 1), min_size=1, max_size=40))
    turns = data.draw(st.lists(st.integers(0, 5), min_size=len(rows), max_size=len(rows)))
    orders = [(0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)]
    F = np.array([sphere.faces[r][list(orders[t])] for r, t in zip(rows, turns)])
    V = sphere.vertices.copy()
    copies = data.draw(st.lists(st.integers(0, len(V) - 1), max_size=10))
    V = np.vstack([V, V[copies]])
    for i, c in enumerate(copies):  # the copy replaces its original in some faces
        F[(F == c) & (np.arange(len(F)) % 2 == i % 2)[:, None]] = len(sphere.vertices) + i
    V[V == 0.0] = data.draw(st.sampled_from([0.0, -0.0]))
    if data.draw(st.booleans()):
        V[0] = np.nan
        V = np.vstack([V, V[:1]])
    r = check_mesh(Mesh(V, F, "repeats"))
    assert r.n_duplicate_faces == len(F) - len({tuple(sorted(f)) for f in F})
    used = V[np.unique(F)]
    assert r.n_duplicate_vertices == len(used) - len({tuple(p) for p in used + 0.0 if np.isfinite(p).all()}) - int(
        (~np.isfinite(used).all(axis=1)).sum()
    )


@settings(max_examples=80, deadline=None)
@given(st.lists(st.integers(0, 15), max_size=60), st.sampled_from([1, 2**40, 2**59]))
def test_stable_sort_is_numpys_stable_argsort(keys, scale):
    """The packed sort (keys with their index in the low bits) and its argsort fallback (keys of
    2**59 leave no room for the index) against numpy's stable argsort: the same order, ties by
    index, and the sorted keys; also on no keys."""
    from carpalspec.mesh import stable_sort

    key = np.array(keys, dtype=np.int64) * scale
    order, sorted_key = stable_sort(key)
    assert np.array_equal(order, np.argsort(key, kind="stable"))
    assert np.array_equal(sorted_key, np.sort(key))


@pytest.mark.parametrize("huge", [False, True])
@given(st.lists(st.tuples(st.integers(0, 12), st.integers(0, 12), st.integers(0, 12)), max_size=25))
def test_undirected_edges_match_brute_force(huge, faces):
    """Every half-edge maps to its edge, each edge once with its face count, and ``order`` sorts the
    half-edges by edge: on any index array, on none, and with an index of 4e8 (its keys do not fit
    the packed sort: the argsort path)."""
    from carpalspec.mesh import undirected_edges

    F = np.array(faces, dtype=np.int64).reshape(-1, 3)
    if huge and len(F):
        F[0, 0] = 400_000_000
    e = undirected_edges(F)
    half = [(f[j], f[(j + 1) % 3]) for j in range(3) for f in F]  # half-edge j*m + f
    assert [tuple(h) for h in e.half] == half
    want = sorted({tuple(sorted(h)) for h in half})
    assert [tuple(x) for x in e.edges] == want
    assert [tuple(e.edges[i]) for i in e.inverse] == [tuple(sorted(h)) for h in half]
    assert list(e.counts) == [sum(tuple(sorted(h)) == w for h in half) for w in want]
    assert sorted(e.order) == list(range(len(half))) and np.all(np.diff(e.inverse[e.order]) >= 0)


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 20), st.lists(st.tuples(st.integers(-3, 25), st.integers(-3, 25), st.integers(-3, 25)), max_size=30)
)
def test_validator_never_raises(n, faces):
    """Arbitrary index arrays: check_mesh reports, it does not crash."""
    V = np.random.default_rng(n).standard_normal((n, 3))
    F = np.array(faces, dtype=np.int64).reshape(-1, 3)
    r = check_mesh(Mesh(V, F, "random"))
    if len(F) and ((F < 0) | (F >= n)).any():
        assert not r.ok and r.n_out_of_range_faces > 0
    fixed = repair(Mesh(V, F, "random"))
    assert fixed.report.n_out_of_range_faces == 0 and fixed.report.n_nonmanifold_edges == 0


def test_mesh_rejects_bad_arrays():
    with pytest.raises(ValueError, match=r"vertices must have shape \(n, 3\)"):
        Mesh(np.zeros((4, 2)), np.zeros((1, 3), int))
    with pytest.raises(ValueError, match="faces must be triangles"):
        Mesh(np.zeros((4, 3)), np.zeros((1, 4), int))
    with pytest.raises(TypeError, match="integer indices"):
        Mesh(np.zeros((4, 3)), np.full((1, 3), 0.5))
