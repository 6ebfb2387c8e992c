"""Solid-only solvers for the active-strain beam: quasi-static equilibrium and explicit
dynamics with lumped mass. Neither needs a fluid; a scene that uses them compiles no
fluid code.

- :func:`solve_equilibrium`: Newton's method on the total energy with the exact tangent
  (closed-form element tangents, assembled sparse, solved directly), load stepping in the
  active strain and the external loads, and a backtracking line search; clamped nodes, or
  for a free body three pinned dofs that carry no reaction.
- :func:`make_solid_step`: symplectic Euler with lumped mass ``rho * area`` and optional
  mass-proportional damping ``c``: ``v += dt (f/m - c v); x += dt v``.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .actuation import Constant, Sinusoidal, check_amplitudes
from .beam import BeamMesh
from .grid import _require
from .material import Material, element_tangents, internal_forces, jacobians, total_energy
from .mesh import FEMesh
from .params import check_positive, check_range
from .runner import INVERTED, NONFINITE, first_failure


# ------------------------------------------------------------------------------------
# Quasi-static equilibrium
# ------------------------------------------------------------------------------------


def solve_equilibrium(mesh: FEMesh, material: Material, lam_iso, x0=None, n_load: int = 4,
                      tol: float = 1e-9, max_iter: int = 40, clamped=None, loads=None):
    """Static equilibrium of the body under the active stretch ``lam_iso`` (Ne, nq; or
    ``None`` for a passive body) and external nodal ``loads``.

    - `x0`: start (default the reference shape); clamped nodes stay where it puts them.
    - `clamped`: node indices held fixed (e.g. ``mesh.head_face`` for a cantilever);
      ``None``: a free body, its three rigid modes removed by pinning (x, y) of the head's
      R-face node and y of the tail's R-face node (the internal forces are
      self-equilibrated, so those pins carry no reaction; a free body needs no loads).
    - `loads`: (Nn, 2) external nodal forces (per unit depth, dead loads), e.g. a face
      traction by :func:`face_loads`.
    - `n_load`: load steps (active strain and loads ramped together); `tol`: the relative
      residual each step must reach; `max_iter`: Newton iterations allowed per step.

    Newton's method on ``Pi(x) - loads . x`` with the exact tangent
    (:func:`~fishjax.material.element_tangents`, sparse assembly, direct solve), so it
    converges quadratically near the solution; a backtracking line search (on the energy,
    or the residual where the energy change is below round-off) only acts far from it.

    **Returns:** ``(x, info)``: nodes (Nn, 2) and a dict with the Newton iterations per load
    step, the relative residuals ``max|r| / max|r at first iterate|`` of every iterate
    (``history``, one list per load step) and the final one (``relative_residual``).
    Raises ``RuntimeError`` if a load step does not converge in ``max_iter`` iterations.
    """
    _require(isinstance(n_load, int) and n_load >= 1, "n_load", "an integer >= 1", n_load)
    _require(isinstance(max_iter, int) and max_iter >= 1, "max_iter", "an integer >= 1", max_iter)
    nn = mesh.n_nodes
    lam_iso = None if lam_iso is None else np.asarray(lam_iso, float)
    x = np.array(mesh.X if x0 is None else x0, float)
    loads = np.zeros((nn, 2)) if loads is None else np.asarray(loads, float)
    _require(loads.shape == (nn, 2), "loads", f"an array of shape ({nn}, 2)", loads.shape)
    if clamped is None:
        _require(not loads.any(), "loads", "zero on a free body (pass clamped nodes)", "nonzero")
        fixed = np.array([2 * mesh.right[0], 2 * mesh.right[0] + 1, 2 * mesh.right[-1] + 1])
    else:
        nodes = np.unique(np.asarray(clamped, int))
        _require(nodes.size > 0 and nodes.min() >= 0 and nodes.max() < nn, "clamped",
                 f"node indices in [0, {nn})", clamped)
        fixed = (2 * nodes[:, None] + np.arange(2)).ravel()
    free = np.setdiff1d(np.arange(2 * nn), fixed)
    conn = mesh.iso.conn
    dofs = (2 * conn[:, :, None] + np.arange(2)).reshape(conn.shape[0], -1)
    rows, cols = np.repeat(dofs, dofs.shape[1], 1).ravel(), np.tile(dofs, dofs.shape[1]).ravel()
    energy = jax.jit(lambda x, lam, f: total_energy(mesh, x, material, lam) - jnp.sum(f * x))
    residual = jax.jit(lambda x, lam, f: internal_forces(mesh, x, material, lam) + f)
    tangents = jax.jit(lambda x, lam: element_tangents(mesh, x, material, lam))
    iters, history, rel = [], [], 1.0
    for k in range(1, n_load + 1):
        lam = None if lam_iso is None else 1 + (lam_iso - 1) * k / n_load
        f_ext = loads * k / n_load
        r0 = None
        history.append([])
        for it in range(max_iter + 1):
            r = np.asarray(residual(x, lam, f_ext)).ravel()
            r0 = np.max(np.abs(r[free])) if r0 is None else r0
            rel = np.max(np.abs(r[free])) / max(r0, 1e-300)
            history[-1].append(float(rel))
            if rel < tol or np.max(np.abs(r[free])) < 1e-14 * float(material.G):
                break
            if it == max_iter:
                raise RuntimeError(f"Newton did not converge at load step {k}/{n_load} in "
                                   f"max_iter = {max_iter} iterations (relative residual "
                                   f"{rel:.2e}); raise n_load or max_iter")
            K = sp.csr_matrix((np.asarray(tangents(x, lam)).ravel(), (rows, cols)),
                              shape=(2 * nn, 2 * nn))
            step = np.zeros(2 * nn)
            step[free] = spla.spsolve(K[free][:, free].tocsc(), r[free])
            # backtrack until the energy or the residual decreases (near convergence the
            # energy change is below round-off, the residual is not)
            e0, r_now, a = float(energy(x, lam, f_ext)), np.linalg.norm(r[free]), 1.0
            while a > 1e-4:
                trial = x + a * step.reshape(nn, 2)
                e1 = float(energy(trial, lam, f_ext))
                if np.isfinite(e1) and (e1 < e0 or np.linalg.norm(
                        np.asarray(residual(trial, lam, f_ext)).ravel()[free]) < r_now):
                    break
                a *= 0.5
            x = trial
        iters.append(it)
    return x, {"iterations": iters, "relative_residual": float(rel), "history": history}


def face_loads(mesh: FEMesh, nodes, traction) -> np.ndarray:
    """Nodal loads (Nn, 2) of a uniform dead traction `traction` (2,), force per unit
    length, on the face through `nodes` (node indices in order along it): each node
    carries the traction times half the reference length of each face segment it ends.
    E.g. ``face_loads(mesh, mesh.tail_face, (0, -F / h))`` puts a total force F on the
    beam's tail."""
    nodes = np.asarray(nodes, int)
    seg = np.linalg.norm(np.diff(mesh.X[nodes], axis=0), axis=1)
    share = np.zeros(len(nodes))
    share[:-1] += 0.5 * seg
    share[1:] += 0.5 * seg
    loads = np.zeros((mesh.n_nodes, 2))
    np.add.at(loads, nodes, share[:, None] * np.asarray(traction, float))
    return loads


