"""``run_study(progress=True)``: tqdm.auto bars over the meshes and Table 1, beside the callbacks;
silent without it; closed however the run ends."""

import pytest

from carpalspec.phantoms import write_phantom_cohort
from carpalspec.study import StudyOptions, cohort_from_manifest, run_study
from carpalspec.study import run as run_module
from carpalspec.study.progress import StudyBars

QUICK = StudyOptions(n_coordinates=3, n_permutations=50, classifier_permutations=5)


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cohort")
    return cohort_from_manifest(write_phantom_cohort(folder, n_per_group=3, bones=("lunate", "scaphoid"), level=2))


def test_progress_bars_beside_the_callbacks(cohort, tmp_path, capsys):
    seen = []
    run_study(cohort, tmp_path, options=QUICK, figures=False, progress=True, on_mesh=lambda d, t, r: seen.append(d))
    err = capsys.readouterr().err
    assert seen == list(range(1, 25))  # the user's callback still gets every mesh
    assert "meshes: 100%" in err and "24/24" in err
    assert "Table 1: 100%" in err and "4/4" in err and "scaphoid left" in err  # 2 bones x 2 sides, the last named
    assert "statistics: left and right (" in err and "statistics: the atlas (" in err


def test_silent_without_progress(cohort, tmp_path, capsys):
    run_study(cohort, tmp_path, options=QUICK, figures=False)
    assert capsys.readouterr().err == ""


def test_the_bars_are_tqdm_auto_and_closed_when_the_run_fails(cohort, tmp_path, monkeypatch):
    from tqdm.auto import tqdm

    bars = []

    class Recorded(StudyBars):
        def __init__(self):
            super().__init__()
            bars.append(self)

    monkeypatch.setattr(run_module, "StudyBars", Recorded)

    def interrupt(done, total, result):
        if done == 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(cohort, tmp_path, options=QUICK, figures=False, progress=True, on_mesh=interrupt)
    [recorded] = bars
    bar = recorded._bars["meshes"]
    assert isinstance(bar, tqdm) and bar.n == 2  # a notebook widget in Jupyter, a text bar here
    assert bar.disable  # tqdm marks a bar disabled when it is closed (it was not disabled at the start)
