"""The coupled FD/active-strain step: invariants, transfer kernels, transforms, failures."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fishjax import coupling
from fishjax.beam import BeamGeometry, make_beam_mesh
from fishjax.coupling import (SwimParams, init_swim_state, make_swim_step, observe,
                              power_on_fluid, swim_check)
from fishjax.grid import Grid
from fishjax.frame import Fixed, Follow
from fishjax.kernels import KERNELS, interpolate, spread, stencil
from fishjax.material import Material, jacobians
from fishjax.runner import CFL, INVERTED, NONFINITE, OK, rollout
from fishjax.solid_update import Implicit, ImplicitCG, from_name
from fishjax.validation import run_case
from fishjax.validation.coupled_cases import _params, small_scene
from fishjax.validation.flow_cases import random_solenoidal


@pytest.mark.parametrize("kind", ["bilinear", "roma3", "peskin4"])
def test_kernels_are_adjoint_and_conserve_momentum(kind):
    grid = Grid(32, 24, 2.0, 1.5)
    rng = np.random.default_rng(0)
    pts = jnp.asarray(rng.uniform([-1, -1], [3, 2.5], (50, 2)))    # some wrap around the box
    lam = jnp.asarray(rng.standard_normal((50, 2)))
    dv = jnp.asarray(rng.uniform(0.5, 1.5, 50) * 1e-3)
    u = random_solenoidal(grid, seed=2)
    st = stencil(KERNELS[kind](), grid, pts, jnp.asarray([0.1, -0.2]))
    f = spread(st, grid, lam, dv)
    lhs = jnp.sum(f * u) * grid.cell_area
    rhs = jnp.sum(lam * interpolate(st, u) * dv[:, None])
    assert abs(float(lhs - rhs)) < 1e-13 * float(jnp.sum(jnp.abs(lam * dv[:, None])))
    np.testing.assert_allclose(jnp.sum(f, axis=(1, 2)) * grid.cell_area,
                               jnp.sum(lam * dv[:, None], 0), rtol=1e-13)
    # interpolation reproduces constants and linear fields exactly (away from the wrap)
    X, Y = grid.nodes()
    lin = jnp.asarray(np.stack([1.0 + 0 * X, 0.3 + 0 * X]))
    np.testing.assert_allclose(interpolate(st, lin), np.tile([1.0, 0.3], (50, 1)), atol=1e-13)


def test_kernel_moments():
    """Over 200 positions in a cell: every kernel sums to one; the bilinear and Roma
    kernels have zero first moment (linear fields are interpolated exactly), the Peskin-4
    cosine kernel does not (up to 0.021 cells); Roma's sum of squares is 1/2 everywhere."""
    xi = np.linspace(0, 1, 200, endpoint=False)
    r = xi[:, None] - np.arange(-3, 5)[None]
    phi = {k: np.asarray(KERNELS[k]().phi(jnp.asarray(r))) for k in ("bilinear", "roma3", "peskin4")}
    for k, p in phi.items():
        np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-14)
    for k in ("bilinear", "roma3"):
        assert np.abs((phi[k] * r).sum(1)).max() < 1e-14
    assert 0.020 < np.abs((phi["peskin4"] * r).sum(1)).max() < 0.022
    np.testing.assert_allclose((phi["roma3"] ** 2).sum(1), 0.5, atol=1e-14)


@pytest.mark.parametrize("kind", ["bilinear", "roma3", "peskin4"])
def test_transfers_match_the_kernel_sum(kind):
    """Interpolation and spreading against the kernel sums written out with numpy over
    every node, periodic images included (points across the box edges): the bilinear
    kernel's node-by-node spreading and the wider kernels' windowed one."""
    kernel = KERNELS[kind]()
    grid = Grid(12, 10, 1.2, 1.0)
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform([-0.1, -0.1], [1.3, 1.1], (6, 2)), [[0.01, 0.99], [1.19, 0.0]]])
    x0 = np.array([0.05, -0.03])
    u = rng.standard_normal((2,) + grid.shape)
    lam, dv = rng.standard_normal((len(pts), 2)), rng.uniform(0.5, 1.5, len(pts)) * 1e-2
    X, Y = grid.nodes()
    w = np.zeros((len(pts),) + grid.shape)
    for l, (px, py) in enumerate(pts):
        for sx in (-grid.lx, 0, grid.lx):
            for sy in (-grid.ly, 0, grid.ly):
                rx = (px - x0[0] - X - sx) / grid.hx
                ry = (py - x0[1] - Y - sy) / grid.hy
                w[l] += np.asarray(kernel.phi(jnp.asarray(rx)) * kernel.phi(jnp.asarray(ry)))
    st = stencil(kernel, grid, jnp.asarray(pts), jnp.asarray(x0))
    np.testing.assert_allclose(interpolate(st, jnp.asarray(u)), np.einsum("lij,cij->lc", w, u),
                               atol=1e-13)
    ref = np.einsum("lij,lc,l->cij", w, lam, dv) / grid.cell_area
    np.testing.assert_allclose(spread(st, grid, jnp.asarray(lam), jnp.asarray(dv)), ref, atol=1e-13)


