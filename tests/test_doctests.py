"""Docstring examples are part of the documentation: run them as tests.

They run through the installed names (pherocom.*) so numba's on-disk cache
sees one module name per file.
"""

import doctest
import importlib
import pkgutil

import pytest


SUBPACKAGES = ("agent", "world", "transport", "deploy", "tools")
MODULES = ["pherocom"] + sorted(
    m.name
    for sub in SUBPACKAGES
    for m in pkgutil.walk_packages(importlib.import_module(f"pherocom.{sub}").__path__, f"pherocom.{sub}.")
    if not m.name.endswith("__main__")
)


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name):
    mod = importlib.import_module(name)
    res = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.failed == 0, f"{res.failed} docstring example(s) failed in {name}"
    if res.attempted == 0:  # it imported, but there is nothing to run: say so instead of passing
        pytest.skip(f"{name} has no docstring examples")
