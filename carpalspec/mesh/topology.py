"""Topology of a triangle mesh: edges, boundaries, components, non-manifold and pinched vertices.

Plain numpy/scipy, never libigl, so that it cannot crash on the defective input it exists to detect.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def unique_rows(A: np.ndarray):
    """Unique rows of a non-negative integer array, fast.

    Through one int64 key per row, since 1-D ``np.unique`` is ~10x faster than ``axis=0``; the key
    is exact while ``base ** ncols`` fits in int64, else this falls back to ``axis=0``.

    Parameters
    ----------
    A : (r, c) non-negative int array

    Returns
    -------
    rows : (u, c) array
        The unique rows, sorted.
    first_index : (u,) int array
        Where each first occurs in ``A``.
    inverse : (r,) int array
        The unique row of each row of ``A``.
    counts : (u,) int array
        How often each occurs.
    """
    A = np.asarray(A, dtype=np.int64)
    if len(A) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return A, empty, empty, empty
    base = int(A.max()) + 1 if A.size else 1
    if base ** A.shape[1] >= 2**63:
        _, first, inverse, counts = np.unique(A, axis=0, return_index=True, return_inverse=True, return_counts=True)
    else:
        key = np.zeros(len(A), dtype=np.int64)
        for col in A.T:
            key = key * base + col
        _, first, inverse, counts = np.unique(key, return_index=True, return_inverse=True, return_counts=True)
    return A[first], first, inverse.reshape(-1), counts


class Edges(NamedTuple):
    """The undirected edges of a face array, from one sort of its half-edges (:func:`undirected_edges`).

    Parameters
    ----------
    half : (3m, 2) int64
        Half-edge ``h = j * m + f`` is ``(F[f, j], F[f, (j + 1) % 3])``.
    edges : (e, 2) int64
        Each edge once, as a row ``(lo, hi)`` with ``lo <= hi``, the rows sorted.
    inverse : (3m,) int64
        The edge of each half-edge.
    counts : (e,) int64
        The number of faces on each edge.
    order : (3m,) int64
        The half-edges, edge by edge.
    """

    half: np.ndarray
    edges: np.ndarray
    inverse: np.ndarray
    counts: np.ndarray
    order: np.ndarray


def stable_sort(key: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(order, key[order])``: the stable sort of non-negative integer keys.

    With each key's index in its low bits, one in-place sort of 64-bit values gives the order and
    the sorted keys together: 3-4x faster than ``np.argsort(kind="stable")`` and a gather. Keys too
    large to share 62 bits with the index take the ``argsort`` path.

    Parameters
    ----------
    key : (k,) int64 array
        Non-negative.

    Returns
    -------
    order : (k,) int64 array
        The indices that sort ``key``, ties in index order.
    sorted_key : (k,) int64 array
    """
    key = np.asarray(key, dtype=np.int64)
    shift = len(key).bit_length()
    if key.max(initial=0) < 2 ** (62 - shift):
        packed = (key << shift) | np.arange(len(key))
        packed.sort()
        return packed & ((1 << shift) - 1), packed >> shift
    order = np.argsort(key, kind="stable")
    return order, key[order]


def undirected_edges(F: np.ndarray) -> Edges:
    """The edges of a triangle mesh, each once, with the map from the faces' half-edges.

    Parameters
    ----------
    F : (m, 3) int array
        Faces (indices >= 0).

    Returns
    -------
    Edges
        ``half`` (3m, 2) the half-edges (face edges 01, 12, 20 of every face in turn), ``edges``
        (e, 2) each edge once with its smaller index first, ``inverse`` (3m,) the edge of each
        half-edge, ``counts`` (e,) the faces on each edge, ``order`` (3m,) the half-edges sorted
        by edge.
    """
    m = len(F)
    half = np.empty((3 * m, 2), dtype=np.int64)
    for j in range(3):  # slice copies: fancy indexing (F[:, [0, 1]]) takes 15x as long
        half[j * m : (j + 1) * m, 0], half[j * m : (j + 1) * m, 1] = F[:, j], F[:, (j + 1) % 3]
    lo, hi = np.minimum(half[:, 0], half[:, 1]), np.maximum(half[:, 0], half[:, 1])
    # One int64 key per edge (exact below ~3e9 vertices): a 1-D sort is ~10x faster than
    # np.unique(axis=0).
    key = lo * (int(hi.max(initial=0)) + 1) + hi
    order, sorted_key = stable_sort(key)
    first_of_edge = np.r_[True, sorted_key[1:] != sorted_key[:-1]] if len(key) else np.zeros(0, dtype=bool)
    start = np.flatnonzero(first_of_edge)
    counts = np.diff(np.r_[start, len(key)])
    inverse = np.empty(len(key), dtype=np.int64)
    inverse[order] = np.cumsum(first_of_edge) - 1
    first = order[start]
    return Edges(half, np.stack([lo[first], hi[first]], axis=1), inverse, counts, order)