@pytest.mark.parametrize("kind", ["bilinear", "peskin4"])
def test_power_on_the_fluid_at_the_points_is_the_grid_sum(kind, monkeypatch):
    """Both sums of :func:`fishjax.coupling.power_on_fluid` (the step compiles one of them)
    against the numpy sum over the grid of ``S[lam] . (u^n + u^{n+1}) / 2 hx hy``."""
    grid = Grid(16, 12, 1.6, 1.2)
    rng = np.random.default_rng(5)
    pts = rng.uniform([-0.1, -0.1], [1.7, 1.3], (9, 2))
    lam_old, lam = rng.standard_normal((2, len(pts), 2))
    dv = rng.uniform(0.5, 1.5, len(pts)) * 1e-2
    u_old, u_new = rng.standard_normal((2, 2) + grid.shape)
    st = stencil(KERNELS[kind](), grid, jnp.asarray(pts), jnp.zeros(2))
    fields = (spread(st, grid, jnp.asarray(lam_old), jnp.asarray(dv)),
              spread(st, grid, jnp.asarray(lam - lam_old), jnp.asarray(dv)))
    ref = 0.5 * grid.cell_area * np.sum(np.asarray(sum(fields)) * (u_old + u_new))
    for limit, where in ((float("inf"), "points"), (0.0, "grid")):
        monkeypatch.setattr(coupling, "POWER_AT_POINTS_MAX", limit)
        p = power_on_fluid(st, grid, jnp.asarray(dv), jnp.asarray(lam), fields,
                           jnp.asarray(u_old), jnp.asarray(u_new))
        assert abs(float(p) - ref) < 1e-12 * abs(ref), (where, float(p), ref)


def test_swimmer_momentum_is_conserved():
    r = run_case("swim-momentum")
    assert r["passed"] and r["metrics"]["status"] == "ok", r["metrics"]
    assert r["metrics"]["momentum_drift"] < 1e-13


@pytest.mark.slow
def test_power_balance_converges_with_dt():
    fine = run_case("power-balance")
    coarse = run_case("power-balance", dt=2e-5)
    assert fine["passed"], fine["metrics"]
    assert fine["metrics"]["fluid_mismatch"] < 1e-4          # measured 1.4e-5
    assert 0 < fine["metrics"]["interface_loss"] < 0.005
    # the body-side loss is the splitting error of the step: it falls faster than dt
    assert coarse["metrics"]["interface_loss"] > 2 * fine["metrics"]["interface_loss"]


@pytest.mark.slow
def test_implicit_power_balance_and_its_interface_loss_falls_with_h():
    """Implicit update at its default dt omega_max = 8: the fluid still receives exactly
    the multiplier's work; the body-side surplus (12.9%, 9.7%, 7.1% at h_E = 1/32, 1/48,
    1/64) falls at first order once the grid resolves the body: fitted orders 0.71 from
    1/32 to 1/48 and 1.09 from 1/48 to 1/64."""
    from fishjax.material import Material
    from fishjax.solid import max_frequency

    loss = {}
    for n in (32, 48, 64):
        omega = max_frequency(small_scene(n_per=n).mesh, Material(G=1e3, K0=1e4))
        r = run_case("power-balance", n_per=n, dt=8 / omega, solid_update="implicit",
                     cg_iterations=24)
        assert r["passed"] and r["metrics"]["fluid_mismatch"] < 0.005, r["metrics"]
        loss[n] = r["metrics"]["interface_loss"]
    order = lambda a, b: np.log(loss[a] / loss[b]) / np.log(b / a)
    assert loss[64] > 0.05 and order(32, 48) > 0.5 and 0.8 < order(48, 64) < 1.3, loss


