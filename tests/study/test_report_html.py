"""report.html: self-contained, and checked in a real browser (headless Chromium): every image
loaded, no script error, every table has its rows, the tables sort, the page is not blank."""

import html
import json
import re

import numpy as np
import pytest

from carpalspec.cli import main


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    assert (
        main(
            [
                "study",
                "--subjects",
                "3",
                "--bones",
                "lunate,scaphoid",
                "--coordinates",
                "3",
                "-k",
                "10",
                "--classifier-permutations",
                "5",
                "--permutations",
                "50",
                "-o",
                str(out),
                "-q",
                "--jobs",
                "1",
            ]
        )
        == 0
    )
    return out


def test_report_html_is_self_contained_and_says_what_report_md_says(study):
    page = (study / "report.html").read_text()
    markdown = (study / "report.md").read_text()
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", page)  # nothing from a network
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", markdown)
    assert len(figures) == 8 and page.count('src="data:image/png;base64,') == len(figures)
    for name in ("gps.csv", "table1.csv", "left_right.csv", "atlas.csv", "atlas_distances.csv", "study.json"):
        assert f'href="{name}"' in page and (study / name).is_file()
    assert 'class="synthetic"' in page and "SYNTHETIC DATA" in page
    headings = re.findall(r"^## (.+)$", markdown, flags=re.MULTILINE)
    for i, heading in enumerate(headings, 1):  # each section listed in the contents, which link to it
        shown = html.escape(heading, quote=False)
        assert f'<h2 id="section-{i}">{shown}</h2>' in page and f'<li><a href="#section-{i}">{shown}</a></li>' in page
    assert page.index('<nav class="contents">') < page.index('<h2 id="section-1">') and len(headings) > 5
    assert "Solved by (sparse Cholesky backend)" in page and "carpalspec study --subjects 3" in page


PROBE = """<script>
window.__errors = [];
window.addEventListener("error", function (e) { window.__errors.push(String(e.message)); });
window.addEventListener("load", function () {
  var images = Array.from(document.images);
  var tables = Array.from(document.querySelectorAll("table"));
  var atlas = tables[tables.length - 1], header = atlas.tHead.rows[0].cells;
  var column = Array.from(header).findIndex(function (th) { return th.textContent.trim() === "variance"; });
  header[column].click();
  var sorted = Array.from(atlas.tBodies[0].rows).map(function (r) { return parseFloat(r.cells[column].textContent); });
  document.body.setAttribute("data-probe", JSON.stringify({
    images: images.length,
    loaded: images.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length,
    rows: tables.map(function (t) { return t.tBodies[0].rows.length; }),
    sorted: sorted, errors: window.__errors}));
});
</script>"""


def test_report_html_in_a_real_browser(study, chromium, tmp_path):
    page = (study / "report.html").read_text()
    probe = study / "probe.html"  # beside the report, so its links resolve the same
    probe.write_text(page.replace("<head>", "<head>" + PROBE, 1))
    done = chromium("--virtual-time-budget=10000", "--dump-dom", probe.as_uri())
    found = re.search(r'data-probe="([^"]*)"', done.stdout)
    assert found, done.stderr[-2000:]
    result = json.loads(html.unescape(found.group(1)))
    assert result["errors"] == [] and "Uncaught" not in done.stderr
    assert result["images"] == 8 and result["loaded"] == 8  # every figure of report.md, decoded
    # Cohort (bone x side), the primary test (bone x side), Table 1 (bones), the reviewer's tests
    # (bone x side), the size table (bone x side), left/right (bone x 3 groups), atlas.
    assert result["rows"] == [4, 4, 2, 4, 4, 6, 4]
    assert result["sorted"] == sorted(result["sorted"]) and len(result["sorted"]) == 4  # a click sorts
    shot = tmp_path / "report.png"
    chromium("--window-size=1200,1800", f"--screenshot={shot}", (study / "report.html").as_uri())
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.shape[:2] == (1800, 1200) and pixels.std() > 0.05  # not a blank page
    red = (pixels[..., 0] > 0.6) & (pixels[..., 1] < 0.15) & (pixels[..., 2] < 0.25)
    assert red[:200].sum() > 10_000  # the SYNTHETIC DATA banner, at the top where it cannot be missed
    assert np.mean(pixels[:200] < 0.3) > 0.001  # with text on the page
