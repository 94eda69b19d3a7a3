"""Packages whose public names are imported on first use.

A package's ``__init__.py`` imports its names under ``if TYPE_CHECKING:`` (type checkers and readers
see them there) and calls :func:`attach`, which reads those imports back and imports each module when
one of its names is first asked for. So ``import carpalspec`` and a worker process that runs one
function load that function's modules only: the study's workers loaded the statistics, matplotlib
and pandas (1.2 s) to compute spectra, and ``carpalspec --version`` loaded scipy (0.5 s).
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import sys
import types
from pathlib import Path


class _Package(types.ModuleType):
    """A package whose submodule may share a name with a function it exports (``mesh.repair``,
    ``study.left_right``): importing the submodule sets the package's attribute to it, which must
    not replace the function."""

    def __setattr__(self, name, value):
        lazy = self.__dict__.get("_lazy_names", {})
        if isinstance(value, types.ModuleType) and name in lazy and value.__name__ == f"{self.__name__}.{name}":
            value = getattr(value, name)
        super().__setattr__(name, value)


def _imports(init_file: str) -> dict[str, str]:
    """``name -> module`` of the ``from .module import name`` lines under ``if TYPE_CHECKING:``."""
    names = {}
    for node in ast.parse(Path(init_file).read_text(encoding="utf-8")).body:
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for line in node.body:
                if isinstance(line, ast.ImportFrom):
                    for alias in line.names:
                        names[alias.asname or alias.name] = "." * line.level + (line.module or "")
    return names


def attach(package: str, init_file: str):
    """``(__getattr__, __dir__)`` for the package ``package`` (its ``__name__``) whose ``__init__.py``
    is ``init_file`` (its ``__file__``): each name it imports under ``if TYPE_CHECKING:`` is imported
    from its module at first use, and kept."""
    names = _imports(init_file)
    module = sys.modules[package]
    module.__class__ = _Package
    module._lazy_names = names  # type: ignore[attr-defined]

    def __getattr__(name: str):
        if name not in names:
            if not name.startswith("_") and importlib.util.find_spec(f"{package}.{name}") is not None:
                return importlib.import_module(f"{package}.{name}")  # `import carpalspec; carpalspec.stats`
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(names[name], package), name)
        setattr(module, name, value)
        return value

    def __dir__():
        return sorted(set(vars(module)) | set(names))

    return __getattr__, __dir__
