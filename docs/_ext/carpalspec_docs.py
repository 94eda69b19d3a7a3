"""Build-time pieces of the docs: the API and CLI references generated from the package, and the
gallery's figure scraper.

The references are written into the source tree at ``config-inited`` (``docs/api/`` and
``docs/cli_reference.md``, both ignored by git), from the package's ``__all__`` lists and from
``carpalspec.cli.build_parser()``, so a public name or an option cannot be missing from them.
"""

import os
from pathlib import Path, PurePosixPath

from matplotlib.figure import Figure

# The packages of the API reference, in the order of the pipeline (the README's layout drawing).
PACKAGES = (
    ("carpalspec", "The names most scripts need, re-exported from the packages below."),
    ("carpalspec.mesh", "The Mesh value, geometry, topology, checks and repair."),
    ("carpalspec.io", "Mesh files: one reader and writer per format."),
    ("carpalspec.volumes", "Label volumes in, closed surfaces out."),
    ("carpalspec.spectral", "Operators, the eigensolver, GPS, reconstruction, signature files."),
    ("carpalspec.sensitivity", "Invariance, tessellation and segmentation sensitivity."),
    ("carpalspec.stats", "The statistics of the population study."),
    ("carpalspec.correspondence", "Where on the bone: correspondence, mean bones, per-vertex maps."),
    ("carpalspec.study", "The population study: cohorts, batch, tables, report."),
    ("carpalspec.viz", "Figures (matplotlib, never pyplot) and renders (pyvista)."),
    ("carpalspec.phantoms", "The built-in synthetic data: phantom bones and cohorts, analytic surfaces."),
    ("carpalspec.cli", "The command line's entry point."),
)


def public_names(package: str) -> list[str]:
    import importlib

    module = importlib.import_module(package)
    return sorted(n for n in module.__all__ if not n.startswith("__"))


def write_api(folder: Path) -> None:
    """One page per package; each object documented once, on the first package of PACKAGES that
    exports it (carpalspec's own names on the subpackages'), and linked from the others."""
    import importlib

    folder.mkdir(exist_ok=True)
    lines = ["API reference", "=============", "", ".. toctree::", "   :maxdepth: 1", ""]
    lines += [f"   {package}" for package, _ in PACKAGES]
    lines += ["", *(f"- :doc:`{package}`: {what}" for package, what in PACKAGES), ""]
    _write(folder / "index.rst", "\n".join(lines))
    home: dict[int, str] = {}
    for package, _ in (*PACKAGES[1:], PACKAGES[0]):
        module = importlib.import_module(package)
        for name in public_names(package):
            home.setdefault(id(getattr(module, name)), f"{package}.{name}")
    for package, what in PACKAGES:
        module = importlib.import_module(package)
        documented, linked, constants = [], [], []
        for name in public_names(package):
            value = getattr(module, name)
            if not (callable(value) or isinstance(value, type)):
                constants.append(f"- ``{name}`` = ``{_short(value)}``")
            elif home[id(value)] == f"{package}.{name}":
                documented.append(f"   {name}")
            else:
                linked.append(f"- :py:obj:`{name} <{home[id(value)]}>`")
        page = [
            package,
            "=" * len(package),
            "",
            what,
            "",
            f".. automodule:: {package}",
            "   :no-members:",
            "",
            f".. currentmodule:: {package}",
            "",
        ]
        if documented:
            page += [".. autosummary::", "   :toctree: generated/", "   :nosignatures:", "", *documented, ""]
        if linked:
            page += ["Also here (documented where they are defined):", "", *linked, ""]
        if constants:
            page += ["Constants:", "", *constants, ""]
        _write(folder / f"{package}.rst", "\n".join(page) + "\n")


def _short(value) -> str:
    text = " ".join(repr(value).split())
    return text if len(text) <= 100 else text[:97] + "..."


def write_cli(path: Path) -> None:
    from carpalspec.cli import build_parser

    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal's width: one width for every build
    parser = build_parser()
    commands = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices
    lines = [
        "# Command-line reference",
        "",
        "Generated from the argument parser at build time: each command's `--help`, as printed.",
        "",
        "```text",
        parser.format_help().rstrip(),
        "```",
        "",
    ]
    for name, sub in commands.items():
        lines += [f"## carpalspec {name}", "", "```text", sub.format_help().rstrip(), "```", ""]
    _write(path, "\n".join(lines))


def _write(path: Path, text: str) -> None:
    # Rewritten only when changed, so Sphinx's incremental build sees no new source.
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def _generate(app, config) -> None:
    source = Path(app.srcdir)
    write_api(source / "api")
    write_cli(source / "cli_reference.md")


class FigureScraper:
    """sphinx-gallery scraper for Figures made outside pyplot (carpalspec never touches pyplot).

    After each code block, every ``matplotlib.figure.Figure`` bound to a name of the example that
    was not shown before (or was rebound) is saved and shown.
    """

    def __init__(self) -> None:
        self._shown: dict[str, set[int]] = {}

    def __repr__(self) -> str:  # sphinx-gallery hashes the configuration by its repr
        return "FigureScraper()"

    def __call__(self, block, block_vars, gallery_conf) -> str:
        from sphinx_gallery.scrapers import figure_rst

        shown = self._shown.setdefault(str(block_vars["src_file"]), set())
        figures = [v for v in block_vars["example_globals"].values() if isinstance(v, Figure) and id(v) not in shown]
        paths = []
        for figure, path in zip(figures, block_vars["image_path_iterator"]):
            figure.savefig(path, dpi=110)
            shown.add(id(figure))
            paths.append(PurePosixPath(path))
        return figure_rst(paths, gallery_conf["src_dir"])


def setup(app):
    app.connect("config-inited", _generate)  # before Sphinx lists the source files
    return {"parallel_read_safe": True, "parallel_write_safe": True}
