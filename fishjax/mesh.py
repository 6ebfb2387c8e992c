"""Finite-element meshes of the bodies: quadrature sets and the layout every body mesh
shares (docs/method.md 2.2).

A body mesh (:class:`FEMesh`) is a structured grid of nodes numbered station by station,
``node = station * per_station + j``, with every element joining two neighbouring
stations, so any matrix assembled from element matrices is block tridiagonal
(:mod:`fishjax.blocktri`). Two bodies are built on it: the swimmer's beam
(:mod:`fishjax.beam`, stations along the body) and the x-periodic strip of the slab
benchmark (:mod:`fishjax.strip`, stations across it).

Elements (``element=``): ``"q1-sri"`` bilinear quadrilaterals with the isochoric term at
2x2 Gauss points and the volumetric term at the centre (selective-reduced integration),
``"q1"`` both terms at 2x2 points, ``"p1"`` each quadrilateral split into two linear
triangles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ELEMENTS = ("q1-sri", "q1", "p1")


@dataclass(frozen=True, eq=False)
class Quadrature:
    """One set of quadrature points over the mesh (numpy, static).

    - `conn`: (Ne, nen) node indices of each element.
    - `dN`: (Ne, nq, nen, 2) gradients of the shape functions w.r.t. reference (x, y).
    - `N`: (nq, nen) shape function values at the points.
    - `w`: (Ne, nq) weights (reference area).
    - `s`, `Y`: (Ne, nq) reference body coordinates of the points (the beam's arclength
      and thickness coordinate; the strip's x and y).
    - `F0`: (Ne, nq, 2, 2) constant part of the deformation gradient of elements that
      wrap around a periodic mesh, ``sum_a p_a (x) grad N_a`` with ``p_a`` the period
      added to the wrapped node, or ``None`` on a mesh that does not wrap (then no such
      term is compiled).
    """

    conn: np.ndarray
    dN: np.ndarray
    N: np.ndarray
    w: np.ndarray
    s: np.ndarray
    Y: np.ndarray
    F0: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class FEMesh:
    """What every body mesh carries (numpy arrays; closed over by jitted functions).

    - `element`: one of :data:`ELEMENTS`.
    - `X`: (Nn, 2) reference node positions.
    - `area`: (Nn,) lumped nodal areas (the coupling's quadrature weights; nodal mass at
      density 1).
    - `iso`, `vol`: the :class:`Quadrature` sets of the isochoric and volumetric terms.
    - `stations`, `per_station`: the structured numbering (module docstring).
    """

    element: str
    X: np.ndarray
    area: np.ndarray
    iso: Quadrature
    vol: Quadrature
    stations: int
    per_station: int

    #: Whether the nodes of a station close on themselves (the periodic strip) rather
    #: than end at two faces (the beam's thickness).
    station_wraps = False

    @property
    def n_nodes(self) -> int:
        return self.X.shape[0]

    @property
    def n_elements(self) -> int:
        return self.iso.conn.shape[0]


_GAUSS = np.array([-1.0, 1.0]) / np.sqrt(3.0)
_QUAD_CORNERS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], float)


def _wrap_term(dN, shift):
    return None if shift is None else np.einsum("eai,eqaj->eqij", shift, dN)


def _q1_quadrature(Xe, Se, Ye, conn, points, weights, shift=None):
    """Isoparametric Q1 quadrature at natural ``points`` (nq, 2) with ``weights`` (nq,)."""
    xi, eta = points[:, 0], points[:, 1]
    N = 0.25 * (1 + xi[:, None] * _QUAD_CORNERS[:, 0]) * (1 + eta[:, None] * _QUAD_CORNERS[:, 1])
    dxi = 0.25 * _QUAD_CORNERS[:, 0] * (1 + eta[:, None] * _QUAD_CORNERS[:, 1])
    deta = 0.25 * _QUAD_CORNERS[:, 1] * (1 + xi[:, None] * _QUAD_CORNERS[:, 0])
    dNnat = np.stack([dxi, deta], axis=-1)                       # (nq, 4, 2)
    jac = np.einsum("eai,qaj->eqij", Xe, dNnat)                   # dX/dxi, (Ne, nq, 2, 2)
    det = np.linalg.det(jac)
    dN = np.einsum("qaj,eqji->eqai", dNnat, np.linalg.inv(jac))  # dN/dX
    w = np.abs(det) * weights[None, :]
    return Quadrature(conn=conn, dN=dN, N=N, w=w, s=np.einsum("qa,ea->eq", N, Se),
                      Y=np.einsum("qa,ea->eq", N, Ye), F0=_wrap_term(dN, shift))


def _p1_quadrature(Xe, Se, Ye, conn, shift=None):
    """Linear triangles at their centroids."""
    e1, e2 = Xe[:, 1] - Xe[:, 0], Xe[:, 2] - Xe[:, 0]
    jac = np.stack([e1, e2], axis=-1)                             # (Ne, 2, 2)
    det = np.linalg.det(jac)
    dNnat = np.array([[-1.0, -1.0], [1.0, 0.0], [0.0, 1.0]])
    dN = np.einsum("aj,eji->eai", dNnat, np.linalg.inv(jac))[:, None]
    N = np.full((1, 3), 1 / 3)
    return Quadrature(conn=conn, dN=dN, N=N, w=0.5 * np.abs(det)[:, None],
                      s=Se.mean(1, keepdims=True), Y=Ye.mean(1, keepdims=True),
                      F0=_wrap_term(dN, shift))


def quadratures(element: str, X, quads, coords, shift=None):
    """The ``(iso, vol)`` quadrature sets of quadrilaterals `quads` (Ne, 4, node indices
    counter-clockwise) over reference node positions `X` (Nn, 2).

    - `coords`: (Nn, 2) the body coordinates ``(s, Y)`` of the nodes, interpolated to the
      points.
    - `shift`: (Ne, 4, 2) what to add to ``X[quads]`` for the element's true reference
      shape where it wraps around a periodic mesh (``None``: no wrap).
    """
    Xe = X[quads] if shift is None else X[quads] + shift
    Ce = coords[quads] if shift is None else coords[quads] + shift
    if element == "p1":
        tri = np.array([[0, 1, 2], [0, 2, 3]])
        take = lambda a: None if a is None else np.concatenate([a[:, t] for t in tri])
        conn, Xt, Ct = take(quads), take(Xe), take(Ce)
        q = _p1_quadrature(Xt, Ct[..., 0], Ct[..., 1], conn, take(shift))
        return q, q
    pts = np.array([[x, y] for y in _GAUSS for x in _GAUSS])
    iso = _q1_quadrature(Xe, Ce[..., 0], Ce[..., 1], quads, pts, np.ones(4), shift)
    vol = iso if element == "q1" else _q1_quadrature(
        Xe, Ce[..., 0], Ce[..., 1], quads, np.zeros((1, 2)), np.array([4.0]), shift)
    return iso, vol


def lumped_areas(iso: Quadrature, n_nodes: int) -> np.ndarray:
    """Nodal areas ``sum_e sum_q w_q N_a(q)`` (row-sum lumping), (Nn,)."""
    area = np.zeros(n_nodes)
    np.add.at(area, iso.conn, np.einsum("eq,qa->ea", iso.w, iso.N))
    return area



def _kept(n: int, stride: int, wraps: bool) -> list[int]:
    """Every ``stride``-th of ``n`` nodes in a row from the first, and the last unless the
    row wraps."""
    keep = list(range(0, n, stride))
    return keep if wraps or keep[-1] == n - 1 else keep + [n - 1]


def _share(n: int, stride: int, wraps: bool) -> np.ndarray:
    """(n, m) linear hat weights sharing each node of a row between the ``m`` kept nodes
    (:func:`_kept`) on either side of it; every row sums to 1."""
    keep = _kept(n, stride, wraps)
    W = np.zeros((n, len(keep)))
    for i in range(n):
        j = max(k for k, node in enumerate(keep) if node <= i)
        a = keep[j]
        b = keep[j + 1] if j + 1 < len(keep) else (n if wraps else a)
        t = 0.0 if b == a else (i - a) / (b - a)
        W[i, j] += 1 - t
        if t > 0:
            W[i, (j + 1) % len(keep)] += t
    return W


def coupling_subset(mesh: FEMesh, stride: tuple[int, int]):
    """The nodes that carry the coupling's multiplier when it lives on every ``stride[0]``-th
    station and every ``stride[1]``-th node of a station (the first and last station, and
    the last node of a station that does not wrap, always among them), with their areas
    (:func:`share_to_subset` of the lumped areas, so that they sum to the body's;
    docs/method.md 3.4). Returns ``(index (Nc,), area (Nc,))``; ``stride = (1, 1)`` gives
    every node and ``mesh.area``."""
    along, within = stride
    if mesh.station_wraps and mesh.per_station % within:
        raise ValueError(f"coupling_stride: the second stride must divide the {mesh.per_station} "
                         f"nodes of a station that wraps, got {within}")
    kept_s = np.asarray(_kept(mesh.stations, along, False))
    kept_m = np.asarray(_kept(mesh.per_station, within, mesh.station_wraps))
    index = (kept_s[:, None] * mesh.per_station + kept_m[None, :]).ravel()
    return index, share_to_subset(mesh, stride, mesh.area)


def share_to_subset(mesh: FEMesh, stride: tuple[int, int], values: np.ndarray) -> np.ndarray:
    """Nodal quantities (Nn, ...) summed onto the coupling subset's nodes (Nc, ...), each
    node's share split between the kept nodes around it by linear hat weights along the
    stations and within them (so that totals are kept)."""
    along, within = stride
    Ws = _share(mesh.stations, along, False)
    Wm = _share(mesh.per_station, within, mesh.station_wraps)
    v = np.asarray(values).reshape((mesh.stations, mesh.per_station) + np.shape(values)[1:])
    out = np.einsum("sa,mb,sm...->ab...", Ws, Wm, v)
    return out.reshape((-1,) + np.shape(values)[1:])
