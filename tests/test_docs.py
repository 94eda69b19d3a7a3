"""The built documentation: every page local, and the index and a gallery page in a real browser.

``.ci/run`` builds the docs (``sphinx-build -W``: a warning fails the build) before the tests and
points ``CARPALSPEC_DOCS_HTML`` at them; outside CI the tests skip, with the reason, when no build
is there.
"""

import html
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
BUILT = Path(os.environ.get("CARPALSPEC_DOCS_HTML", ROOT / "docs" / "_build" / "html"))
GALLERY_PAGE = "auto_examples/plot_07_population_study.html"

# Injected into a copy of a page (with a <base> to the build, so its own files load): records
# script errors and failed loads, then writes what it saw into the DOM for --dump-dom.
PROBE = """<script>
window.__errors = [];
window.addEventListener("error", e => window.__errors.push(
  e.target && e.target !== window ? "failed to load " + (e.target.src || e.target.href) : String(e.message)), true);
window.addEventListener("load", () => setTimeout(() => {
  const images = [...document.images];
  document.documentElement.setAttribute("data-probe", JSON.stringify({
    errors: window.__errors,
    title: document.title,
    images: images.length,
    decoded: images.filter(i => i.complete && i.naturalWidth > 0).length,
    navigation: document.querySelectorAll("nav a").length,
    text: document.body.innerText.length,
  }));
}, 500));
</script>"""


@pytest.fixture(scope="module")
def built():
    if not (BUILT / "index.html").is_file():
        if os.environ.get("CI"):
            pytest.fail(f"no docs built at {BUILT}: .ci/run builds them before the tests")
        pytest.skip(f"the docs are not built at {BUILT} (sphinx-build -W -b html docs docs/_build/html)")
    return BUILT


def test_every_page_is_built_and_nothing_loads_from_a_network(built):
    pages = sorted(built.rglob("*.html"))
    names = {p.relative_to(built).as_posix() for p in pages}
    # The user guide, the references and the gallery: each a page.
    for page in (
        "getting_started.html",
        "guide/study.html",
        "guide/volumes.html",
        "api/carpalspec.spectral.html",
        "cli_reference.html",
        "auto_examples/index.html",
        "changelog.html",
    ):
        assert page in names, page
    assert sum(n.startswith("auto_examples/plot_") for n in names) >= 8
    # Every public function of a package has its page (the API reference is generated from __all__).
    assert "api/generated/carpalspec.spectral.spectrum.html" in names
    assert "api/generated/carpalspec.viz.plot_min_coordinates.html" in names
    external = re.compile(r"""<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)=["']?(?:https?:)?//""", re.I)
    offenders = [p.name for p in pages if external.search(p.read_text(errors="replace"))]
    assert offenders == []
    # Code wraps at the column and has a copy button (both local files); the long guide has headings.
    for page in ("getting_started.html", "guide/study.html"):
        text = (built / page).read_text()
        assert "_static/copybutton.js" in text and "_static/carpalspec.css" in text
    assert "white-space: pre-wrap" in (built / "_static" / "carpalspec.css").read_text()
    assert (built / "guide" / "study.html").read_text().count("<h2") >= 5
    # The CLI reference is generated from the parser: every command listed, the study first, and a page
    # per command with each of its options in a table.
    from carpalspec.cli.app import COMMANDS, build_parser, command_parsers

    cli = (built / "cli_reference.html").read_text()
    assert [c for c in COMMANDS if f"carpalspec {c}" in cli] == list(COMMANDS) and next(iter(COMMANDS)) == "study"
    assert cli.index("carpalspec study") < cli.index("carpalspec gps")
    for command, sub in command_parsers(build_parser()).items():
        page = html.unescape((built / "cli_commands" / f"{command}.html").read_text())
        assert "<table" in page
        options = [o for a in sub._actions for o in a.option_strings if o.startswith("--") and a.help != "==SUPPRESS=="]
        missing = [o for o in options if o not in ("--help", "--quiet", "--verbose") and f"{o}<" not in page]
        assert not missing, (command, missing)


@pytest.mark.parametrize("page, min_images", [("index.html", 0), (GALLERY_PAGE, 3)])
def test_docs_pages_in_a_real_browser(built, chromium, tmp_path, page, min_images):
    source = built / page
    text = source.read_text()
    base = f'<base href="{source.parent.as_uri()}/">'
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("<head>", "<head>" + base + PROBE, 1))
    done = chromium("--virtual-time-budget=10000", "--dump-dom", probe.as_uri())
    found = re.search(r'data-probe="([^"]*)"', done.stdout)
    assert found, done.stderr[-2000:]
    seen = json.loads(html.unescape(found.group(1)))
    assert seen["errors"] == [] and "Uncaught" not in done.stderr
    assert "carpalspec" in seen["title"] and seen["navigation"] >= 10 and seen["text"] > 500
    assert seen["images"] >= min_images and seen["decoded"] == seen["images"]  # every figure decoded
    shot = tmp_path / "page.png"
    chromium("--window-size=1200,1400", f"--screenshot={shot}", source.as_uri())
    import matplotlib.image

    pixels = matplotlib.image.imread(shot)[..., :3]
    assert pixels.shape[:2] == (1400, 1200) and pixels.std() > 0.05  # not a blank page
    assert np.mean(pixels < 0.3) > 0.002  # with text on it
