"""The study's figures as files for papers: every asked format at the asked resolution, stale
formats of an earlier run removed, and no empty figure (the report says why it is missing)."""

import xml.etree.ElementTree as ET

import pytest
from PIL import Image

from carpalspec.phantoms import write_phantom_cohort
from carpalspec.study import StudyOptions, cohort_from_manifest, run_study
from carpalspec.study.folder import FIGURES

QUICK = StudyOptions(n_coordinates=3, n_permutations=50, classifier_permutations=5)


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    """3 + 3 phantom subjects, one bone, both sides, 162-vertex meshes."""
    folder = tmp_path_factory.mktemp("cohort")
    return cohort_from_manifest(write_phantom_cohort(folder, n_per_group=3, bones=("lunate",), level=2))


def test_every_figure_in_every_asked_format_at_the_asked_dpi(cohort, tmp_path):
    result = run_study(cohort, tmp_path, options=QUICK, figure_formats=("svg", "pdf"), dpi=150)
    drawn = [stem for stem in FIGURES if (tmp_path / f"{stem}.png").is_file()]
    assert {"figure4", "p_curves", "weyl", "atlas_scores", "distance_matrices", "cohort"} <= set(drawn)
    for stem in drawn:
        assert {f"{stem}.png", f"{stem}.pdf", f"{stem}.svg"} <= set(result.files)  # PNG too: the report shows it
        with Image.open(tmp_path / f"{stem}.png") as png:
            # PNG stores whole dots per metre: 150 dpi is 5905.5, stored 5906, read 150.012.
            assert png.info["dpi"] == pytest.approx((150, 150), abs=0.02)
        assert (tmp_path / f"{stem}.pdf").read_bytes().startswith(b"%PDF-")
        assert ET.parse(tmp_path / f"{stem}.svg").getroot().tag.endswith("svg")
    # The default run of the same folder: PNG only, at 300 dpi, and the other formats of the earlier
    # run removed (they would look like this run's).
    with Image.open(tmp_path / "figure4.png") as png:
        width = png.width
    run_study(cohort, tmp_path, options=QUICK)
    assert not list(tmp_path.glob("*.pdf")) and not list(tmp_path.glob("*.svg"))
    with Image.open(tmp_path / "figure4.png") as png:
        assert png.info["dpi"] == pytest.approx((300, 300), abs=0.02) and png.width == 2 * width  # the same inches
    with Image.open(tmp_path / "cohort.png") as png:  # a contact sheet of thumbnails: capped at SHEET_DPI
        assert png.info["dpi"] == pytest.approx((150, 150), abs=0.02)


def test_unknown_formats_and_resolutions_are_refused_before_any_work(cohort, tmp_path):
    for formats, dpi, message in ((("jpg",), 300, "not 'jpg'"), (("png",), 1e6, "dpi must be in [50, 1200]")):
        with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
            run_study(cohort, tmp_path / "out", options=QUICK, figure_formats=formats, dpi=dpi)
    assert not (tmp_path / "out").exists()


def test_a_pilot_with_nothing_to_test_gets_no_empty_figure(tmp_path):
    """One group only: Table 1 has nothing to compare, so figure 4 and the p-curves would be empty
    axes. They are not written, and the report says why where the figure would be."""
    folder = tmp_path / "cohort"
    manifest = write_phantom_cohort(folder, n_per_group=3, groups=("all",), bones=("lunate",), level=2)
    out = tmp_path / "out"
    result = run_study(cohort_from_manifest(manifest), out, options=QUICK)
    assert not (out / "figure4.png").exists() and not (out / "p_curves.png").exists()
    assert (out / "weyl.png").is_file() and (out / "atlas_scores.png").is_file()  # these have something to show
    assert "figure4.png not drawn: no bone and side could be tested (see Table 1's reasons)" in result.notes
    report = (out / "report.md").read_text()
    assert "*figure4.png not drawn: no bone and side could be tested (see Table 1's reasons).*" in report
    assert "](figure4.png)" not in report