def boundary_vertices(faces: np.ndarray) -> np.ndarray:
    """Sorted indices of the vertices on a boundary edge (an edge of one face only).

    Parameters
    ----------
    faces : (m, 3) int array

    Returns
    -------
    (b,) int64 array
        Empty for a closed surface.
    """
    F = np.asarray(faces, dtype=np.int64)
    if len(F) == 0:
        return np.zeros(0, dtype=np.int64)
    edges = undirected_edges(F)
    return np.unique(edges.edges[edges.counts == 1])


def _n_duplicate_points(P: np.ndarray) -> int:
    """How many rows of a float array repeat an earlier row exactly (``-0.0 == 0.0``, NaN never)."""
    if len(P) < 2:
        return 0
    P = P + 0.0  # -0.0 becomes 0.0: equal points get equal bits
    # One 64-bit hash per row and an integer sort (a lexsort of three float columns costs 10x
    # more); equal points have equal hashes, so only rows whose hash repeats are compared exactly.
    bits = P.view(np.uint64)
    h = (bits[:, 0] * np.uint64(0x9E3779B97F4A7C15)) ^ (bits[:, 1] * np.uint64(0xC2B2AE3D27D4EB4F)) ^ bits[:, 2]
    order = np.argsort(h)
    tied = np.flatnonzero(h[order][1:] == h[order][:-1])
    if not len(tied):
        return 0
    S = P[np.unique(np.concatenate([order[tied], order[tied + 1]]))]
    S = S[np.lexsort(S.T[::-1])]
    return int(np.sum(np.all(S[1:] == S[:-1], axis=1)))


def _n_components(n: int, edges: np.ndarray) -> tuple[int, np.ndarray]:
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)


def _nonmanifold_vertices(F: np.ndarray, edges: Edges) -> np.ndarray:
    """Vertices whose incident faces form more than one edge-connected fan."""
    m = len(F)
    if m == 0:
        return np.zeros(0, dtype=np.int64)
    order, inverse, half = edges.order, edges.inverse, edges.half
    if np.all(edges.counts == 2):
        h1, h2 = order[0::2], order[1::2]  # the two half-edges of each edge
        if np.all(half[h1, 0] != half[h2, 0]):  # closed and consistently oriented: the common case
            return _pinched_vertices(F, half, h1, h2)
    # Half-edge h = j*m + f is the edge (F[f, j], F[f, (j+1)%3]); its two
    # corners are (f, j) and (f, (j+1)%3), numbered corner = 3*f + j.
    h = np.arange(3 * m)
    f, j = h % m, h // m
    c_start, c_end = 3 * f + j, 3 * f + (j + 1) % 3
    same = inverse[order[1:]] == inverse[order[:-1]]
    h1, h2 = order[:-1][same], order[1:][same]
    # Two half-edges of one edge join the corners that sit on the same vertex: start to end when
    # they run in opposite directions (a consistent orientation), start to start otherwise.
    parallel = half[h1, 0] == half[h2, 0]
    pairs = np.concatenate(
        [
            np.stack([c_start[h1], np.where(parallel, c_start[h2], c_end[h2])], axis=1),
            np.stack([c_end[h1], np.where(parallel, c_end[h2], c_start[h2])], axis=1),
        ]
    )
    n_fans, label = _n_components(3 * m, pairs)
    # A fan's corners all sit on one vertex: count the fans per vertex.
    vertex_of_fan = np.empty(n_fans, dtype=np.int64)
    vertex_of_fan[label] = F.reshape(-1)  # the vertex of corner 3*f + j
    return np.flatnonzero(np.bincount(vertex_of_fan) > 1)


def _pinched_vertices(F: np.ndarray, half: np.ndarray, h1: np.ndarray, h2: np.ndarray) -> np.ndarray:
    """:func:`_nonmanifold_vertices` of a closed, consistently oriented, edge-manifold mesh.

    There, the half-edges leaving a vertex are permuted by ``h -> next(twin(h))`` (turning around
    the vertex face by face), and each fan is one cycle of that permutation. Each half-edge's
    cycle is labelled by its smallest member with pointer doubling (log2 of the largest valence
    steps on arrays, 4-6x faster than a graph search over all corners); a vertex with more than
    one labelled cycle is pinched.
    """
    m = len(F)
    twin = np.empty(3 * m, dtype=np.int64)
    twin[h1], twin[h2] = h2, h1
    succ = (twin + m) % (3 * m)  # next(j*m + f) = ((j+1) % 3)*m + f
    start = half[:, 0]
    label = np.arange(3 * m)
    for _ in range(int(np.ceil(np.log2(max(np.bincount(start).max(), 2))))):
        label = np.minimum(label, label[succ])
        succ = succ[succ]
    fans = np.bincount(start[label == np.arange(3 * m)], minlength=int(start.max()) + 1)
    return np.flatnonzero(fans > 1)
