"""The ``carpalspec`` command line: one module per command, each of which parses its options,
calls the library and writes what it returns; :mod:`~.driver` is the one per-mesh loop they
share and :mod:`~.options` the option types (every default is the library's own constant)."""

from .app import build_parser, main

__all__ = ["build_parser", "main"]
