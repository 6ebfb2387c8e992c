"""Closed-loop tracking rollouts of PID genomes, batched."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fishjax.controller import ControllerConfig
from fishjax.coupling import SwimParams, make_swim_step, swim_check
from fishjax.material import Material
from fishjax.population import (PENALTY, TrackingScene, make_batch_rollout,
                                make_tracking_rollout)
from fishjax.runner import OK, step_through
from fishjax.validation.coupled_cases import small_scene

DT = 2e-5


def _scene(t_end=0.2, solid_update="explicit"):
    cfg = small_scene(n_per=16, solid_update=solid_update)
    ctrl = ControllerConfig(period=cfg.actuation.period, dt_c=0.01, t_forward=0.05,
                            t_heading=0.1)
    return TrackingScene(swimmer=cfg, controller=ctrl, t_end=t_end,
                         steps_per_control=int(round(0.01 / DT)))


def test_a_failed_rollout_keeps_its_last_healthy_state_and_stepping_it_finds_the_failing_step():
    # Re = 1e-3: explicit viscosity far above its limit, the rollout fails in a few steps;
    # the implicit solid update, so the stepping follows the factorisation schedule
    scene = _scene(t_end=0.03, solid_update="implicit")
    spc = scene.steps_per_control
    genome = jnp.asarray([0.1, 0.0, 0.0, 0.1, 0.0, 0.0])
    record = lambda s, p: {"x": s.x, "alpha": jnp.stack([p.alpha_l, p.alpha_r])}
    _, diag, st = jax.jit(make_tracking_rollout(scene, health=True, keep_state=True,
                                                record=record))(
        genome, jnp.asarray(1e-3), jnp.asarray(DT), jnp.asarray(1e3), jnp.asarray(1e4))
    fail, kept = int(st.step), diag["state"]
    assert int(st.code) != OK and fail % spc == 0
    # the state kept is the one at the start of the failing control interval, finite
    assert int(kept.n) == fail - spc
    assert all(bool(jnp.all(jnp.isfinite(a))) for a in jax.tree.leaves(kept))
    # the watched body speed and multiplier are the kept state's once it is frozen
    assert diag["node_speed"].shape == diag["multiplier"].shape == (scene.n_control,)
    np.testing.assert_allclose(diag["node_speed"][-1], jnp.max(jnp.linalg.norm(kept.v, axis=1)))
    np.testing.assert_allclose(diag["multiplier"][-1], jnp.max(jnp.linalg.norm(kept.lam, axis=1)))
    # what `record` asked for, at every control interval: the kept state's nodes at the
    # last, the interval's controller output
    rec = diag["recorded"]
    assert rec["x"].shape == (scene.n_control,) + kept.x.shape
    np.testing.assert_array_equal(rec["x"][-1], kept.x)
    np.testing.assert_array_equal(rec["alpha"], jnp.stack([diag["alpha_l"], diag["alpha_r"]], 1))
    k = fail // spc - 1
    p = SwimParams(re=1e-3, dt=DT, material=Material(G=1e3, K0=1e4),
                   alpha_l=diag["alpha_l"][k], alpha_r=diag["alpha_r"][k])
    seen, failing = step_through(make_swim_step(scene.swimmer), kept, p, spc,
                                 swim_check(scene.swimmer),
                                 lambda s, p: {"u": jnp.max(jnp.abs(s.flow.u))})
    # one record a step, consecutive, healthy until the last, which fails inside the interval
    assert [r["step"] for r in seen] == list(range(int(kept.n) + 1, int(kept.n) + 1 + len(seen)))
    assert [r["code"] for r in seen[:-1]] == [OK] * (len(seen) - 1) and seen[-1]["code"] != OK
    assert int(kept.n) < seen[-1]["step"] <= fail
    # and the failing step's stages, in the step's order, end in the state it returned
    assert list(failing) == ["force", "u_star", "u_at_points", "v", "lam", "x", "residual",
                             "force_change", "u_new", "state"]
    assert int(failing["state"].n) == seen[-1]["step"]
    # the observations say how: the flow's top speed grew step by step, by orders of magnitude
    u = [r["u"] for r in seen]
    assert all(b > a for a, b in zip(u, u[1:])) and u[-1] > 1e6 * u[0]


@pytest.mark.slow
def test_batched_rollout_single_trace_matches_single_and_flags_divergence():
    scene = _scene()
    run = make_tracking_rollout(scene)
    traces = []

    def counted(*args):
        traces.append(1)
        return run(*args)

    batched = jax.jit(jax.vmap(counted))
    genomes = jnp.asarray([[0.1, 0.0, 0.0, 0.1, 0.0, 0.0], [0.3, 0.01, 0.5, 0.05, 0.0, 0.2],
                           [0.1, 0.0, 0.0, 0.1, 0.0, 0.0]])
    n = genomes.shape[0]
    res = lambda r: (jnp.asarray(r), jnp.full(n, DT), jnp.full(n, 1e3), jnp.full(n, 1e4))
    # the third member runs at Re = 1e-3: explicit viscosity far above its limit, it diverges
    obj, diag, st = batched(genomes, *res([500.0, 500.0, 1e-3]))
    obj2, _, _ = batched(genomes[jnp.asarray([1, 0, 2])], *res([500.0, 500.0, 1e-3]))
    assert len(traces) == 1                                   # one compile per scene
    assert obj.shape == (3, 3) and diag["alpha_l"].shape == (3, scene.n_control)
    assert [int(c) for c in st.code[:2]] == [OK, OK] and int(st.code[2]) != OK
    # when: the step count at the end of the control interval whose check failed
    fail_step = int(st.step[2])
    assert [int(s) for s in st.step[:2]] == [-1, -1]
    assert 0 < fail_step <= scene.n_control * scene.steps_per_control
    assert fail_step % scene.steps_per_control == 0
    assert np.all(np.asarray(obj[2]) == PENALTY) and np.all(np.isfinite(np.asarray(obj[:2])))
    # the healthy members are unaffected by their diverging neighbour and by their order
    single = jax.jit(run)(genomes[0], jnp.asarray(500.0), jnp.asarray(DT), jnp.asarray(1e3),
                          jnp.asarray(1e4))[0]
    np.testing.assert_allclose(obj[0], single, rtol=1e-10)
    # watching the health check's quantities changes nothing and sees a healthy body
    watched, seen, _ = jax.jit(make_tracking_rollout(scene, health=True))(
        genomes[0], jnp.asarray(500.0), jnp.asarray(DT), jnp.asarray(1e3), jnp.asarray(1e4))
    np.testing.assert_array_equal(watched, single)
    assert seen["j_min"].shape == seen["cfl"].shape == (scene.n_control,)
    assert 0.5 < float(seen["j_min"].min()) <= 1.0 + 1e-6 and 0 < float(seen["cfl"].max()) < 0.5
    assert 0 <= float(seen["solve_residual"][-1]) < 1e-3
    np.testing.assert_allclose(obj2[1], obj[0], rtol=1e-10)
    # objectives: a positive tracking error about the 1 L start offset, positive energy
    assert 0.8 < float(obj[0, 0]) < 1.6 and float(obj[0, 2]) > 0
    # the controller really drives the muscles: the gains change the actuation history
    assert float(jnp.max(jnp.abs(diag["alpha_r"][0] - diag["alpha_r"][1]))) > 1e-3


def test_a_batch_runs_its_genomes_vmapped_or_each_alone_as_vectorize_says():
    """``vectorize = 1``: every genome of a batch gets the bits of its own rollout, in any
    batch and order; 0 (one vmapped call) and 2 (two at a time) give the same objectives to
    round-off; a bad value is refused by name."""
    scene = _scene(t_end=0.05)
    genomes = jnp.asarray([[0.1, 0.0, 0.0, 0.1, 0.0, 0.0], [0.3, 0.01, 0.5, 0.05, 0.0, 0.2],
                           [0.2, 0.0, 1.0, 0.0, 0.0, 0.5]])
    args = tuple(jnp.asarray(v) for v in (500.0, DT, 1e3, 1e4))
    alone = jax.jit(make_tracking_rollout(scene))
    each = np.stack([np.asarray(alone(g, *args)[0]) for g in genomes])
    by = {v: jax.jit(make_batch_rollout(scene, v)) for v in (0, 1, 2)}
    np.testing.assert_array_equal(by[1](genomes, *args)[0], each)
    np.testing.assert_array_equal(by[1](genomes[::-1], *args)[0], each[::-1])
    for v in (0, 2):
        np.testing.assert_allclose(by[v](genomes, *args)[0], each, rtol=1e-10)
    with pytest.raises(ValueError, match="vectorize must be an integer >= 0"):
        make_batch_rollout(scene, -1)


SHARD_SCRIPT = """
import os, sys, json
devices, workers = int(sys.argv[1]), int(sys.argv[2])
os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=" + str(devices)
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
from fishjax.evaluation import make_population_evaluator
from fishjax.tracking import tracking_setup
cfg = tracking_setup("quick", t_end=0.05, cells_per_length=16, box=[2.0, 1.0], dtype="float64",
                     jump_correction=False,
                     pop_size=3, batch=2)
