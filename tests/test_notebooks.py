"""Every notebook's code cells run top to bottom (smoke sizes), without Jupyter."""

import glob
import json
import os

import matplotlib
import pytest

NOTEBOOKS = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "notebooks", "*.ipynb")))


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_runs(path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.setenv("FISHJAX_SMOKE", "1")
    nb = json.load(open(path))
    src = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    exec(compile(src, path, "exec"), {"__name__": "__notebook__"})


def test_there_is_a_notebook():
    assert NOTEBOOKS