def fit_circle(points) -> tuple[float, np.ndarray]:
    """Least-squares circle through 2D points (Kasa fit): ``(curvature, centre)``."""
    p = np.asarray(points, float)
    A = np.column_stack([2 * p[:, 0], 2 * p[:, 1], np.ones(len(p))])
    b = (p**2).sum(1)
    cx, cy, c = np.linalg.lstsq(A, b, rcond=None)[0]
    return 1.0 / np.sqrt(c + cx**2 + cy**2), np.array([cx, cy])


# ------------------------------------------------------------------------------------
# Explicit dynamics
# ------------------------------------------------------------------------------------


class SolidParams(eqx.Module):
    """Traced parameters of the solid-only integrator.

    - `material`: :class:`~fishjax.material.Material`.
    - `alpha_l`, `alpha_r`: contraction amplitudes of the L and R faces, in [0, 1).
    - `dt`: time step (> 0). `density`: solid density rho_s (> 0; 1 = neutrally buoyant).
    - `damping`: mass-proportional damping rate c (>= 0), 1/time.
    """

    material: Material
    alpha_l: jax.Array
    alpha_r: jax.Array
    dt: jax.Array
    density: jax.Array = eqx.field(default_factory=lambda: jnp.asarray(1.0))
    damping: jax.Array = eqx.field(default_factory=lambda: jnp.asarray(0.0))

    def __check_init__(self):
        check_amplitudes(self.alpha_l, self.alpha_r)
        check_positive("dt", self.dt)
        check_positive("density", self.density)
        check_range("damping", self.damping, lo=0, allowed=">= 0")