ev = make_population_evaluator(cfg, workers=workers)
X = np.array([[0.1, 0, 0, 0.1, 0, 0], [0.3, 0.01, 0.5, 0.05, 0, 0.2], [0.2, 0, 1, 0, 0, 0.5]])
F, flags = ev(X)
print(json.dumps({"devices": jax.device_count(), "workers": ev.workers, "F": F.tolist(),
                  "flags": flags.tolist(), "failed_at": ev.last_failed_at.tolist()}), flush=True)
if len(sys.argv) > 3:                  # hang with the workers alive, to be killed
    import time
    time.sleep(600)
"""


def _shard_run(tmp_path, *args):
    import json
    import subprocess
    import sys
    script = tmp_path / "shard.py"
    script.write_text(SHARD_SCRIPT)
    res = subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True,
                         text=True, check=True, timeout=300)
    return json.loads(res.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_population_sharded_over_two_devices_or_two_workers_matches_one(tmp_path):
    """Two pinned worker processes run the same batches as one process, and two devices
    split each batch, each device running its genomes one after another (the default
    `vectorize` on a CPU): the same bits."""
    one = _shard_run(tmp_path, 1, 1)
    two_devices = _shard_run(tmp_path, 2, 1)
    two_workers = _shard_run(tmp_path, 1, 2)
    assert one["devices"] == 1 and two_devices["devices"] == 2
    assert two_workers["workers"] == 2
    assert two_workers["F"] == one["F"] == two_devices["F"]
    assert two_devices["flags"] == two_workers["flags"] == [0, 0, 0]
    for run in (one, two_devices, two_workers):          # healthy: no failure time, each engine
        assert len(run["failed_at"]) == 3 and np.isnan(run["failed_at"]).all()


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux)."""
    out = []
    for task in os.listdir(f"/proc/{pid}/task"):
        for child in map(int, open(f"/proc/{pid}/task/{task}/children").read().split()):
            out += [child] + _descendants(child)
    return out


