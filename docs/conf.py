"""Sphinx configuration of the carpalspec documentation (built by ``.ci/run`` with warnings as errors).

Build: ``sphinx-build -W -b html docs docs/_build/html`` (``pip install -e ".[docs]"`` first).
The API reference and the command-line reference are generated at build time from the package's
``__all__`` lists and its argument parser, so neither can fall out of date; the gallery's examples
are run at build time on the built-in data.
"""

import os
import sys
from pathlib import Path

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")  # renders in the examples, with no screen

from carpalspec_docs import FigureScraper  # noqa: E402

import carpalspec  # noqa: E402

project = "carpalspec"
author = "the carpalspec authors"
copyright = "the carpalspec authors, MIT license"  # noqa: A001 (Sphinx's name)
version = release = carpalspec.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.doctest",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "sphinx_copybutton",  # a copy button on every code block (its script is local: nothing fetched)
    "carpalspec_docs",
]
# The copy button copies the prompted lines of a doctest without their prompts or output (so what is
# copied runs), and a block with no prompt whole.
copybutton_prompt_text = r">>> |\.\.\. |\$ "
copybutton_prompt_is_regexp = True
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "api/generated/*.examples", "**.ipynb_checkpoints", "auto_examples/*.ipynb"]
myst_heading_anchors = 3  # "#what-carpalspec-promises" links resolve as on GitHub
myst_enable_extensions = ["colon_fence"]
suppress_warnings = ["myst.header"]  # the user guide's pages keep the README's heading levels

autosummary_generate = True
autodoc_default_options = {"members": False}
autodoc_typehints = "none"  # numpydoc sections say the types; signatures stay readable
numpydoc_show_class_members = False  # each dataclass documents its fields in its docstring
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "pydata_sphinx_theme"
html_title = f"carpalspec {release}"
html_theme_options = {
    "navigation_depth": 2,
    "show_toc_level": 2,
    "navbar_end": ["navbar-icon-links"],  # no theme switcher script that fetches anything
    "footer_start": ["copyright"],
    "footer_end": [],
}
html_static_path = ["_static"]
html_css_files = ["carpalspec.css"]
html_last_updated_fmt = None

sphinx_gallery_conf = {
    "examples_dirs": str(HERE.parent / "examples"),
    "gallery_dirs": str(HERE / "auto_examples"),
    "filename_pattern": r"/plot_",
    "image_scrapers": (FigureScraper(),),  # carpalspec never uses pyplot: its Figures are found by type
    "reset_modules": (),
    "download_all_examples": False,
    "remove_config_comments": True,
    "abort_on_example_error": True,
    "show_memory": False,
    "write_computation_times": False,  # its page loads scripts from CDNs, and times differ per build
    "within_subsection_order": "FileNameSortKey",
    "capture_repr": ("_repr_html_",),  # tables shown; the reprs of Axes calls are not
}
