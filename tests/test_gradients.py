"""Gradients of the objectives through the closed-loop rollout, Pareto stationarity and
refinement with optax."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fishjax.controller import ControllerConfig
from fishjax.gradients import (min_norm_combination, make_objective_jacobian,
                               pareto_stationarity, project_on_bounds, refine,
                               scalarised_value)
from fishjax.optimize import RunLog
from fishjax.target import Sinusoidal
from fishjax.population import TrackingScene
from fishjax.runner import GRADIENT, OK
from fishjax.validation.coupled_cases import small_scene

DT = 0.01 / 17
G0 = [0.1, 0.01, 0.05, 0.05, 0.0, 0.01]
G1 = [0.3, 0.02, 0.5, 0.1, 0.01, 0.2]


def _scene(t_end=0.12):
    cfg = small_scene(n_per=16, period=0.04, solid_update="implicit")
    ctrl = ControllerConfig(period=0.04, dt_c=0.01, t_forward=0.02, t_heading=0.04)
    return TrackingScene(swimmer=cfg, controller=ctrl, target=Sinusoidal(), t_end=t_end,
                         target_offset=(1.0, 0.3), steps_per_control=17)


def _batched(jac):
    return jax.jit(jax.vmap(jac, in_axes=(0, 0, None, None, None)))


REST = (jnp.asarray(DT), jnp.asarray(1e3), jnp.asarray(1e4))


@pytest.fixture(scope="module")
def forward_jacobian():
    """The scene and its batched forward-mode Jacobian, compiled once for batches of 3."""
    scene = _scene()
    return scene, _batched(make_objective_jacobian(scene, "forward"))


@pytest.mark.slow
def test_batch_jacobian_equals_its_members_and_finite_differences_and_a_flag_stays_put(
        forward_jacobian):
    """The sanity check of an evolutionary result: d(e, C_ot, E)/d(gains) through the
    closed-loop rollout (implicit solid update, both PID loops on) in forward and reverse
    mode and against central differences; a diverging member is flagged, its Jacobian
    zero, its batch-mates untouched."""
    scene, fwd = forward_jacobian
    genomes = jnp.asarray([G0, G1, G0])
    # the third member runs at Re = 1e-3: explicit viscosity far above its limit, it diverges
    re = jnp.asarray([500.0, 500.0, 1e-3])
    F, J, st = fwd(genomes, re, *REST)
    assert [int(c) for c in st.code[:2]] == [OK, OK] and int(st.code[2]) not in (OK, GRADIENT)
    assert np.all(np.asarray(J[2]) == 0) and np.all(np.isfinite(np.asarray(J)))
    assert float(jnp.min(jnp.abs(J[0, :, 0]))) > 1e-5      # k_p,position moves every objective
    # each member's Jacobian is its own: the same in another batch, at another place, with
    # healthy batch-mates instead of the diverging one
    # (re keeps the dtype and weak type of the first call's: the compiled program is reused)
    healthy = re.at[2].set(500.0)
    F2, J2, st2 = fwd(genomes[jnp.asarray([1, 0, 1])], healthy, *REST)
    np.testing.assert_allclose(J2[1], J[0], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(J2[0], J[1], rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(F2[:2], F[jnp.asarray([1, 0])], rtol=1e-12)
    # central differences in k_p,position and k_p,heading, from the objectives the same
    # program returns at the perturbed genomes
    eps = 1e-4
    for k in (0, 3):
        d = jnp.zeros(6).at[k].set(eps)
        Fp, _, stp = fwd(jnp.stack([genomes[0] + d, genomes[0] - d, genomes[0]]), healthy, *REST)
        assert [int(c) for c in stp.code] == [OK, OK, OK]
        fd = (Fp[0] - Fp[1]) / (2 * eps)
        assert float(jnp.max(jnp.abs(fd))) > 1e-6
        np.testing.assert_allclose(J[0, :, k], fd, rtol=2e-4,
                                   atol=1e-4 * float(jnp.max(jnp.abs(fd))))
    # reverse mode through the two-level checkpointed rollout (12 control intervals in
    # segments of 5: two segments and a remainder of 2): the same Jacobian and flag
    Fr, Jr, str_ = _batched(make_objective_jacobian(scene, "reverse", checkpoint=5))(
        genomes, re, *REST)
    np.testing.assert_allclose(Jr[:2], J[:2], rtol=1e-8, atol=1e-10 * float(jnp.max(jnp.abs(J))))
    assert int(str_.code[2]) == int(st.code[2]) and np.all(np.asarray(Jr[2]) == 0)


def test_min_norm_combination_is_the_exact_minimum_over_the_simplex():
    rng = np.random.default_rng(3)
    grid = [np.array(l) / 60 for l in itertools.product(range(61), repeat=3) if sum(l) == 60]
    for trial in range(20):
        G = rng.normal(size=(3, 6)) + (trial % 2) * 2.0      # odd trials: one shared side
        lam, d = min_norm_combination(G)
        assert abs(lam.sum() - 1) < 1e-12 and np.all(lam >= 0)
        np.testing.assert_allclose(d, lam @ G, atol=1e-12)
        brute = min(np.linalg.norm(l @ G) for l in grid)
        assert np.linalg.norm(d) <= brute + 1e-12
        assert np.linalg.norm(d) > brute - 0.05 * np.linalg.norm(G)   # the grid's resolution
        # the direction -d lowers every objective whose gradient it combines (d != 0)
        if np.linalg.norm(d) > 1e-9:
            assert np.all(G @ d >= np.dot(d, d) - 1e-9)
    # opposed gradients: stationary
    lam, d = min_norm_combination(np.array([[1.0, 0], [-1.0, 0], [0, 1.0]]))
    assert np.linalg.norm(d) < 1e-12 and lam[2] < 1e-12


def test_projection_drops_the_components_that_leave_the_bounds():
    G = np.array([[1.0, -1.0, 1.0, -1.0, 2.0, 0.0]])
    z = np.array([0.0, 0.0, 1.0, 1.0, 0.5, 0.0])
    np.testing.assert_array_equal(project_on_bounds(G, z), [[0.0, -1.0, 1.0, 0.0, 2.0, 0.0]])


LOWER, UPPER = np.zeros(6), np.array([0.5, 0.05, 2.0, 0.2, 0.02, 1.0])
CENTRES = np.array([[0.2, 0.5, 0.5, 0.5, 0.5, 1.3], [0.8, 0.5, 0.5, 0.5, 0.5, -0.4],
                    [0.5, 0.9, 0.1, 0.5, 0.5, 0.5]])


def _quadratic_jacobian(calls=None, fail_after=None):
    """Objectives 1 + |z - c_i|^2 in the normalised gains, with their exact Jacobian; two
    centres lie outside the box."""

    def jacobian(X):
        if calls is not None:
            calls.append(1)
            if fail_after is not None and len(calls) > fail_after:
                raise KeyboardInterrupt
        z = (np.asarray(X) - LOWER) / (UPPER - LOWER)
        diff = z[:, None, :] - CENTRES[None]
        F = 1 + np.sum(diff ** 2, axis=-1)
        J = 2 * diff / (UPPER - LOWER)
        return F, J, np.zeros(len(X), np.int32)

    return jacobian


def test_refinement_stays_in_bounds_lowers_its_objective_and_resumes(tmp_path):
    X0 = LOWER + np.array([[0.5, 0.5, 0.5, 0.5, 0.5, 0.5],
                           [0.9, 0.1, 0.3, 0.6, 0.4, 0.95]]) * (UPPER - LOWER)
    jac = _quadratic_jacobian()
    F0 = jac(X0)[0]
    for method in ("mgd", "weighted", "chebyshev"):
        out = refine(jac, X0, LOWER, UPPER, method=method, steps=20, learning_rate=0.05)
        assert np.all(out["X"] >= LOWER) and np.all(out["X"] <= UPPER)
        F = out["F"][-1]
        value = lambda f: scalarised_value(method, f, out["F_ref"], out["weights"], out["ideal"])
        best = out["F"][out["best"], [0, 1]]
        assert np.all(value(best) <= value(F0))
        # member 1 starts far from the front, member 0 near it
        assert value(best)[1] < value(F0)[1] - 0.05
        if method == "mgd":      # plain steps along a common descent direction: dominate
            assert np.all(F <= F0) and np.all(F[1] < F0[1] - 0.1)
            assert np.all(out["best"] == 20)
    # the projection holds at the bound the weighted sum pushes against (gain 6, z -> 1)
    out = refine(jac, X0, LOWER, UPPER, method="weighted", weights=[1.0, 0.0, 0.0], steps=60,
                 learning_rate=0.05)
    assert np.allclose(out["X"][-1, :, 5], UPPER[5]) and np.all(out["X"][:, :, 5] <= UPPER[5])
    # stationarity: member 0 near it, member 1 far; the direction lowers all three objectives
    st = pareto_stationarity(X0, F0, jac(X0)[1], LOWER, UPPER)
    assert st["norm"][0] < 0.05 and st["norm"][1] > 0.3
    step = X0 + 0.01 * st["direction"] * (UPPER - LOWER)
    assert np.all(jac(step)[0] < F0)
    # resume: interrupted after 3 Jacobians, rerun with the same settings -> the same steps
    path = str(tmp_path / "run.h5")
    meta = {"method": "mgd", "steps": 6}
    full = refine(jac, X0, LOWER, UPPER, steps=6)
    calls = []
    with pytest.raises(KeyboardInterrupt):
        refine(_quadratic_jacobian(calls, fail_after=3), X0, LOWER, UPPER, steps=6,
               log=RunLog(path, meta, 2, group="refine", jacobian=True))
    calls2 = []
    again = refine(_quadratic_jacobian(calls2), X0, LOWER, UPPER, steps=6,
                   log=RunLog(path, meta, 2, group="refine", jacobian=True))
    assert len(calls2) == 4                        # 7 Jacobians in all, 3 of them replayed
    np.testing.assert_array_equal(again["X"], full["X"])
    with pytest.raises(ValueError, match="different configuration"):
        RunLog(path, {**meta, "steps": 7}, 2, group="refine", jacobian=True)


def test_refinement_through_the_rollout_lowers_the_weighted_objective(forward_jacobian):
    """Two projected Adam steps from non-stationary genomes on the coupled scene: the
    weighted sum of each member's relative objectives goes down."""
    _, fwd = forward_jacobian

    def jacobian(X):
        F, J, st = fwd(jnp.asarray(X), jnp.full(3, 500.0), *REST)
        return np.asarray(F), np.asarray(J), np.asarray(st.code)

    out = refine(jacobian, np.asarray([G1, G0, [0.2, 0.0, 1.0, 0.15, 0.0, 0.5]]), LOWER, UPPER,
                 method="weighted", weights=[1 / 3, 1 / 3, 1 / 3], steps=2, learning_rate=0.01)
    s = np.sum(out["F"] / out["F_ref"], axis=2) / 3
    assert np.all(s[1] < s[0]) and np.all(s[2] < s[0])
    assert np.all(out["flags"] == 0)