@pytest.mark.slow
def test_population_workers_die_with_a_killed_parent(tmp_path):
    import subprocess
    import sys
    import time
    script = tmp_path / "shard.py"
    script.write_text(SHARD_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script), "1", "2", "hang"],
                            stdout=subprocess.PIPE, text=True)
    assert '"workers": 2' in proc.stdout.readline()      # evaluated on 2 live workers
    children = _descendants(proc.pid)                     # the workers and their nannies
    assert len(children) >= 4
    proc.kill()
    proc.wait()
    deadline = time.time() + 10
    while time.time() < deadline and any(os.path.exists(f"/proc/{c}") for c in children):
        time.sleep(0.1)
    alive = [c for c in children if os.path.exists(f"/proc/{c}")
             and open(f"/proc/{c}/stat").read().split()[2] != "Z"]
    assert alive == []


def test_population_workers_must_be_a_positive_integer():
    import pytest

    from fishjax.evaluation import make_population_evaluator
    from fishjax.tracking import tracking_setup
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        make_population_evaluator(tracking_setup("quick"), workers=0)


@pytest.mark.slow
def test_the_jump_corrected_swimmer_runs_vmapped_as_alone():
    """The tracking presets' constraint (the jump correction, on by default) in a batch:
    one vmapped call gives each genome's objectives of its own rollout to round-off, and
    they differ from the kernel's constraint (a body 3.2 cells thick, as the presets')."""
    from fishjax.tracking import tracking_scene, tracking_setup

    cfg = dict(t_end=0.05, cells_per_length=32, thickness=0.1, box=[2.0, 1.0],
               dtype="float64", t_forward=0.0, t_heading=0.0)
    genomes = jnp.asarray([[0.3, 0.01, 0.5, 0.05, 0.0, 0.2], [0.2, 0.0, 1.0, 0.0, 0.0, 0.5]])
    out = {}
    for jump in (True, False):
        scene, dt = tracking_scene(tracking_setup("quick", jump_correction=jump, **cfg))
        assert scene.swimmer.jump_correction is jump
        args = tuple(jnp.asarray(v) for v in (500.0, dt, 1e3, 1e4))
        out[jump] = [np.asarray(jax.jit(make_batch_rollout(scene, v))(genomes, *args)[0])
                     for v in ((0, 1) if jump else (1,))]
    np.testing.assert_allclose(out[True][0], out[True][1], rtol=1e-10)
    assert np.all(np.isfinite(out[True][0])) and np.all(out[True][0][:, 2] > 0)
    assert np.max(np.abs(out[True][1] - out[False][0]) / np.abs(out[False][0])) > 1e-4