@pytest.mark.slow
@pytest.mark.parametrize("update,dt", [("explicit", 2e-5), ("implicit", 2e-4)])
def test_relaxation_energy_decreases(update, dt):
    r = run_case("relaxation", dt=dt, solid_update=update)
    assert r["passed"], r["metrics"]
    assert r["metrics"]["elastic_left"] < 0.5


def test_neutral_step_has_no_inertia_or_gravity_terms():
    cfg = small_scene(n_per=16)
    heavy = dataclasses.replace(cfg, neutral=False)
    p = _params()
    ph = SwimParams(re=p.re, dt=p.dt, material=p.material, alpha_l=p.alpha_l, alpha_r=p.alpha_r,
                    rho_r=jnp.asarray(1.0), froude=jnp.asarray(0.0), gravity=jnp.asarray([0.0, -1.0]))
    s = init_swim_state(cfg, p)
    j_neutral = jax.make_jaxpr(make_swim_step(cfg))(s, p)
    j_heavy = jax.make_jaxpr(make_swim_step(heavy))(s, ph)
    assert len(j_neutral.jaxpr.invars) + 3 == len(j_heavy.jaxpr.invars)
    assert len(j_neutral.jaxpr.eqns) < len(j_heavy.jaxpr.eqns)
    # at rho_r = 1 the general formula reduces to the neutral one
    a = jax.jit(lambda s: jax.lax.fori_loop(0, 30, lambda i, s: make_swim_step(cfg)(s, p), s))(s)
    b = jax.jit(lambda s: jax.lax.fori_loop(0, 30, lambda i, s: make_swim_step(heavy)(s, ph), s))(s)
    np.testing.assert_allclose(a.x, b.x, atol=1e-12)
    np.testing.assert_allclose(a.flow.u, b.flow.u, atol=1e-10)


def _short(cfg, p, n=200):
    step = make_swim_step(cfg)
    return jax.jit(lambda s: jax.lax.fori_loop(0, n, lambda i, s: step(s, p), s))(
        init_swim_state(cfg, p))