class SolidState(eqx.Module):
    """``x``, ``v``: (Nn, 2) node positions and velocities; ``n``: step counter (t = n dt)."""

    x: jax.Array
    v: jax.Array
    n: jax.Array


def init_solid_state(mesh: BeamMesh, x0=None, dtype="float64") -> SolidState:
    x = jnp.asarray(mesh.X if x0 is None else x0, dtype)
    return SolidState(x=x, v=jnp.zeros_like(x), n=jnp.zeros((), jnp.int32))


def make_solid_step(mesh: BeamMesh, actuation: Sinusoidal | Constant):
    """Build ``step(state, params) -> state`` (pure; jit, vmap and scan it)."""
    geom = mesh.geometry

    def step(state: SolidState, p: SolidParams) -> SolidState:
        t = (state.n + 1) * p.dt
        lam = actuation(geom, mesh.iso.s, mesh.iso.Y, t, p.alpha_l, p.alpha_r)
        f = internal_forces(mesh, state.x, p.material, lam.astype(state.x.dtype))
        mass = p.density * jnp.asarray(mesh.area, state.x.dtype)[:, None]
        v = state.v + p.dt * (f / mass - p.damping * state.v)
        return SolidState(x=state.x + p.dt * v, v=v, n=state.n + 1)

    return step


def solid_check(mesh: BeamMesh):
    """Rollout health check: non-finite positions, or an inverted element (J <= 0)."""

    def check(state, params):
        finite = jnp.all(jnp.isfinite(state.x))
        jmin = jnp.min(jacobians(mesh, jnp.where(finite, state.x, jnp.asarray(mesh.X, state.x.dtype))))
        return first_failure([jnp.where(finite, 0, NONFINITE), jnp.where(jmin <= 0, INVERTED, 0)])

    return check


def max_frequency(mesh: BeamMesh, material: Material, density: float = 1.0, x=None,
                  lam_iso=None, iterations: int = 200, seed: int = 0) -> float:
    """Largest angular frequency ``sqrt(max eig(M^-1 K))`` of the lumped-mass beam, by power
    iteration with Hessian-vector products (``jax.jvp`` of the internal forces). The
    explicit integrator is stable for ``dt < 2 / omega_max`` (undamped, no fluid)."""
    x = jnp.asarray(mesh.X if x is None else x)
    lam = jnp.ones_like(mesh.iso.w) if lam_iso is None else jnp.asarray(lam_iso)
    m = density * jnp.asarray(mesh.area)[:, None]
    force = lambda y: internal_forces(mesh, y, material, lam)
    kv = jax.jit(lambda v: -jax.jvp(force, (x,), (v,))[1] / m)
    v = jnp.asarray(np.random.default_rng(seed).standard_normal(x.shape))
    lam_max = 0.0
    for _ in range(iterations):
        w = kv(v)
        lam_max = float(jnp.vdot(v, w) / jnp.vdot(v, v))
        v = w / jnp.linalg.norm(w)
    return float(np.sqrt(max(lam_max, 0.0)))
