"""The fictitious-domain / active-strain step: the beam fully coupled to the flow
([S] section 2, eqs. 4-7; docs/method.md 3.1-3.4).

One step ``t^n -> t^{n+1}`` (direct forcing, Yu & Shao 2007):

1. fluid predictor with the previous multiplier spread as a body force,
   ``u* = P[u^n + dt(-AB2 N + S[lam^n]) + viscous]``;
2. solid sub-problem at the FE nodes, with ``u*_l = I[u*](X^n)`` and the elastic force
   density ``f_e = -F_int(X^n; lambda_a(t^{n+1})) / dV``: the configured
   :mod:`~fishjax.solid_update` gives ``V^{n+1}``, ``lam^{n+1}`` and ``X^{n+1}``
   (:class:`~fishjax.solid_update.Implicit` by default: linearised backward Euler, exact
   block-tridiagonal solve, stable at any dt);
3. fluid correction ``u^{n+1} = u* + dt S[lam^{n+1} - lam^n](X^n)``, spread with the same
   weights as the interpolation;
4. frame (:mod:`fishjax.frame`): ``Follow()`` moves the box with the centre-of-mass
   velocity low-passed over ``tau`` (``dU/dt = (u_com - U)/tau``), exact for any
   ``U(t)``; ``Fixed()`` keeps
   ``U = 0``.

Spreading and interpolation use the same kernel at the same points, so momentum and power
move between fluid and body exactly; at ``rho_r = 1`` (every case of the seed; the
inertia and gravity terms are then absent from the compiled step) the internal forces sum
to zero and the total momentum stays at its initial value to round-off.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import fluid
from .actuation import LAWS, Constant, Sinusoidal, check_amplitudes
from .mesh import FEMesh, coupling_subset
from .diagnostics import kinetic_energy, max_cfl
from .grid import _require
from .interface import check_rows, compliance, correct_multiplier
from .kernels import Bilinear, Kernel, check_kernel, interpolate, spread, stencil
from .material import Material, jacobians, strain_energy
from .params import cast_floats, check_positive, check_range
from .rigid import PointCloud, cloud_loads
from .runner import CFL, INVERTED, NONFINITE, SOLVE, first_failure
from .frame import FRAMES, Fixed, Follow
from .solid_update import Explicit, Implicit, ImplicitCG, Inertia


class SwimmerConfig(eqx.Module):
    """Static description of a coupled scene.

    - `flow`: the :class:`~fishjax.fluid.FlowConfig` (grid, viscosity, advection, fringe,
      body force).
    - `mesh`: the body's :class:`~fishjax.mesh.FEMesh` (the swimmer's
      :class:`~fishjax.beam.BeamMesh`, or e.g. a :class:`~fishjax.strip.StripMesh`).
    - `actuation`: the beam's active-strain law (:mod:`fishjax.actuation`: ``Sinusoidal(period,
      first)``, ``Constant()``), or ``None`` for a passive body (no
      active-strain term in the compiled step; the mesh need not be a beam).
    - `kernel`: a :class:`~fishjax.kernels.Kernel`: ``Bilinear()`` (default, [YS07]),
      ``Roma3()`` or ``Peskin4()``.
    - `neutral`: ``rho_r = 1`` (default): inertia and gravity terms are compiled out.
    - `frame`: a :mod:`fishjax.frame` module, ``Follow()`` (default; its time constant
      ``tau`` defaults to the actuation period) or ``Fixed()``.
    - `cfl_max`: the CFL number above which a rollout is flagged as failed.
    - `solid_update`: a :mod:`fishjax.solid_update` module: ``Implicit()`` (default, any
      ``rho_r``), ``ImplicitCG(iterations)`` (``rho_r = 1``, no held nodes) or ``Explicit()``.
      The implicit updates trade an interface loss (the body-side work exceeds the work
      done on the fluid: 12.9%, 9.7%, 7.1% at h_E = 1/32, 1/48, 1/64 in the power-balance case
      at dt omega_max = 8) for stability at any dt.
    - `obstacles`: rigid bodies held at rest in the same step, a
      :class:`~fishjax.rigid.PointCloud` (walls, a cylinder; several bodies by its labels),
      or ``None`` (default: absent from the compiled step). Their points exchange force
      with the fluid through the same kernel and direct forcing as the body's nodes
      (:func:`obstacle_loads` gives their force and torque). With `jump_correction` the
      face points of a cloud with ``rows`` (e.g. :func:`fishjax.rigid.disk_face_points`)
      are jump-corrected too.
    - `clamped`: indices of body nodes held where they start (a bar fixed to a wall), or
      ``None``. A held node's velocity is zero and its multiplier the one that holds the
      fluid there; its rows and columns of the implicit system are dropped.
    - `coupling_stride`: ``(along, within)``: the multiplier lives on every ``along``-th
      station and every ``within``-th node of a station
      (:func:`fishjax.mesh.coupling_subset`); the nodes between carry none and are held in
      elastic equilibrium with the coupled ones (no inertia of their own at ``rho_r = 1``).
      ``(2, 2)`` (default: about 1.6 h_E apart) removes the body modes finer than the
      kernel that the fluid cannot move but a multiplier at every node (``(1, 1)``) holds
      (docs/method.md 3.4). A stride other than ``(1, 1)`` needs ``Implicit()``, at
      ``rho_r >= 1``; ``Explicit()`` and ``ImplicitCG()`` take ``(1, 1)``.
    - `jump_correction`: hold each coupling point to the fluid's velocity corrected for the
      kink that its row's force puts into the flow (:mod:`fishjax.interface`), instead of
      the kernel's interpolation of it. ``True`` (default); ``False``: the kernel's
      interpolation, absent from the compiled step. Needs ``Bilinear()``, ``Implicit()``
      and a `coupling_stride` whose rows are at least a cell apart.

    The defaults of `kernel`, `solid_update`, `coupling_stride` and `jump_correction` are
    the swimmer's (:class:`fishjax.scene.SwimSetup`'s); a scene they do not fit (the
    explicit or CG update, Peskin-4, a mesh finer than the grid) names its own.
    """

    flow: fluid.FlowConfig
    mesh: FEMesh = eqx.field(static=True)
    actuation: Sinusoidal | Constant | None
    kernel: Kernel = eqx.field(static=True, default=Bilinear())
    neutral: bool = eqx.field(static=True, default=True)
    frame: Follow | Fixed = eqx.field(static=True, default=Follow())
    cfl_max: float = eqx.field(static=True, default=0.5)
    solid_update: Explicit | Implicit | ImplicitCG = eqx.field(static=True, default=Implicit())
    obstacles: PointCloud | None = eqx.field(static=True, default=None)
    clamped: tuple[int, ...] | None = eqx.field(static=True, default=None)
    coupling_stride: tuple[int, int] = eqx.field(static=True, default=(2, 2))
    jump_correction: bool = eqx.field(static=True, default=True)

    def __check_init__(self):
        st = self.coupling_stride
        _require(isinstance(st, tuple) and len(st) == 2
                 and all(isinstance(k, int) and k >= 1 for k in st), "coupling_stride",
                 "two integers >= 1 (stations, nodes within a station)", st)
        _require(st == (1, 1) or isinstance(self.solid_update, Implicit), "coupling_stride",
                 "(1, 1) unless solid_update is Implicit() (the nodes between the coupled "
                 "ones need its solve)", st)
        if st != (1, 1):
            self.coupling_points()           # a stride that cannot cut the mesh fails here
        if self.jump_correction:
            _require(isinstance(self.kernel, Bilinear), "kernel", "Bilinear() with "
                     "jump_correction (the correction is the bilinear stencil's)", self.kernel)
            _require(st != (1, 1), "coupling_stride", "a subset other than (1, 1) with "
                     "jump_correction (rows 0.8 cells apart overlap their stencils)", st)
            check_rows(self.mesh, st, self.flow.grid)
        _require(self.obstacles is None or isinstance(self.obstacles, PointCloud), "obstacles",
                 "a fishjax.rigid.PointCloud or None", self.obstacles)
        if self.clamped is not None:
            c = np.asarray(self.clamped)
            _require(c.ndim == 1 and c.size > 0 and np.issubdtype(c.dtype, np.integer)
                     and c.min() >= 0 and c.max() < self.mesh.n_nodes, "clamped",
                     f"a tuple of node indices in [0, {self.mesh.n_nodes})", self.clamped)
            _require(not isinstance(self.solid_update, ImplicitCG), "solid_update",
                     "Implicit() or Explicit() for a body with clamped nodes", self.solid_update)
        _require(isinstance(self.solid_update, (Explicit, Implicit, ImplicitCG)), "solid_update",
                 "Explicit(), Implicit() or ImplicitCG(...) (fishjax.solid_update)",
                 self.solid_update)
        _require(not self.solid_update.neutral_only or self.neutral, "solid_update",
                 "Explicit() or Implicit() when rho_r != 1", self.solid_update)
        check_kernel(self.kernel)
        _require(isinstance(self.frame, FRAMES), "frame", "Follow(tau) or Fixed() (fishjax.frame)",
                 self.frame)
        _require(self.actuation is None or isinstance(self.actuation, LAWS), "actuation",
                 "Sinusoidal(period, first), Constant() (fishjax.actuation) or None", self.actuation)
        _require(not (isinstance(self.frame, Follow) and self.frame.tau is None
                      and self.period is None), "frame",
                 "Follow(tau=...) with a time constant, or Fixed(), for a body whose actuation "
                 "has no period", self.frame)

    def coupling_points(self):
        """``(index, area)``: the nodes that carry the multiplier and their areas (numpy),
        ``index = None`` when every node does (:func:`fishjax.mesh.coupling_subset`)."""
        if self.coupling_stride == (1, 1):
            return None, self.mesh.area
        return _subset(self.mesh, self.coupling_stride)

    @property
    def period(self) -> float | None:
        """The actuation period (``None`` for a passive or constant body)."""
        return getattr(self.actuation, "period", None)

    def free_mask(self, dtype):
        """(Nn, 1): 0 at the clamped nodes, 1 elsewhere (``None`` when none is clamped)."""
        if self.clamped is None:
            return None
        free = np.ones((self.mesh.n_nodes, 1))
        free[list(self.clamped)] = 0.0
        return jnp.asarray(free, dtype)


class SwimParams(eqx.Module):
    """Traced parameters of a coupled scene (vmappable, differentiable).

    - `re`: Reynolds number ``f_c L^2 / nu`` (> 0); `dt` (> 0).
    - `material`: G, K0. `alpha_l`, `alpha_r`: contraction amplitudes in [0, 1) (``None``
      for a passive body).
    - `rho_r`, `froude`, `gravity`: density ratio (> 0), Froude number (>= 0) and the unit
      gravity direction (2,); used only when the config is not neutral.
    - `force`: the flow's body force density (2, nx, ny), when the flow config has
      ``body_force=True``.
    """

    re: jax.Array
    dt: jax.Array
    material: Material
    alpha_l: jax.Array | None = None
    alpha_r: jax.Array | None = None
    rho_r: jax.Array | None = None
    froude: jax.Array | None = None
    gravity: jax.Array | None = None
    force: jax.Array | None = None

    def __check_init__(self):
        check_positive("re", self.re)
        check_positive("dt", self.dt)
        if self.alpha_l is not None or self.alpha_r is not None:
            check_amplitudes(self.alpha_l, self.alpha_r)
        if self.rho_r is not None:
            check_positive("rho_r", self.rho_r)
        if self.froude is not None:
            check_range("froude", self.froude, lo=0, allowed=">= 0")

    def flow_params(self) -> fluid.FlowParams:
        return fluid.FlowParams(re=self.re, dt=self.dt, force=self.force)


class Accumulators(eqx.Module):
    """Running time integrals: ``work = int P dt`` (P = sum lam . V dV, the power of the
    multiplier at the body's velocity), ``work_pos`` (its positive part), ``work_fluid =
    int P_f dt`` (``P_f = sum lam^{n+1} . I[(u^n + u^{n+1})/2] dV``, the power the fluid
    receives, which equals P when the body moves with the fluid; with obstacles it includes
    their multipliers' power), ``strain = int E dt``, and ``residual``, the largest relative residual of the solid update's linear solve so
    far (0 for the explicit update)."""

    work: jax.Array
    work_pos: jax.Array
    work_fluid: jax.Array
    strain: jax.Array
    residual: jax.Array


class SwimState(eqx.Module):
    """State of the coupled step: `flow` (:class:`~fishjax.fluid.FlowState`), body node
    positions `x` and velocities `v` (Nn, 2, absolute frame), multiplier `lam` (Nc, 2,
    force per unit area at the coupling points: every node, Nc = Nn, unless
    ``config.coupling_stride`` keeps fewer), the :class:`Accumulators` `acc`, and the
    obstacles' multiplier `lam_obstacles` (No, 2; ``None`` without obstacles)."""

    flow: fluid.FlowState
    x: jax.Array
    v: jax.Array
    lam: jax.Array
    acc: Accumulators
    lam_obstacles: jax.Array | None = None

    @property
    def n(self):
        return self.flow.n


@functools.lru_cache(maxsize=16)
def _subset(mesh: FEMesh, stride: tuple[int, int]):
    """:func:`fishjax.mesh.coupling_subset`, built once per mesh and stride."""
    return coupling_subset(mesh, stride)


def place_body(mesh: FEMesh, head=(0.0, 0.0), heading: float = 0.0):
    """Reference node positions with the head at ``head``, rotated to ``heading`` (rad)."""
    c, s = np.cos(heading), np.sin(heading)
    return mesh.X @ np.array([[c, s], [-s, c]]) + np.asarray(head)


def init_swim_state(config: SwimmerConfig, params: SwimParams, x0=None, u0=None,
                    dtype="float64") -> SwimState:
    """Fluid at rest (or ``u0``), body in its reference shape at ``x0`` (default: head at
    the box centre plus L/2, so the body is centred), multipliers zero."""
    grid = config.flow.grid
    index, _ = config.coupling_points()
    if index is not None and not config.neutral and params.rho_r is not None:
        check_range("rho_r", params.rho_r, lo=1.0,
                    allowed=">= 1 with a coupling_stride other than (1, 1) (the uncoupled "
                            "nodes' excess mass rho_r - 1 must not be negative)")
    if x0 is None:
        _require(hasattr(config.mesh, "geometry"), "x0", "the node positions (Nn, 2) of a body "
                 "that is not a beam", None)
        L = config.mesh.geometry.length
        x0 = place_body(config.mesh, head=(0.5 * grid.lx + 0.5 * L, 0.5 * grid.ly))
    x0 = jnp.asarray(x0, dtype)
    u0 = jnp.zeros((2,) + grid.shape, dtype) if u0 is None else jnp.asarray(u0, dtype)
    fs = fluid.init_flow_state(config.flow, u0, params.flow_params())
    zero = jnp.zeros((), dtype)
    obstacles = config.obstacles
    lam = jnp.zeros_like(x0) if index is None else jnp.zeros((len(index), 2), dtype)
    return SwimState(flow=fs, x=x0, v=jnp.zeros_like(x0), lam=lam,
                     acc=Accumulators(work=zero, work_pos=zero, work_fluid=zero, strain=zero,
                                      residual=zero),
                     lam_obstacles=None if obstacles is None
                     else jnp.zeros(obstacles.points.shape, dtype))


def active_field(config: SwimmerConfig, t, alpha_l, alpha_r):
    """``lambda_a`` at the isochoric quadrature points at time ``t`` (``None`` for a
    passive body)."""
    if config.actuation is None:
        return None
    q = config.mesh.iso
    return config.actuation(config.mesh.geometry, q.s, q.Y, t, alpha_l, alpha_r)


def _cast(stretch, dtype):
    return None if stretch is None else stretch.astype(dtype)


class SwimStep(eqx.Module):
    """The pure coupled step of a :class:`SwimmerConfig`, ``step(state, params) -> state``
    (made by :func:`make_swim_step`).

    ``step.prepare(state, params)`` gives what the solid update can reuse over several
    steps (the factorised implicit system of :class:`~fishjax.solid_update.Implicit`,
    ``None`` for the other updates), and ``step(state, params, prepared)`` uses it instead
    of making its own; ``step.refresh`` says for how many steps it may serve (``None``: no
    reuse). :func:`fishjax.runner.rollout` does this by itself; a step called without
    ``prepared`` factorises the current tangent, so a loop of your own is always exact.
    """

    config: SwimmerConfig
    #: The names of :meth:`stages`' fields, in the order the step makes them.
    STAGES = ("force", "u_star", "u_at_points", "v", "lam", "x", "residual", "force_change",
              "u_new", "state")

    @property
    def refresh(self) -> int | None:
        return self.config.solid_update.refresh

    def _frozen(self, state: SwimState, p: SwimParams):
        """The step's dtype-cast parameters, time step, nodal areas, active stretch at
        ``t^{n+1}`` and inertia terms."""
        config, dtype = self.config, state.x.dtype
        p = cast_floats(p, dtype)
        t1 = (state.flow.n + 1) * p.dt
        stretch = _cast(active_field(config, t1, p.alpha_l, p.alpha_r), dtype)
        inertia = None if config.neutral else Inertia(p.rho_r, p.froude, p.gravity)
        return p, jnp.asarray(config.mesh.area, dtype), stretch, inertia

    def prepare(self, state: SwimState, p: SwimParams):
        """The solid update's factorisation at this state (``None`` if it has none)."""
        config = self.config
        update = config.solid_update
        if update.refresh is None:
            return None
        p, dv, stretch, inertia = self._frozen(state, p)
        held = self._solid_extras(state, p)
        return update.factorise(config.mesh, p.material, stretch, state.x, p.dt, dv, inertia,
                                **held)

    def _solid_extras(self, state: SwimState, p: SwimParams, factorising: bool = True) -> dict:
        """The solid update's optional inputs: the held nodes' mask, the coupling subset
        and, when it `factorises`, the points' compliance of the jump-corrected constraint
        (each only when the scene has it)."""
        config, extras, dtype = self.config, {}, state.x.dtype
        if config.clamped is not None:
            extras["free"] = config.free_mask(dtype)
        index, area = config.coupling_points()
        if index is not None:
            extras["coupled"] = (index, jnp.asarray(area, dtype))
        if config.jump_correction and factorising:
            free = extras.get("free")
            extras["compliance"] = compliance(
                config.mesh, config.coupling_stride, config.flow.grid, state.x[index],
                state.flow.x0, p.re, extras["coupled"][1], None if free is None else free[index])
        return extras

    def __call__(self, state: SwimState, p: SwimParams, prepared=None) -> SwimState:
        return self.stages(state, p, prepared)["state"]

    def stages(self, state: SwimState, p: SwimParams, prepared=None) -> dict:
        """The step's fields stage by stage, keyed by :attr:`STAGES`, the order it makes
        them in (to find which stage of a failing step first goes non-finite): ``force``
        (2, nx, ny), the previous multiplier spread; ``u_star``, the predicted velocity;
        ``u_at_points`` (Np, 2), it interpolated; the solid update's ``v``, ``lam``, ``x``
        and ``residual``; ``force_change``, the multiplier's change spread; ``u_new``; and
        ``state``, the new :class:`SwimState` (what the step returns)."""
        config = self.config
        flow, mesh, update, grid = config.flow, config.mesh, config.solid_update, config.flow.grid
        obstacles = config.obstacles
        p, dv, stretch, inertia = self._frozen(state, p)
        fs, dt = state.flow, p.dt
        # the transfer points: the body's coupling points, then the obstacles' (if any)
        index, area = config.coupling_points()
        points = state.x if index is None else state.x[index]
        areas, lam_old = jnp.asarray(area, dv.dtype), state.lam
        n_body = points.shape[0]
        v_body = lambda v: v if index is None else v[index]
        if obstacles is not None:
            points = jnp.concatenate([points, jnp.asarray(obstacles.points, points.dtype)])
            areas = jnp.concatenate([areas, jnp.asarray(obstacles.weights, areas.dtype)])
            lam_old = jnp.concatenate([lam_old, state.lam_obstacles])
        weights = stencil(config.kernel, grid, points, fs.x0)
        # 1. fluid predictor with the previous multiplier as a body force
        force = spread(weights, grid, lam_old, areas)
        u_star, g = fluid.predict(flow, fs, p.flow_params(), force)
        us = interpolate(weights, u_star)
        # 2. solid sub-problem at the nodes (the obstacles: held at rest by direct forcing)
        reuse = {} if update.refresh is None else {"factorised": prepared}
        reuse.update(self._solid_extras(state, p, factorising=update.refresh is None
                                        or prepared is None))
        v, lam, x, residual = update(mesh, p.material, stretch, state.x, state.v, state.lam,
                                     us[:n_body], dt, dv, inertia, **reuse)
        lam_new, lam_obstacles = lam, None
        if obstacles is not None:
            lam_obstacles = state.lam_obstacles - us[n_body:] / dt
            if config.jump_correction and obstacles.rows is not None:
                lam_obstacles = correct_multiplier(obstacles.rows, grid, points[n_body:], fs.x0,
                                                   p.re, areas[n_body:], dt, lam_obstacles)
            lam_new = jnp.concatenate([lam, lam_obstacles])
        # 3. fluid correction with the same weights
        force_change = spread(weights, grid, lam_new - lam_old, areas)
        u_new = u_star + dt * force_change
        # 4. frame
        frame_u = config.frame(fs.frame_u, v, dv, dt, config.period)
        power = jnp.sum(areas[:n_body, None] * lam * v_body(v))
        power_fluid = power_on_fluid(weights, grid, areas, lam_new, (force, force_change),
                                     fs.u, u_new)
        energy = strain_energy(mesh, x, p.material, stretch)
        acc = state.acc
        acc = Accumulators(work=acc.work + dt * power,
                           work_pos=acc.work_pos + dt * jnp.maximum(power, 0.0),
                           work_fluid=acc.work_fluid + dt * power_fluid,
                           strain=acc.strain + dt * energy,
                           residual=jnp.maximum(acc.residual, residual))
        new = SwimState(flow=fluid.advance(fs, u_new, g, dt, frame_u), x=x, v=v, lam=lam,
                        acc=acc, lam_obstacles=lam_obstacles)
        return dict(zip(self.STAGES, (force, u_star, us, v, lam, x, residual, force_change,
                                      u_new, new)))


#: The power on the fluid is summed at the points while their windows cover at most this
#: fraction of the grid's nodes (``Nl W^2 <= POWER_AT_POINTS_MAX nx ny``), else on the grid.
#: The step's time with the sum at the points over that on the grid (one core, float32;
#: benchmarks/coupled_step.py power): the default swimmer 0.90-0.93 (bilinear and Peskin-4,
#: h_E = 1/128 and 1/192, windows 1-5% of the nodes), the h = 0.05 body 0.96 with the
#: bilinear kernel (9%, 1/64) and 1.01-1.04 with Peskin-4 (31-35%, 1/64 and 1/128).
POWER_AT_POINTS_MAX = 1 / 8


def power_on_fluid(weights, grid, areas, lam, spread_fields, u_old, u_new):
    """The power the fluid receives over a step, ``P_f = sum_l lam_l^{n+1} .
    I[(u^n + u^{n+1})/2]_l dV_l``: `lam` (Nl, 2) at the points of `weights` with areas
    (Nl,); `spread_fields` the step's two spread fields, whose sum is ``S[lam^{n+1}]``
    (2, nx, ny); `u_old`, `u_new` (2, nx, ny). Spreading is interpolation's adjoint, so
    the same sum is ``hx hy sum_ij S[lam^{n+1}]_ij . (u^n + u^{n+1})_ij / 2`` on the grid;
    the cheaper of the two is taken (:data:`POWER_AT_POINTS_MAX`), the other is absent from
    the compiled step."""
    if weights.flat.size <= POWER_AT_POINTS_MAX * grid.nx * grid.ny:
        u_sum = interpolate(weights, u_old) + interpolate(weights, u_new)
        return 0.5 * jnp.sum(areas[:, None] * lam * u_sum)
    return 0.5 * grid.cell_area * jnp.sum(sum(spread_fields) * (u_old + u_new))


def obstacle_loads(config: SwimmerConfig, state: SwimState):
    """Force (B, 2) and torque (B,) of the fluid on each obstacle
    (:func:`fishjax.rigid.cloud_loads`)."""
    cloud = config.obstacles
    return cloud_loads(cloud, jnp.asarray(cloud.points, state.x.dtype), state.lam_obstacles)


def body_multiplier_force(config: SwimmerConfig, state: SwimState):
    """(2,) ``sum lam dV`` over the body's coupling points: the force the multiplier applies
    to the fluid (the fluid's force on the body, ``-`` this, plus the rate of change of the
    fictitious fluid's momentum inside it)."""
    _, area = config.coupling_points()
    return jnp.sum(state.lam * jnp.asarray(area, state.lam.dtype)[:, None], 0)


def make_swim_step(config: SwimmerConfig) -> SwimStep:
    """The pure coupled step ``step(state, params) -> state`` of `config` (a
    :class:`SwimStep`)."""
    return SwimStep(config)


def swim_check(config: SwimmerConfig):
    """Rollout health check: non-finite values, an inverted element, the CFL number
    ``|u - U| dt / h`` above ``config.cfl_max``, or a solid solve whose relative residual
    exceeded its update's ``tolerance``."""
    mesh, grid = config.mesh, config.flow.grid
    tol = getattr(config.solid_update, "tolerance", None)

    def check(state: SwimState, p: SwimParams):
        finite = jnp.all(jnp.isfinite(state.x)) & jnp.all(jnp.isfinite(state.flow.u))
        safe_x = jnp.where(finite, state.x, jnp.asarray(mesh.X, state.x.dtype))
        jmin = jnp.min(jacobians(mesh, safe_x))
        cfl = max_cfl(state.flow.u, state.flow.frame_u, p.dt, grid)
        codes = [jnp.where(finite, 0, NONFINITE), jnp.where(jmin <= 0, INVERTED, 0),
                 jnp.where(cfl > config.cfl_max, CFL, 0)]
        if tol is not None:
            codes.append(jnp.where(state.acc.residual > tol, SOLVE, 0))
        return first_failure(codes)

    return check


def observe(config: SwimmerConfig):
    """Diagnostics recorded after each rollout chunk (``head`` and ``tail``, the mean
    positions of the end faces, only for a beam)."""
    mesh, grid = config.mesh, config.flow.grid
    beam = hasattr(mesh, "head_face")

    def obs(state: SwimState, p: SwimParams):
        dtype = state.x.dtype
        dv = jnp.asarray(mesh.area, dtype)
        m = jnp.sum(dv)
        t = state.flow.n * p.dt
        stretch = _cast(active_field(config, t, p.alpha_l, p.alpha_r), dtype)
        ends = ({"head": jnp.mean(state.x[mesh.head_face], 0),
                 "tail": jnp.mean(state.x[mesh.tail_face], 0)} if beam else {})
        index, area = config.coupling_points()
        v_c = state.v if index is None else state.v[index]
        return {"t": t,
                "com": jnp.sum(dv[:, None] * state.x, 0) / m,
                "u_com": jnp.sum(dv[:, None] * state.v, 0) / m, **ends,
                "strain_energy": strain_energy(mesh, state.x, p.material, stretch),
                "power": jnp.sum(jnp.asarray(area, dtype)[:, None] * state.lam * v_c),
                "work": state.acc.work, "work_pos": state.acc.work_pos,
                "work_fluid": state.acc.work_fluid,
                "strain_integral": state.acc.strain, "solve_residual": state.acc.residual,
                "fluid_momentum": jnp.sum(state.flow.u, axis=(1, 2)) * grid.cell_area,
                "kinetic_energy": kinetic_energy(state.flow.u, grid),
                "j_min": jnp.min(jacobians(mesh, state.x)),
                "cfl": max_cfl(state.flow.u, state.flow.frame_u, p.dt, grid),
                "frame_x0": state.flow.x0, "frame_u": state.flow.frame_u}

    return obs
