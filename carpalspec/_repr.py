"""Short reprs for the result objects: a notebook shows a summary (shapes, sizes, a few numbers),
not every array element, as pyvista's and pandas' objects do."""

from __future__ import annotations

import dataclasses
import html

import numpy as np

SHOWN_CHARACTERS = 60  # of a text field; longer ones end in "..."


def summarised(cls):
    """Give dataclass ``cls`` a one-line ``__repr__`` and an HTML table ``_repr_html_`` of its fields."""
    cls.__repr__ = _repr
    cls._repr_html_ = _repr_html
    return cls


def summary(value) -> str:
    """One field in a few characters: arrays and tables by their shape, long sequences by their length."""
    if isinstance(value, np.ndarray):
        if value.size <= 6 and value.ndim <= 1:
            return "[" + ", ".join(f"{x:.4g}" if isinstance(x, float) else repr(x) for x in value.tolist()) + "]"
        return f"array{value.shape} {value.dtype}"
    if hasattr(value, "shape") and hasattr(value, "columns"):  # a DataFrame
        return f"DataFrame({value.shape[0]} rows x {value.shape[1]} columns)"
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return f"{type(value).__name__}(...)"
    if isinstance(value, (tuple, list, dict, set)):
        if len(value) <= 4 and all(isinstance(v, (int, float, str, bool, type(None))) for v in value):
            return _short(repr(value))
        return f"{type(value).__name__} of {len(value)}"
    if isinstance(value, float):
        return f"{value:.6g}"
    return _short(repr(value))


def _short(text: str) -> str:
    return text if len(text) <= SHOWN_CHARACTERS else text[: SHOWN_CHARACTERS - 3] + "..."


def _fields(obj):
    return [(f.name, summary(getattr(obj, f.name))) for f in dataclasses.fields(obj) if f.repr]


def _repr(self) -> str:
    return f"{type(self).__name__}(" + ", ".join(f"{name}={text}" for name, text in _fields(self)) + ")"


def _repr_html(self) -> str:
    rows = "".join(
        f"<tr><th style='text-align:left'>{html.escape(name)}</th><td>{html.escape(text)}</td></tr>"
        for name, text in _fields(self)
    )
    return f"<table><caption style='text-align:left'><b>{html.escape(type(self).__name__)}</b></caption>{rows}</table>"
