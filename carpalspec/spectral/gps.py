"""Global Point Signatures: the shape signature, the point-wise embedding, distances, files.

The shape signature of the paper's eq. 3 is ``1 / sqrt(lambda_i)``. Scaling a
surface by ``alpha`` multiplies ``lambda_i`` by ``alpha**-2`` and the area
``A`` by ``alpha**2``, so ``lambda_i * A`` is scale-invariant and the
normalised signature is ``1 / sqrt(lambda_i * A)`` (default). The paper's
section 2.2 says the eigenvalues were "multiplied by the square of the surface
area"; ``lambda * A**2`` scales as ``alpha**2`` and is *not* scale-invariant,
so carpalspec does not offer it. ``normalize=False`` gives the size-inclusive
signature ``1 / sqrt(lambda_i)`` [length units] of the paper's section 3.3.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .eigen import Spectrum
from ..io import atomic_write, write_csv
from ..provenance import package_versions


@dataclass(frozen=True, eq=False)
class Signature:
    """The GPS shape signature of one mesh.

    Attributes
    ----------
    values : (k,) float64
        GPS coordinates: ``1/sqrt(lambda_i * A)`` (dimensionless) if
        ``normalized``, else ``1/sqrt(lambda_i)`` [length units].
    eigenvalues : (k,) float64, [length units]**-2
    area : float, [length units]**2
    normalized : bool
    name : str
    stiffness, mass, boundary : str or None
        The operators and boundary condition of the spectrum (None: not recorded, e.g. a
        table written without them). :func:`shape_distance` refuses to compare signatures
        whose recorded values differ.
    """

    values: np.ndarray
    eigenvalues: np.ndarray
    area: float
    normalized: bool = True
    name: str = "mesh"
    stiffness: str | None = None
    mass: str | None = None
    boundary: str | None = None

    @property
    def k(self) -> int:
        return len(self.values)


def gps_signature(spec: Spectrum, *, normalize: bool = True) -> Signature:
    """The GPS shape signature (paper eq. 3) of a spectrum."""
    lam = np.asarray(spec.values, dtype=np.float64)
    scale = spec.area if normalize else 1.0
    return Signature(1.0 / np.sqrt(lam * scale), lam, spec.area, normalize, spec.name,
                     spec.stiffness, spec.mass, spec.boundary)


def gps_embedding(spec: Spectrum) -> np.ndarray:
    """Point-wise GPS embedding (paper eq. 2): ``phi_i(s) / sqrt(lambda_i)``, shape ``(n, k)``.

    With M-orthonormal ``phi`` this is in [length units]; its squared
    Euclidean distances sum the Green's-function expansion of the paper.
    """
    if spec.vectors is None:
        raise ValueError(f"{spec.name}: the spectrum was computed without eigenvectors")
    return spec.vectors / np.sqrt(spec.values)


def shape_distance(a: Signature, b: Signature, *, n: int | None = None) -> float:
    """The l2 distance between two signatures over their first ``n`` coordinates."""
    if a.normalized != b.normalized:
        raise ValueError("cannot compare a normalised with an unnormalised signature")
    differ = [f"{what} {getattr(a, what)} vs {getattr(b, what)}" for what in OPERATOR_FIELDS
              if None not in (getattr(a, what), getattr(b, what)) and getattr(a, what) != getattr(b, what)]
    if differ:
        raise ValueError(f"cannot compare {a.name} with {b.name}: their spectra were computed with other "
                         f"operators or conditions ({'; '.join(differ)})")
    n = min(a.k, b.k) if n is None else n
    if n > min(a.k, b.k):
        raise ValueError(f"n = {n} exceeds the signature lengths {a.k} and {b.k}")
    return float(np.linalg.norm(a.values[:n] - b.values[:n]))


def nmse(reference, other) -> float:
    """``||ref - other||^2 / ||ref||^2`` (the paper's section 2.4.1), on arrays or signatures."""
    ref = np.asarray(getattr(reference, "values", reference), dtype=np.float64)
    oth = np.asarray(getattr(other, "values", other), dtype=np.float64)
    if ref.shape != oth.shape:
        raise ValueError(f"shapes differ: {ref.shape} vs {oth.shape}")
    return float(np.sum((ref - oth) ** 2) / np.sum(ref**2))


OPERATOR_FIELDS = ("stiffness", "mass", "boundary")


def signature_columns(k: int) -> list[str]:
    """Column names of a GPS table with ``k`` coordinates."""
    return (
        ["mesh", "area"]
        + [f"lambda_{i}" for i in range(1, k + 1)]
        + [f"gps_{i}" for i in range(1, k + 1)]
        + [f"gps_raw_{i}" for i in range(1, k + 1)]
    )


def signature_row(sig: Signature) -> dict:
    """One table row: eigenvalues, normalised and unnormalised GPS (both from the same solve), as
    Python floats (a CSV writer gives each its shortest exact text)."""
    lam = sig.eigenvalues
    row = {"mesh": sig.name, "area": float(sig.area)}
    row.update({f"lambda_{i}": float(x) for i, x in enumerate(lam, 1)})
    row.update({f"gps_{i}": float(x) for i, x in enumerate(1 / np.sqrt(lam * sig.area), 1)})
    row.update({f"gps_raw_{i}": float(x) for i, x in enumerate(1 / np.sqrt(lam), 1)})
    return row


def save_signatures(path, signatures, *, provenance: dict | None = None) -> None:
    """Write signatures to ``.csv`` (one row per mesh, full precision) or ``.npz``, atomically.

    With the table goes its provenance: the operators and boundary condition of the
    signatures, package versions, and any ``provenance`` entries given (k, tol, the
    Cholesky backend, ...). A ``.csv`` gets it in a sidecar ``.json`` of the same name
    (``gps.csv`` -> ``gps.json``), which pandas and spreadsheets need not know about; an
    ``.npz`` holds it as the JSON string ``provenance``. :func:`load_signatures` reads both.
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
    record = json.dumps({"k": k, **labels, **(provenance or {}), "versions": package_versions()},
                        indent=1, default=str)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise ValueError(f"{path}: signatures are saved as .csv or .npz")
    if suffix == ".npz":
        with atomic_write(path, "wb") as handle:
            np.savez(
                handle,
                mesh=np.array([s.name for s in signatures]),
                area=np.array([s.area for s in signatures]),
                eigenvalues=np.stack([s.eigenvalues for s in signatures]),
                provenance=np.array(record),
            )
        return
    with atomic_write(path.with_suffix(".json")) as handle:
        handle.write(record + "\n")
    write_csv(path, [signature_row(s) for s in signatures], signature_columns(k))


def read_provenance(path) -> dict:
    """The provenance :func:`save_signatures` wrote beside or into ``path`` (empty if none)."""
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
    """Read signatures written by :func:`save_signatures` (eigenvalues and areas are stored;
    the operators and boundary condition come from the provenance record when there is one)."""
    path = Path(path)
    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as data:
            names, areas, lams = data["mesh"], data["area"], data["eigenvalues"]
    else:
        with open(path, newline="", encoding="utf-8-sig", errors="surrogateescape") as handle:
            rows = list(csv.DictReader(handle))
        if not rows:
            raise ValueError(f"{path}: no rows")
        k = sum(1 for c in rows[0] if c.startswith("lambda_"))
        names = [r["mesh"] for r in rows]
        areas = np.array([float(r["area"]) for r in rows])
        lams = np.array([[float(r[f"lambda_{i}"]) for i in range(1, k + 1)] for r in rows])
    record = read_provenance(path)
    labels = {what: record.get(what) for what in OPERATOR_FIELDS}
    out = []
    for name, area, lam in zip(names, areas, lams):
        scale = area if normalize else 1.0
        out.append(Signature(1 / np.sqrt(lam * scale), lam, float(area), normalize, str(name), **labels))
    return out