def test_vmap_over_actuation_and_material():
    cfg = small_scene(n_per=16)
    alphas = jnp.asarray([0.05, 0.15])

    def run(a):
        p = _params()
        p = SwimParams(re=p.re, dt=p.dt, material=Material(G=jnp.asarray(1e3), K0=jnp.asarray(1e4)),
                       alpha_l=a, alpha_r=a)
        return _short(cfg, p).x

    batched = jax.jit(jax.vmap(run))(alphas)
    for i in range(2):
        np.testing.assert_allclose(batched[i], jax.jit(run)(alphas[i]), atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("update,dt,n,stride", [("explicit", 2e-5, 300, (1, 1)),
                                               ("implicit", 6e-4, 100, (1, 1)),
                                               ("implicit", 6e-4, 100, (2, 2))])
def test_grad_of_swimming_speed_matches_finite_differences(update, dt, n, stride):
    """d(mean CoM x-velocity over a short rollout)/d(alpha), reverse mode vs central FD
    (the implicit update at its default dt omega_max = 8, through the block solve; also with
    the multiplier on every other station and node)."""
    cfg = dataclasses.replace(small_scene(n_per=16, period=0.02, solid_update=update,
                                          cg_iterations=24), coupling_stride=stride)
    mesh = cfg.mesh
    dv = jnp.asarray(mesh.area)

    @jax.jit
    def speed(alpha):
        p = _params(alpha=(0.15, 0.15), dt=dt)
        p = SwimParams(re=p.re, dt=p.dt, material=p.material, alpha_l=alpha, alpha_r=alpha)
        step = make_swim_step(cfg)

        def body(s, _):
            s = step(s, p)
            return s, jnp.sum(dv * s.v[:, 0]) / jnp.sum(dv)

        _, u = jax.lax.scan(body, init_swim_state(cfg, p), None, length=n)
        return jnp.mean(u)

    g = jax.jit(jax.grad(speed))(0.15)
    eps = 1e-4
    fd = (speed(0.15 + eps) - speed(0.15 - eps)) / (2 * eps)
    assert abs(float(fd)) > 1e-6
    assert abs(float(g) - float(fd)) < 1e-4 * abs(float(fd)), (g, fd)


def test_divergence_is_flagged_and_state_stays_finite():
    cfg = small_scene(n_per=16)
    ok, bad = _params(dt=2e-5), _params(dt=6e-4)
    run = lambda p: jax.jit(lambda s: rollout(make_swim_step(cfg), s, p, 10, 50, observe(cfg),
                                              swim_check(cfg)))(init_swim_state(cfg, p))
    _, st_ok, _ = run(ok)
    final, st, obs = run(bad)
    assert int(st_ok.code) == OK
    assert int(st.code) in (NONFINITE, INVERTED, CFL) and int(st.step) > 0
    assert all(np.all(np.isfinite(np.asarray(v))) for v in jax.tree.leaves(final))
    assert np.all(np.isfinite(np.asarray(obs["com"])))


def test_float32_swimmer_runs():
    cfg = small_scene(n_per=16)
    p = _params()
    s = init_swim_state(cfg, p, dtype="float32")
    out = jax.jit(lambda s: jax.lax.fori_loop(0, 100, lambda i, s: make_swim_step(cfg)(s, p), s))(s)
    assert out.x.dtype == jnp.float32 and out.flow.u.dtype == jnp.float32
    ref = _short(cfg, p, 100)
    assert float(jnp.max(jnp.abs(out.x - ref.x))) < 1e-5


@pytest.mark.parametrize("update", [Implicit(), ImplicitCG(40)])
def test_implicit_solid_update_conserves_momentum(update):
    cfg = small_scene(n_per=16)
    imp = dataclasses.replace(cfg, solid_update=update)
    p = _params(dt=2e-4)                     # 10x the explicit limit of this mesh
    step = make_swim_step(imp)
    s = jax.jit(lambda s: jax.lax.fori_loop(0, 300, lambda i, s: step(s, p), s))(init_swim_state(imp, p))
    mom = jnp.sum(s.flow.u, axis=(1, 2)) * imp.flow.grid.cell_area
    assert float(jnp.max(jnp.abs(mom))) < 1e-12 * float(jnp.sum(jnp.abs(s.flow.u)) * imp.flow.grid.cell_area)
    assert float(jnp.min(jacobians(imp.mesh, s.x))) > 0.9
    assert 0 < float(s.acc.residual) < 1e-9          # float64: the solve's relative residual


@pytest.mark.parametrize("update", ["implicit", "explicit"])
def test_obstacles_and_clamped_nodes_in_the_coupled_step(update):
    """A flapping beam clamped at its tail beside a rigid disk, in one coupled step: the
    clamped nodes stay where they started, the fluid's momentum is the impulse of every
    multiplier (body and obstacle) to round-off, the obstacle holds the fluid at its points
    to a few percent of the flow speed, and the two solid updates agree at a small dt."""
    from fishjax.coupling import obstacle_loads
    from fishjax.rigid import PointCloud, disk_points

    base = small_scene(n_per=16, solid_update=update)
    disk = disk_points(0.15, base.flow.grid.hx, centre=(0.5, 0.5))
    clamped = tuple(int(i) for i in base.mesh.tail_face)
    cfg = dataclasses.replace(base, frame=Fixed(), obstacles=PointCloud(*disk), clamped=clamped)
    p = _params(dt=2e-5)
    step = make_swim_step(cfg)
    grid = cfg.flow.grid
    dv = jnp.asarray(cfg.mesh.area)

    def body(i, carry):
        s, impulse = carry
        s = step(s, p)
        return s, impulse + p.dt * (jnp.sum(s.lam * dv[:, None], 0)
                                    - obstacle_loads(cfg, s)[0][0])

    s0 = init_swim_state(cfg, p)
    s, impulse = jax.jit(lambda s: jax.lax.fori_loop(0, 2000, body, (s, jnp.zeros(2))))(s0)
    np.testing.assert_array_equal(np.asarray(s.x[np.array(clamped)]), np.asarray(s0.x[np.array(clamped)]))
    assert float(jnp.max(jnp.abs(s.v[np.array(clamped)]))) == 0.0
    mom = jnp.sum(s.flow.u, axis=(1, 2)) * grid.cell_area
    scale = float(jnp.sum(jnp.abs(s.flow.u)) * grid.cell_area)
    assert float(jnp.max(jnp.abs(mom - impulse))) < 1e-12 * scale
    assert float(jnp.max(jnp.abs(impulse))) > 1e-6 * scale           # the clamp did push
    u_obs = interpolate(stencil(cfg.kernel, grid, jnp.asarray(disk[0]), s.flow.x0), s.flow.u)
    assert float(jnp.max(jnp.abs(u_obs))) < 0.05 * float(jnp.max(jnp.abs(s.flow.u)))
    tip = lambda s: cfg.mesh.midline(s.x)[0]
    other = dataclasses.replace(cfg, solid_update=Implicit() if update == "explicit" else
                                from_name("explicit"))
    s2 = jax.jit(lambda s: jax.lax.fori_loop(0, 2000, lambda i, s: make_swim_step(other)(s, p), s))(
        init_swim_state(other, p))
    moved = float(jnp.linalg.norm(tip(s) - tip(s0)))
    assert moved > 1e-4
    assert float(jnp.linalg.norm(tip(s) - tip(s2))) < 0.1 * moved


def test_clamped_and_obstacle_input_is_checked():
    base = small_scene(n_per=16)
    with pytest.raises(ValueError, match="clamped"):
        dataclasses.replace(base, clamped=(0, base.mesh.n_nodes))
    with pytest.raises(ValueError, match="solid_update"):
        dataclasses.replace(base, solid_update=ImplicitCG(8), clamped=(0,))
    with pytest.raises(ValueError, match="obstacles"):
        dataclasses.replace(base, obstacles=[(0.0, 0.0)] * 3)


@pytest.mark.slow
def test_lagged_factorisation_converges_to_the_exact_step():
    """A rollout's implicit system factorised every step is the plain step loop (which
    always factorises); one factorisation serving R steps moves the body by an error that
    falls with R (fitted order from R = 4, 16), and keeps the momentum at round-off."""
    cfg = small_scene(n_per=16, solid_update="implicit")
    p = _params(dt=2e-4)
    n = 320
    step = make_swim_step(cfg)
    plain = jax.jit(lambda s: jax.lax.fori_loop(0, n, lambda i, s: step(s, p), s))(init_swim_state(cfg, p))
    runs = {}
    for r in (1, 4, 16):
        c = dataclasses.replace(cfg, solid_update=Implicit(refresh=r))
        runs[r] = jax.jit(lambda s: rollout(make_swim_step(c), s, p, 2, n // 2)[0])(init_swim_state(c, p))
    disp = float(jnp.max(jnp.abs(plain.x - init_swim_state(cfg, p).x)))
    err = {r: float(jnp.max(jnp.abs(s.x - plain.x))) / disp for r, s in runs.items()}
    assert err[1] < 1e-12
    assert 1e-7 < err[4] < err[16] < 1e-4, err
    order = np.log(err[16] / err[4]) / np.log(4)
    assert 1.0 < order < 2.5, (order, err)
    mom = jnp.sum(runs[16].flow.u, axis=(1, 2)) * cfg.flow.grid.cell_area
    assert float(jnp.max(jnp.abs(mom))) < 1e-12 * float(jnp.sum(jnp.abs(runs[16].flow.u)) * cfg.flow.grid.cell_area)


@pytest.mark.slow
@pytest.mark.parametrize("element", ["q1-sri", "q1", "p1"])
def test_element_tangents_are_the_hessian_of_the_energy(element):
    from fishjax.material import element_tangents, total_energy

    mesh = make_beam_mesh(BeamGeometry(), 12, 3, element=element)
    rng = np.random.default_rng(0)
    x = jnp.asarray(mesh.X + 0.003 * rng.standard_normal(mesh.X.shape))
    lam = jnp.asarray(1 - 0.3 * rng.uniform(size=mesh.iso.w.shape))
    mat = Material(G=jnp.asarray(1e3), K0=jnp.asarray(1e4))
    Ke = np.asarray(element_tangents(mesh, x, mat, lam))
    dofs = (2 * mesh.iso.conn[:, :, None] + np.arange(2)).reshape(len(mesh.iso.conn), -1)
    K = np.zeros((2 * mesh.n_nodes,) * 2)
    for e, d in enumerate(dofs):
        K[np.ix_(d, d)] += Ke[e]
    H = np.asarray(jax.hessian(lambda y: total_energy(mesh, y.reshape(-1, 2), mat, lam))(x.ravel()))
    assert np.max(np.abs(K - H)) < 1e-12 * np.max(np.abs(H))


@pytest.mark.slow
@pytest.mark.parametrize("n_along", [9, 10, 12, 66])      # 10, 11, 13, 67 stations: odd and even
def test_block_tridiagonal_assembly_and_cyclic_reduction_are_exact(n_along):
    """67 stations: the first level's 33 odd blocks are inverted with the batch axis last,
    the later levels' with it first."""
    from fishjax import blocktri
    from fishjax.material import element_tangents

    mesh = make_beam_mesh(BeamGeometry(), n_along, 3)
    if n_along == 66:                                       # both layouts of the elimination
        assert (n_along + 1) // 2 >= blocktri.GJ_BATCH_LAST > (n_along + 1) // 4
    rng = np.random.default_rng(1)
    x = jnp.asarray(mesh.X + 0.002 * rng.standard_normal(mesh.X.shape))
    mat = Material(G=jnp.asarray(1e3), K0=jnp.asarray(1e4))
    Ke = element_tangents(mesh, x, mat, jnp.ones_like(jnp.asarray(mesh.iso.w)))
    pattern = blocktri.station_pattern(mesh)
    mass = jnp.repeat(jnp.asarray(mesh.area), 2)
    D, U = blocktri.assemble(pattern, 1e-4 * Ke, mass)       # M + dt^2 K at dt = 1e-2
    dofs = (2 * mesh.iso.conn[:, :, None] + np.arange(2)).reshape(len(mesh.iso.conn), -1)
    A = np.diag(np.asarray(mass))
    for e, d in enumerate(dofs):
        A[np.ix_(d, d)] += 1e-4 * np.asarray(Ke[e])
    r = rng.standard_normal((pattern.n, pattern.b))
    np.testing.assert_allclose(np.asarray(blocktri.matvec(D, U, jnp.asarray(r))).ravel(), A @ r.ravel(),
                               rtol=1e-12, atol=1e-12 * np.abs(A).max())
    x_ref = np.linalg.solve(A, r.ravel())
    x = np.asarray(jax.jit(blocktri.solve)(D, U, jnp.asarray(r))).ravel()
    assert np.max(np.abs(x - x_ref)) < 1e-9 * np.max(np.abs(x_ref)), np.linalg.cond(A)


@pytest.mark.slow
def test_direct_implicit_update_equals_converged_cg_and_flags_a_failed_solve():
    """The exact block solve and conjugate gradients run to convergence give the same step;
    a residual above the update's tolerance is a health failure with its reason."""
    from fishjax.runner import REASONS, SOLVE

    cfg = small_scene(n_per=16)
    p = _params(dt=2e-4)
    states = {}
    for name, update in (("direct", Implicit()), ("cg", ImplicitCG(400))):
        c = dataclasses.replace(cfg, solid_update=update)
        states[name] = _short(c, p, 20)
    d, c = states["direct"], states["cg"]
    assert float(jnp.max(jnp.abs(d.v - c.v))) < 1e-8 * float(jnp.max(jnp.abs(d.v)))
    assert float(jnp.max(jnp.abs(d.lam - c.lam))) < 1e-7 * float(jnp.max(jnp.abs(d.lam)))
    strict = dataclasses.replace(cfg, solid_update=Implicit(tolerance=0.0))
    _, status, _ = rollout(make_swim_step(strict), init_swim_state(strict, p), p, 2, 5,
                           None, swim_check(strict))
    assert int(status.code) == SOLVE and int(status.step) == 5
    assert REASONS[SOLVE] == "solid solve residual above its tolerance"


@pytest.mark.slow
def test_one_refinement_brings_a_stiff_bodys_float32_solve_within_its_tolerance():
    """A nearly incompressible body (G = 100, K0 = 1e5) with the multiplier at stride 2 x 2
    at dt omega_max = 40 (within twice the default dt's cap), h_E = 1/128, float32: the
    cyclic reduction's residual is above the update's tolerance (1e-3) on its own (measured
    1.9e-3: what failed the stability map at T / 5000) and far below it after one
    refinement."""
    from fishjax.material import Material
    from fishjax.scene import SwimSetup, build
    from fishjax.solid import max_frequency
    from fishjax.solid_update import _solve

    base = SwimSetup(box=(3.0, 1.5), cells_per_length=128, G=100.0, K0=1e5)
    config, _ = build(base)
    omega = float(max_frequency(config.mesh, Material(G=base.G, K0=base.K0)))
    config, p = build(dataclasses.replace(base, dt=40.0 / omega))
    state = init_swim_state(config, p, dtype="float32")
    factorised = make_swim_step(config).prepare(state, p)
    r = jax.random.normal(jax.random.PRNGKey(0), factorised.D.shape[:2], jnp.float32)
    tolerance = config.solid_update.tolerance
    assert config.solid_update.refinements == 1
    assert float(_solve(factorised, r, 0, 0.1 * tolerance)[2]) > tolerance
    assert float(_solve(factorised, r, 1, 0.1 * tolerance)[2]) < 0.1 * tolerance
    assert float(_solve(factorised, r, 1, 1.0)[2]) > tolerance       # not asked for: not run


@pytest.mark.slow
def test_frame_choice_is_within_discretisation_error():
    """Fixed frame vs a frame that follows the CoM (tau = T/10, so the box really moves):
    the CoM and tail paths differ by less than a change of resolution does."""
    paths = {}
    for n in (32, 48):
        for frame, strategy in (("fixed", Fixed()), ("follow", Follow(tau=0.05))):
            cfg = small_scene(n_per=n, frame=strategy, solid_update="implicit")
            p = _params(dt=2e-4)                      # the default implicit update
            _, st, o = jax.jit(lambda s: rollout(make_swim_step(cfg), s, p, 10, 150, observe(cfg),
                                                 swim_check(cfg)))(init_swim_state(cfg, p))
            assert int(st.code) == OK
            paths[n, frame] = np.concatenate([np.asarray(o["com"]), np.asarray(o["tail"])], 1)
    frame_diff = np.max(np.abs(paths[48, "fixed"] - paths[48, "follow"]))
    resolution_diff = np.max(np.abs(paths[48, "fixed"] - paths[32, "fixed"]))
    moved = np.max(np.abs(paths[48, "fixed"] - paths[48, "fixed"][0]))
    assert frame_diff < 0.5 * resolution_diff and resolution_diff < 0.5 * moved


@pytest.mark.slow
@pytest.mark.parametrize("update", ["explicit", "implicit"])
def test_mirrored_actuation_gives_the_mirrored_swimmer(update):
    """(alpha_L, alpha_R) = (0.1, 0.2) with the left face first, and (0.2, 0.1) with the
    right face first, on a grid symmetric about the body's centreline: the node paths are
    mirror images to round-off (the exact form of the seed's turning symmetry, S6)."""
    import dataclasses

    from fishjax.actuation import Sinusoidal

    base = small_scene(n_per=16, period=0.05, solid_update=update)
    dt = 2e-5 if update == "explicit" else 5e-4
    mirror = dataclasses.replace(base, actuation=Sinusoidal(base.actuation.period, "right"))
    runs = []
    for cfg, alpha in ((base, (0.1, 0.2)), (mirror, (0.2, 0.1))):
        p = _params(dt=dt, alpha=alpha)
        step = make_swim_step(cfg)
        s = jax.jit(lambda s: jax.lax.fori_loop(0, 200, lambda i, s: step(s, p), s))(init_swim_state(cfg, p))
        runs.append(np.asarray(s.x).reshape(-1, cfg.mesh.n_across + 1, 2))
    a, b = runs
    ly = base.flow.grid.ly
    mirrored = np.stack([a[:, ::-1, 0], ly - a[:, ::-1, 1]], -1)
    moved = np.max(np.abs(a - np.asarray(base.mesh.X).reshape(a.shape) - a[0, 0] + base.mesh.X[0]))
    assert moved > 1e-4                                   # it did bend
    assert np.max(np.abs(b - mirrored)) < 1e-11, np.max(np.abs(b - mirrored))


def test_coupling_subset_shares_the_areas_and_checks_its_input():
    """The multiplier's points: every node at stride (1, 1); at (2, 2) every other station
    and node plus the last of each, their areas summing to the body's, a station that wraps
    (the slab's strip) kept periodic; a stride the update or the mesh cannot take is refused
    before anything compiles."""
    from fishjax.mesh import coupling_subset, share_to_subset
    from fishjax.strip import make_strip_mesh

    cfg = small_scene(n_per=16, solid_update="implicit")
    mesh = cfg.mesh
    index, area = coupling_subset(mesh, (1, 1))
    np.testing.assert_array_equal(index, np.arange(mesh.n_nodes))
    np.testing.assert_allclose(area, mesh.area, rtol=1e-14)
    index, area = coupling_subset(mesh, (2, 2))
    kept = [s * mesh.per_station + j for s in sorted({*range(0, mesh.stations, 2), mesh.stations - 1})
            for j in sorted({*range(0, mesh.per_station, 2), mesh.per_station - 1})]
    np.testing.assert_array_equal(index, kept)
    assert abs(area.sum() - mesh.area.sum()) < 1e-14 and area.min() > 0
    np.testing.assert_allclose(share_to_subset(mesh, (2, 2), mesh.X).sum(0), mesh.X.sum(0), atol=1e-12)
    strip = make_strip_mesh(0.5, 0.3, 0.55, 8, 4)
    index, area = coupling_subset(strip, (2, 2))
    assert len(index) == 3 * 4 and np.allclose(area, area[0] * np.repeat([1, 2, 1], 4))
    with pytest.raises(ValueError, match="coupling_stride"):
        coupling_subset(strip, (1, 3))
    with pytest.raises(ValueError, match="coupling_stride"):
        dataclasses.replace(small_scene(n_per=16), coupling_stride=(2, 2))      # explicit update
    with pytest.raises(ValueError, match="coupling_stride"):
        dataclasses.replace(cfg, coupling_stride=(0, 2))
    heavy = dataclasses.replace(cfg, neutral=False, coupling_stride=(2, 2))
    light = SwimParams(re=jnp.asarray(500.0), dt=jnp.asarray(2e-4), material=_params().material,
                       alpha_l=jnp.asarray(0.15), alpha_r=jnp.asarray(0.15), rho_r=jnp.asarray(0.5),
                       froude=jnp.asarray(0.0), gravity=jnp.zeros(2))
    with pytest.raises(ValueError, match="rho_r"):
        init_swim_state(heavy, light)


def test_coupling_subset_conserves_momentum_and_holds_the_other_nodes_in_equilibrium():
    """With the multiplier on every other station and node, the fluid's momentum stays the
    impulse of the multiplier to round-off (zero for the neutral swimmer), and the nodes
    without one carry no net force: their linearised elastic force vanishes at the step's
    end, so at ``X^{n+1}`` it is second order in the step (below 1% of the coupled nodes')."""
    from fishjax.material import internal_forces

    cfg = dataclasses.replace(small_scene(n_per=16, solid_update="implicit"), coupling_stride=(2, 2))
    p = _params(dt=2e-4)
    step = make_swim_step(cfg)
    s = jax.jit(lambda s: jax.lax.fori_loop(0, 300, lambda i, s: step(s, p), s))(init_swim_state(cfg, p))
    grid = cfg.flow.grid
    mom = jnp.sum(s.flow.u, axis=(1, 2)) * grid.cell_area
    assert float(jnp.max(jnp.abs(mom))) < 1e-12 * float(jnp.sum(jnp.abs(s.flow.u)) * grid.cell_area)
    assert float(jnp.min(jacobians(cfg.mesh, s.x))) > 0.9
    index, _ = cfg.coupling_points()
    assert s.lam.shape == (len(index), 2) and 0 < float(s.acc.residual) < 1e-9
    t = float(s.n * p.dt)
    from fishjax.coupling import active_field
    f = np.linalg.norm(np.asarray(internal_forces(cfg.mesh, s.x, p.material,
                                                  active_field(cfg, t, p.alpha_l, p.alpha_r))), axis=1)
    other = np.setdiff1d(np.arange(cfg.mesh.n_nodes), index)
    assert f[other].max() < 1e-2 * f[index].max()

