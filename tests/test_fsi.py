"""Dynamic elastic FSI: the periodic strip, passive bodies in a forced flow, the implicit
update at any density ratio, the slab in oscillatory shear against its exact solution, and
Turek & Hron's channel (CFD2, the bar alone, FSI2)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fishjax import blocktri, fluid
from fishjax.coupling import make_swim_step, observe
from fishjax.grid import Grid
from fishjax.material import Material, deformation_gradient, internal_forces, kirchhoff_stress
from fishjax.rigid import PointCloud, RigidConfig, RigidParams, init_rigid_state, make_rigid_step
from fishjax.solid_update import Explicit, Implicit, Inertia
from fishjax.strip import make_strip_mesh
from fishjax.validation import run_case
from fishjax.validation.fsi_cases import SLAB_PARAMETERS, slab_amplitude, slab_scene, slab_shear
from fishjax.validation.registry import fitted_order


def test_strip_wraps_and_carries_a_uniform_shear_exactly():
    """Simple shear of the periodic strip: F is the imposed one in every element (the
    wrapped column included), the stress is the exact neo-Hookean one, the interior nodes
    are free of force and each face carries the traction -/+ G gamma per unit length."""
    mesh = make_strip_mesh(0.5, 0.3, 0.55, 8, 5)
    g, G = 0.3, 2.0
    x = mesh.X + np.stack([g * (mesh.X[:, 1] - 0.3), 0 * mesh.X[:, 1]], 1)
    F = np.asarray(deformation_gradient(mesh.iso, jnp.asarray(x)))
    np.testing.assert_allclose(F, np.broadcast_to([[1, g], [0, 1]], F.shape), atol=1e-14)
    mat = Material(G=jnp.asarray(G), K0=jnp.asarray(10 * G))
    tau = np.asarray(kirchhoff_stress(jnp.asarray(F), jnp.ones(F.shape[:2]), mat))
    np.testing.assert_allclose(tau[..., 0, 1], G * g, rtol=1e-14)
    f = np.asarray(internal_forces(mesh, jnp.asarray(x), mat, None))
    interior = np.setdiff1d(np.arange(mesh.n_nodes), np.concatenate([mesh.bottom, mesh.top]))
    assert np.abs(f[interior]).max() < 1e-13
    dx = 0.5 / 8
    np.testing.assert_allclose(f[mesh.top], np.tile([-G * g * dx, 0.0], (8, 1)), atol=1e-14)
    np.testing.assert_allclose(f[mesh.bottom], np.tile([G * g * dx, 0.0], (8, 1)), atol=1e-14)
    assert abs(mesh.area.sum() - 0.5 * 0.25) < 1e-14
    pattern = blocktri.station_pattern(mesh)
    assert (pattern.n, pattern.b) == (6, 16)


def test_strip_tangent_is_block_tridiagonal_and_solved_exactly():
    """The wrapped elements stay inside the station blocks; with blocks above
    ``GJ_MAX_BLOCK`` the cyclic reduction inverts them by LAPACK, and the solve matches a
    dense one."""
    from fishjax.material import element_tangents

    mesh = make_strip_mesh(0.5, 0.3, 0.55, 16, 7)
    assert 2 * mesh.per_station > blocktri.GJ_MAX_BLOCK
    rng = np.random.default_rng(2)
    x = jnp.asarray(mesh.X + 0.003 * rng.standard_normal(mesh.X.shape))
    mat = Material(G=jnp.asarray(10.0), K0=jnp.asarray(100.0))
    Ke = jax.jit(lambda x: element_tangents(mesh, x, mat, None))(x)
    pattern = blocktri.station_pattern(mesh)
    mass = jnp.repeat(jnp.asarray(mesh.area), 2)
    D, U = blocktri.assemble(pattern, 1e-3 * Ke, mass)
    dofs = (2 * mesh.iso.conn[:, :, None] + np.arange(2)).reshape(len(mesh.iso.conn), -1)
    A = np.diag(np.asarray(mass))
    for e, d in enumerate(dofs):
        A[np.ix_(d, d)] += 1e-3 * np.asarray(Ke[e])
    r = rng.standard_normal((pattern.n, pattern.b))
    x_ref = np.linalg.solve(A, r.ravel())
    x = np.asarray(jax.jit(blocktri.solve)(D, U, jnp.asarray(r))).ravel()
    np.testing.assert_allclose(x, x_ref, rtol=0, atol=1e-10 * np.abs(x_ref).max())


def _slab_fe(n, rho_r, G, re, omega=2 * np.pi):
    """The slab's amplitude by linear elements with lumped mass on n periodic nodes (the
    faces on nodes), a dense solve."""
    y = np.arange(n) / n
    mid = y + 0.5 / n                                              # cell k = [y_k, y_k+1]
    solid = (mid >= 0.30) & (mid <= 0.55)
    kap = 1 / re + np.where(solid, G / (1j * omega), 0)
    rho = np.where(solid, rho_r, 1.0)
    k = np.arange(n)
    A = np.zeros((n, n), complex)
    A[k, (k + 1) % n] += kap * n**2
    A[k, (k - 1) % n] += kap[(k - 1) % n] * n**2
    A[k, k] -= (kap + kap[(k - 1) % n]) * n**2 + 0.5j * omega * (rho + rho[(k - 1) % n])
    return y, np.linalg.solve(A, -np.sin(2 * np.pi * y))


def test_slab_amplitude_solves_its_boundary_value_problem():
    """The closed form against an independent 1D solve of the same frequency-domain
    problem: the difference falls at second order (x4 per halving) to about 1e-5 of
    max |v| at 2000 nodes."""
    for rho_r, G, re in SLAB_PARAMETERS.values():
        errs = []
        for n in (1000, 2000):
            y, v_fe = _slab_fe(n, rho_r, G, re)
            v = slab_amplitude(y, rho_r, G, re)
            errs.append(np.abs(v - v_fe).max() / np.abs(v).max())
        assert errs[1] < 2e-5 and 3.6 < errs[0] / errs[1] < 4.4, (rho_r, G, re, errs)


def test_periodic_force_is_evaluated_at_the_step_time():
    grid = Grid(8, 8, 1.0, 1.0)
    with pytest.raises(ValueError, match="force_frequency"):
        fluid.FlowConfig(grid, force_frequency=1.0)
    config = fluid.FlowConfig(grid, body_force=True, force_frequency=2.0, viscous="explicit")
    force = jnp.ones((2, 8, 8))
    p = fluid.FlowParams(re=jnp.asarray(10.0), dt=jnp.asarray(0.01), force=force)
    u = jnp.zeros((2, 8, 8))
    g = fluid.explicit_tendency(config, u, jnp.zeros(2), p, 0.125)   # sin(2 pi 2 / 8) = 1
    np.testing.assert_allclose(g, force, atol=1e-15)
    with pytest.raises(ValueError, match="force"):
        fluid.explicit_tendency(config, u, jnp.zeros(2), fluid.FlowParams(
            re=jnp.asarray(10.0), dt=jnp.asarray(0.01)), 0.0)


def test_rigid_step_composes_with_a_body_force():
    """A uniform force on a box holding a small fixed disk: each step the fluid's momentum
    gains the force on the whole box and the multiplier's force ``sum lam dV``, exactly."""
    grid = Grid(16, 16, 1.0, 1.0)
    pts, dv = np.array([[0.5, 0.5], [0.52, 0.5]]), np.array([1e-3, 1e-3])
    config = RigidConfig(flow=fluid.FlowConfig(grid, body_force=True), body=PointCloud(pts, dv))
    dt = 1e-3
    p = RigidParams(re=jnp.asarray(10.0), dt=jnp.asarray(dt), velocity=jnp.zeros(2),
                    force=jnp.stack([jnp.ones((16, 16)), jnp.zeros((16, 16))]))
    s = init_rigid_state(config, p)
    step = make_rigid_step(config)
    expected = np.zeros(2)
    for _ in range(5):
        s = step(s, p)
        expected += dt * (np.array([1.0, 0.0]) + np.asarray(jnp.sum(s.lam * dv[:, None], 0)))
    np.testing.assert_allclose(jnp.sum(s.flow.u, axis=(1, 2)) * grid.cell_area, expected, atol=1e-15)
    assert float(jnp.sum(s.lam[:, 0])) < 0                  # the disk is held against the force
    with pytest.raises(ValueError, match="force"):
        step(s, dataclasses.replace(p, force=None))


