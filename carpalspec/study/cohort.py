"""Cohorts: which mesh is which subject's which bone on which side, in which group.

A cohort is a table with the columns ``path, subject, group, side, bone``
plus any covariates (age, ...). It comes from a manifest CSV, from a folder
and a filename pattern (with a demographics CSV joined on ``subject``), or
from the Moore et al. (2007) wrist database layout. Bone and side names are
matched case-insensitively with the usual spellings and mapped to one
vocabulary: bones ``capitate hamate lunate pisiform scaphoid trapezium
trapezoid triquetrum metacarpal1 .. metacarpal5 radius ulna``, sides
``right left``.
"""

from __future__ import annotations

import csv
import functools
import io
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from .._files import SYNTHETIC_COLUMN, carries_synthetic_mark, truthy
from .._repr import summarised
from ..errors import CohortError
from ..io import FORMATS
from ..tables import computed_column

_BONE_ALIASES = {
    "capitate": ("cap", "capitate", "os capitatum"),
    "hamate": ("ham", "hamate"),
    "lunate": ("lun", "lunate"),
    "pisiform": ("pis", "pisiform"),
    "scaphoid": ("sca", "scaphoid", "navicular"),
    "trapezium": ("tpm", "trapezium", "greater multangular"),
    "trapezoid": ("tpd", "trapezoid", "lesser multangular"),
    "triquetrum": ("trq", "triquetrum", "triquetral"),
    "radius": ("rad", "radius"),
    "ulna": ("uln", "ulna"),
    **{
        f"metacarpal{i}": (f"mc{i}", f"{i}mc", f"metacarpal{i}", f"metacarpal {i}", f"metacarpal_{i}")
        for i in range(1, 6)
    },
}
_SIDE_ALIASES = {"right": ("r", "right", "rt"), "left": ("l", "left", "lt")}
BONES = tuple(_BONE_ALIASES)
CARPALS = ("capitate", "hamate", "lunate", "pisiform", "scaphoid", "trapezium", "trapezoid", "triquetrum")
_BONE_LOOKUP = {alias: bone for bone, names in _BONE_ALIASES.items() for alias in names}
_SIDE_LOOKUP = {alias: side for side, names in _SIDE_ALIASES.items() for alias in names}
COLUMNS = ("path", "subject", "group", "side", "bone")
ONE_GROUP = "all"  # the group of every subject when no demographics give groups


def canonical_bone(name: str) -> str:
    """A bone's name in the vocabulary: ``'Cap'``, ``'capitate'``, ``'1mc'`` give ``'capitate'``, ``'metacarpal1'``.

    Parameters
    ----------
    name : str

    Returns
    -------
    str

    Raises
    ------
    CohortError
        For a name that is no known bone.
    """
    key = str(name).strip().lower().replace("-", " ")
    if key not in _BONE_LOOKUP:
        raise CohortError(
            f"unknown bone {name!r} (known: {', '.join(BONES)}, or their codes "
            "cap ham lun pis sca tpm tpd trq rad uln mc1-mc5)"
        )
    return _BONE_LOOKUP[key]


def canonical_side(name: str) -> str:
    """A side's name in the vocabulary: ``'R'``, ``'right'``, ``'Lt'`` give ``'right'`` or ``'left'``.

    Parameters
    ----------
    name : str

    Returns
    -------
    {"right", "left"}

    Raises
    ------
    CohortError
        For anything else.
    """
    key = str(name).strip().lower()
    if key not in _SIDE_LOOKUP:
        raise CohortError(f"unknown side {name!r} (use R/right or L/left)")
    return _SIDE_LOOKUP[key]


