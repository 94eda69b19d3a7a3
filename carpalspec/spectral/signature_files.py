"""Signature tables on disk: ``.csv`` (one row per mesh, with a ``.json`` provenance sidecar) or ``.npz``."""

from __future__ import annotations

import csv
import io
import json
import zipfile
from pathlib import Path

import numpy as np

from .._files import SYNTHETIC_COLUMN, atomic_write, read_regular, synthetic_output, write_csv
from ..provenance import package_versions
from ..tables import OPERATOR_FIELDS, signature_columns
from .gps import Signature, gps_values, normalising_size


def signature_row(sig: Signature) -> dict:
    """One table row of a signature, as Python floats (a CSV writer gives each its shortest exact text).

    Parameters
    ----------
    sig : Signature

    Returns
    -------
    dict
        ``mesh``, ``area`` (a solid's also ``volume``), ``lambda_1..k``, ``gps_1..k`` (normalised:
        a solid's ``1/sqrt(lambda V^(2/3))``) and ``gps_raw_1..k`` (unnormalised), from one solve.
    """
    lam = sig.eigenvalues
    row = {"mesh": sig.name, "area": float(sig.area)}
    if sig.volume is not None:
        row["volume"] = float(sig.volume)
    row.update({f"lambda_{i}": float(x) for i, x in enumerate(lam, 1)})
    row.update({f"gps_{i}": float(x) for i, x in enumerate(gps_values(lam, sig.size), 1)})
    row.update({f"gps_raw_{i}": float(x) for i, x in enumerate(gps_values(lam, sig.area, normalize=False), 1)})
    return row


def save_signatures(path, signatures, *, provenance: dict | None = None) -> None:
    """Write signatures to ``.csv`` (one row per mesh, full precision) or ``.npz``, atomically.

    With the table goes its provenance: the operators and boundary condition of the signatures,
    package versions, and any ``provenance`` entries given (k, tol, the Cholesky backend, ...). A
    ``.csv`` gets it in a sidecar ``.json`` of the same name (``gps.csv``: ``gps.json``), which
    pandas and spreadsheets need not know about; an ``.npz`` holds it as the JSON string
    ``provenance``. :func:`load_signatures` reads both.

    Parameters
    ----------
    path : str or Path
    signatures : sequence of Signature
        Of one kind of operators and boundary condition (mixing them is refused).
    provenance : dict, optional
        More entries for the record.

    Raises
    ------
    ValueError
        For signatures of different operators or boundary conditions.
    OutputError
    """
    path = Path(path)
    signatures = list(signatures)
    if not signatures:
        raise ValueError("no signatures to save")
    k = signatures[0].k
    if any(s.k != k for s in signatures):
        raise ValueError("all signatures must have the same number of coordinates")
    labels = {}
    for what in OPERATOR_FIELDS:
        values = {getattr(s, what) for s in signatures} - {None}
        if len(values) > 1:
            raise ValueError(f"one table holds signatures of different {what}: {', '.join(sorted(values))}")
        labels[what] = values.pop() if values else None
    fields = {"k": k, **labels, **(provenance or {}), "versions": package_versions()}
    if synthetic_output():  # the table of phantoms says so in its record too
        fields[SYNTHETIC_COLUMN] = True
    record = json.dumps(fields, indent=1, default=str)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise ValueError(f"{path}: signatures are saved as .csv or .npz")
    solid = labels["stiffness"] == "tetrahedral"
    if solid and any(s.volume is None for s in signatures):
        raise ValueError("signatures of solids (stiffness tetrahedral) need their volumes")
    if suffix == ".npz":
        arrays = {
            "mesh": np.array([s.name for s in signatures]),
            "area": np.array([s.area for s in signatures]),
            "eigenvalues": np.stack([s.eigenvalues for s in signatures]),
            "provenance": np.array(record),
        }
        if solid:
            arrays["volume"] = np.array([s.volume for s in signatures], dtype=np.float64)
        with atomic_write(path, "wb") as handle:
            np.savez(handle, **arrays)  # type: ignore[arg-type]  # numpy's stub types only allow_pickle
        return
    with atomic_write(path.with_suffix(".json")) as handle:
        handle.write(record + "\n")
    columns = signature_columns(k)
    write_csv(path, [signature_row(s) for s in signatures], columns[:2] + ["volume"] * solid + columns[2:])


