"""--operator and the anisotropic operator's settings on the command line: what goes together, what
is recorded, and that a cached isotropic spectrum never answers an anisotropic request."""

import contextlib
import dataclasses
import hashlib
import json

import numpy as np
import pandas as pd
import pytest
from conftest import run_cli

from carpalspec import save_mesh
from carpalspec.phantoms import bone_phantom
from carpalspec.spectral import Anisotropy, load_signatures, shape_distance
from carpalspec.study.batch import CACHE_VERSION, GpsParameters


@pytest.fixture
def meshes(tmp_path):
    folder = tmp_path / "in"
    for i in (1, 2):
        save_mesh(folder / f"b{i}.stl", bone_phantom(i, level=2))
    return folder


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--alpha", "2"], "--alpha needs --operator principal or mean"),
        (["--psi", "exp", "--curvature-rings", "3"], "--psi, --curvature-rings need --operator principal or mean"),
        (["--operator", "mean", "--theta", "1"], "--theta turns the principal frame: it needs --operator principal"),
        (["--operator", "principal", "--stiffness", "intrinsic_delaunay"], "is built on the given triangles"),
        (["--operator", "principal", "--curvature-estimator", "tensor", "--curvature-rings", "3"], ""),
    ],
)
def test_options_that_do_not_go_together_are_refused_before_any_work(meshes, tmp_path, capsys, argv, message):
    out = tmp_path / "out" / "gps.csv"
    code, _, err = run_cli(["gps", meshes, "-k", "4", "-o", out, *argv], capsys)
    if not message:  # rings without the libigl estimator: taken, recorded, harmless
        assert code == 0, err
        return
    assert code == 2 and message in err, err
    assert not (tmp_path / "out").exists()


def test_an_anisotropic_table_records_its_operator_and_is_not_compared_with_an_isotropic_one(meshes, tmp_path, capsys):
    iso, aniso = tmp_path / "iso.csv", tmp_path / "aniso.csv"
    assert run_cli(["gps", meshes, "-k", "6", "-o", iso], capsys)[0] == 0
    code, _, err = run_cli(["gps", meshes, "-k", "6", "-o", aniso, "--operator", "principal", "--alpha", "2"], capsys)
    assert code == 0, err
    record = json.loads(aniso.with_suffix(".json").read_text())
    assert record["stiffness"] == "anisotropic"
    assert record["operator"] == Anisotropy(alpha=2.0).label
    assert record["anisotropy"] == Anisotropy(alpha=2.0).settings()
    a, b = load_signatures(iso)[0], load_signatures(aniso)[0]
    assert a.operator == "isotropic" and b.operator == Anisotropy(alpha=2.0).label
    assert not np.allclose(a.values, b.values, rtol=1e-3)  # a different operator: other numbers
    with pytest.raises(ValueError, match="other operators or conditions"):
        shape_distance(a, b)


def test_a_scale_in_mesh_units_is_said_and_recorded(meshes, tmp_path, capsys):
    out = tmp_path / "gps.csv"
    code, _, err = run_cli(
        ["gps", meshes, "-k", "4", "-o", out, "--operator", "mean", "--curvature-scale", "2.5"], capsys
    )
    assert code == 0
    assert "carpalspec: warning: a curvature scale of 2.5 in the meshes' units" in err
    assert json.loads(out.with_suffix(".json").read_text())["anisotropy"]["scale"] == 2.5


def test_an_isotropic_cache_key_is_what_it_was_and_every_setting_changes_the_anisotropic_one():
    """Caches written before the operators existed stay valid (the isotropic key is the same hash of
    the same fields), and no two operators share a key."""
    content = b"solid mesh"
    old_fields = {"k": 30, "stiffness": "cotan", "mass": "full", "tol": 1e-6, "repair": False, "mirror": False}
    old = json.dumps({**old_fields, "cache_version": CACHE_VERSION}, sort_keys=True)
    assert GpsParameters().key(content) == hashlib.sha256(old.encode() + b"\0" + content).hexdigest()
    base = GpsParameters(stiffness="anisotropic", anisotropy=Anisotropy())
    keys = {GpsParameters().key(content), base.key(content)}
    for change in ({"alpha": 2.0}, {"theta": 0.3}, {"psi": "exp"}, {"curvature": "mean"}, {"smoothing": 0.1},
                   {"rings": 4}, {"estimator": "tensor"}, {"scale": 3.0}):  # fmt: skip
        with pytest.warns(UserWarning) if "scale" in change else contextlib.nullcontext():
            settings = dataclasses.replace(Anisotropy(), **change)
        keys.add(dataclasses.replace(base, anisotropy=settings).key(content))
    assert len(keys) == 10


def test_a_study_with_an_anisotropic_operator_recomputes_what_an_isotropic_one_cached(tmp_path, capsys):
    common = ["study", "-k", "5", "--subjects", "2", "--bones", "lunate", "--permutations", "50",
              "--classifier-permutations", "5", "--jobs", "1", "--cache", tmp_path / "cache"]  # fmt: skip
    assert run_cli([*common, "-o", tmp_path / "iso"], capsys)[0] == 0
    code, _, err = run_cli([*common, "-o", tmp_path / "aniso", "--operator", "principal"], capsys)
    assert code == 0, err
    iso, aniso = (pd.read_csv(tmp_path / name / "gps.csv") for name in ("iso", "aniso"))
    assert not np.allclose(iso["lambda_1"], aniso["lambda_1"], rtol=1e-3)
    record = json.loads((tmp_path / "aniso" / "study.json").read_text())
    assert record["parameters"]["anisotropy"]["curvature"] == "principal"
    report = (tmp_path / "aniso" / "report.md").read_text()
    assert "stiffness anisotropic (principal alpha=1" in report
    assert "Weyl's asymptote is the isotropic operator's" in report
    assert "Weyl's asymptote is the isotropic operator's" not in (tmp_path / "iso" / "report.md").read_text()


def test_correspond_takes_an_operator_only_where_it_uses_eigenfunctions(meshes, tmp_path, capsys):
    from carpalspec.correspondence import correspond
    from carpalspec.phantoms import bone_phantom

    a, b = meshes / "b1.stl", meshes / "b2.stl"
    code, _, err = run_cli(["correspond", a, b, "-o", tmp_path / "map.csv", "--operator", "mean"], capsys)
    assert code == 2 and "changes only --refine zoomout" in err and not (tmp_path / "map.csv").exists()
    argv = ["correspond", a, b, "-o", tmp_path / "map.csv", "--operator", "mean", "--refine", "zoomout"]
    assert run_cli(argv, capsys)[0] == 0
    with pytest.raises(ValueError, match='anisotropy changes only refine="zoomout"'):
        correspond(bone_phantom(1, level=2), bone_phantom(2, level=2), anisotropy=Anisotropy())