@summarised
@dataclass(frozen=True)
class Cohort:
    """The meshes of a study, and where they came from.

    Parameters
    ----------
    rows : tuple of dict
        ``path, subject, group, side, bone`` and any covariates (``label`` for a label volume).
    source : str
        Where the rows came from (a manifest, a folder and pattern, the Moore layout).
    mirror_left : bool
        Mirror the left bones (``x -> -x``) before the spectra.
    notes : tuple of str
        What the user should know about how the tables were read.
    """

    rows: tuple
    source: str
    mirror_left: bool = False
    notes: tuple = ()  # what the user should know about how the tables were read

    @functools.cached_property
    def synthetic(self) -> bool:
        """Whether any row is marked synthetic (``synthetic`` true or yes: the phantom cohort's manifest),
        or any mesh file says so itself (the phantoms carry the mark, whatever table lists them)."""
        return any(truthy(r.get(SYNTHETIC_COLUMN, "")) for r in self.rows) or any(
            carries_synthetic_mark(r["path"]) for r in self.rows
        )

    def summary(self) -> dict:
        """Mesh counts per ``(bone, side, group)``."""
        return dict(sorted(Counter((r["bone"], r["side"], r["group"]) for r in self.rows).items()))

    def restricted(self, *, bones) -> Cohort:
        """The same cohort with only the rows of ``bones`` (canonical names)."""
        rows = tuple(r for r in self.rows if r["bone"] in bones)
        if not rows:
            raise CohortError(f"{self.source}: no meshes of {', '.join(bones)}")
        return Cohort(rows, f"{self.source}, bones {', '.join(bones)}", self.mirror_left, self.notes)

    def select(self, **where) -> list[dict]:
        """Rows whose columns equal the given values, e.g. ``select(bone="lunate", side="left")``."""
        return [r for r in self.rows if all(r.get(k) == v for k, v in where.items())]


def read_text(path) -> tuple[str, str]:
    """A table's text and a note: UTF-8 (a byte-order mark, as Excel writes, is dropped), else
    Windows-1252 (what spreadsheets on Windows save), said in the note with the first bad byte."""
    data = Path(path).read_bytes()
    try:
        return data.decode("utf-8-sig"), ""
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        bad = f"byte 0x{data[exc.start]:02x} on line {line}"
    for encoding in ("cp1252", "latin-1"):  # latin-1 decodes any byte; cp1252 leaves 5 undefined
        try:
            text = data.decode(encoding)
        except UnicodeDecodeError:
            continue
        return text, (
            f"{path} is not UTF-8 ({bad}); read as {encoding}. "
            "Save it as UTF-8 (CSV UTF-8 in Excel) to be sure of the names"
        )
    raise AssertionError("latin-1 decodes every byte")  # pragma: no cover


def _read_table(path, notes=None) -> list[dict]:
    """The rows of a manifest or demographics table, column names stripped and in lower case.

    A name that two columns share once so written (``group`` and ``Group``) is refused: which one is
    meant cannot be known. A column that carpalspec computes (``gps_7``, ``lambda_3``, ``area``: a
    ``gps.csv`` used as a manifest) is dropped with a note: a coordinate of another run, taken for
    this one's, would be a silently wrong number."""
    path = Path(path)
    if not path.is_file():
        raise CohortError(f"{path}: no such file")
    try:
        text, note = read_text(path)
    except OSError as exc:
        raise CohortError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if note and notes is not None:
        notes.append(note)
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        header = [name.strip().lower() for name in (reader.fieldnames or []) if name]
        twice = sorted({n for n in header if header.count(n) > 1})
        if twice:
            spellings = [name for name in reader.fieldnames or [] if name and name.strip().lower() in twice]
            raise CohortError(
                f"{path}: the columns {', '.join(map(repr, spellings))} are one name in another case or spacing; "
                "keep one"
            )
        computed = [n for n in header if computed_column(n)]
        rows = [
            {
                k.strip().lower(): (v or "").strip()
                for k, v in row.items()
                if k and not computed_column(k.strip().lower())
            }
            for row in reader
        ]
    except csv.Error as exc:
        raise CohortError(f"{path}: line {reader.line_num}: not a CSV table ({exc})") from None
    if not rows:
        raise CohortError(f"{path}: no rows")
    if computed and notes is not None:
        shown = ", ".join(computed[:6]) + (f" and {len(computed) - 6} more" if len(computed) > 6 else "")
        notes.append(f"{path}: ignored the columns that carpalspec computes ({shown}): each run computes its own")
    return rows


def _finish(rows: list[dict], source: str, mirror_left: bool, notes=()) -> Cohort:
    seen = {}
    for i, row in enumerate(rows):
        if not Path(row["path"]).is_file():
            raise CohortError(f"{source}: row {i + 1}: mesh file {row['path']} does not exist")
        key = (row["subject"], row["side"], row["bone"])
        if key in seen:
            raise CohortError(
                f"{source}: subject {key[0]} has two {key[1]} {key[2]} meshes: {seen[key]} and {row['path']}"
            )
        seen[key] = row["path"]
    return Cohort(tuple(rows), source, mirror_left, tuple(notes))


