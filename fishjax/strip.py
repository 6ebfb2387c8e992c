"""An x-periodic elastic strip: the slab of the oscillatory-shear benchmark (an infinite
layer ``y0 <= y <= y1`` that spans the box's whole x period).

Nodes ``(x_i, y_j) = (i P / n_x, y0 + j (y1 - y0) / n_y)``, ``i < n_x``, numbered station
by station across the strip (``node = j n_x + i``: a station is one row of constant y),
so the tangent is block tridiagonal across it (:mod:`fishjax.blocktri`). The last column
of elements joins column ``n_x - 1`` to column 0; their reference shape adds the period P
to the wrapped nodes (:attr:`fishjax.mesh.Quadrature.F0`), so the strip has no ends and a
uniform deformation of it is exactly representable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import _require
from .mesh import ELEMENTS, FEMesh, lumped_areas, quadratures


@dataclass(frozen=True, eq=False)
class StripMesh(FEMesh):
    """A :class:`~fishjax.mesh.FEMesh` (`stations` = ``n_y + 1`` rows of `per_station` =
    ``n_x`` nodes) with its `period` P, faces `y0` < `y1`, element counts `n_x`, `n_y`, and
    the node indices of its `bottom` (y = y0) and `top` (y = y1) faces, (n_x,)."""

    period: float
    y0: float
    y1: float
    n_x: int
    n_y: int
    bottom: np.ndarray
    top: np.ndarray

    station_wraps = True          # a station is a row of constant y, periodic in x


def make_strip_mesh(period: float, y0: float, y1: float, n_x: int, n_y: int,
                    element: str = "q1-sri") -> StripMesh:
    """The strip ``0 <= x < period`` (periodic), ``y0 <= y <= y1``, with ``n_x`` elements
    along x and ``n_y`` across."""
    _require(period > 0, "period", "> 0", period)
    _require(y1 > y0, "y1", f"> y0 = {y0}", y1)
    _require(isinstance(n_x, (int, np.integer)) and n_x >= 3, "n_x", "an integer >= 3", n_x)
    _require(isinstance(n_y, (int, np.integer)) and n_y >= 1, "n_y", "an integer >= 1", n_y)
    _require(element in ELEMENTS, "element", f"one of {ELEMENTS}", element)
    x1 = np.arange(n_x) * period / n_x
    y1d = np.linspace(y0, y1, n_y + 1)
    Yg, Xg = np.meshgrid(y1d, x1, indexing="ij")
    X = np.stack([Xg.ravel(), Yg.ravel()], axis=1)
    j, i = np.meshgrid(np.arange(n_y), np.arange(n_x), indexing="ij")
    i, j = i.ravel(), j.ravel()
    ip = (i + 1) % n_x
    quads = np.stack([j * n_x + i, j * n_x + ip, (j + 1) * n_x + ip, (j + 1) * n_x + i], axis=1)
    shift = np.zeros(quads.shape + (2,))
    shift[i == n_x - 1, 1:3, 0] = period                   # the wrapped corners, one period on
    iso, vol = quadratures(element, X, quads, X, shift)
    idx = np.arange(X.shape[0]).reshape(n_y + 1, n_x)
    return StripMesh(element=element, X=X, area=lumped_areas(iso, X.shape[0]), iso=iso, vol=vol,
                     stations=n_y + 1, per_station=n_x, period=float(period), y0=float(y0),
                     y1=float(y1), n_x=int(n_x), n_y=int(n_y), bottom=idx[0], top=idx[-1])