@pytest.mark.slow
def test_implicit_update_at_any_density_ratio():
    """Through its inertia branch at rho_r = 1 the implicit update gives the neutral
    update's step to round-off; at rho_r = 2 it agrees with the explicit update at small
    dt on the slab (both first order in dt: their difference halves with dt). A passive
    body's step has no active-strain term, and its diagnostics no beam terms."""
    config, params, state, _ = slab_scene("c", cells=16, dt=1e-3)
    mesh, material = config.mesh, params.material
    dv = jnp.asarray(mesh.area)
    rng = np.random.default_rng(0)
    us = jnp.asarray(rng.standard_normal(state.x.shape) * 0.01)
    update = jax.jit(lambda inertia: Implicit()(mesh, material, None, state.x, state.v,
                                                state.lam, us, 1e-3, dv, inertia))
    a, b = update(None), update(Inertia(jnp.asarray(1.0), jnp.asarray(0.0), jnp.zeros(2)))
    for p, q in zip(a[:3], b[:3]):
        np.testing.assert_allclose(p, q, atol=1e-12 * float(jnp.abs(p).max()))
    v = {}
    for name, update in (("implicit", Implicit()), ("explicit", Explicit())):
        step = make_swim_step(dataclasses.replace(config, solid_update=update))
        run = jax.jit(lambda s, p, n: jax.lax.fori_loop(0, n, lambda _, s: step(s, p), s))
        v[name] = [run(state, dataclasses.replace(params, dt=jnp.asarray(dt)), int(round(2e-3 / dt))).v
                   for dt in (2e-5, 1e-5)]
    diffs = [float(jnp.abs(a - b).max()) for a, b in zip(v["implicit"], v["explicit"])]
    assert diffs[1] < 0.6 * diffs[0] and diffs[0] < 1e-3 * float(jnp.abs(state.v).max()), diffs
    # the swimmer's diagnostics run on any body; the end faces exist only on a beam
    o = observe(config)(make_swim_step(config)(state, params), params)
    assert "head" not in o and float(o["strain_energy"]) > 0
    assert config.actuation is None and params.alpha_l is None


