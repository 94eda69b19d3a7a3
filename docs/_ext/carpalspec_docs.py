"""Build-time pieces of the docs: the API and CLI references generated from the package, and the
gallery's figure scraper.

The references are written into the source tree at ``config-inited`` (``docs/api/``,
``docs/cli_reference.md`` and ``docs/cli_commands/``, all ignored by git), from the package's
``__all__`` lists and from ``carpalspec.cli.build_parser()``, so a public name or an option cannot be
missing from them.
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


def write_cli(path: Path, folder: Path) -> None:
    """``path``: the commands in a table, the study first (the parser's order); ``folder``: a page per
    command, its usage and its options in a table (flag, value, default, what it does)."""
    import argparse

    from carpalspec.cli import build_parser
    from carpalspec.cli.app import COMMANDS, command_parsers

    os.environ["COLUMNS"] = "100"  # argparse wraps the usage at the terminal's width: one width for every build
    parser = build_parser()
    folder.mkdir(exist_ok=True)
    lines = [
        "# Command-line reference",
        "",
        "Generated from the argument parser at build time, so that no option can be missing.",
        "Every command also takes `-q` (no progress lines), `-v`/`-vv` (what each step did) and `-h`.",
        "",
        "| command | what it does |",
        "| --- | --- |",
        *(f"| [`carpalspec {name}`]({folder.name}/{name}.md) | {_cell(line)} |" for name, line in COMMANDS.items()),
        "",
        "```{toctree}",
        ":hidden:",
        "",
        *(f"{folder.name}/{name}" for name in COMMANDS),
        "```",
        "",
    ]
    _write(path, "\n".join(lines))
    for name, sub in command_parsers(parser).items():
        page = [f"# carpalspec {name}", "", _cell(COMMANDS[name]) + ".", ""]
        if sub.description:
            page += [sub.description, ""]
        page += ["```text", sub.format_usage().strip().removeprefix("usage: "), "```", ""]
        rows, formatter = [], sub._get_formatter()
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
                continue
            if action.dest in ("quiet", "verbose"):
                continue
            flags = ", ".join(f"`{f}`" for f in action.option_strings) or f"`{action.metavar or action.dest}`"
            takes = action.nargs != 0 and action.option_strings  # a flag takes nothing; a positional is its name
            value = f"`{action.metavar or action.dest.upper()}`" if takes else ""
            if action.choices:
                value = " \\| ".join(f"`{c}`" for c in action.choices)
            default = action.default
            if isinstance(default, tuple):
                default = ",".join(map(str, default))
            unset = default is None or default is False or default == argparse.SUPPRESS or action.required
            default = "" if unset else f"`{default}`"
            meaning = formatter._expand_help(action) if action.help else ""  # %(default)s as --help says it
            rows.append(f"| {flags} | {value} | {default} | {_cell(meaning)} |")
        page += ["| option | value | default | what it does |", "| --- | --- | --- | --- |", *rows, ""]
        _write(folder / f"{name}.md", "\n".join(page))


def _cell(text: str) -> str:
    """Text that stays inside one cell of a Markdown table."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _write(path: Path, text: str) -> None:
    # Rewritten only when changed, so Sphinx's incremental build sees no new source.
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


def _generate(app, config) -> None:
    source = Path(app.srcdir)
    write_api(source / "api")
    write_cli(source / "cli_reference.md", source / "cli_commands")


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
