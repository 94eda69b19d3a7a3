"""Names from the data cannot change the report's structure or make it embed a file (issue #24).

A group, subject or file name holding a line break and a Markdown image of a file outside the study,
table pipes, HTML or backticks: report.md keeps every table's columns, report.html embeds exactly the
figures the study drew and no byte of the outside file.
"""

import base64
import csv
import re
import shutil

import pytest

from carpalspec.phantoms import write_phantom_cohort
from carpalspec.study import cohort_from_manifest, run_study
from carpalspec.study.analysis import StudyOptions

HOSTILE = ["a\n![leak]({secret})", "b|c<script>alert(1)</script>", "`x` **y** [z](http://example.invalid) # h"]


@pytest.mark.parametrize("where", ["group", "subject", "path"])
@pytest.mark.parametrize("name", HOSTILE, ids=["image-line", "pipes-html", "markup"])
def test_a_name_stays_a_name(where, name, tmp_path):
    secret = tmp_path / "secret.png"
    secret.write_bytes(b"\x89PNG\r\n\x1a\nTHE-SECRET-BYTES")
    name = name.format(secret=secret)
    cohort_dir = tmp_path / "cohort"
    manifest = write_phantom_cohort(cohort_dir, n_per_group=3, bones=("lunate",), sides=("right",), level=3)
    with open(manifest, newline="") as f:
        rows = list(csv.DictReader(f))
    for i, row in enumerate(rows):
        if where == "path" and i == 0:
            odd = cohort_dir / (name.replace("/", "_") + ".vtp")
            shutil.copy(cohort_dir / row["path"], odd)
            row["path"] = odd.name
        elif where == "group" and row["group"] == rows[0]["group"]:
            row["group"] = name
        elif where == "subject" and i == 0:
            row["subject"] = name
    with open(manifest, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    out = tmp_path / "study"
    options = StudyOptions(n_coordinates=3, n_permutations=50, classifier_permutations=5)
    result = run_study(cohort_from_manifest(manifest), out, options=options, cache_dir=None)
    assert result.n_failed == 0
    page = (out / "report.html").read_text()
    figures = [f for f in result.files if f.endswith(".png")]
    assert figures and len(re.findall(r"<img ", page)) == len(figures)  # the study's figures, and no other
    leaked = base64.b64encode(secret.read_bytes()).decode()
    assert leaked[:24] not in page and "THE-SECRET" not in page
    assert "<script>alert" not in page and page.count("<script>") == 1  # the page's own (table sorting)
    report = (out / "report.md").read_text()
    assert not any(line.startswith("![leak]") for line in report.splitlines())
    for block in re.findall(r"(?:^\|.*\|\n)+", report, flags=re.M):  # every table keeps its columns
        widths = {len(re.split(r"(?<!\\)\|", line.strip())) for line in block.splitlines()}
        assert len(widths) == 1, block


@pytest.mark.filterwarnings("error::UserWarning")  # a glyph missing from the font is one too
def test_names_from_file_names_no_font_can_draw(tmp_path, capsys):
    """Subjects and groups taken from file names (``--folder --pattern``) that are not UTF-8, or hold
    a line break, an escape sequence or a right-to-left override: every figure is drawn (once: the
    font renderer raised a TypeError on the subject 'S\\udce9' and the study ended in a traceback),
    and the tables keep the names' exact bytes."""
    import os

    from carpalspec.cli import main

    manifest = write_phantom_cohort(tmp_path / "c", n_per_group=3, bones=("lunate",), sides=("right",), level=2)
    with open(manifest, newline="") as f:
        rows = list(csv.DictReader(f))
    odd = {"S01": "S\udce9", "S02": "S\n2", "S04": "S\x1b[31m4", "S05": "S\u202e5"}
    folder = tmp_path / "named"
    folder.mkdir()
    for row in rows:
        group = "gr\udcfcn" if row["group"] == rows[0]["group"] else row["group"]
        name = f"{group}_{odd.get(row['subject'], row['subject'])}_{row['side']}_{row['bone']}.vtp"
        shutil.copy(tmp_path / "c" / row["path"], os.fsencode(folder) + b"/" + os.fsencode(name))
    out = tmp_path / "out"
    argv = [
        "study",
        "--folder",
        str(folder),
        "--pattern",
        "{group}_{subject}_{side}_{bone}.vtp",
        "-k",
        "6",
        "-o",
        str(out),
    ]
    assert main(argv + ["--permutations", "50", "--classifier-permutations", "5", "-q"]) == 0
    assert "Traceback" not in capsys.readouterr().err
    drawn = {p.name for p in out.glob("*.png")}
    assert {"cohort.png", "p_curves.png", "distance_matrices.png", "embedding.png"} <= drawn
    table = (out / "gps.csv").read_bytes()
    for name in [*odd.values(), "gr\udcfcn"]:
        assert os.fsencode(name) in table  # written as it was read: the bytes of the file name