def test_each_figure_sits_under_its_own_heading(cohort, tmp_path):
    """The effect-size heat map (of the normalised GPS) sat under the report's heading of the size
    tests (the unnormalised GPS): each figure now sits under the heading that says what it shows."""
    run_study(cohort, tmp_path, options=QUICK)
    heading, under = "", {}
    for line in (tmp_path / "report.md").read_text().splitlines():
        if line.startswith("## "):
            heading = line
        for name in ("figure4", "p_curves", "effect_sizes", "weyl", "atlas_scores"):
            if f"]({name}.png)" in line:
                under[name] = heading
    assert under["effect_sizes"] == "## Effect sizes per coordinate"
    assert under["figure4"].startswith("## Figure 4") and under["p_curves"].startswith("## Figure 4")
    assert under["weyl"] == "## Spectra against Weyl's law" and under["atlas_scores"] == "## Shape atlas (eq. 9)"


def test_figures_drawn_on_workers_are_the_bytes_drawn_here(tmp_path, monkeypatch):
    """``n_jobs=2``: the figures are drawn on the spectra's worker processes, the same files as one
    process draws (Agg is deterministic); the cohort sheet reads the meshes by their relative paths
    from the caller's folder, not from the one the workers started in."""
    monkeypatch.chdir(tmp_path)
    cohort = cohort_from_manifest(write_phantom_cohort("c", n_per_group=3, bones=("lunate",), level=2))
    assert not cohort.rows[0]["path"].startswith("/")
    run_study(cohort, "one", options=QUICK, synthetic=True)  # a mesh not found would be a red cell on the sheet
    run_study(cohort, "two", options=QUICK, synthetic=True, n_jobs=2)
    stems = [stem for stem in FIGURES if (tmp_path / "one" / f"{stem}.png").is_file()]
    assert "cohort" in stems and len(stems) >= 6
    for stem in stems:
        assert (tmp_path / "one" / f"{stem}.png").read_bytes() == (tmp_path / "two" / f"{stem}.png").read_bytes(), stem


def test_a_figure_that_fails_on_a_worker_fails_here_and_nothing_is_written_after(tmp_path):
    """The error is raised here once the figures already handed out have ended: no worker is left
    writing into the folder after the study has let go of it."""
    import time

    from carpalspec.study.figures import FigureJob, draw_figures

    jobs = [FigureJob("first", _a_figure), FigureJob("broken", _a_broken_figure), FigureJob("third", _a_slow_figure)]
    with pytest.raises(ZeroDivisionError, match="no figure"):
        draw_figures(tmp_path, jobs, workers=2)
    written = sorted(p.name for p in tmp_path.iterdir())
    time.sleep(2)  # longer than the slow figure takes
    assert sorted(p.name for p in tmp_path.iterdir()) == written
    assert not list(tmp_path.glob("broken*")) and not list(tmp_path.glob("*.tmp*"))


def _a_figure():
    from carpalspec.viz.figure import _figure

    fig = _figure(figsize=(1, 1))
    fig.add_subplot().plot([0, 1])
    return fig


def _a_broken_figure():
    raise ZeroDivisionError("no figure for you")


def test_an_interrupt_while_workers_draw_stops_them_and_keeps_no_half_figure(tmp_path):
    """Ctrl-C in the caller while the workers draw: KeyboardInterrupt here, the workers stopped (a
    slow figure is not written after the study has let go of its folder), nothing half-written."""
    import time

    from joblib.externals.loky import reusable_executor

    from carpalspec.study.figures import FigureJob, draw_figures

    jobs = [FigureJob("interrupting", _an_interrupting_figure), FigureJob("slow", _a_slow_figure)]
    with pytest.raises(KeyboardInterrupt):
        draw_figures(tmp_path, jobs, workers=2)
    executor = reusable_executor._executor
    assert executor is not None and executor._flags.shutdown
    time.sleep(3)  # longer than the slow figure would take
    assert not list(tmp_path.iterdir())


def _an_interrupting_figure():
    import os
    import signal
    import time

    os.kill(os.getppid(), signal.SIGINT)  # the caller's Ctrl-C
    time.sleep(5)


def _a_slow_figure():
    import time

    time.sleep(1.5)
    return _a_figure()
