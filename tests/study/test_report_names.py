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
