"""Solid-only solvers for the active-strain beam: quasi-static equilibrium and explicit
dynamics with lumped mass. Neither needs a fluid; a scene that uses them compiles no
fluid code.

- :func:`solve_equilibrium`: Newton's method on the total energy with the exact tangent
  (element Hessians from ``jax.hessian``, assembled sparse, solved directly), load
  stepping in the active strain and a backtracking line search. The free body's three
  rigid modes are removed by pinning (x, y) of the head's R-face node and y of the tail's
  R-face node; internal forces are self-equilibrated, so the pins carry no reaction.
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

from .actuation import Actuation, active_stretch, check_amplitudes
from .beam import BeamMesh
from .material import (Material, internal_forces, isochoric_energy_density, jacobians,
                       total_energy, volumetric_energy_density)
from .params import check_positive, check_range
from .rollout import INVERTED, NONFINITE, first_failure


# ------------------------------------------------------------------------------------
# Quasi-static equilibrium
# ------------------------------------------------------------------------------------


def _element_hessians(mesh: BeamMesh, material: Material, lam_iso):
    """Element tangent matrices (Ne, 2 nen, 2 nen) of the isochoric and volumetric sets."""

    def elem(density):
        def energy(xe, dN, w, *extra):
            F = jnp.einsum("ai,qaj->qij", xe, dN)
            return jnp.sum(w * density(F, *extra))

        return energy

    iso = elem(lambda F, lam: isochoric_energy_density(F, lam, material.G))
    vol = elem(lambda F: volumetric_energy_density(F, material.G, material.K0))
    hess = lambda f: jax.jit(jax.vmap(jax.hessian(f)))
    return iso, vol, hess


def solve_equilibrium(mesh: BeamMesh, material: Material, lam_iso, x0=None, n_load: int = 4,
                      tol: float = 1e-9, max_iter: int = 40):
    """Static equilibrium of the free beam under the active stretch ``lam_iso`` (Ne, nq).

    **Returns:** ``(x, info)``: nodes (Nn, 2) and a dict with the Newton iterations per load
    step and the final relative residual ``max|f| / max|f at first iterate|``.
    Raises ``RuntimeError`` if Newton does not converge.
    """
    lam_iso = np.asarray(lam_iso, float)
    x = np.array(mesh.X if x0 is None else x0, float)
    nn = mesh.n_nodes
    fixed = np.array([2 * mesh.right[0], 2 * mesh.right[0] + 1, 2 * mesh.right[-1] + 1])
    free = np.setdiff1d(np.arange(2 * nn), fixed)
    iso, vol, hess = _element_hessians(mesh, material, lam_iso)
    h_iso, h_vol = hess(iso), hess(vol)
    conn_i, conn_v = mesh.iso.conn, mesh.vol.conn

    def dofs(conn):
        return (2 * conn[:, :, None] + np.arange(2)).reshape(conn.shape[0], -1)

    di, dv = dofs(conn_i), dofs(conn_v)
    energy = jax.jit(lambda x, lam: total_energy(mesh, x, material, lam))
    forces = jax.jit(lambda x, lam: internal_forces(mesh, x, material, lam))
    iters, rel = [], 1.0
    for k in range(1, n_load + 1):
        lam = 1 + (lam_iso - 1) * k / n_load
        r0 = None
        for it in range(max_iter):
            f = np.asarray(forces(x, lam)).ravel()
            r0 = np.max(np.abs(f[free])) if r0 is None else r0
            rel = np.max(np.abs(f[free])) / max(r0, 1e-300)
            if rel < tol or np.max(np.abs(f[free])) < 1e-14 * float(material.G):
                break
            Ki = np.asarray(h_iso(x[conn_i], mesh.iso.dN, mesh.iso.w, lam))
            Kv = np.asarray(h_vol(x[conn_v], mesh.vol.dN, mesh.vol.w))
            rows = np.concatenate([np.repeat(di, di.shape[1], 1).ravel(),
                                   np.repeat(dv, dv.shape[1], 1).ravel()])
            cols = np.concatenate([np.tile(di, di.shape[1]).ravel(), np.tile(dv, dv.shape[1]).ravel()])
            K = sp.csr_matrix((np.concatenate([Ki.ravel(), Kv.ravel()]), (rows, cols)),
                              shape=(2 * nn, 2 * nn))
            step = np.zeros(2 * nn)
            step[free] = spla.spsolve(K[free][:, free].tocsc(), f[free])
            if np.max(np.abs(step)) < 1e-13 * mesh.geometry.length:
                break
            # backtrack until the energy or the residual decreases (near convergence the
            # energy change is below round-off, the residual is not)
            e0, r_now, a = float(energy(x, lam)), np.linalg.norm(f[free]), 1.0
            while a > 1e-4:
                trial = x + a * step.reshape(nn, 2)
                e1 = float(energy(trial, lam))
                if np.isfinite(e1) and (e1 < e0 or np.linalg.norm(
                        np.asarray(forces(trial, lam)).ravel()[free]) < r_now):
                    break
                a *= 0.5
            x = trial
        else:
            raise RuntimeError(f"Newton did not converge at load step {k}/{n_load} "
                               f"(relative residual {rel:.2e})")
        iters.append(it)
    return x, {"iterations": iters, "relative_residual": float(rel)}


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


def make_solid_step(mesh: BeamMesh, actuation: Actuation):
    """Build ``step(state, params) -> state`` (pure; jit, vmap and scan it)."""
    geom = mesh.geometry

    def step(state: SolidState, p: SolidParams) -> SolidState:
        t = (state.n + 1) * p.dt
        lam = active_stretch(actuation, geom, mesh.iso.s, mesh.iso.Y, t, p.alpha_l, p.alpha_r)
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