@pytest.mark.slow
def test_slab_error_is_first_order_in_h():
    """Case (rho_r, G, Re) = (1, 1, 10), explicit update, Peskin-4: the L-inf error of the
    velocity over the third period falls at first order or better (measured 0.160, 0.067
    at 16 and 32 cells, slope 1.25; 0.036 at 64, docs/validation.md), and peaks within two
    cells of a face."""
    res = [run_case("slab-shear", parameters="a", cells=n) for n in (16, 32)]
    err = [r["metrics"]["error"] for r in res]
    assert all(r["metrics"]["status"] == "ok" for r in res)
    assert 0.8 < fitted_order([1 / 16, 1 / 32], err) < 2.0, err
    assert 0.05 < err[1] < 0.08, err
    assert res[1]["metrics"]["error_from_face"] < 2.0
    assert res[1]["metrics"]["max_uy"] < 1e-10                      # the flow stays 1D



@pytest.mark.slow
def test_turek_hron_cfd2_at_half_resolution():
    """Turek & Hron's CFD2 (cylinder and bar in the channel, Re = 100) at 10 cells per
    diameter, half the case's default grid, bilinear kernel: the flow reaches its steady
    state (the mean loads change by under 1% from one second to the next) with drag
    within 5% of 136.7 N/m (measured +3.1%; +1.2% at the fringe rate before, 200/s) and
    lift within 10% of 10.53 N/m (measured -4.9%, -6.7% at 200/s; inside 5% from 20 cells,
    benchmarks/fsi.py). The obstacle and the walls are two bodies of one point cloud."""
    r = run_case("turek-hron-cfd2", cells_per_diameter=10)
    m = r["metrics"]
    assert m["status"] == "ok" and m["drift"] < 0.01, m
    assert abs(m["drag_error"]) < 0.05, m
    assert abs(m["lift_error"]) < 0.10, m


def test_turek_hron_csm_bar_alone_converges_to_the_published_tip():
    """The FSI bar without fluid (Turek & Hron's CSM1 and CSM2: clamped, under gravity) on
    4, 8 and 16 elements through its thickness: the tip's u_y within 2% (measured +0.41%
    and +0.44% at 16), its error falling at about second order (2.5% -> 0.8% -> 0.4%,
    settling on the 0.3% between the neo-Hookean law and the benchmark's Saint
    Venant-Kirchhoff one), u_x within 5%. So the solid is not what keeps FSI3's flutter
    low: at the FSI3 meshes (3-5 elements across) the bar is 2-3% too soft, not too
    stiff."""
    for test in ("csm1", "csm2"):
        r = run_case("turek-hron-csm", test=test)
        m = r["metrics"]
        assert r["passed"], m
        e = np.abs(m["uy_error_by_mesh"])
        assert e[0] > e[1] > e[2] and e[0] / e[1] > 2.5, m


