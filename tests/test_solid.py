"""The active-strain neo-Hookean beam, solid only."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fishjax.actuation import Constant, Sinusoidal
from fishjax.beam import BeamGeometry, make_beam_mesh
from fishjax.material import Material, internal_forces, jacobians, strain_energy, total_energy
from fishjax.runner import INVERTED, NONFINITE, OK, rollout
from fishjax.solid import (SolidParams, face_loads, fit_circle, init_solid_state,
                           make_solid_step, max_frequency, solid_check, solve_equilibrium)
from fishjax.validation import run_case
from fishjax.validation.solid_cases import LINEAR_KAPPA_H_OVER_ALPHA

MAT = Material(G=jnp.asarray(1e3), K0=jnp.asarray(1e4))


def test_linear_theory_constant():
    assert abs(LINEAR_KAPPA_H_OVER_ALPHA - 0.83262) < 1e-5


@pytest.mark.parametrize("name", ["patch-stretch", "patch-rotation", "mirror-symmetry"])
def test_exact_cases(name):
    r = run_case(name)
    assert r["passed"], r["metrics"]


@pytest.mark.slow
def test_compatible_arc():
    m = run_case("compatible-arc")["metrics"]
    assert m["kappa_error"] < 1e-5            # 1.5e-6 at 8 elements across
    assert m["order"] > 1.8 and m["energy_order"] > 1.8


def test_active_bending_small_alpha():
    r = run_case("active-bending")
    m = r["metrics"]
    assert r["passed"], m
    assert abs(m["kappa_h_over_alpha"] / 0.8326 - 1) < 0.02
    assert 1.7 < m["observed_order"] < 2.3
    assert m["K0_sensitivity"] < 1e-3


@pytest.mark.slow
def test_locking_elements_lose_the_bend():
    """The reason for the default element: full Q1 and P1 lock at K0/G = 10."""
    vals = {}
    for el in ("q1-sri", "q1", "p1"):
        vals[el] = run_case("active-bending", element=el, across=(4, 6, 8))["metrics"]["by_mesh"][0]
    assert abs(vals["q1-sri"] / LINEAR_KAPPA_H_OVER_ALPHA - 1) < 0.01
    assert vals["q1"] < 0.9 * vals["q1-sri"] and vals["p1"] < 0.7 * vals["q1-sri"]


def _deformed(mesh, seed=0, amp=0.004):
    rng = np.random.default_rng(seed)
    return jnp.asarray(mesh.X + amp * rng.standard_normal(mesh.X.shape))


@pytest.mark.slow
@pytest.mark.parametrize("element", ["q1-sri", "q1", "p1"])
def test_forces_are_minus_energy_gradient(element):
    mesh = make_beam_mesh(BeamGeometry(), 20, 3, element)
    x = _deformed(mesh)
    lam = jnp.asarray(1 - 0.2 * np.random.default_rng(1).random(mesh.iso.w.shape))
    f = internal_forces(mesh, x, MAT, lam)
    g = jax.grad(total_energy, argnums=1)(mesh, x, MAT, lam)
    np.testing.assert_allclose(f, -g, atol=1e-9 * float(jnp.max(jnp.abs(g))))
    # and against central finite differences of the energy, a few components
    e = lambda y: float(total_energy(mesh, y, MAT, lam))
    for node, comp in ((0, 0), (17, 1), (mesh.n_nodes - 1, 0)):
        d = jnp.zeros_like(x).at[node, comp].set(1e-6)
        fd = (e(x + d) - e(x - d)) / 2e-6
        assert abs(-float(f[node, comp]) - fd) < 1e-5 * max(1.0, abs(fd))
    # self-equilibrated: no net force, no net torque
    assert float(jnp.max(jnp.abs(f.sum(0)))) < 1e-9
    torque = jnp.sum(x[:, 0] * f[:, 1] - x[:, 1] * f[:, 0])
    assert abs(float(torque)) < 1e-9


def test_uniform_active_strain_is_stress_free():
    """Uniform F_a on a free body: equilibrium F = F_a, energy 0 (a patch test)."""
    mesh = make_beam_mesh(BeamGeometry(), 40, 4)
    lam = np.full(mesh.iso.w.shape, 0.9)
    x, _ = solve_equilibrium(mesh, MAT, lam, n_load=2)
    assert float(strain_energy(mesh, jnp.asarray(x), MAT, jnp.asarray(lam))) < 1e-9
    length = np.linalg.norm(x[mesh.tail_face].mean(0) - x[mesh.head_face].mean(0))
    assert abs(length - 0.9) < 1e-9                   # the body shortened by lambda_a = 0.9
    assert abs(float(jnp.min(jacobians(mesh, jnp.asarray(x)))) - 1) < 1e-9


def test_active_strain_reversibility():
    mesh = make_beam_mesh(BeamGeometry(), 40, 4)
    geom = mesh.geometry
    lam = Constant()(geom, mesh.iso.s, mesh.iso.Y, 0.0, 0.2, 0.0)
    x, _ = solve_equilibrium(mesh, MAT, lam, n_load=4)
    assert np.max(np.abs(x - mesh.X)) > 0.05
    back, _ = solve_equilibrium(mesh, MAT, np.ones_like(lam), x0=x, n_load=1)
    # back to the reference shape up to a rigid motion
    from fishjax.validation.solid_cases import _procrustes
    assert _procrustes(mesh.X, back) < 1e-9


def test_actuation_law_one_face_at_a_time():
    geom = BeamGeometry()
    act = Sinusoidal(period=2.0)
    s = jnp.asarray([0.3, 0.3, 0.05, 0.7])
    Y = jnp.asarray([geom.thickness, 0.0, geom.thickness, 0.0])
    # t = T/4: the left face contracts by alpha_L; the right face sees exp(-3) of it
    lam = act(geom, s, Y, 0.5, 0.2, 0.1)
    np.testing.assert_allclose(lam, [0.8, 1 - 0.2 * np.exp(-3), 1.0, 1.0], atol=1e-12)
    # t = 3T/4: the right face contracts by alpha_R, the left sees exp(-3) of it
    lam = act(geom, s, Y, 1.5, 0.2, 0.1)
    np.testing.assert_allclose(lam, [1 - 0.1 * np.exp(-3), 0.9, 1.0, 1.0], atol=1e-12)
    assert float(act(geom, s, Y, 0.0, 0.2, 0.1).min()) == 1.0


def _solid_run(mesh, params, n_chunks, every, act=Constant(), x0=None):
    step = make_solid_step(mesh, act)
    obs = lambda s, p: {"x": s.x, "p": jnp.sum(mesh.area[:, None] * s.v, axis=0)}
    return jax.jit(lambda s, p: rollout(step, s, p, n_chunks, every, obs, solid_check(mesh)))(
        init_solid_state(mesh, x0), params)


def test_damped_dynamics_relaxes_to_the_static_equilibrium():
    mesh = make_beam_mesh(BeamGeometry(), 40, 4)
    geom = mesh.geometry
    alpha = 0.1
    dt = 0.5 * 2 / max_frequency(mesh, MAT)
    params = SolidParams(material=MAT, alpha_l=jnp.asarray(alpha), alpha_r=jnp.asarray(0.0),
                         dt=jnp.asarray(dt), damping=jnp.asarray(20.0))
    final, status, _ = _solid_run(mesh, params, 50, int(np.ceil(1.5 / dt / 50)))
    assert int(status.code) == OK
    lam = Constant()(geom, mesh.iso.s, mesh.iso.Y, 0.0, alpha, 0.0)
    xs, _ = solve_equilibrium(mesh, MAT, lam)
    sel = (mesh.s[mesh.right] > 0.12) & (mesh.s[mesh.right] < 0.48)
    k_dyn = fit_circle(mesh.midline(np.asarray(final.x))[sel])[0]
    k_sta = fit_circle(mesh.midline(xs)[sel])[0]
    assert abs(k_dyn / k_sta - 1) < 1e-3


def test_undamped_dynamics_conserves_momentum_and_energy():
    mesh = make_beam_mesh(BeamGeometry(), 40, 4)
    act = Sinusoidal(period=0.2)
    params = SolidParams(material=MAT, alpha_l=jnp.asarray(0.1), alpha_r=jnp.asarray(0.05),
                         dt=jnp.asarray(1e-4))
    _, status, obs = _solid_run(mesh, params, 20, 100, act)
    assert int(status.code) == OK
    assert float(jnp.max(jnp.abs(obs["p"]))) < 1e-12
    # free vibration from a bent shape, no actuation: symplectic Euler keeps the total energy
    # bounded (no drift), with an oscillation that is first order in dt
    x0 = mesh.X + np.stack([0 * mesh.X[:, 0], 0.05 * mesh.X[:, 0] ** 2], 1)
    step = make_solid_step(mesh, Constant())
    ones = jnp.ones_like(jnp.asarray(mesh.iso.w))
    energy = lambda s: total_energy(mesh, s.x, MAT, ones) + 0.5 * jnp.sum(mesh.area[:, None] * s.v**2)
    e0 = float(energy(init_solid_state(mesh, x0)))
    errs = []
    for dt, every in ((1e-4, 50), (5e-5, 100)):
        p0 = SolidParams(material=MAT, alpha_l=jnp.asarray(0.0), alpha_r=jnp.asarray(0.0),
                         dt=jnp.asarray(dt))
        _, _, e = jax.jit(lambda s: rollout(step, s, p0, 40, every, lambda s, p: energy(s)))(
            init_solid_state(mesh, x0))
        errs.append(float(jnp.max(jnp.abs(e - e0))) / e0)
        assert abs(float(jnp.mean(e[20:]) - jnp.mean(e[:20]))) < 0.02 * e0   # no drift
    assert errs[0] < 0.1 and 1.6 < errs[0] / errs[1] < 2.6


def test_inverted_or_diverged_elements_are_flagged():
    mesh = make_beam_mesh(BeamGeometry(), 40, 4)
    omega = max_frequency(mesh, MAT)
    good = SolidParams(material=MAT, alpha_l=jnp.asarray(0.1), alpha_r=jnp.asarray(0.0),
                       dt=jnp.asarray(0.9 * 2 / omega))
    bad = SolidParams(material=MAT, alpha_l=jnp.asarray(0.1), alpha_r=jnp.asarray(0.0),
                      dt=jnp.asarray(1.3 * 2 / omega))
    _, st_good, _ = _solid_run(mesh, good, 20, 50)
    final, st_bad, obs = _solid_run(mesh, bad, 20, 50)
    assert int(st_good.code) == OK
    assert int(st_bad.code) in (INVERTED, NONFINITE) and 0 < int(st_bad.step) <= 1000
    assert np.all(np.isfinite(np.asarray(final.x))) and np.all(np.isfinite(np.asarray(obs["x"])))


def test_vmap_over_material():
    mesh = make_beam_mesh(BeamGeometry(), 20, 3)
    step = make_solid_step(mesh, Constant())
    Gs = jnp.asarray([500.0, 1000.0, 2000.0])

    def run(G):
        p = SolidParams(material=Material(G=G, K0=jnp.asarray(1e4)), alpha_l=jnp.asarray(0.1),
                        alpha_r=jnp.asarray(0.0), dt=jnp.asarray(1e-4), damping=jnp.asarray(5.0))
        return jax.lax.fori_loop(0, 200, lambda i, s: step(s, p), init_solid_state(mesh)).x

    batched = jax.jit(jax.vmap(run))(Gs)
    for i, G in enumerate(Gs):
        np.testing.assert_allclose(batched[i], run(G), atol=1e-12)
    assert float(jnp.max(jnp.abs(batched[0] - batched[2]))) > 1e-4


@pytest.mark.parametrize("build,name", [
    (lambda: Material(G=jnp.asarray(0.0), K0=jnp.asarray(1e4)), "G"),
    (lambda: Material(G=jnp.asarray(1e3), K0=jnp.asarray(-1.0)), "K0"),
    (lambda: SolidParams(material=MAT, alpha_l=jnp.asarray(1.0), alpha_r=jnp.asarray(0.0),
                         dt=jnp.asarray(1e-4)), "alpha_L"),
    (lambda: SolidParams(material=MAT, alpha_l=jnp.asarray(0.1), alpha_r=jnp.asarray(-0.1),
                         dt=jnp.asarray(1e-4)), "alpha_R"),
    (lambda: BeamGeometry(delta=0.95), "delta"),
    (lambda: BeamGeometry(delta=0.0), "delta"),
    (lambda: BeamGeometry(thickness=0.0), r"thickness \(h\)"),
    (lambda: make_beam_mesh(BeamGeometry(), 40, 2), "n_across"),
])
def test_bad_input(build, name):
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        build()


@pytest.mark.slow
def test_active_bending_cli(capsys):
    from fishjax.cli import main
    import json
    assert main(["validate", "active-bending", "--alpha", "0.02"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["parameters"]["alpha"] == 0.02 and out["passed"]
    assert abs(out["metrics"]["kappa_h_over_alpha"] - 0.8326) < 0.02 * 0.8326


def test_clamped_cantilever_under_a_tip_load_matches_timoshenko():
    """Head face clamped, a dead load F spread over the tail face: the tip deflects by
    Timoshenko's ``F L^3 / (3 E' I) + F L / (kappa G h)`` (plane strain ``E' = 4 G (G + K0)
    / (2 G + K0)``, the linearised Lame constants being G and K0) to 0.1% at 160 x 8
    elements, and Newton with the exact tangent needs three iterations."""
    G, K0, h, F = 1e3, 1e4, 0.05, 1e-3
    mesh = make_beam_mesh(BeamGeometry(thickness=h), 160, 8)
    loads = face_loads(mesh, mesh.tail_face, (0.0, -F / h))
    np.testing.assert_allclose(loads.sum(0), [0.0, -F], rtol=1e-14)
    mat = Material(G=jnp.asarray(G), K0=jnp.asarray(K0))
    x, info = solve_equilibrium(mesh, mat, None, clamped=mesh.head_face, loads=loads, n_load=1)
    tip = x[mesh.tail_face, 1].mean() - mesh.X[mesh.tail_face, 1].mean()
    E = 4 * G * (G + K0) / (2 * G + K0)
    timoshenko = -F / (3 * E * h**3 / 12) - F / (5 / 6 * G * h)
    assert abs(tip / timoshenko - 1) < 1e-3, tip / timoshenko
    assert info["iterations"] == [3]
    h1 = info["history"][0]                         # relative residuals: quadratic at the end
    assert h1[-1] < 1e-7 and h1[-1] < 10 * h1[-2] ** 2, h1
    np.testing.assert_allclose(x[mesh.head_face], mesh.X[mesh.head_face], atol=0)
    with pytest.raises(ValueError, match="loads must be zero on a free body"):
        solve_equilibrium(mesh, mat, None, loads=loads)
    with pytest.raises(ValueError, match="clamped must be node indices"):
        solve_equilibrium(mesh, mat, None, clamped=[mesh.n_nodes], loads=loads)
    with pytest.raises(RuntimeError, match="max_iter = 1 iterations"):
        solve_equilibrium(mesh, mat, None, clamped=mesh.head_face, loads=loads, max_iter=1)
