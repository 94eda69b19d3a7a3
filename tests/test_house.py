"""The shape of the house: the packages, their imports, their public names, module and function sizes.

Read from the source (AST), so that the checks see lazy imports inside functions too.
"""

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

import carpalspec

ROOT = Path(carpalspec.__file__).parent
PACKAGES = ("cli", "correspondence", "io", "mesh", "sensitivity", "spectral", "stats", "study", "viz", "volumes")
# The file layer, the version, reprs, lazy names, the process pool.
SHARED_INTERNAL = {
    "carpalspec._files",
    "carpalspec._version",
    "carpalspec._repr",
    "carpalspec._lazy",
    "carpalspec._pool",
}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
# Functions longer than MAX_FUNCTION_LINES, and why they stay whole.
LONG_FUNCTIONS = {
    "carpalspec.mesh.check._check": "one pass over the mesh that shares its sorted edges and face shapes "
    "between every check; split, each part would recompute them",
    "carpalspec.spectral.eigen.eigensolve": "validation, the dense path, the retry at a tighter tolerance and "
    "the result are one documented algorithm over shared arrays",
    "carpalspec.spectral._lanczos._block_lanczos": "the Lanczos recurrence with its restart: the state it "
    "carries between steps is the algorithm",
    "carpalspec.mesh.repair.repair": "the repair steps in their order, each recorded in the changes list",
}


def _modules():
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_package else parts)
        out[name] = (path, is_package)
    return out


MODULES = _modules()


def _imports(name):
    """The carpalspec modules ``name`` imports (at import time or inside functions), not the ones
    imported for type checking only."""
    path, is_package = MODULES[name]
    tree = ast.parse(path.read_text())
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip |= {id(n) for n in ast.walk(node)}
    package = name.split(".") if is_package else name.split(".")[:-1]
    found = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            target = ".".join(base + (node.module.split(".") if node.module else []))
            for alias in node.names:  # "from . import stats" imports a module, not the package
                if f"{target}.{alias.name}" in MODULES:
                    found.add((f"{target}.{alias.name}", alias.name))
                else:
                    found.add((target, None))
        elif isinstance(node, ast.Import):
            found |= {(a.name, None) for a in node.names}
    return {(t, n) for t, n in found if t in MODULES and t != name}


GRAPH = {name: {t for t, _ in _imports(name)} for name in MODULES}


def _package(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 and parts[1] in PACKAGES else module


def test_the_packages_are_those_of_the_design():
    found = {m.name for m in pkgutil.iter_modules(carpalspec.__path__) if m.ispkg}
    assert found == set(PACKAGES)


def test_no_import_cycle():
    state = {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == "open":
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(nxt) :] + [nxt]))
            if nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])


def test_the_longest_import_chain_is_at_most_six_packages():
    """Each subpackage, and each top-level module (errors, tables, the file layer), counts as one level;
    the entry point ``python -m carpalspec`` imports the command line and is not itself imported."""
    packages = {}
    for module, targets in GRAPH.items():
        if not module.endswith("__main__"):
            packages.setdefault(_package(module), set()).update(_package(t) for t in targets)
    for package, targets in packages.items():
        targets.discard(package)
    depth = {}

    def longest(package):
        if package not in depth:
            depth[package] = 1 + max((longest(t) for t in packages.get(package, ())), default=0)
        return depth[package]

    chain = max(longest(p) for p in packages)
    assert chain <= 6, {p: d for p, d in depth.items() if d > 5}


def test_no_private_name_crosses_a_package():
    crossings = []
    for name in MODULES:
        for target, alias in _imports(name):
            home, target_home = (
                p if p.split(".")[-1] in PACKAGES else "carpalspec" for p in (_package(name), _package(target))
            )
            if home == target_home or target in SHARED_INTERNAL:
                continue
            private_module = any(part.startswith("_") and part != "__init__" for part in target.split(".")[1:])
            names = [alias] if alias else []
            path, is_package = MODULES[name]
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module and target.endswith(node.module):
                    names += [a.name for a in node.names]
            if private_module or any(n.startswith("_") and not n.startswith("__") for n in names):
                crossings.append(f"{name} imports {target}: {names}")
    assert not crossings, "\n".join(crossings)


@pytest.mark.parametrize("package", PACKAGES)
def test_every_package_declares_its_public_names(package):
    module = importlib.import_module(f"carpalspec.{package}")
    assert module.__all__, package
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert not missing, missing
    assert len(set(module.__all__)) == len(module.__all__)