@pytest.mark.slow
def test_turek_hron_fsi2_flutters_near_the_published_cycle():
    """Turek & Hron's FSI2 (heavy elastic bar, density ratio 10, Re = 100) at 15 cells per
    diameter with the default kernel and the implicit update, t = 12 s: the bar, clamped
    behind the cylinder in the walled channel, is driven into its large flutter by the
    flow alone; over the last 2 s its tip's u_y amplitude is within 15% of 80.6 mm
    (measured -9.7%; inside 10% from 20 cells, benchmarks/fsi.py) at a frequency within 5%
    of 2.0 Hz (measured -1.2%), and the drag mean within 15% of 208.83 N/m (+12.3%; at the
    fringe rate before, 200/s: -9.5%, -2.3%, +9.3%)."""
    r = run_case("turek-hron-fsi2", cells_per_diameter=15, t_end=12.0, window=2.0)
    m = r["metrics"]
    assert m["status"] == "ok", m
    assert abs(m["uy_amplitude_error"]) < 0.15, m
    assert abs(m["uy_frequency_error"]) < 0.05, m
    assert abs(m["drag_mean_error"]) < 0.15, m


def test_channel_cases_check_their_window_and_fringe_before_anything_runs():
    from fishjax.validation.channel_cases import turek_hron_cfd2, turek_hron_cfd3

    for kwargs, name in (({"t_end": 3.0, "window": 2.0}, "t_end, window"),
                         ({"fringe_strength": 0.0}, "fringe_strength"),
                         ({"cells_per_diameter": 2}, "cells_per_diameter"),
                         ({"re_d": 0.0}, "re_d"), ({"retraction": 1.0}, "retraction"),
                         ({"retraction": -0.1}, "retraction")):
        with pytest.raises(ValueError, match=name):
            turek_hron_cfd3(**kwargs)
    with pytest.raises(ValueError, match="fringe_strength"):
        turek_hron_cfd2(fringe_strength=-1.0)
    with pytest.raises(ValueError, match="retraction"):
        turek_hron_cfd2(retraction=2.0)


def test_a_channel_run_that_blows_up_reports_when_and_why_and_no_numbers():
    """CFD3's channel at 8 cells per D and Re = 3000 (a cell Reynolds number near 400,
    far past what AB2 with central advection holds at CFL 0.25) stops with the CFL flag
    during the inflow's ramp: the case says when and why, its statistics are NaN and it
    fails its bands, instead of reporting the loads of a dead run or raising."""
    from fishjax.validation.channel_cases import turek_hron_cfd3

    r = turek_hron_cfd3(8, re_d=3000.0, t_end=2.5, window=1.0)
    m = r["metrics"]
    assert m["status"].startswith("failed at step") and "CFL" in m["status"]
    assert 0.5 < float(m["status"].split("t = ")[1].split(")")[0]) < 2.5
    assert not r["passed"] and all(np.isnan(v) for k, v in m.items()
                                   if k not in ("status", "wall_s"))


def test_a_channel_run_observes_what_it_is_asked_to():
    """`run_channel(observe=)` samples its own observation in place of the obstacle's
    forces: the obstacle's multiplier sum gives the default samples to round-off, and the
    fluid's largest speed, sampled at the same times, grows with the inflow's ramp and
    stays below its peak 1.5 U (1 - cos(pi t / 2)) / 2, which the fringe drives the fluid
    toward at a finite rate (measured 13-53% of it over the first 0.05 s at 4 cells)."""
    from fishjax.validation.channel_cases import FLUID_DENSITY, channel_scene, run_channel

    config = channel_scene(4, bar=False)
    t, forces, _, _, _ = run_channel(config, 0.05, sample_every=0.01)
    labels = jnp.asarray(config.body.body_labels == 0)[:, None]

    def own(s):
        f = -FLUID_DENSITY * s.lam * jnp.asarray(config.body.weights, s.lam.dtype)[:, None]
        return jnp.append(jnp.sum(jnp.where(labels, f, 0.0), 0), jnp.max(jnp.hypot(*s.flow.u)))

    t2, mine, _, _, _ = run_channel(config, 0.05, sample_every=0.01, observe=own)
    np.testing.assert_array_equal(t2, t)
    np.testing.assert_allclose(mine[:, :2], forces, rtol=1e-5, atol=1e-5 * np.abs(forces).max())
    peak = 1.5 * (1 - np.cos(np.pi * t / 2)) / 2
    assert (np.diff(mine[:, 2]) > 0).all() and (mine[:, 2] < peak).all(), (mine[:, 2], peak)


