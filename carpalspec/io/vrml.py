"""Open Inventor 2.1, VRML 1.0 and VRML 2.0 (VRML97) scene files as one triangle mesh.

The dialect comes from the first line, never from the file name: the Brown/Crisco wrist
database ships VRML 1.0 (``#VRML V1.0 ascii``, Geomagic Studio exports) in ``.iv`` files,
other wrist data sets VRML 1.0 in ``.wrl`` files, and VTK's importer reads only VRML 2.0
(on VRML 1.0 ``pyvista.read`` returns an empty MultiBlock without an error).

Inventor and VRML 1.0 share one grammar and a traversal state: ``Coordinate3`` sets the
current points, ``IndexedFaceSet`` (and Inventor's ``IndexedTriangleStripSet``) index the
most recent ones, transformation nodes (``Transform``, ``Translation``, ``Rotation``,
``RotationXYZ``, ``Scale``, ``MatrixTransform``, ``ResetTransform``) compose onto the
current matrix, and ``Separator`` restores the state it found. VRML 2.0 nests instead:
``Transform { children [...] }`` and ``Shape { geometry IndexedFaceSet { coord Coordinate
{ point [...] } coordIndex [...] } }``. Both: ``DEF``/``USE``, comments, commas, several
shapes per file (concatenated into one vertex array; a point set used by several face sets
under one matrix is stored once), ``Switch`` (its chosen child) and ``LOD`` (its most
detailed level). Nodes that would change the geometry in a way not read here (``Array``,
``MultipleCopy``, ``Inline``, ``PROTO`` instances) are refused, never silently skipped.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import MeshReadError

_STRINGS_OR_COMMENTS = re.compile(r'"(?:[^"\\]|\\.)*"|#[^\n]*')
_TOKEN = re.compile(r'\s*(?:("(?:[^"\\]|\\.)*")|([{}\[\]])|([^\s{}\[\]"]+))')
_NODE_REFERENCE = re.compile(r"\b(?:USE|DEF)\b")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$|0[xX][0-9a-fA-F]+$")

_REFUSED = {
    "Array": "replicates its children",
    "MultipleCopy": "replicates its children",
    "Inline": "includes another file",
    "WWWInline": "includes another file",
    "PROTO": "defines new node types",
    "EXTERNPROTO": "defines new node types",
}


class _List:
    """A ``[ ... ]`` value: raw text (numbers, converted when a reader needs them) or nodes."""

    __slots__ = ("text", "items")

    def __init__(self, text=None, items=None):
        self.text, self.items = text, items


class _Node:
    __slots__ = ("kind", "fields", "children", "cache")

    def __init__(self, kind):
        self.kind, self.fields, self.children, self.cache = kind, {}, [], None


class _Parser:
    def __init__(self, text: str, source: str):
        # Commas separate values like spaces do; comments go, strings stay.
        self.text = _STRINGS_OR_COMMENTS.sub(lambda m: m.group(0) if m.group(0)[0] == '"' else " ", text)
        self.text = self.text.replace(",", " ")
        self.source = source
        self.pos = 0
        self.defs: dict[str, _Node] = {}

    def fail(self, what: str):
        line = self.text.count("\n", 0, self.pos) + 1
        raise MeshReadError(f"{self.source}: {what} (line {line})")

    def peek(self, ahead: int = 0):
        pos = self.pos
        m = None
        for _ in range(ahead + 1):
            m = _TOKEN.match(self.text, pos)
            if m is None or m.end() == pos:
                return None
            pos = m.end()
        assert m is not None  # ahead >= 0: the loop ran; for the type checker only
        return m.group(1) or m.group(2) or m.group(3)

    def next(self):
        m = _TOKEN.match(self.text, self.pos)
        if m is None or not (m.group(1) or m.group(2) or m.group(3)):
            self.fail("the file ends inside a node (a '}' or ']' is missing)")
        self.pos = m.end()
        return m.group(1) or m.group(2) or m.group(3)

    def nodes(self) -> list[_Node]:
        out = []
        while self.peek() is not None:
            if self.peek() in ("ROUTE",):  # ROUTE a.b TO c.d: events, no geometry
                for _ in range(4):
                    self.next()
                continue
            out.append(self.node())
        return out

    def node(self) -> _Node:
        word = self.next()
        if word == "DEF":
            name = self.next()
            node = self.node()
            self.defs[name] = node
            return node
        if word == "USE":
            name = self.next()
            if name not in self.defs:
                self.fail(f"USE {name} before any DEF {name}")
            return self.defs[name]
        if word in "{}[]" or word.startswith('"'):
            self.fail(f"expected a node, found {word!r}")
        if word in _REFUSED:
            self.fail(f"{word} {_REFUSED[word]}: not supported")
        if self.next() != "{":
            self.fail(f"{word} is not followed by '{{'")
        node = _Node(word)
        while True:
            tok = self.peek()
            if tok is None:
                self.fail(f"the file ends inside {word} (a '}}' is missing)")
            if tok == "}":
                self.next()
                return node
            if tok in ("DEF", "USE") or self.peek(1) == "{":
                node.children.append(self.node())  # Inventor / VRML 1.0: children inline
                continue
            if tok in "[]{" or tok.startswith('"'):
                self.fail(f"unexpected {tok!r} in {word}")
            self.next()
            node.fields[tok] = self.value()

    def value(self):
        tok = self.peek()
        if tok == "[":
            return self.list_value()
        if tok in ("DEF", "USE") or self.peek(1) == "{":
            return self.node()
        if tok is None or tok in "]}":
            self.fail("a field without a value")
        if tok.startswith('"'):
            return self.next()
        if not _NUMBER.match(tok):
            return self.next()  # TRUE, FALSE, NULL, an enum
        values = []
        while (t := self.peek()) is not None and _NUMBER.match(t):
            values.append(self.next())
        return " ".join(values)

    def list_value(self) -> _List:
        start = self.pos = self.text.index("[", self.pos) + 1
        end = self.text.find("]", start)
        if end < 0:
            self.fail("a '[' is never closed")
        chunk = self.text[start:end]
        if "{" not in chunk and '"' not in chunk and not _NODE_REFERENCE.search(chunk):  # numbers: kept as text
            self.pos = end + 1
            return _List(text=chunk)
        items = []
        while self.peek() != "]":
            if self.peek() is None:
                self.fail("a '[' is never closed")
            if _NUMBER.match(self.peek()):  # numbers, then a node: the list of numbers lost its ']'
                self.pos = start - 1
                self.fail("a '[' of numbers is never closed (a node begins before its ']')")
            items.append(self.next() if self.peek().startswith('"') else self.node())
        self.next()
        return _List(items=items)


def _numbers(value, dtype, source: str, what: str) -> np.ndarray:
    text = value.text if isinstance(value, _List) else value
    if not isinstance(text, str):
        raise MeshReadError(f"{source}: {what} is not a list of numbers")
    tokens = text.split()
    try:
        return np.array(tokens, dtype=dtype)
    except (ValueError, OverflowError):
        bad = next(t for t in tokens if not _is_number(t, dtype))
        raise MeshReadError(
            f"{source}: {what} holds {bad[:30]!r}, which is not a number (or too large for one)"
        ) from None


def _is_number(token: str, dtype) -> bool:
    try:
        np.array([token], dtype=dtype)
    except (ValueError, OverflowError):
        return False
    return True


def _field_numbers(node: _Node, name: str, count: int, default, source: str) -> np.ndarray:
    if name not in node.fields:
        return np.asarray(default, dtype=float)
    values = _numbers(node.fields[name], float, source, f"{node.kind} {name}")
    if values.size != count:
        raise MeshReadError(f"{source}: {node.kind} {name} needs {count} numbers, got {values.size}")
    return values


def _rotation(axis_angle: np.ndarray, source: str) -> np.ndarray:
    axis, angle = axis_angle[:3], axis_angle[3]
    norm = np.linalg.norm(axis)
    if norm == 0:
        if angle != 0:
            raise MeshReadError(f"{source}: a rotation about the zero axis")
        return np.eye(3)
    x, y, z = axis / norm
    K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def _homogeneous(R=np.eye(3), t=np.zeros(3)) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = R, t
    return H


def _transform_matrix(node: _Node, source: str) -> np.ndarray:
    """``T C R SR S SR^-1 C^-1`` of a Transform node (VRML 1.0 and 2.0 alike)."""

    def f(name, n, default):
        return _field_numbers(node, name, n, default, source)

    scale_name = "scaleFactor" if "scaleFactor" in node.fields else "scale"
    T = _homogeneous(t=f("translation", 3, [0, 0, 0]))
    C = _homogeneous(t=f("center", 3, [0, 0, 0]))
    R = _homogeneous(_rotation(f("rotation", 4, [0, 0, 1, 0]), source))
    SR = _homogeneous(_rotation(f("scaleOrientation", 4, [0, 0, 1, 0]), source))
    S = np.diag(np.r_[f(scale_name, 3, [1, 1, 1]), 1.0])
    Cinv, SRinv = C.copy(), SR.T.copy()
    Cinv[:3, 3] *= -1
    return T @ C @ R @ SR @ S @ SRinv @ Cinv


def _node_matrix(node: _Node, source: str) -> np.ndarray | None:
    """The matrix an Inventor / VRML 1.0 transformation node composes onto the current one."""
    kind = node.kind
    if kind == "Transform":
        return _transform_matrix(node, source)
    if kind == "Translation":
        return _homogeneous(t=_field_numbers(node, "translation", 3, [0, 0, 0], source))
    if kind == "Rotation":
        return _homogeneous(_rotation(_field_numbers(node, "rotation", 4, [0, 0, 1, 0], source), source))
    if kind == "RotationXYZ":
        axis = {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1]}.get(str(node.fields.get("axis", "X")))
        if axis is None:
            raise MeshReadError(f"{source}: RotationXYZ axis must be X, Y or Z")
        angle = _field_numbers(node, "angle", 1, [0.0], source)
        return _homogeneous(_rotation(np.r_[axis, angle], source))
    if kind == "Scale":
        return np.diag(np.r_[_field_numbers(node, "scaleFactor", 3, [1, 1, 1], source), 1.0])
    if kind == "MatrixTransform":
        # Inventor stores the matrix for row vectors (p' = p M): transpose for columns.
        return _field_numbers(node, "matrix", 16, np.eye(4).ravel(), source).reshape(4, 4).T
    return None


class _Collector:
    """Vertex blocks and faces; one block per (point set, matrix)."""

    def __init__(self, source: str):
        self.source = source
        self.blocks: list = []
        self.faces: list = []
        self.offsets: dict = {}
        self.n = 0
        self.kinds: set[str] = set()

    def points(self, coord: _Node) -> np.ndarray:
        if coord.cache is None:
            if "point" not in coord.fields:
                raise MeshReadError(f"{self.source}: {coord.kind} without a 'point [ ... ]' field")
            values = _numbers(coord.fields["point"], float, self.source, f"{coord.kind} point")
            if values.size % 3:
                raise MeshReadError(f"{self.source}: {coord.kind} has {values.size} numbers, not a multiple of 3")
            coord.cache = values.reshape(-1, 3)
        return coord.cache

    def add(self, coord: _Node, matrix: np.ndarray, index, *, strips: bool, reverse: bool):
        points = self.points(coord)
        key = (id(coord), matrix.tobytes())
        if key not in self.offsets:
            self.offsets[key] = self.n
            transformed = points if np.array_equal(matrix, np.eye(4)) else points @ matrix[:3, :3].T + matrix[:3, 3]
            self.blocks.append(transformed)
            self.n += len(points)
        kind = "IndexedTriangleStripSet" if strips else "IndexedFaceSet"
        idx = _numbers(index, int, self.source, f"{kind} coordIndex")
        F = (strips_to_triangles if strips else polygons_to_triangles)(idx, len(points), self.source)
        if reverse ^ (np.linalg.det(matrix[:3, :3]) < 0):  # keep the outward side outward
            F = F[:, ::-1]
        self.faces.append(F + self.offsets[key])

    def result(self, dialect: str):
        if not self.faces:
            if dialect == "vrml2":
                raise MeshReadError(f"{self.source}: no Shape with an IndexedFaceSet geometry")
            if "Coordinate3" not in self.kinds:
                raise MeshReadError(f"{self.source}: no Coordinate3 node")
            raise MeshReadError(f"{self.source}: no IndexedFaceSet node")
        return np.concatenate(self.blocks), np.concatenate(self.faces)


def _traverse_v1(nodes, state, out: _Collector):
    """Inventor / VRML 1.0: a state (current points, matrix) that nodes change in order."""
    for node in nodes:
        kind = node.kind
        out.kinds.add(kind)
        if kind in ("Separator", "TransformSeparator"):
            inner = dict(state)
            _traverse_v1(node.children, inner, out)
            if kind == "TransformSeparator":  # keeps the points, restores the matrix
                state["coord"] = inner["coord"]
        elif kind in ("Group", "WWWAnchor"):
            _traverse_v1(node.children, state, out)
        elif kind == "Switch":
            which = int(float(node.fields.get("whichChild", -1)))
            chosen = node.children if which == -3 else node.children[which : which + 1] if which >= 0 else []
            _traverse_v1(chosen, state, out)
        elif kind == "LOD":
            _traverse_v1(node.children[:1], state, out)
        elif kind == "Coordinate3":
            out.points(node)  # read where it stands, so that a bad one is named even if unused
            state["coord"] = node
        elif kind == "ResetTransform":
            state["matrix"] = np.eye(4)
        elif kind in ("IndexedFaceSet", "IndexedTriangleStripSet"):
            if state["coord"] is None:
                raise MeshReadError(f"{out.source}: {kind} before any Coordinate3")
            if "coordIndex" in node.fields:
                out.add(
                    state["coord"],
                    state["matrix"],
                    node.fields["coordIndex"],
                    strips=kind == "IndexedTriangleStripSet",
                    reverse=False,
                )
        else:
            matrix = _node_matrix(node, out.source)
            if matrix is not None:
                state["matrix"] = state["matrix"] @ matrix


def _children_v2(node: _Node):
    value = node.fields.get("children")
    items = value.items if isinstance(value, _List) and value.items is not None else []
    return [c for c in items if isinstance(c, _Node)] + node.children


def _traverse_v2(nodes, matrix, out: _Collector):
    """VRML 2.0: grouping nodes nest, ``Transform`` carries its own matrix."""
    for node in nodes:
        kind = node.kind
        if kind == "Transform":
            _traverse_v2(_children_v2(node), matrix @ _transform_matrix(node, out.source), out)
        elif kind in ("Group", "Anchor", "Billboard", "Collision"):
            _traverse_v2(_children_v2(node), matrix, out)
        elif kind in ("Switch", "LOD"):
            field = "choice" if kind == "Switch" else "level"
            value = node.fields.get(field)
            items = [c for c in (value.items or []) if isinstance(c, _Node)] if isinstance(value, _List) else []
            if isinstance(value, _Node):
                items = [value]
            if kind == "Switch":
                which = int(float(node.fields.get("whichChoice", -1)))
                items = items[which : which + 1] if which >= 0 else []
            _traverse_v2(items[:1], matrix, out)
        elif kind == "Shape":
            geometry = node.fields.get("geometry")
            if isinstance(geometry, _Node) and geometry.kind == "IndexedFaceSet":
                coord = geometry.fields.get("coord")
                if not isinstance(coord, _Node):
                    raise MeshReadError(f"{out.source}: IndexedFaceSet without a 'coord Coordinate {{ ... }}'")
                if "coordIndex" in geometry.fields:
                    reverse = str(geometry.fields.get("ccw", "TRUE")) == "FALSE"
                    out.add(coord, matrix, geometry.fields["coordIndex"], strips=False, reverse=reverse)


def scene_dialect(text: str) -> str | None:
    """``"inventor"``, ``"vrml1"``, ``"vrml2"`` from the first line, else None."""
    head = text.lstrip("\ufeff \t\r\n")[:64]
    if head.startswith("#Inventor"):
        return "inventor"
    if head.startswith("#VRML V1."):
        return "vrml1"
    if head.startswith("#VRML V2.") or head.startswith("#X3D"):
        return "vrml2" if head.startswith("#VRML") else None
    return None


def parse_scene(text: str, *, source: str = "<string>"):
    """Parse Open Inventor 2.1, VRML 1.0 or VRML 2.0 text (see the module docstring).

    Parameters
    ----------
    text : str
    source : str
        The file, named in every error with its line.

    Returns
    -------
    V : (n, 3) float64 array
        Every shape's points, transformed, in one array.
    F : (m, 3) int64 array
        Every shape's faces, oriented with the outside out.

    Raises
    ------
    MeshReadError
    """
    dialect = scene_dialect(text)
    header = text.lstrip("\ufeff \t\r\n").splitlines()[0] if text.strip() else ""
    if dialect is None:
        raise MeshReadError(f"{source}: not an Open Inventor or VRML file (no '#Inventor' or '#VRML' header)")
    if dialect == "inventor" and "ascii" not in header.lower():
        raise MeshReadError(f"{source}: only ASCII Open Inventor is supported, header is {header!r}")
    out = _Collector(source)
    try:
        nodes = _Parser(text.lstrip("\ufeff"), source).nodes()  # the header is a comment
        if dialect == "vrml2":
            _traverse_v2(nodes, np.eye(4), out)
        else:
            _traverse_v1(nodes, {"coord": None, "matrix": np.eye(4)}, out)
    except RecursionError:
        raise MeshReadError(f"{source}: nodes nested too deeply to read") from None
    return out.result(dialect)


def polygons_to_triangles(index: np.ndarray, n_points: int, source: str) -> np.ndarray:
    """Fan-triangulate ``-1``-terminated polygons (the last terminator may be missing)."""
    index = _checked_index(index, n_points, source)
    if index.size == 0:
        return np.zeros((0, 3), dtype=np.int64)
    ends = np.flatnonzero(index == -1)
    starts = np.concatenate([[0], ends[:-1] + 1])
    sizes = ends - starts
    if np.any(sizes < 3):
        raise MeshReadError(f"{source}: a face with fewer than 3 vertices in coordIndex")
    if np.all(sizes == 3):
        return index[np.stack([starts, starts + 1, starts + 2], axis=1)]
    triangles: list = []
    for s, k in zip(starts, sizes):
        poly = index[s : s + k]
        triangles.extend((poly[0], poly[i], poly[i + 1]) for i in range(1, k - 1))
    return np.array(triangles, dtype=np.int64)


def strips_to_triangles(index: np.ndarray, n_points: int, source: str) -> np.ndarray:
    index = _checked_index(index, n_points, source)
    triangles: list = []
    start = 0
    for end in map(int, np.flatnonzero(index == -1)):
        strip = index[start:end]
        if len(strip) < 3:
            raise MeshReadError(f"{source}: a triangle strip with fewer than 3 vertices")
        for i in range(len(strip) - 2):  # every other triangle of a strip is reversed
            a, b, c = strip[i : i + 3]
            triangles.append((a, b, c) if i % 2 == 0 else (b, a, c))
        start = end + 1
    return np.array(triangles, dtype=np.int64).reshape(-1, 3)


def _checked_index(index: np.ndarray, n_points: int, source: str) -> np.ndarray:
    index = np.asarray(index, dtype=np.int64)
    if index.size and index[-1] != -1:
        index = np.append(index, -1)  # the last polygon may omit its terminator
    bad = index[(index < -1) | (index >= n_points)]
    if bad.size:
        raise MeshReadError(f"{source}: coordIndex {int(bad[0])} is out of range for {n_points} points")
    return index


def format_iv(V: np.ndarray, F: np.ndarray) -> str:
    """Open Inventor ASCII text for one shape; ``repr`` floats, so a round trip is exact.

    Parameters
    ----------
    V : (n, 3) float array
        Vertices.
    F : (m, 3) int array
        Faces.

    Returns
    -------
    str
    """
    points = ",\n".join(" ".join(repr(float(x)) for x in row) for row in V)
    index = ",\n".join(f"{a}, {b}, {c}, -1" for a, b, c in F)
    return (
        "#Inventor V2.1 ascii\n\n"
        "Separator {\n"
        "  Coordinate3 {\n    point [\n" + points + "\n    ]\n  }\n"
        "  IndexedFaceSet {\n    coordIndex [\n" + index + "\n    ]\n  }\n"
        "}\n"
    )