def read_provenance(path) -> dict:
    """The provenance :func:`save_signatures` wrote beside or into a table.

    Parameters
    ----------
    path : str or Path
        The ``.csv`` (its ``.json`` beside it is read) or the ``.npz``.

    Returns
    -------
    dict
        Empty if there is none.
    """
    path = Path(path)
    try:
        if path.suffix.lower() == ".npz":
            with np.load(path, allow_pickle=False) as data:
                return json.loads(str(data["provenance"])) if "provenance" in data.files else {}
        sidecar = path.with_suffix(".json")
        return json.loads(sidecar.read_text()) if sidecar.is_file() else {}
    except (ValueError, OSError) as exc:
        raise ValueError(f"{path}: its provenance record cannot be read ({exc})") from None


def load_signatures(path, *, normalize: bool = True) -> list[Signature]:
    """Read signatures written by :func:`save_signatures` (``.csv`` with its ``.json``, or ``.npz``).

    Eigenvalues and areas are stored; the operators and boundary condition come from the provenance
    record when there is one.

    Parameters
    ----------
    path : str or Path
    normalize : bool
        Give the normalised (True) or the unnormalised GPS.

    Returns
    -------
    list of Signature
        One per row.
    """
    path = Path(path)
    try:
        names, areas, lams, volumes = _read_table(path)
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: not a signature table ({exc})") from None
    except (OSError, KeyError, TypeError, zipfile.BadZipFile, EOFError) as exc:  # missing, torn, foreign, short rows
        raise ValueError(f"{path}: not a signature table ({type(exc).__name__}: {exc})") from None
    lams, areas = np.asarray(lams, dtype=np.float64), np.asarray(areas, dtype=np.float64)
    if lams.ndim != 2 or lams.shape[1] == 0 or len(names) != len(lams) or areas.shape != (len(lams),):
        raise ValueError(f"{path}: not a signature table (eigenvalues of shape {lams.shape}, {len(areas)} areas)")
    # A spectrum: finite, positive, ascending eigenvalues of a surface of finite, positive area. NaN
    # passes no comparison, so each bad row is found by what it is not.
    bad = ~(np.all(np.isfinite(lams), axis=1) & np.all(lams > 0, axis=1) & np.all(np.diff(lams, axis=1) >= 0, axis=1))
    bad |= ~(np.isfinite(areas) & (areas > 0))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{path}: row {i + 1} ({names[i]}) holds no spectrum: eigenvalues must be finite, positive and "
            "ascending, the area finite and positive"
        )
    record = read_provenance(path)
    labels = {what: record.get(what) for what in OPERATOR_FIELDS}
    if labels["stiffness"] is not None and (labels["stiffness"] == "tetrahedral") != (volumes is not None):
        raise ValueError(
            f"{path}: a table of solids (stiffness tetrahedral) has a volume column, and only it; "
            f"this one's record says stiffness {labels['stiffness']} and its volumes are "
            f"{'there' if volumes is not None else 'missing'}"
        )
    if volumes is not None:
        volumes = np.asarray(volumes, dtype=np.float64)
        bad = ~(np.isfinite(volumes) & (volumes > 0))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{path}: row {i + 1} ({names[i]}): the volume must be finite and positive")
    out = []
    for i, (name, area, lam) in enumerate(zip(names, areas, lams)):
        volume = None if volumes is None else float(volumes[i])
        out.append(
            Signature(
                gps_values(lam, normalising_size(area, volume), normalize),
                lam,
                float(area),
                normalize,
                str(name),
                **labels,
                volume=volume,
            )
        )
    return out


def _read_table(path: Path):
    """``(names, areas, eigenvalues, volumes or None)`` of a ``.npz`` (never unpickled) or ``.csv`` table."""
    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as data:
            volumes = data["volume"] if "volume" in data.files else None
            return data["mesh"], np.asarray(data["area"], dtype=np.float64), data["eigenvalues"], volumes
    text = read_regular(path, what="the signature table").decode("utf-8-sig", errors="surrogateescape")
    rows = list(csv.DictReader(io.StringIO(text, newline="")))
    if not rows:
        raise ValueError(f"{path}: no rows")
    k = sum(1 for c in rows[0] if c.startswith("lambda_"))
    names = [r["mesh"] for r in rows]
    areas = np.array([float(r["area"]) for r in rows])
    volumes = np.array([float(r["volume"]) for r in rows]) if "volume" in rows[0] else None
    return names, areas, [[float(r[f"lambda_{i}"]) for i in range(1, k + 1)] for r in rows], volumes