def test_retracted_channel_bodies_cover_the_retracted_geometry():
    """`retraction` moves every rigid face inward: the obstacle's weights sum to the area
    of the cylinder of radius r - d with its bar of half-thickness 0.01 - d ending at
    0.6 - d (up to the lens between circle and bar, below 2e-7 m^2), the wall band loses
    2 d of its height, and no point lies outside the retracted shapes; `placement` moves
    every point, and the inflow's channel, up by that many cells."""
    from fishjax.validation.channel_cases import (BAR_END, CHANNEL, CYLINDER_CENTRE,
                                                  CYLINDER_RADIUS, channel_scene)

    h = 0.1 / 20
    for d_cells in (0.0, 1.0 / 3.0):
        d = d_cells * h
        cfg = channel_scene(20, retraction=d_cells)
        pts, w, body = cfg.body.points, cfg.body.weights, cfg.body.body_labels
        inlet = cfg.flow.fringe.inlet
        r, half = CYLINDER_RADIUS - d, 0.01 - d
        x0 = CYLINDER_CENTRE[0] + np.sqrt(r**2 - half**2)
        area = np.pi * r**2 + (BAR_END - d - x0) * 2 * half
        assert abs(w[body == 0].sum() - area) < 2e-7
        ob = pts[body == 0] - [inlet + CYLINDER_CENTRE[0], CYLINDER_CENTRE[1]]
        inside = (np.hypot(*ob.T) <= r) | ((np.abs(ob[:, 1]) <= half)
                                           & (ob[:, 0] <= BAR_END - d - CYLINDER_CENTRE[0]))
        assert inside.all()
        band = cfg.flow.grid.ly - CHANNEL[1] - 2 * d
        np.testing.assert_allclose(w[body == 1].sum(), band * cfg.flow.grid.lx, rtol=1e-12)
        moved = channel_scene(20, retraction=d_cells, placement=0.5)      # every point up h/2
        np.testing.assert_allclose(moved.body.points - pts, np.broadcast_to([0, h / 2], pts.shape),
                                   atol=1e-12)
        np.testing.assert_array_equal(moved.body.weights, w)
        assert moved.flow.fringe.channel == (h / 2, h / 2 + CHANNEL[1])


def test_a_whole_cell_of_placement_moves_the_fsi_scene_with_the_grid():
    """`placement` moves the channel, its bodies and its inflow up against the grid: by a
    whole cell the scene is the same discrete problem one grid row up (after 60 coupled
    steps the fluid is the unmoved run's rolled by one row to round-off, the bar and the
    loads the same), by half a cell the bilinear kernel sees other faces (the loads move)."""
    from fishjax.coupling import obstacle_loads
    from fishjax.runner import jit_rollout, rollout
    from fishjax.validation.channel_cases import fsi_scene

    def run(placement):
        # float64: in float32 the stiff bar's round-off strain at rest (an ulp of its
        # absolute coordinates) drives the early, weak flow as much as the inflow does
        config, params, state, _ = fsi_scene("fsi3", 8, "bilinear", placement=placement,
                                             dtype="float64")
        params = dataclasses.replace(params, dt=jnp.asarray(2e-3))
        end, _, _ = jit_rollout(lambda s: rollout(make_swim_step(config), s, params, 1, 60))(state)
        return end, obstacle_loads(config, end)[0], config.flow.grid.hy

    (s0, f0, h), (s1, f1, _), (_, f_half, _) = run(0.0), run(1.0), run(0.5)
    scale = float(jnp.max(jnp.abs(s0.flow.u)))
    assert scale > 0.01                                   # the inflow is ramping up
    np.testing.assert_allclose(jnp.roll(s0.flow.u, 1, axis=2), s1.flow.u, atol=1e-10 * scale)
    np.testing.assert_allclose(s1.x - s0.x, np.broadcast_to([0.0, h], s0.x.shape), atol=1e-12)
    np.testing.assert_allclose(f1, f0, rtol=1e-8, atol=1e-9 * float(jnp.max(jnp.abs(f0))))
    assert float(jnp.max(jnp.abs(f_half - f0))) > 1e-2 * float(jnp.max(jnp.abs(f0)))
    with pytest.raises(ValueError, match="placement"):
        fsi_scene("fsi3", 8, placement=1.5)


