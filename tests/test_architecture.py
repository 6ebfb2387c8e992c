"""The layer order of docs/architecture.md holds: no module imports one above it, and
every module has its place in the order."""

import os
import pkgutil
import tomllib

import fishjax

ROOT = os.path.join(os.path.dirname(__file__), "..")
PYPROJECT = os.path.join(ROOT, "pyproject.toml")


def _layers():
    contract = tomllib.load(open(PYPROJECT, "rb"))["tool"]["importlinter"]["contracts"][0]
    return [[m.strip() for m in layer.split("|")] for layer in contract["layers"]]


def test_every_module_has_a_layer():
    """A module missing from the contract would be unchecked: each of fishjax's modules
    and subpackages is named in exactly one layer."""
    named = [m for layer in _layers() for m in layer]
    modules = sorted(m.name for m in pkgutil.iter_modules(fishjax.__path__))
    assert sorted(named) == modules


def test_no_module_imports_a_layer_above_it():
    """``lint-imports`` on the contract in pyproject.toml (imports inside functions
    count)."""
    from importlinter.cli import lint_imports

    cwd = os.getcwd()
    os.chdir(ROOT)
    try:
        assert lint_imports(config_filename=PYPROJECT, no_cache=True, no_logo=True) == 0
    finally:
        os.chdir(cwd)