def _join(rows, demographics, group_column: str, source: str, notes: list) -> list[dict]:
    if demographics is None:  # one group: left vs right and the atlas, no group comparison
        for row in rows:
            row.setdefault("group", ONE_GROUP)
        return rows
    people = _read_table(demographics, notes)
    if "subject" not in people[0]:
        raise CohortError(f"{demographics}: needs a 'subject' column")
    table, line = {}, {}
    for i, person in enumerate(people, 2):  # line 1 is the header
        subject = person["subject"]
        if subject in table and table[subject] != person:
            raise CohortError(
                f"{demographics}: subject {subject} is listed twice, differently, on lines "
                f"{line[subject]} and {i}; keep one"
            )
        table[subject], line[subject] = person, line.get(subject, i)
    missing = sorted({r["subject"] for r in rows} - set(table))
    if missing:
        raise CohortError(f"{source}: subjects without demographics in {demographics}: {', '.join(missing)}")
    own = sorted(set(people[0]) & {"path", "side", "bone", "label"})
    if own:  # the mesh's own side or bone, replaced by a person's: every row silently another mesh's
        raise CohortError(
            f"{demographics}: the column {', '.join(own)} would replace the meshes' own; rename it (e.g. dominant_side)"
        )
    out = []
    for row in rows:
        extra = {k: v for k, v in table[row["subject"]].items() if k != "subject"}
        if group_column not in extra:
            raise CohortError(f"{demographics}: no column {group_column!r} for the groups")
        out.append({**row, **extra, "group": extra[group_column]})
    return out


def cohort_from_manifest(path, *, mirror_left: bool = False) -> Cohort:
    """A cohort from a CSV with at least ``path, subject, group, side, bone``.

    Parameters
    ----------
    path : str or Path
        Paths in it are relative to its folder; a ``label`` column makes a row a label volume's.
    mirror_left : bool

    Returns
    -------
    Cohort

    Raises
    ------
    CohortError
        Naming the file and row: missing columns or files, unknown bones or sides, duplicates.
    """
    path = Path(path)
    notes = []
    rows = _read_table(path, notes)
    missing = [c for c in COLUMNS if c not in rows[0]]
    if missing:
        raise CohortError(f"{path}: missing columns {', '.join(missing)} (needs {', '.join(COLUMNS)})")
    out = []
    for i, row in enumerate(rows):
        try:
            row = {**row, "bone": canonical_bone(row["bone"]), "side": canonical_side(row["side"])}
        except CohortError as exc:
            raise CohortError(f"{path}: row {i + 1}: {exc}") from None
        mesh = Path(row["path"])
        row["path"] = str(mesh if mesh.is_absolute() else path.parent / mesh)
        out.append(row)
    return _finish(out, str(path), mirror_left, notes)


def pattern_regex(pattern: str, required=("subject", "side", "bone")) -> re.Pattern:
    """The regular expression of a filename pattern: ``{field}`` matches one path component's
    text; a field used twice must match the same text both times; ``required`` fields must be there."""
    pieces = re.split(r"(\{[^{}]*\})", pattern)
    fields, regex = [], ""
    for piece in pieces:
        if piece.startswith("{") and piece.endswith("}"):
            name = piece[1:-1]
            if not name.isidentifier():
                raise CohortError(
                    f"pattern {pattern!r}: {piece} is not a field name "
                    "(letters, digits and _, not starting with a digit)"
                )
            regex += f"(?P={name})" if name in fields else f"(?P<{name}>[^/]+?)"
            fields.append(name)
        elif "{" in piece or "}" in piece:
            raise CohortError(f"pattern {pattern!r}: unbalanced brace in {piece!r}")
        else:
            regex += re.escape(piece)
    for needed in required:
        if needed not in fields:
            raise CohortError(f"pattern {pattern!r} has no {{{needed}}} field")
    return re.compile(regex + "$", flags=re.IGNORECASE)