def test_turek_hron_fsi_input_is_checked_before_anything_runs():
    from fishjax.validation.channel_cases import turek_hron_fsi

    for kwargs, name in (({"test": "fsi9"}, "test"), ({"t_end": -1.0}, "t_end"),
                         ({"window": 30.0}, "window"), ({"cells_per_diameter": 2}, "cells_per_diameter"),
                         ({"kernel": "foo"}, "kernel"), ({"dt": 0.0}, "dt"),
                         ({"re_d": -200.0}, "re_d"), ({"retraction": 1.0}, "retraction")):
        with pytest.raises(ValueError, match=name):
            turek_hron_fsi(**kwargs)


def test_a_retracted_fsi_bar_keeps_its_bending_stiffness_and_mass_per_length():
    """FSI's `retraction` moves the cylinder's and the walls' faces inward by d as CFD3's
    does, and thins the elastic bar by d on each face, to t' = 0.02 - 2 d: its moduli
    scaled so that G t^3 (the bending stiffness) is the benchmark's, its excess density so
    that (rho_r - 1) t is, its free end where it was."""
    from fishjax.validation.channel_cases import (BAR_LENGTH, BAR_THICKNESS, CHANNEL,
                                                  CYLINDER_RADIUS, FLUID_DENSITY, FSI_TESTS,
                                                  fsi_scene)

    h = 0.1 / 20
    for test in ("fsi3", "fsi2"):
        spec = FSI_TESTS[test]
        for d_cells in (0.0, 1.0 / 3.0):
            d = d_cells * h
            config, params, state, _ = fsi_scene(test, 20, retraction=d_cells)
            X = np.asarray(config.mesh.X)
            t = X[:, 1].max() - X[:, 1].min()
            assert abs(t - (BAR_THICKNESS - 2 * d)) < 1e-12
            np.testing.assert_allclose(float(params.material.G) * t**3,
                                       spec["mu_s"] / FLUID_DENSITY * BAR_THICKNESS**3,
                                       rtol=1e-9)
            np.testing.assert_allclose(float(params.material.K0), 4 * float(params.material.G))
            if test == "fsi2":
                np.testing.assert_allclose((float(params.rho_r) - 1) * t,
                                           (spec["rho_r"] - 1) * BAR_THICKNESS, rtol=1e-9)
            x = np.asarray(state.x, float)
            inlet = config.flow.fringe.inlet
            assert abs(x[:, 0].max() - (inlet + 0.6)) < 1e-6          # the free end stays
            assert abs(x[:, 0].min() - (inlet + 0.6 - BAR_LENGTH)) < 1e-6
            w, body = config.obstacles.weights, config.obstacles.body_labels
            np.testing.assert_allclose(w[body == 0].sum(), np.pi * (CYLINDER_RADIUS - d)**2,
                                       rtol=1e-3)
            band = config.flow.grid.ly - CHANNEL[1] - 2 * d
            np.testing.assert_allclose(w[body == 1].sum(), band * config.flow.grid.lx, rtol=1e-12)


@pytest.mark.slow
def test_coupling_subset_moves_the_slab_closer_to_its_exact_solution():
    """The stiff slab (case b: a nearly rigid plate in its Stokes layer) at 32 cells, implicit
    update, each at its default dt: with the multiplier on every other row of nodes across
    the layer (about 1.6 h_E apart) the error against the exact solution falls from 44% to
    25% (docs/validation.md), and the layer's own nodes still move with it (within 3%)."""
    full = slab_shear("b", cells=32, solid_update="implicit")["metrics"]
    half = slab_shear("b", cells=32, solid_update="implicit", coupling_stride=(2, 1))["metrics"]
    assert full["status"] == half["status"] == "ok"
    assert half["error"] < 0.3 and half["error"] < 0.65 * full["error"], (half, full)
    assert half["body_error"] < 0.03


