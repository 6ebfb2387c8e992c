"""The solid sub-problem of the coupled step: how the body's nodes get their new velocity
``V^{n+1}`` and the multiplier ``lam^{n+1}`` from the interpolated fluid velocity
``u*_l = I[u*](X^n)`` (step 2 of :mod:`fishjax.coupling`).

Each update is a small static module chosen on :class:`~fishjax.coupling.SwimmerConfig`
(``solid_update=Implicit()``). Called with the active stretch ``stretch`` (``lambda_a`` at
the quadrature points, ``None`` for a passive body), the body's state (nodes ``x``,
velocities ``v``), the multiplier ``lam`` applied to the fluid and the interpolated predictor
velocity ``us``, it returns ``(V^{n+1}, lam^{n+1}, X^{n+1}, residual)``, ``residual`` the
relative residual of its linear solve (0 where it has none), a health value of the
rollout (:func:`fishjax.coupling.swim_check`).

- :class:`Implicit` (the default): linearised backward Euler on the elastic force, the
  tangent assembled from element matrices and the block-tridiagonal system solved exactly
  by cyclic reduction, refined once where its residual asks for it. Its cost does not
  depend on the time step; its default dt is the period's ``T / 5000`` with the
  multiplier on a subset of the nodes and ``8 / omega_max`` on every node, for accuracy
  (the coupling's splitting error in U grows with dt: :func:`fishjax.scene.default_dt`,
  docs/method.md 3.4). In a rollout one factorisation serves ``refresh`` steps
  (:meth:`Implicit.factorise`, made at the start of each chunk).
  With the multiplier on a subset of the nodes
  (:attr:`~fishjax.coupling.SwimmerConfig.coupling_stride`) only those carry the fluid's
  mass; the others are held in elastic equilibrium with them (:meth:`Implicit._coupled`).
- :class:`ImplicitCG`: the same scheme solved matrix-free by a fixed number of conjugate
  gradient iterations (the previous default); its cost and accuracy depend on
  ``dt omega_max``.
- :class:`Explicit`: the direct-forcing update of Yu & Shao (2007), any density ratio,
  stable only for ``dt omega_max`` below about 0.5.

In force density units (per unit reference area, nodal areas ``dV`` as the lumped mass)
the implicit system is ``(M + dt^2 K) V^{n+1} = M [u*_l + dt (f_e(X^n) - lam^n)]`` with
``K = -d F_int / dX`` at ``X^n``; then ``lam^{n+1} = f_e(X^n) - dt M^-1 K V^{n+1}`` and the
body moves to ``X^{n+1} = X^n + dt V^{n+1}``, where the force was taken (energy-stable).
At a density ratio ``rho_r != 1`` the body's excess mass ``(rho_r - 1) M`` joins the
system (:class:`Implicit`)::

    (rho_r M + dt^2 K) V^{n+1} = M [u*_l + (rho_r - 1) V^n + dt (f_e - lam^n + (rho_r - 1) Fr g)]

from the two equations of the step, the excess mass
``(rho_r - 1)(V^{n+1} - V^n)/dt = f_e(X^{n+1}) - lam^{n+1} + (rho_r - 1) Fr g`` with the
force linearised at ``X^n``, and the fluid inside the body
``V^{n+1} = u*_l + dt (lam^{n+1} - lam^n)``, which then gives ``lam^{n+1}``.
It damps every body mode with ``dt omega >> 1``: the sub-kernel modes that the fluid
cannot see and that slowly grow under the explicit update (docs/method.md 3.4).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp

from . import blocktri
from .mesh import FEMesh
from .grid import _require
from .interface import jump_mass
from .material import Material, element_tangents, internal_forces


class Inertia(eqx.Module):
    """Traced terms of a body that is not neutrally buoyant: density ratio `rho_r`,
    Froude number `froude`, unit gravity direction `gravity` (2,)."""

    rho_r: jax.Array
    froude: jax.Array
    gravity: jax.Array


class Explicit(eqx.Module):
    """Direct forcing with the elastic force at ``X^n``::

        rho_r V^{n+1} = (rho_r - 1) V^n + u*_l + dt (f_e - lam^n + (rho_r - 1) Fr g_hat)
        lam^{n+1}     = (V^{n+1} - u*_l) / dt + lam^n
        X^{n+1}       = X^n + dt (V^n + V^{n+1}) / 2

    At ``rho_r = 1`` (``inertia=None``) this is ``lam^{n+1} = f_e``,
    ``V^{n+1} = u*_l + dt (f_e - lam^n)``, and the inertia terms are absent."""

    neutral_only = False
    refresh = None               # nothing to factorise

    def __call__(self, mesh: FEMesh, material: Material, stretch, x, v, lam, us, dt, dv,
                 inertia: Inertia | None = None, free=None):
        f_e = internal_forces(mesh, x, material, stretch) / dv[:, None]
        if inertia is None:
            v_new = us + dt * (f_e - lam)
            lam_new = f_e
        else:
            rho = inertia.rho_r
            v_new = ((rho - 1) * v + us
                     + dt * (f_e - lam + (rho - 1) * inertia.froude * inertia.gravity)) / rho
            lam_new = (v_new - us) / dt + lam
        if free is not None:
            v_new, lam_new = _hold(free, v_new, lam_new, lam, us, dt)
        return v_new, lam_new, x + 0.5 * dt * (v + v_new), jnp.zeros((), x.dtype)


class ImplicitCG(eqx.Module):
    """The implicit scheme (module docstring) solved by `iterations` steps of conjugate
    gradients in the mass inner product, with Hessian-vector products from ``jax.jvp``
    (the system's condition number is ``1 + (dt omega_max)^2``; 3 iterations per unit of
    ``dt omega_max`` were measured to converge). `tolerance`: the largest relative
    residual a rollout accepts. Neutral buoyancy only."""

    iterations: int = 24
    tolerance: float = 1e-2
    neutral_only = True
    refresh = None               # matrix-free: nothing to factorise

    def __check_init__(self):
        _require(isinstance(self.iterations, int) and self.iterations >= 1, "cg_iterations",
                 "an integer >= 1", self.iterations)

    def __call__(self, mesh, material, stretch, x, v, lam, us, dt, dv, inertia=None):
        force = lambda y: internal_forces(mesh, y, material, stretch) / dv[:, None]
        f_e = force(x)
        stiff = lambda w: -jax.jvp(force, (x,), (w,))[1]
        b = us + dt * (f_e - lam)
        v_new, res = _cg(lambda w: w + dt**2 * stiff(w), b, dv, self.iterations)
        return v_new, f_e - dt * stiff(v_new), x + dt * v_new, res


class Factorised(eqx.Module):
    """The implicit system's matrix ``A = M (or rho_r M) + dt^2 K`` as blocks `D`, `U`
    (:func:`fishjax.blocktri.assemble`) and its block cyclic reduction `levels`
    (:func:`fishjax.blocktri.factor`), made by :meth:`Implicit.factorise`; `jump` (Nc, 2, 2)
    the jump-corrected constraint's factor on the coupling points' mass and multiplier
    (:func:`fishjax.interface.jump_mass`, taken with the tangent), or ``None``."""

    D: jax.Array
    U: jax.Array
    levels: list
    jump: jax.Array | None = None


class Implicit(eqx.Module):
    """The implicit scheme (module docstring) with the tangent assembled exactly
    (:func:`fishjax.material.element_tangents`) and solved by block cyclic reduction
    (:mod:`fishjax.blocktri`): one solve per step at any dt, no iteration count, any
    density ratio.

    - `tolerance`: the largest relative residual ``|A V - r| / |r|`` a rollout accepts (a
      solve above it, e.g. a singular system, is a health failure).
    - `refresh`: how many steps one factorisation serves in a rollout
      (:func:`fishjax.runner.rollout` factorises at the start of every chunk and at least
      every `refresh` steps): the stiffness ``K`` of the system is then the tangent at the
      run's first step (lagged), while the elastic force ``f_e(X^n)`` stays current.
      **[R]** 11 (0.005 time units at the default dt of h_E = 1/64;
      :class:`~fishjax.scene.SwimSetup` takes it from dt,
      :func:`fishjax.scene.refresh_for`): measured on the seed's swimmer (h_E = 1/64, t = 8,
      alpha0 = 0.25, R = 12) U within 0.3% and E within 0.03% of a factorisation every
      step (docs/method.md 3.4). A step called on its own (no factorisation passed) factorises
      the current tangent, as ``refresh = 1``.
    - `refinements`: steps of iterative refinement of a solve whose residual is above a
      tenth of `tolerance` (:func:`_solve`). **[R]** 1: the cyclic reduction without
      pivoting loses accuracy in float32 on stiff, nearly incompressible bodies with
      massless uncoupled nodes (G = 100, K0 = 1e5 at dt omega_max = 40, h_E = 1/128:
      residual 1.9e-3 alone, 3.6e-5 after one; test). The default swimmer's residuals
      (4e-6 to 1e-5) never ask for it.
    """

    tolerance: float = 1e-3
    refresh: int = 11
    refinements: int = 1
    neutral_only = False

    def __check_init__(self):
        _require(isinstance(self.refresh, int) and self.refresh >= 1, "tangent_refresh",
                 "an integer >= 1 (steps per factorisation)", self.refresh)
        _require(isinstance(self.refinements, int) and self.refinements >= 0, "refinements",
                 "an integer >= 0 (iterative refinements of each solve)", self.refinements)

    def factorise(self, mesh, material, stretch, x, dt, dv, inertia=None,
                  free=None, coupled=None, compliance=None) -> Factorised:
        """The system's matrix at the nodes `x`, assembled and factorised; with `free` (Nn, 1,
        0 at held nodes) the held nodes' rows and columns of ``K`` are dropped, so their
        equations read ``M V = 0``. With `coupled` (the coupling points' node indices and
        areas) the fluid's mass ``M`` is theirs alone (:func:`_coupled_mass`), and with
        `compliance` (:func:`fishjax.interface.compliance`) each coupling point's is
        ``dV (1 - a tau tau^T)`` (the jump-corrected constraint)."""
        pattern = _pattern(mesh)
        blocks = jump = None
        if coupled is None:
            diag = jnp.repeat(dv, 2) if inertia is None else inertia.rho_r * jnp.repeat(dv, 2)
        else:
            diag = jnp.repeat(_coupled_mass(coupled, dv, inertia, free), 2)
            if compliance is not None:
                index, area = coupled
                jump = jump_mass(*compliance, dt)
                eye = jnp.eye(2, dtype=x.dtype)
                blocks = jnp.zeros((mesh.n_nodes, 2, 2), x.dtype).at[index].set(
                    area[:, None, None] * (jump - eye))
        Ke = element_tangents(mesh, x, material, stretch)
        if free is not None:
            m = jnp.repeat(free[:, 0], 2)[blocktri.element_dofs(mesh)]                  # (Ne, 2 nen)
            Ke = Ke * m[:, :, None] * m[:, None, :]
        D, U = blocktri.assemble(pattern, dt**2 * Ke, diag, blocks)
        return Factorised(D=D, U=U, levels=blocktri.factor(D, U), jump=jump)

    def __call__(self, mesh, material, stretch, x, v, lam, us, dt, dv, inertia=None,
                 factorised: Factorised | None = None, free=None, coupled=None,
                 compliance=None):
        if factorised is None:
            factorised = self.factorise(mesh, material, stretch, x, dt, dv, inertia, free, coupled,
                                        compliance)
        if coupled is not None:
            return self._coupled(mesh, material, stretch, x, v, lam, us, dt, dv, inertia,
                                 factorised, free, coupled)
        pattern = _pattern(mesh)
        f_e = internal_forces(mesh, x, material, stretch) / dv[:, None]
        mass = jnp.repeat(dv, 2).reshape(pattern.n, pattern.b)
        rhs = us + dt * (f_e - lam)
        if inertia is not None:
            rho = inertia.rho_r
            rhs = rhs + (rho - 1) * (v + dt * inertia.froude * inertia.gravity)
        if free is not None:
            rhs = rhs * free
        vb, av, res = _solve(factorised, mass * rhs.reshape(mass.shape), self.refinements,
                             self.tolerance / 10)
        v_new = vb.reshape(x.shape)
        if inertia is None:      # dt M^-1 K V = (A V - M V) / (dt M), from the residual's product
            lam_new = f_e - ((av - mass * vb) / (dt * mass)).reshape(x.shape)
        else:                    # the fluid inside the body: V = u*_l + dt (lam^{n+1} - lam^n)
            lam_new = lam + (v_new - us) / dt
        if free is not None:
            v_new, lam_new = _hold(free, v_new, lam_new, lam, us, dt)
        return v_new, lam_new, x + dt * v_new, res

    def _coupled(self, mesh, material, stretch, x, v, lam, us, dt, dv, inertia, factorised,
                 free, coupled):
        """The update with the multiplier on a subset of the nodes (`lam`, `us` (Nc, 2) at
        them): ``(M_c + (rho_r - 1) M + dt^2 K) V^{n+1} = M_c (u*_l - dt lam^n) + dt F_e
        + (rho_r - 1) M (V^n + dt Fr g)`` with ``M_c`` the coupling points' areas (zero at
        the other nodes, whose rows then say that the linearised elastic force there
        vanishes at ``X^{n+1}``), ``lam^{n+1} = lam^n + (V^{n+1} - u*_l) / dt`` at the
        coupling points. With the jump-corrected constraint (``factorised.jump``, ``J``)
        the points move with the fluid's ``u*_l + C lam_t^{n+1} tau``: ``M_c`` becomes
        ``M_c J`` and ``lam^{n+1} = J (lam^n + (V^{n+1} - u*_l) / dt)``."""
        index, area = coupled
        pattern = _pattern(mesh)
        jump = factorised.jump
        times = (lambda a: a) if jump is None else (lambda a: jnp.einsum("lij,lj->li", jump, a))
        r = (jnp.zeros_like(x).at[index].set(area[:, None] * times(us - dt * lam))
             + dt * internal_forces(mesh, x, material, stretch))
        if inertia is not None:
            rho = inertia.rho_r
            r = r + (rho - 1) * dv[:, None] * (v + dt * inertia.froude * inertia.gravity)
        if free is not None:
            r = r * free
        vb, _, res = _solve(factorised, r.reshape(pattern.n, pattern.b), self.refinements,
                            self.tolerance / 10)
        v_new = vb.reshape(x.shape)
        lam_new = times(lam + (v_new[index] - us) / dt)
        if free is not None:
            v_new = free * v_new
            lam_new = jnp.where(free[index] > 0, lam_new, lam - us / dt)
        return v_new, lam_new, x + dt * v_new, res


def _solve(factorised: Factorised, r, refinements: int, above: float):
    """``V = A^-1 r`` by the factorisation, with ``A V`` and the relative residual
    ``|A V - r| / |r|`` (the rollout's health value); where that residual is above `above`,
    `refinements` steps of iterative refinement ``V += A^-1 (r - A V)`` first (a
    ``lax.cond``: a step that does not need them does not run them, unless vmapped)."""
    D, U = factorised.D, factorised.U
    tiny = jnp.finfo(r.dtype).tiny
    residual = lambda av: jnp.sqrt(jnp.sum((av - r) ** 2) / jnp.maximum(jnp.sum(r**2), tiny))

    def refine(carry):
        vb, av, _ = carry
        for _ in range(refinements):
            vb = vb + blocktri.solve(D, U, r - av, factorised.levels)
            av = blocktri.matvec(D, U, vb)
        return vb, av, residual(av)

    vb = blocktri.solve(D, U, r, factorised.levels)
    av = blocktri.matvec(D, U, vb)
    carry = (vb, av, residual(av))
    if refinements:
        carry = jax.lax.cond(carry[2] > above, refine, lambda c: c, carry)
    return carry


def _coupled_mass(coupled, dv, inertia, free):
    """(Nn,) the diagonal of the coupled-subset system: the coupling points' areas, plus
    the excess mass ``(rho_r - 1) dV`` at every node, and ``dV`` at held nodes (their
    equations ``dV V = 0``)."""
    index, area = coupled
    m = jnp.zeros_like(dv).at[index].set(area)
    if inertia is not None:
        m = m + (inertia.rho_r - 1) * dv
    return m if free is None else jnp.where(free[:, 0] > 0, m, dv)


#: The updates by their names on the command line and in :class:`~fishjax.scene.SwimSetup`.
SOLID_UPDATES = ("implicit", "implicit-cg", "explicit")


def from_name(name: str, cg_iterations: int | None = None, refresh: int | None = None):
    """The update called `name` (:data:`SOLID_UPDATES`); `cg_iterations` is read only by
    ``"implicit-cg"`` (default 24), `refresh` only by ``"implicit"`` (default 11)."""
    _require(name in SOLID_UPDATES, "solid_update", f"one of {SOLID_UPDATES}", name)
    if name == "implicit-cg":
        return ImplicitCG(24 if cg_iterations is None else cg_iterations)
    if name == "implicit":
        return Implicit() if refresh is None else Implicit(refresh=refresh)
    return Explicit()


def _hold(free, v_new, lam_new, lam, us, dt):
    """Held nodes (``free = 0``) at rest, their multiplier the one that holds the fluid
    there, ``lam + (0 - u*_l) / dt`` (the rigid points' direct forcing)."""
    return free * v_new, jnp.where(free > 0, lam_new, lam - us / dt)


@functools.lru_cache(maxsize=16)
def _pattern(mesh: FEMesh) -> blocktri.BlockPattern:
    """The mesh's block pattern, built once per mesh (meshes hash by identity)."""
    return blocktri.station_pattern(mesh)


def _cg(apply, b, m, iterations: int):
    """``iterations`` steps of conjugate gradients for ``apply(x) = b`` with ``apply``
    self-adjoint and positive in the inner product ``<a, c> = sum m a.c``; x0 = b.
    Returns ``(x, |r| / |b|)``."""
    dot = lambda a, c: jnp.sum(m[:, None] * a * c)
    tiny = jnp.finfo(b.dtype).tiny

    def body(_, carry):
        x, r, d, rr = carry
        ad = apply(d)
        a = rr / jnp.maximum(dot(d, ad), tiny)
        x, r = x + a * d, r - a * ad
        rr_new = dot(r, r)
        return x, r, r + (rr_new / jnp.maximum(rr, tiny)) * d, rr_new

    r0 = b - apply(b)
    x, _, _, rr = jax.lax.fori_loop(0, iterations, body, (b, r0, r0, dot(r0, r0)))
    return x, jnp.sqrt(rr / jnp.maximum(dot(b, b), tiny))