def cohort_from_pattern(
    folder,
    pattern: str,
    *,
    demographics=None,
    group_column: str = "sex",
    mirror_left: bool = False,
    labels: dict | None = None,
) -> Cohort:
    """Mesh files (or label volumes) under a folder whose relative path matches a pattern.

    Parameters
    ----------
    folder : str or Path
    pattern : str
        With ``{subject}``, ``{side}``, ``{bone}`` (and any other ``{field}``), e.g.
        ``"{subject}_{side}_{bone}.stl"`` or ``"{subject}/{side}/{bone}.vtk"``.
    demographics : str or Path, optional
        A CSV joined on ``subject``.
    group_column : str
        Its column giving the group.
    mirror_left : bool
    labels : dict of int to str, optional
        ``{label value: bone}``: the files are label volumes (e.g. ``"{subject}_{side}.nii.gz"``,
        no ``{bone}``), each giving one row per label with a ``label`` column; the batch meshes them.

    Returns
    -------
    Cohort

    Raises
    ------
    CohortError
    """
    from ..volumes.read import is_volume_path

    folder = Path(folder)
    if not folder.is_dir():
        raise CohortError(f"{folder}: no such folder")
    if labels:
        if re.search(r"\{bone\}", pattern):
            raise CohortError(
                f"pattern {pattern!r}: with labels, the bones come from the label map; drop {{bone}} from the "
                "pattern, or, for one label volume per bone, list the files in a --manifest with columns path, "
                "subject, side, bone and label (the label of that bone in that file)"
            )
        regex = pattern_regex(pattern, required=("subject", "side"))
        bones = {value: canonical_bone(bone) for value, bone in labels.items()}
        wanted, what = is_volume_path, "label volume"
    else:
        regex, wanted, what = pattern_regex(pattern), (lambda p: p.suffix.lower() in FORMATS), "mesh file"
    rows = []
    for f in sorted(p for p in folder.rglob("*") if p.is_file() and wanted(p)):
        match = regex.match(f.relative_to(folder).as_posix())
        if not match:
            continue
        fields = match.groupdict()
        try:
            fields["side"] = canonical_side(fields["side"])
            if not labels:
                fields["bone"] = canonical_bone(fields["bone"])
        except CohortError as exc:
            raise CohortError(f"{f}: {exc}") from None
        if labels:
            rows += [{"path": str(f), **fields, "bone": bone, "label": str(value)} for value, bone in bones.items()]
        else:
            rows.append({"path": str(f), **fields})
    if not rows:
        raise CohortError(f"{folder}: no {what} matches the pattern {pattern!r}")
    notes = []
    rows = _join(rows, demographics, group_column, str(folder), notes)
    return _finish(rows, f"{folder} ({pattern})", mirror_left, notes)


def cohort_from_moore(folder, demographics=None, *, group_column: str = "sex") -> Cohort:
    """The Moore et al. (2007) layout ``<subject>/RightIV/<subject>_<bone>_R.iv`` (and LeftIV, _L).

    Subjects may have one side only; names are matched case-insensitively (``_SCA_L.iv``,
    ``leftiv``). The files are VRML 1.0 despite their suffix, which :func:`carpalspec.load_mesh`
    reads by content. Left bones in that database are already mirrored, so they are not mirrored.

    Parameters
    ----------
    folder : str or Path
    demographics : str or Path, optional
        A CSV with a ``subject`` column; without it every subject is in one group (no group
        comparison; left vs right and the atlas still run).
    group_column : str
        The demographics column giving the groups.

    Returns
    -------
    Cohort

    Raises
    ------
    CohortError
    """
    cohort = cohort_from_pattern(
        folder, "{subject}/{folder}/{name}_{bone}_{side}.iv", demographics=demographics, group_column=group_column
    )
    folders = {"right": "rightiv", "left": "leftiv"}
    bad = [
        r["path"]
        for r in cohort.rows
        if r["name"].lower() != r["subject"].lower() or r["folder"].lower() != folders[r["side"]]
    ]
    if bad:
        raise CohortError(f"{folder}: files outside the Moore layout: {', '.join(bad[:3])}")
    rows = tuple({k: v for k, v in r.items() if k not in ("name", "folder")} for r in cohort.rows)
    return Cohort(rows, f"{folder} (Moore et al. 2007 layout)", mirror_left=False, notes=cohort.notes)