def test_compliance_is_the_kink_interpolation_error_of_each_row():
    """The jump-corrected constraint's moment ``m = sum_j w_j max(0, d_j)`` is the bilinear
    interpolation error of a unit kink along the row: ``theta (1 - theta) h`` for a row
    ``theta h`` above a grid line, and on a tilted row the interpolation of the kink
    function itself; the compliance is ``Re m dV / ds`` on the two face rows, zero on the
    rows inside and at held points."""
    from fishjax.interface import compliance, rows
    from fishjax.mesh import coupling_subset

    config, params, state, _ = slab_scene("b", cells=32, kernel="bilinear",
                                          solid_update="implicit", coupling_stride=(2, 1))
    mesh, grid, stride = config.mesh, config.flow.grid, (2, 1)
    index, area = coupling_subset(mesh, stride)
    pts = jnp.asarray(mesh.X[index])
    c, tau = compliance(mesh, stride, grid, pts, jnp.zeros(2), 100.0, jnp.asarray(area))
    theta = pts[:, 1] / grid.hy - np.floor(pts[:, 1] / grid.hy)
    ds = mesh.period / mesh.n_x
    np.testing.assert_allclose(tau, np.tile([1.0, 0.0], (index.size, 1)), atol=1e-12)
    face = np.isin(index // mesh.per_station, [0, mesh.stations - 1])       # the two faces
    assert face.sum() == 2 * mesh.n_x
    np.testing.assert_allclose(c, 100.0 * theta * (1 - theta) * grid.hy * area / ds * face,
                               rtol=1e-12, atol=1e-15)
    free = jnp.zeros((index.size, 1))
    assert float(jnp.abs(compliance(mesh, stride, grid, pts, jnp.zeros(2), 100.0,
                                    jnp.asarray(area), free)[0]).max()) == 0.0
    # a row tilted by 30 degrees: m against the bilinear interpolation of max(0, d)
    rot = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
    tilted = jnp.asarray((mesh.X[index] - 0.25) @ rot.T + 0.25 + 0.013)
    c_t, tau_t = compliance(mesh, stride, grid, tilted, jnp.zeros(2), 1.0, jnp.ones(index.size))
    prev, nxt, _, _ = rows(mesh, stride)
    k = 7
    n = np.array([-tau_t[k, 1], tau_t[k, 0]])
    p = np.asarray(tilted[k]) / grid.hx
    i0 = np.floor(p)
    m = sum((1 - abs(p[0] - (i0[0] + a))) * (1 - abs(p[1] - (i0[1] + b)))
            * max(0.0, ((i0[0] + a - p[0]) * n[0] + (i0[1] + b - p[1]) * n[1]) * grid.hx)
            for a in (0, 1) for b in (0, 1))
    half_chord = 0.5 * np.linalg.norm(np.asarray(tilted[nxt[k]] - tilted[prev[k]]))
    np.testing.assert_allclose(c_t[k], m / half_chord, rtol=1e-10)


def test_jump_correction_is_refused_where_its_stencils_would_overlap():
    """Before anything compiles: the correction needs the bilinear kernel, a coupling
    stride, and rows at least a cell apart, and says so naming the parameter."""
    for kw, name in ((dict(kernel="peskin4", coupling_stride=(2, 1)), "kernel"),
                     (dict(kernel="bilinear", coupling_stride=(1, 1)), "coupling_stride"),
                     (dict(kernel="bilinear", coupling_stride=(1, 2)), "coupling_stride")):
        with pytest.raises(ValueError, match=name):
            slab_scene("a", cells=32, solid_update="implicit", jump_correction=True, **kw)


def test_the_fsi_bar_takes_the_correction_on_whole_strides_across():
    """FSI3's bar with the jump correction: the elements across it rounded up to whole
    strides (30 cells per D: 7 -> 8), so that no face row sits one element from the next;
    the cylinder and walls stay the kernel's obstacles; every node coupled is refused."""
    from fishjax.interface import check_rows
    from fishjax.validation.channel_cases import fsi_scene

    plain = fsi_scene("fsi3", 30, "bilinear", coupling_stride=(2, 2))[0]
    config = fsi_scene("fsi3", 30, "bilinear", coupling_stride=(2, 2), jump_correction=True)[0]
    assert (plain.mesh.per_station, config.mesh.per_station) == (8, 9)
    assert config.jump_correction and config.obstacles is not None
    with pytest.raises(ValueError, match="rows 0.86 cells apart"):
        check_rows(plain.mesh, (2, 2), plain.flow.grid)
    with pytest.raises(ValueError, match="coupling_stride"):
        fsi_scene("fsi3", 30, "bilinear", jump_correction=True)


def test_the_corrected_cylinder_is_no_face_where_the_elastic_bar_joins_it():
    """FSI3 with the cylinder's face corrected too (`rigid_jump`): the ring's points inside
    the bar's clamped end are not face points, as in the rigid channel's
    :func:`obstacle_points`, and every other ring point is."""
    from fishjax.validation.channel_cases import (BAR_THICKNESS, CYLINDER_CENTRE,
                                                  channel_corner, fsi_scene, obstacle_points)

    config = fsi_scene("fsi3", 20, "bilinear", coupling_stride=(2, 2), jump_correction=True,
                       rigid_jump=True)[0]
    cloud = config.obstacles
    ring = cloud.body_labels == 0
    face = np.asarray(cloud.rows[3])[ring]
    d = cloud.points[ring] - (channel_corner(config.flow.fringe) + CYLINDER_CENTRE)
    under_bar = (d[:, 0] > 0) & (np.abs(d[:, 1]) <= 0.5 * BAR_THICKNESS)
    assert 4 <= under_bar.sum() <= 5 and len(face) > 30       # 0.02 m of arc, h = 0.005
    np.testing.assert_array_equal(face, ~under_bar)
    rigid = obstacle_points(0.005, faces=True)
    assert rigid[2][3][:len(face)].sum() == face.sum()


def test_validate_takes_the_stride_and_the_correction_as_flags(capsys):
    """``fishjax validate slab-shear --coupling-stride A B --jump-correction`` reaches the
    scene: a stride whose rows are 0.8 cells apart is refused naming it, exit status 2."""
    from fishjax.cli import main

    args = ["validate", "slab-shear", "--parameters", "a", "--cells", "32", "--kernel",
            "bilinear", "--solid-update", "implicit", "--coupling-stride", "1", "2",
            "--jump-correction"]
    assert main(args) == 2
    assert "coupling_stride must be a subset whose rows" in capsys.readouterr().err


@pytest.mark.slow
def test_jump_correction_brings_the_heavy_slab_to_its_exact_solution():
    """Case c (rho_r = 2, G = 10, Re = 10) at 32 cells, bilinear kernel, implicit update,
    the multiplier on every other row, the default dt (T / 5000 of the forcing): the
    jump-corrected constraint cuts the fluid's error outside the layer from 9.8% to 0.8% and
    the layer's own from 1.8% to 0.2% (docs/validation.md)."""
    kw = dict(cells=32, kernel="bilinear", solid_update="implicit", coupling_stride=(2, 1))
    plain = slab_shear("c", **kw)["metrics"]
    jump = slab_shear("c", jump_correction=True, **kw)["metrics"]
    assert plain["status"] == jump["status"] == "ok"
    assert plain["fluid_error"] > 0.08 and jump["fluid_error"] < 0.01, (plain, jump)
    assert jump["body_error"] < 0.004 < plain["body_error"], (plain, jump)


def test_a_beams_face_rows_run_along_its_faces():
    """On the beam the rows run along the body, one per node kept across the thickness:
    the correction sits on the two face rows but their head and tail points, each point's
    tangent along the straight reference body, its spacing the kept stations'."""
    from fishjax.interface import compliance, rows
    from fishjax.mesh import coupling_subset
    from fishjax.scene import SwimSetup, build

    config, params = build(SwimSetup(thickness=0.05, cells_per_length=64, box=(3.0, 1.5),
                                     jump_correction=True))
    mesh, stride, grid = config.mesh, config.coupling_stride, config.flow.grid
    index, area = coupling_subset(mesh, stride)
    _, _, _, face = rows(mesh, stride)
    across = index % mesh.per_station
    station = index // mesh.per_station
    expect = (np.isin(across, [0, mesh.per_station - 1])
              & ~np.isin(station, [0, mesh.stations - 1]))
    np.testing.assert_array_equal(face, expect)
    x = jnp.asarray(mesh.X[index] + 0.3 * grid.hx)
    c, tau = compliance(mesh, stride, grid, x, jnp.zeros(2), 500.0, jnp.asarray(area))
    np.testing.assert_allclose(np.abs(tau[:, 0]), 1.0, atol=1e-12)
    assert float(jnp.min(c[face])) >= 0 and float(jnp.max(c[face])) > 0
    assert float(jnp.abs(c[~face]).max()) == 0.0
