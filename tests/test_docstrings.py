"""The API reference's docstrings: numpydoc sections on every public name, with array shapes.

Every public function and class of the packages the docs document (``docs/_ext/carpalspec_docs.py``)
is checked by numpydoc's own validator: each parameter documented (PR01) and no unknown one
(PR02), a Returns section where the function returns something (RT01), a docstring at all
(GL08). Each parameter or return described as an array names its shape, e.g. ``(n, 3)``.
"""

import importlib
import inspect
import re
import sys
from pathlib import Path

import numpydoc.validate as numpydoc_validate
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "docs" / "_ext"))
from carpalspec_docs import PACKAGES, public_names  # noqa: E402

CHECKS = {"PR01", "PR02", "RT01", "GL08"}
SHAPE = re.compile(r"\(\s*[\w\s+*-]*,[\w\s,+*-]*\)|\(\s*[\w+*-]+\s*,?\s*\)")  # (n, 3), (m,), (n, k)


def _public_objects():
    seen = {}
    for package, _ in (*PACKAGES[1:], PACKAGES[0]):
        module = importlib.import_module(package)
        for name in public_names(package):
            value = getattr(module, name)
            if callable(value) or isinstance(value, type):
                seen.setdefault(id(value), (f"{package}.{name}", value))
    return sorted(seen.values())


OBJECTS = _public_objects()


def _problems(value) -> list[str]:
    result = numpydoc_validate.validate(f"{value.__module__}.{value.__qualname__}")
    found = [f"{code} {message}" for code, message in result["errors"] if code in CHECKS]
    if isinstance(value, type) and issubclass(value, BaseException):
        found = [f for f in found if not f.startswith("PR01")]  # an exception's arguments are its message
    doc = numpydoc_validate.Validator(numpydoc_validate.get_doc_object(value))
    for name, kind, text in [*doc.doc["Parameters"], *doc.doc["Returns"]]:
        described = f"{kind} {' '.join(text)}"
        if re.search(r"\barray\b|ndarray", kind) and not SHAPE.search(described):
            found.append(f"shape: {name or kind!r} is an array without its shape")
    return found


def test_every_public_name_is_in_the_reference():
    assert len(OBJECTS) > 150  # the whole API, not a sample


@pytest.mark.parametrize("name, value", OBJECTS, ids=[n for n, _ in OBJECTS])
def test_numpydoc_sections_with_shapes(name, value):
    assert inspect.getdoc(value), f"{name} has no docstring"
    assert _problems(value) == [], name
