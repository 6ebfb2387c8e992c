"""The beam's reference geometry and its finite-element mesh (docs/method.md 2.1-2.2).

Reference coordinates: ``s`` along the body measured from the head (0 <= s <= L) and
``Y`` across the thickness from the right (R) face (Y = 0) to the left (L) face
(Y = h). The body lies along the x axis facing +x with its head at the origin, so a
reference node sits at ``(x, y) = (-s, Y - h/2)``; the left face is the +y face, as
"viewed from the tail toward the head" in [S].

Segments [S]: passive head ``s < head`` (0.1 L), active ``head <= s <= head + delta``,
passive tail beyond. Element edges fall on both segment ends, so the discontinuous
actuation never cuts an element.

Element types (``element=``, :mod:`fishjax.mesh`):

- ``"q1-sri"`` (default): bilinear quadrilaterals, selective-reduced integration: the
  isochoric term at 2x2 Gauss points, the volumetric term at the element centre. Free of
  volumetric locking in bending at K0/G = 10-100 (see ``benchmarks/solid.py`` and
  ``docs/validation.md``, which measured it against full 2x2 Q1 and P1).
- ``"q1"``: the same element with full 2x2 integration of both terms (locks at large K0/G).
- ``"p1"``: each quad split into two linear triangles, one point (locks).

The mesh numbers its nodes station by station along the body (``n_across + 1`` nodes per
station), the layout of every :class:`~fishjax.mesh.FEMesh`.
"""

from __future__ import annotations

from dataclasses import dataclass

import equinox as eqx
import numpy as np

from .grid import _require
from .mesh import ELEMENTS, FEMesh, lumped_areas, quadratures


class BeamGeometry(eqx.Module):
    """Static geometry of the beam, in body lengths.

    - `length`: L (> 0), default 1.
    - `thickness`: h (> 0), default 0.05. **[R]** the seed does not state it.
    - `delta`: active length, in (0, 0.9] body lengths; 0.4 (free swimming, [S] Fig. 3)
      or 0.5 (the seed's optimisation runs).
    - `head`: passive head length, default 0.1 L [S].
    - `d0`: decay length of the contraction through the thickness; ``None`` = h/3 [S].
    """

    length: float = eqx.field(static=True, default=1.0)
    thickness: float = eqx.field(static=True, default=0.05)
    delta: float = eqx.field(static=True, default=0.4)
    head: float = eqx.field(static=True, default=0.1)
    d0: float | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        _require(self.length > 0, "length", "> 0", self.length)
        _require(0 < self.thickness < self.length, "thickness (h)", "in (0, length)", self.thickness)
        _require(0 < self.delta <= 0.9 * self.length, "delta", "in (0, 0.9] body lengths", self.delta)
        _require(0 <= self.head and self.head + self.delta <= self.length, "head",
                 "in [0, length - delta]", self.head)
        if self.d0 is not None:
            _require(self.d0 > 0, "d0", "> 0", self.d0)

    @property
    def decay(self) -> float:
        """The decay length d0 (h/3 by default)."""
        return self.thickness / 3 if self.d0 is None else self.d0


@dataclass(frozen=True, eq=False)
class BeamMesh(FEMesh):
    """A structured mesh of the beam, a :class:`~fishjax.mesh.FEMesh` (`X`, `area`, `iso`,
    `vol`, `stations` = ``n_along + 1``, `per_station` = ``n_across + 1``) with:

    - `geometry`, `n_along`, `n_across` (elements along and across);
    - `s`, `Y`: (Nn,) body coordinates of the nodes;
    - `right`, `left`: (n_along+1,) node indices of the R (Y = 0) and L (Y = h) faces,
      head to tail; `head_face`, `tail_face`: node indices of the end faces.
    - `mid_a`, `mid_b`: (n_along+1,) the node rows whose mean is the FE position of the
      material midline Y = h/2 (the same row when ``n_across`` is even).
    """

    geometry: BeamGeometry
    n_along: int
    n_across: int
    s: np.ndarray
    Y: np.ndarray
    right: np.ndarray
    left: np.ndarray
    head_face: np.ndarray
    tail_face: np.ndarray
    mid_a: np.ndarray
    mid_b: np.ndarray

    def midline(self, x):
        """Deformed material midline Y = h/2 at the node stations, (n_along+1, 2)."""
        return 0.5 * (x[..., self.mid_a, :] + x[..., self.mid_b, :])


def _stations(geom: BeamGeometry, n_along: int) -> np.ndarray:
    """Node stations in s with edges on the segment ends, about L/n_along apart."""
    bounds = [0.0, geom.head, geom.head + geom.delta, geom.length]
    pieces = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a <= 1e-12 * geom.length:
            continue
        m = max(1, int(round(n_along * (b - a) / geom.length)))
        pieces.append(np.linspace(a, b, m + 1)[:-1])
    return np.concatenate(pieces + [np.array([geom.length])])


def make_beam_mesh(geometry: BeamGeometry | None = None, n_along: int = 80, n_across: int = 4,
                   element: str = "q1-sri") -> BeamMesh:
    """Build the structured mesh: about ``n_along`` elements along the body (adjusted so
    edges fall on the segment ends) and ``n_across`` across the thickness.

    Raises ``ValueError`` when the mesh cannot resolve the actuation: the element
    thickness must not exceed the decay length d0 (``n_across >= h / d0``, 3 at the
    seed's d0 = h/3), and ``n_along >= 4``.
    """
    geom = BeamGeometry() if geometry is None else geometry
    _require(element in ELEMENTS, "element", f"one of {ELEMENTS}", element)
    _require(isinstance(n_along, (int, np.integer)) and n_along >= 4, "n_along",
             "an integer >= 4", n_along)
    need = int(np.ceil(geom.thickness / geom.decay - 1e-9))
    _require(isinstance(n_across, (int, np.integer)) and n_across >= max(need, 1), "n_across",
             f"an integer >= h/d0 = {need} (elements thinner than the decay length d0)",
             n_across)
    s1 = _stations(geom, n_along)
    Y1 = np.linspace(0.0, geom.thickness, n_across + 1)
    S, Yg = np.meshgrid(s1, Y1, indexing="ij")
    m = n_across + 1
    s_n, Y_n = S.ravel(), Yg.ravel()
    X = np.stack([-s_n, Y_n - geom.thickness / 2], axis=1)
    i, j = np.meshgrid(np.arange(len(s1) - 1), np.arange(n_across), indexing="ij")
    a = (i * m + j).ravel()
    quads = np.stack([a, a + m, a + m + 1, a + 1], axis=1)      # (s,Y) counter-clockwise
    iso, vol = quadratures(element, X, quads, np.stack([s_n, Y_n], axis=1))
    idx = np.arange(len(s_n)).reshape(len(s1), m)
    return BeamMesh(element=element, X=X, area=lumped_areas(iso, len(s_n)), iso=iso, vol=vol,
                    stations=len(s1), per_station=m, geometry=geom, n_along=len(s1) - 1,
                    n_across=n_across, s=s_n, Y=Y_n, right=idx[:, 0],
                    left=idx[:, -1], head_face=idx[0], tail_face=idx[-1],
                    mid_a=idx[:, n_across // 2], mid_b=idx[:, (n_across + 1) // 2])