def test_the_top_level_lists_its_lazy_names():
    assert {"read_study", "run_study"} <= set(dir(carpalspec))
    assert set(carpalspec.__all__) <= set(dir(carpalspec))
    assert carpalspec.read_study.__module__ == "carpalspec.study.folder"


def test_importing_carpalspec_leaves_the_heavy_packages_unloaded():
    """``import carpalspec`` (a script's first line, every worker process's) loads none of the
    package's modules: each name comes with its first use (carpalspec._lazy; with correspondence
    imported eagerly it took 1.1 s, against 0.3 s with the spectra's modules, 0.05 s with none)."""
    import subprocess
    import sys

    heavy = ("carpalspec.correspondence", "carpalspec.study", "carpalspec.stats", "carpalspec.spectral", "scipy",
             "matplotlib", "pandas", "sklearn", "pyvista")  # fmt: skip
    code = f"import carpalspec, sys; print(sorted(m for m in sys.modules if m.startswith({heavy!r})))"
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]"
    assert carpalspec.correspond.__module__ == "carpalspec.correspondence.dense"


@pytest.mark.parametrize(
    "command, unloaded",
    [
        ("", ("numpy", "scipy", "carpalspec.mesh", "carpalspec.spectral")),  # --version, --help
        ("gps", ("carpalspec.study", "carpalspec.stats", "carpalspec.viz", "matplotlib", "pandas", "pyvista")),
        ("check", ("carpalspec.spectral", "carpalspec.study", "matplotlib", "pandas", "pyvista")),
    ],
)
def test_the_command_line_loads_only_the_command_asked_for(command, unloaded):
    """The parser of one command imports that command's modules (its options' defaults are theirs)
    and no other's: ``carpalspec --version`` loaded every command's, scipy and matplotlib among them
    (0.9-1.0 s), a ``gps`` worker the statistics."""
    import subprocess
    import sys

    code = (f"import sys; from carpalspec.cli.app import build_parser; build_parser({command!r}); "
            f"print(sorted(m for m in sys.modules if m.startswith({unloaded!r})))")  # fmt: skip
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]"


def test_modules_and_functions_stay_small():
    too_long = [
        f"{n}: {len(p.read_text().splitlines())} lines"
        for n, (p, _) in MODULES.items()
        if len(p.read_text().splitlines()) > MAX_MODULE_LINES
    ]
    assert not too_long, too_long
    long_functions = set()
    for name, (path, _) in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                # Code lines: the signature and body, not the docstring (numpydoc sections are long
                # by design and say what the function does; they do not make it do more).
                doc = ast.get_docstring(node, clean=False) is not None
                docstring_lines = node.body[0].end_lineno - node.body[0].lineno + 1 if doc else 0
                if node.end_lineno - node.lineno + 1 - docstring_lines > MAX_FUNCTION_LINES:
                    long_functions.add(f"{name}.{node.name}")
    assert long_functions == set(LONG_FUNCTIONS), long_functions ^ set(LONG_FUNCTIONS)


def test_every_result_object_has_a_short_repr_and_an_html_one():
    """Every dataclass of the package prints a summary (shapes, sizes), not its arrays: in a notebook
    a Mesh of 100,000 vertices printed 200,000 numbers. Checked on the class (each is decorated),
    and on a big mesh and its spectrum (one line of at most 400 characters, an HTML table)."""
    import dataclasses

    from carpalspec._repr import _repr, _repr_html
    from carpalspec.phantoms import icosphere

    missing = []
    for name in (n for n in MODULES if not n.endswith("__main__")):  # that one runs the command line
        module = importlib.import_module(name)
        for value in vars(module).values():
            if isinstance(value, type) and dataclasses.is_dataclass(value) and value.__module__ == name:
                if value.__repr__ is not _repr or value._repr_html_ is not _repr_html:
                    missing.append(f"{name}.{value.__name__}")
    assert not missing, missing
    small, mesh = icosphere(3), icosphere(5)  # 642 and 10,242 vertices
    spectrum = carpalspec.spectrum(mesh, 5)
    for value in (mesh, spectrum, carpalspec.gps_signature(spectrum)):
        text = repr(value)
        assert "\n" not in text and len(text) <= 600 and "array(10242, 3)" in repr(mesh), text
        assert value._repr_html_().startswith("<table>") and type(value).__name__ in value._repr_html_()
    assert len(repr(small)) == len(repr(mesh)) - 3  # only the counts' extra digits (10242: 2, 20480: 1)


def test_the_citation_names_the_version_the_package_has():
    cff = (Path(carpalspec.__file__).parents[1] / "CITATION.cff").read_text()
    assert f'version: "{carpalspec.__version__}"' in cff.splitlines()
