"""Every notebook's code cells run top to bottom (smoke sizes), without Jupyter, and what
they compute holds."""

import glob
import json
import os

import matplotlib
import numpy as np
import pytest

NOTEBOOKS = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "notebooks", "*.ipynb")))


def _quickstart(ns):
    """Taylor-Green second order, the bent beam in equilibrium, a healthy swim rollout
    whose strain energy rises from zero, two healthy genomes with a finite Jacobian: zero
    while no loop is on yet (the smoke run ends before t_forward), else not."""
    assert ns["r"]["passed"] and ns["r"]["metrics"]["spatial_order"] > 1.8
    assert ns["info"]["relative_residual"] < 1e-8
    mid = np.asarray(ns["mid"])
    assert np.ptp(mid[:, 1]) > 0.02                       # the contracted beam bent
    assert int(ns["status"].code) == 0
    e = np.asarray(ns["series"]["strain_energy"])
    assert e[0] >= 0 and e[-1] > e[0]
    assert list(ns["flags"]) == [0, 0] and np.all(np.isfinite(ns["F"])) and np.all(ns["F"] > 0)
    J = np.asarray(ns["J"])
    assert J.shape == (3, 6) and np.all(np.isfinite(J))
    assert np.any(J != 0) == (ns["cfg"]["t_end"] > ns["cfg"]["t_forward"])


def _gradients(ns):
    """Four healthy genomes with finite Jacobians; stationarity measures in [0, inf) and
    weights on the simplex; the refinement stays in the bounds and reports its best step."""
    assert list(ns["flags"]) == [0, 0, 0, 0] and np.all(np.isfinite(ns["J"]))
    st = ns["st"]
    assert np.all(st["norm"] >= 0)
    np.testing.assert_allclose(st["lam"].sum(1), 1.0, atol=1e-9)
    out = ns["out"]
    assert np.all(out["X"] >= ns["lower"] - 1e-12) and np.all(out["X"] <= ns["upper"] + 1e-12)
    assert len(out["best"]) == len(ns["X"])


CHECKS = {"00_quickstart.ipynb": _quickstart, "01_gradients.ipynb": _gradients}


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=os.path.basename)
def test_notebook_runs(path, monkeypatch):
    matplotlib.use("Agg")
    monkeypatch.setenv("FISHJAX_SMOKE", "1")
    nb = json.load(open(path))
    src = "\n".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "code")
    ns = {"__name__": "__notebook__"}
    exec(compile(src, path, "exec"), ns)
    CHECKS[os.path.basename(path)](ns)


def test_every_notebook_is_checked():
    assert NOTEBOOKS and sorted(CHECKS) == sorted(os.path.basename(p) for p in NOTEBOOKS)
