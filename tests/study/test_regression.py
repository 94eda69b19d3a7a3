"""The study's tables are the same bytes as before the house was rebuilt (issue #23).

The hashes were taken with the flat-module code (commit c28fc81) on the same command. Tolerance:
none, byte for byte: moving code between modules must not change one digit; a change that is
meant to change a number updates these hashes in its own commit and says why. Changed since:
table1.csv (#25: power at stated effects g = 0.5, 0.8 instead of the observed one; the max-T
coordinate's interval simultaneous, the coordinate the largest |t|; the primary test's columns),
left_right.csv and left_right_summary.csv (#25: the default
equivalence margin 1% of the mean, fixed in advance, instead of 0.5 SD of the tested subjects);
then every table but p_curves.csv, table1.md, failures.csv and left_right_summary.csv (#26: the
eigensolver's block of 4 rounds differently; against the block of 8 the GPS moved by at most 2.8e-13
relative, every other number by at most 7.5e-10, every p-value not at all).
"""

import hashlib

from carpalspec.cli import main

BEFORE_THE_MOVE = {
    "atlas.csv": "1a2cdf54f962403c361326f8c0ffe04d77d23e14373db561bd2d7f1a1960b4a6",
    "atlas_distances.csv": "86a37255559c8f3f0c5a00392638e88acc427220d701a679cd42936ee88a16d4",
    "effect_sizes.csv": "d39d7b326106c1869fd4ea4f5d36fae8c5cb9bdea219a5902faa37ffe458e62c",
    "failures.csv": "9aeaabfc8a3ce134180e82f3a5eeba262d2e75fa86f3a2fa2206b52963808fbb",
    "gps.csv": "a1a2a42cd92f1f762d2326a60bca4f20ca9e9782e3a07313887b68fda83cc5b5",
    "left_right.csv": "91a0e96e24ea5b85f4ce50b67641e5bf57517d0997b3c996e816086865caa1e0",
    "left_right_summary.csv": "9e0674d34a31b91f8f934d66c379fe134c4654b73530b5bca5ede72c3a7b248f",
    "p_curves.csv": "5b7364d11f28732c01ca73d7c02ac0887b745c306df671deabbebf911bbb39ac",
    "table1.csv": "769f5dc7a9044bbc533c136b00465ec057f71d530d5853663f838efcc02b3544",
    "table1.md": "6d21ec537bfea7e97acdd0ad39a04b778df8f737691c658a487a6782d35dd181",
    "distance_matrices/lunate_left.csv": "f2caadacbee460849a2b519335ba1ebcd09bfb7d6da249ad67a3e53d7d5beddc",
    "distance_matrices/lunate_right.csv": "e8eb54a341e68e16108203c5e652de6aba69b2c0cafa96354e3aefb399425acf",
    "distance_matrices/scaphoid_left.csv": "574579ccd0dc0ecef92343ebe4917859200fe264c47476fc13064a4c4dd6dc49",
    "distance_matrices/scaphoid_right.csv": "78e8ae139b584d92e3fef1b7f3aba3482637df9d8ddb71d203a9ae84b584f75b",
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
