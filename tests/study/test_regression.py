"""The study's tables are the same bytes as before the house was rebuilt (issue #23).

The hashes were taken with the flat-module code (commit c28fc81) on the same command. Tolerance:
none, byte for byte: moving code between modules must not change one digit; a change that is
meant to change a number updates these hashes in its own commit and says why. Changed since:
table1.csv (#25: power at stated effects g = 0.5, 0.8 instead of the observed one; the max-T
coordinate's interval simultaneous, the coordinate the largest |t|; the primary test's columns;
the power at stated effects from the normal model at the exact test's attainable level, and the
subjects per group for 80%),
left_right.csv and left_right_summary.csv (#25: the default equivalence margin 1% of the mean,
fixed in advance, instead of 0.5 SD of the tested subjects). The eigensolver's block of 4 (#26) is
for meshes of 8000 vertices or more: these phantoms keep the block of 8, and their bytes.
"""

import hashlib

from carpalspec.cli import main

BEFORE_THE_MOVE = {
    "atlas.csv": "9c3536ee1ac35e141f776b8a8f57b7ac1ac50a2a8b935f2b4ed202c678e10ea2",
    "atlas_distances.csv": "d530fc61d5a5dde0532ea3bb666fec047cfffcd973c07bd351cb3fc57a5492c8",
    "effect_sizes.csv": "b4e765da2255392ca2a8109656ec07086cae8640a4ff5a900bf607df185357f0",
    "failures.csv": "9aeaabfc8a3ce134180e82f3a5eeba262d2e75fa86f3a2fa2206b52963808fbb",
    "gps.csv": "cacc18d029f3bfe3e824620bc11793dccadee9e2c5d712bde566804a6d95f4e9",
    "left_right.csv": "d9b2eee286e07b50f16aa2e1688c85f14824e3798baf02f4f370cb493fded124",
    "left_right_summary.csv": "9e0674d34a31b91f8f934d66c379fe134c4654b73530b5bca5ede72c3a7b248f",
    "p_curves.csv": "5b7364d11f28732c01ca73d7c02ac0887b745c306df671deabbebf911bbb39ac",
    "table1.csv": "bd73a471ec8a427f33da525762d16da64805125da2d54841b198c1ae7106c452",
    "table1.md": "6d21ec537bfea7e97acdd0ad39a04b778df8f737691c658a487a6782d35dd181",
    "distance_matrices/lunate_left.csv": "b387c60fdd09b23c5554b6a4f942865147b50d5d1fbdf691bbf91b5c0452eac4",
    "distance_matrices/lunate_right.csv": "f7aff285bba7fcd3706fd00d43fef0274379f5c3ae00620adcd89b63662fe7e1",
    "distance_matrices/scaphoid_left.csv": "d19bf5ef7f223d97f1bb4c6256ab13e2758d19602735302f5e3142186cf12796",
    "distance_matrices/scaphoid_right.csv": "d40c44aaf67ee83772600eea8ac3901931009a4274d58615b49e4470023194e0",
}


def test_tables_are_byte_identical_to_before_the_move(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the gps.csv paths are relative: out/phantom_cohort/...
    argv = ["study", "-q", "-o", "out", "--no-cache", "--no-figures", "--subjects", "3", "--bones", "lunate,scaphoid"]
    assert main(argv) == 0
    found = {name: hashlib.sha256((tmp_path / "out" / name).read_bytes()).hexdigest() for name in BEFORE_THE_MOVE}
    assert found == BEFORE_THE_MOVE
    assert not list((tmp_path / "out").glob("*.png"))  # --no-figures drew none


def test_relative_paths_hold_after_the_process_changes_folder(tmp_path, monkeypatch):
    """joblib reuses its workers, which keep the folder they were started in: a second study with
    relative paths from another folder must read and write in that folder (once: every mesh
    'No such file')."""
    argv = ["study", "-q", "-o", "out", "--no-cache", "--no-figures", "--subjects", "2", "--bones", "lunate"]
    argv += ["--jobs", "2", "--classifier-permutations", "5"]
    for folder in ("first", "second"):
        (tmp_path / folder).mkdir()
        monkeypatch.chdir(tmp_path / folder)
        assert main(argv) == 0
        assert len((tmp_path / folder / "out" / "gps.csv").read_text().splitlines()) == 1 + 8
