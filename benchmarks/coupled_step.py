"""The coupled step against the flow step, and how large a time step its answers allow.

    python benchmarks/coupled_step.py timing      # ms per step, side by side, one core
    python benchmarks/coupled_step.py timing-calibrated  # the default swimmer's step, and the previous
    python benchmarks/coupled_step.py accuracy    # work-precision in dt (resumable)
    python benchmarks/coupled_step.py refresh     # one factorisation for R steps: error and cost (resumable)
    python benchmarks/coupled_step.py refresh-calibrated [GRID ...]  # the default swimmer at large dt, small R
    python benchmarks/coupled_step.py stability   # stiff and extreme scenes at 1x, 2x the default dt
    python benchmarks/coupled_step.py stability-calibrated [N [R]]  # the default swimmer (1/128) [at T / N, refresh R]
    python benchmarks/coupled_step.py parts       # where the step's time goes (1/64, one core)
    python benchmarks/coupled_step.py parts-calibrated  # the same for the default swimmer (1/128)
    python benchmarks/coupled_step.py power       # the power on the fluid: points or grid
    python benchmarks/coupled_step.py jump        # the jump-corrected constraint's cost
    python benchmarks/coupled_step.py subset [GRID ...]  # the accuracy sweep at coupling_stride (2, 2)
    python benchmarks/coupled_step.py calibrated [GRID ...] [--alpha A ...]  # the default swimmer
    python benchmarks/coupled_step.py turning-calibrated [GRID ...]  # its yaw over dt, open loop
    python benchmarks/coupled_step.py table       # redraw the tables from the JSON

**timing**: the h = 0.05 swimmer (fishjax.scene.H005, box 3 x 1.5, float32, one process pinned to one core) at
h_E = 1/64 and 1/128; each solid update's step and the flow step alone on the same grid,
jitted rollouts of 200 steps (``fishjax.rollout``, so the implicit update's factorisation
serves ``refresh`` steps as in any rollout), compiled first, then timed in 7 interleaved
rounds (each variant once per round, the best kept). ``implicit-cg`` is the matrix-free
CG update (24 iterations), ``implicit`` the assembled tangent with the exact
block-tridiagonal solve, factorised every step (refresh 1) or at the default refresh
(one factorisation per 0.005 time units, the rule when they ran: 12 at 1/64, 23 at 1/128),
all at the default dt = 8 / omega_max. Records ``{impl, refresh, nx, ny, nodes,
coupled_ms, fluid_ms, ratio, dt, wall_s_per_time_unit}`` with ``wall_s_per_time_unit =
coupled_ms / dt / 1000``.

**accuracy**: the alpha0 = 0.15 and 0.25 swimmers at h = 0.05 and 0.03, h_E = 1/64 and
1/128, t = 8, U and E over t = 4-8, C_ot and the interface loss over the run, at
dt = 0.02 / k for k in a sweep (so the 0.02 sampling is a whole number of steps), each
against the smallest-dt run of the same scene (k = 80, dt = 2.5e-4; k = 160 for the
seed's swimmer at 1/64 and 1/128, where 2.5e-4 is itself not converged), and the seed's
swimmer at k = 160 on 1/96 and 1/192 too (its grid study). ``u_peak``: the largest
``|u - U|`` seen (from the CFL series). One line per run is printed, the JSON rewritten
after each (a killed run resumes where it stopped).

**subset**: the same for the multiplier at ``coupling_stride = (2, 2)`` (docs/method.md
3.4): the seed's thickness, alpha0 = 0.15 and 0.25 at 1/64 and 1/128 over dt, and the
alpha0 = 0.15 swimmer at k = 160 from 1/64 to 1/256 (the grid study); ``subset 64 128``
runs only the grids named, so two processes can share it.

**calibrated**: the same sweep for fishjax's default swimmer (``SwimSetup()``: h = 0.025,
bilinear kernel, multiplier at stride 2 x 2) in the tracking study's box 3 x 1.5,
alpha0 = 0.15 (the seed's gait) and 0.2 (the study's alpha_max) at h_E = 1/128 (the quick
preset's grid) and 1/192 (the study preset's), each against its own k = 320
(dt = 6.25e-5); k = 50 is the default dt T / 5000 (with its refresh and refinement; the
records say which), k = 92 and 138 the previous default 8 / omega_max of the two grids to
within 0.1%. The records without ``refresh`` ran with one factorisation per 0.005 time
units and no refinement (the defaults before T / 5000).

**refresh**: the alpha0 = 0.15 and 0.25 swimmers (h = 0.05) at h_E = 1/64 and 1/128, the
default dt, t = 8, with one factorisation of the implicit system serving R steps
(``Implicit(refresh=R)``), U and E over t = 4-8 and the work on the fluid, each against
R = 1 (a factorisation every step) of the same scene; ``wall_s`` includes the compile.

**stability**: the G x K0 map (G 1e2-1e4, K0 1e3-1e5), alpha0 = 0.4, Re = 50, Re = 5000 at
h_E = 1/64 from rest to t = 4, at the default dt and at 2x it; stable = no health flag in
either run and their per-period peak strain energies within 25%.
``stability-calibrated`` runs the same map for the default swimmer at h_E = 1/128 (box
3 x 1.5), at its default step; ``stability-calibrated N [R]`` at ``dt = T / N`` within
the flow's limits, uncapped, with one factorisation per R steps (the candidate T / 5000
before its cap and refinement, kept as parts ``stability_calibrated_per_period*``; the
previous default's map is part ``stability_calibrated_8_omega``; docs/method.md 3.4).

**refresh-calibrated**: the default swimmer at dt = 5e-4 and 1e-3 with one factorisation
per 1 or 4 steps (:data:`REFRESH_CALIBRATED`), t = 8 as in the accuracy sweep, beside its
rows at the default refresh.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "coupled_step.json")


def _load():
    return json.load(open(OUT)) if os.path.exists(OUT) else {"timing": [], "accuracy": [], "stability": []}


def _save(part: str, records, **extra):
    """Write one part of the results (re-reading the others, so that the parts can run
    side by side in two processes)."""
    data = _load()
    data[part] = records
    data.update(extra)
    tmp = OUT + ".tmp"
    json.dump(data, open(tmp, "w"), indent=1)
    os.replace(tmp, OUT)


#: Timing rounds; every variant is timed once per round, the best kept.
REPEATS = 7


def _compiled(step, state, params, n: int):
    """A jitted rollout of `n` steps of `step` from `state`, compiled and run once; returns
    a callable that runs it again and waits for the result."""
    import jax
    from fishjax.runner import jit_rollout, rollout

    run = jit_rollout(lambda s: rollout(step, s, params, 1, n)[0])
    jax.block_until_ready(run(state))
    return lambda: jax.block_until_ready(run(state))


def _interleaved_best(runs: dict) -> dict:
    """The best wall time (s) of each callable of `runs` over :data:`REPEATS` rounds, each
    run once per round, so that noise hits all alike."""
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(REPEATS):
        for k, run in runs.items():
            t0 = time.perf_counter()
            run()
            best[k] = min(best[k], time.perf_counter() - t0)
    return best


def _warm_state(config, params):
    """The scene's float32 state at t = 0.19 from rest (the timed runs' start)."""
    import jax
    from fishjax.coupling import init_swim_state, make_swim_step
    from fishjax.runner import rollout

    state = init_swim_state(config, params, dtype="float32")
    warm = int(round(0.19 / float(params.dt)))
    return jax.jit(lambda s: rollout(make_swim_step(config), s, params, 1, warm)[0])(state)


#: ``timing-calibrated``: the default swimmer at its default step (dt = T / 5000, one
#: factorisation per ``refresh_for`` steps, one refinement of each solve) and at the
#: previous default (dt = 8 / omega_max, one factorisation per 0.005 time units, no
#: refinement); ``unrefined`` is the default without its refinement.
TIMING_CALIBRATED = ("default", "unrefined", "previous")


def _unrefined(config):
    return dataclasses.replace(config, solid_update=dataclasses.replace(
        config.solid_update, refinements=0))


def _previous_default(setup):
    """``(config, params)`` of `setup` at the default step before dt = T / 5000."""
    import jax.numpy as jnp
    from fishjax.material import Material
    from fishjax.scene import IMPLICIT_DT_OMEGA, build
    from fishjax.solid import max_frequency
    config, _ = build(setup)
    dt = IMPLICIT_DT_OMEGA / float(max_frequency(config.mesh, Material(
        G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0))))
    config, params = build(dataclasses.replace(setup, dt=dt, tangent_refresh=_time_refresh(dt)))
    return _unrefined(config), params


def timing(calibrated=False):
    """ms per step of each solid update beside the flow step (module docstring); with
    `calibrated` (part ``timing_calibrated``) the default swimmer at h_E = 1/128 and 1/192
    in the variants of :data:`TIMING_CALIBRATED`."""
    if not os.path.exists("/dev/nvidiactl"):                   # a CPU host: one core, before JAX starts
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax
    from fishjax import fluid
    from fishjax.coupling import init_swim_state, make_swim_step
    from fishjax.scene import H005, SwimSetup, build

    variants = ([{"solid_update": impl, "tangent_refresh": refresh, "coupling_stride": stride}
                 for impl, refresh, stride in (("implicit-cg", None, (1, 1)), ("implicit", 1, (1, 1)),
                                               ("implicit", None, (1, 1)), ("implicit", None, (2, 2)))]
                if not calibrated else TIMING_CALIBRATED)
    recs = []
    for n in ((128, 192) if calibrated else (64, 128)):
        rows = []
        for variant in variants:
            if calibrated:
                setup = SwimSetup(box=(3.0, 1.5), cells_per_length=n)
                config, params = build(setup) if variant != "previous" else _previous_default(setup)
                config = _unrefined(config) if variant == "unrefined" else config
                impl = variant
            else:
                config, params = build(SwimSetup(**{**H005, "box": (3.0, 1.5),
                                                    "cells_per_length": n, **variant}))
                impl = variant.get("solid_update", SwimSetup.solid_update)
            state = init_swim_state(config, params, dtype="float32")
            rows.append((impl, config.solid_update.refresh, config, params,
                         _compiled(make_swim_step(config), state, params, 200)))
        fstep = fluid.make_flow_step(config.flow)
        runs = [r[-1] for r in rows] + [_compiled(lambda s, p: fstep(s, p.flow_params()),
                                                  state.flow, params, 200)]
        best = list(_interleaved_best(dict(enumerate(runs))).values())
        fluid_ms = 1e3 * best[-1] / 200
        for (impl, refresh, config, params, _), b in zip(rows, best):
            grid = config.flow.grid
            dt = float(params.dt)
            c_ms = 1e3 * b / 200
            recs.append({"impl": impl, "refresh": refresh,
                         "refinements": getattr(config.solid_update, "refinements", None),
                         "nx": grid.nx, "ny": grid.ny,
                         "nodes": config.mesh.n_nodes,
                         "coupling_stride": list(config.coupling_stride),
                         "coupling_points": len(config.coupling_points()[1]),
                         "coupled_ms": c_ms, "fluid_ms": fluid_ms, "ratio": c_ms / fluid_ms,
                         "dt": dt, "wall_s_per_time_unit": c_ms / dt / 1e3})
            print(json.dumps(recs[-1]), flush=True)
    if calibrated:
        _save("timing_calibrated", recs, timing_calibrated_measured=time.strftime("%Y-%m-%d"))
        return
    _save("timing", recs, timing_measured=time.strftime("%Y-%m-%d"),
          timing_device=(f"a {os.cpu_count()}-core CPU" if jax.default_backend() == "cpu"
                         else jax.devices()[0].device_kind))


def parts(calibrated=False):
    """Where the step's time goes (one core, best of 7 interleaved rounds, 220 steps from a
    state at t = 0.19): the h = 0.05 swimmer at h_E = 1/64 (part ``parts``) or
    (`calibrated`, part ``parts_calibrated``) the default swimmer at h_E = 1/128 at its
    default step. The step, and the step with pieces replaced by stand-ins of the same
    shapes: no strain energy, no solid update (the body moves with the fluid, no
    factorisation), then also no spreading, then no transfer at all (the plumbing of a
    coupled step around the flow step), against the flow step alone. Each variant is its
    own compiled program."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax.numpy as jnp
    from fishjax import coupling, fluid
    from fishjax.coupling import make_swim_step
    from fishjax.scene import H005, SwimSetup, build
    from fishjax.solid_update import Implicit

    setup = (SwimSetup(box=(3.0, 1.5), cells_per_length=128) if calibrated
             else SwimSetup(**{**H005, "box": (3.0, 1.5)}))
    config, params = build(setup)
    state = _warm_state(config, params)
    compiled = lambda step, st: _compiled(step, st, params, 220)

    class Moving(Implicit):                  # the body moves with the fluid, nothing solved
        def factorise(self, *a, **k):
            return None

        def __call__(self, mesh, material, stretch, x, v, lam, us, dt, dv, inertia=None, **k):
            if "coupled" in k:
                index = k["coupled"][0]
                v = jnp.zeros_like(x).at[index].set(us)
                return v, lam, x + dt * v, jnp.zeros((), x.dtype)
            return us, lam, x + dt * us, jnp.zeros((), x.dtype)

    fstep = fluid.make_flow_step(config.flow)
    runs = {"coupled step": compiled(make_swim_step(config), state),
            "flow step": compiled(lambda s, p: fstep(s, p.flow_params()), state.flow)}
    saved = {k: getattr(coupling, k) for k in ("strain_energy", "spread", "interpolate")}
    try:
        coupling.strain_energy = lambda *a: jnp.zeros((), jnp.float32)
        runs["no strain energy"] = compiled(make_swim_step(config), state)
        moving = dataclasses.replace(config, solid_update=Moving(refresh=config.solid_update.refresh))
        runs["no strain energy, no solid update"] = compiled(make_swim_step(moving), state)
        coupling.spread = lambda w, g, lam, dv: jnp.zeros((2,) + g.shape, lam.dtype) + jnp.sum(lam)
        runs["... and no spreading"] = compiled(make_swim_step(moving), state)
        coupling.interpolate = lambda w, u: jnp.zeros((w.base.shape[0], 2), u.dtype) + u[0, 0, 0]
        runs["... and no interpolation"] = compiled(make_swim_step(moving), state)
    finally:
        for k, f in saved.items():
            setattr(coupling, k, f)
    best = _interleaved_best(runs)
    recs = [{"variant": k, "ms": 1e3 * b / 220, "ratio_to_flow": b / best["flow step"]}
            for k, b in best.items()]
    for r in recs:
        print(json.dumps(r), flush=True)
    part = "parts_calibrated" if calibrated else "parts"
    _save(part, recs, **{f"{part}_measured": time.strftime("%Y-%m-%d")})


#: The scenes of ``power``: (body, h_E as cells per length, SwimSetup overrides).
POWER_SCENES = (("default", 128, {}), ("default", 192, {}), ("default", 128, {"kernel": "peskin4"}),
                ("h005", 64, {}), ("h005", 64, {"kernel": "bilinear"}),
                ("h005", 64, {"coupling_stride": (2, 2)}), ("h005", 128, {}))


def power():
    """The step with the power on the fluid summed at the points against on the grid
    (:func:`fishjax.coupling.power_on_fluid`, each forced by
    ``coupling.POWER_AT_POINTS_MAX``), beside the flow step, for :data:`POWER_SCENES`: one
    core, float32, box 3 x 1.5, 200 steps from the state at t = 0.19, best of 7 interleaved
    rounds (part ``power``)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax import coupling, fluid
    from fishjax.coupling import make_swim_step
    from fishjax.scene import H005, SwimSetup, build

    recs, default_max = [], coupling.POWER_AT_POINTS_MAX
    for body, n, extra in POWER_SCENES:
        base = {"box": (3.0, 1.5), "cells_per_length": n, **extra}
        config, params = build(SwimSetup(**base) if body == "default"
                               else SwimSetup(**{**H005, **base}))
        state = _warm_state(config, params)
        compiled = lambda step, st: _compiled(step, st, params, 200)
        fstep = fluid.make_flow_step(config.flow)
        runs = {"flow": compiled(lambda s, p: fstep(s, p.flow_params()), state.flow)}
        try:
            for where, limit in (("grid", 0.0), ("points", float("inf"))):
                coupling.POWER_AT_POINTS_MAX = limit
                runs[where] = compiled(make_swim_step(config), state)
        finally:
            coupling.POWER_AT_POINTS_MAX = default_max
        best = _interleaved_best(runs)
        grid, kernel = config.flow.grid, config.kernel
        points = len(config.coupling_points()[1])
        fraction = points * kernel.width**2 / (grid.nx * grid.ny)
        recs.append({"body": body, "cells_per_length": n, "kernel": kernel.name,
                     "coupling_stride": list(config.coupling_stride), "nx": grid.nx,
                     "ny": grid.ny, "points": points, "window_fraction": fraction,
                     **{f"{k}_ms": 1e3 * b / 200 for k, b in best.items()},
                     "points_over_grid": best["points"] / best["grid"],
                     "chosen": "points" if fraction <= default_max else "grid"})
        print(json.dumps(recs[-1]), flush=True)
    _save("power", recs, power_measured=time.strftime("%Y-%m-%d"))


def jump():
    """The default swimmer's step with the kernel's constraint and with the jump-corrected
    one (``jump_correction``, :mod:`fishjax.interface`) beside the flow step, at h_E =
    1/128 and 1/192: one core, float32, box 3 x 1.5, 200 steps from the state at t = 0.19,
    best of 7 interleaved rounds (part ``jump``, table ``coupled-jump``)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section
    from fishjax import fluid
    from fishjax.coupling import make_swim_step
    from fishjax.scene import SwimSetup, build

    recs = []
    for n in (128, 192):
        setups = {k: SwimSetup(box=(3.0, 1.5), cells_per_length=n, jump_correction=k == "jump")
                  for k in ("kernel", "jump")}
        built = {k: build(v) for k, v in setups.items()}
        config, params = built["kernel"]
        state = _warm_state(config, params)
        fstep = fluid.make_flow_step(config.flow)
        runs = {"flow": _compiled(lambda s, p: fstep(s, p.flow_params()), state.flow, params, 200),
                **{k: _compiled(make_swim_step(c), state, p, 200) for k, (c, p) in built.items()}}
        best = _interleaved_best(runs)
        recs.append({"cells_per_length": n, "dt": float(params.dt),
                     **{f"{k}_ms": 1e3 * b / 200 for k, b in best.items()},
                     "jump_over_kernel": best["jump"] / best["kernel"]})
        print(json.dumps(recs[-1]), flush=True)
    _save("jump", recs, jump_measured=time.strftime("%Y-%m-%d"))
    rows = ["| h_E | flow ms | kernel's constraint ms | jump-corrected ms | jump / kernel |",
            "|---|---|---|---|---|"]
    rows += [f"| 1/{r['cells_per_length']} | {r['flow_ms']:.3f} | {r['kernel_ms']:.3f} "
             f"| {r['jump_ms']:.3f} | {r['jump_over_kernel']:.3f} |" for r in recs]
    write_readme_section("coupled-jump", "\n".join(rows))


ACC_KS = {64: (80, 40, 20, 10, 4), 96: (160,), 128: (80, 40, 20, 10), 192: (160,)}
ACC_SCENES = ([(64, h, a) for h in (0.05, 0.03) for a in (0.15, 0.25)]
              + [(128, h, 0.15) for h in (0.05, 0.03)] + [(128, h, 0.25) for h in (0.05, 0.03)]
              + [(n, 0.05, 0.15) for n in (96, 192)])    # beside the subset's grid study
#: A smaller-dt reference where dt = 2.5e-4 is itself not converged (k = 160: dt = 1.25e-4),
#: and the default dt = 8 / omega_max of the seed's swimmer to within 0.1%.
ACC_EXTRA = {(128, 0.05, 0.15): (160, 92), (64, 0.05, 0.15): (160, 46)}   # 92, 46: the default dt
#: The multiplier on every other station and node (``coupling_stride = (2, 2)``), the seed's
#: thickness: its own reference at k = 160 (dt = 1.25e-4) on both grids.
SUBSET_KS = {64: (160, 80, 46, 40, 20, 10, 4), 96: (160, 80), 128: (160, 92, 80, 40, 20, 10),
             192: (160,), 256: (160,)}
SUBSET_SCENES = ([(n, 0.05, a) for n in (64, 128) for a in (0.15, 0.25)]
                 + [(n, 0.05, 0.15) for n in (96, 192, 256)])
#: The default swimmer (``SwimSetup()``'s body, kernel and stride): dt = 0.02 / k.
CALIBRATED_KS = {128: (320, 160, 92, 80, 50, 40, 20, 10), 192: (320, 160, 138, 80, 50, 40, 20, 10)}
CALIBRATED_SCENES = [(n, 0.025, a) for n in (128, 192) for a in (0.15, 0.2)]


def _run_t8(config, params, k: int):
    """The scene from rest to t = 8 in 400 chunks of k steps (float32): ``(status,
    observations as numpy, wall s with the compile, U and E over t = 4-8)``."""
    import numpy as np
    from fishjax.coupling import init_swim_state, make_swim_step, observe, swim_check
    from fishjax.runner import jit_rollout, rollout

    step = make_swim_step(config)
    t0 = time.time()
    _, status, obs = jit_rollout(lambda s: rollout(
        step, s, params, 400, k, observe(config), swim_check(config)))(
        init_swim_state(config, params, dtype="float32"))
    obs = {key: np.asarray(v) for key, v in obs.items()}
    wall = time.time() - t0
    t, com, strain = obs["t"], obs["com"], obs["strain_integral"]
    i, j = int(np.argmin(np.abs(t - 4.0))), int(np.argmin(np.abs(t - 8.0)))
    return (status, obs, wall, float(np.linalg.norm(com[j] - com[i]) / (t[j] - t[i])),
            float((strain[j] - strain[i]) / (t[j] - t[i])))


def _time_refresh(dt: float) -> int:
    """The refresh every record without a ``refresh`` field ran at: one factorisation per
    ``IMPLICIT_REFRESH_TIME``, the default before :data:`fishjax.scene.REFRESH_DT_OMEGA`."""
    from fishjax.scene import IMPLICIT_REFRESH_TIME
    return max(1, int(round(IMPLICIT_REFRESH_TIME / dt)))


def _stride(r) -> tuple:
    return tuple(r.get("coupling_stride", (1, 1)))


def accuracy(stride=(1, 1), grids=(64, 96, 128, 192, 256), calibrated=False, alphas=None):
    """The dt sweeps at every node's multiplier (``stride = (1, 1)``, :data:`ACC_SCENES`), on
    a coarser subset (:data:`SUBSET_SCENES`) or of the default swimmer (`calibrated`,
    :data:`CALIBRATED_SCENES`), on the grids named (two processes can share the sweep by
    grid, or by alpha0 with `alphas`: each record is appended to the file as re-read just
    before)."""
    import numpy as np
    from fishjax.runner import describe
    from fishjax.scene import H005, SwimSetup, build
    from fishjax.analysis import swim_metrics

    stride = tuple(stride)
    body = {} if calibrated else H005               # the default swimmer, or the h = 0.05 one
    scenes = [(n, h, a, ACC_EXTRA.get((n, h, a), ()) + ACC_KS[n]) for n, h, a in ACC_SCENES]
    if calibrated:
        stride = SwimSetup().coupling_stride
        scenes = [(n, h, a, CALIBRATED_KS[n]) for n, h, a in CALIBRATED_SCENES]
    elif stride != (1, 1):
        scenes = [(n, h, a, SUBSET_KS[n]) for n, h, a in SUBSET_SCENES]
    kernel = SwimSetup(**body).kernel
    done = {(r["cells_per_length"], r["thickness"], r["alpha0"], r["k"], _stride(r),
             r.get("kernel", "peskin4")) for r in _load()["accuracy"]}
    for n, h, a, ks in scenes:
        if n not in grids or (alphas and a not in alphas):
            continue
        for k in ks:
            if (n, h, a, k, stride, kernel) in done:
                continue
            dt = 0.02 / k
            setup = SwimSetup(**{**body, "box": (3.0, 1.5), "cells_per_length": n, "thickness": h,
                                 "alpha0": a, "dt": dt, "coupling_stride": stride})
            config, params = build(setup)
            status, obs, wall, U, E = _run_t8(config, params, k)
            m = swim_metrics(obs, setup.period)
            h_e = min(config.flow.grid.hx, config.flow.grid.hy)
            rec = {"cells_per_length": n, "thickness": h, "alpha0": a, "k": k, "dt": dt,
                   "status": describe(status, dt), "wall_s": wall, "U": U, "E": E,
                   "C_ot": m["C_ot"], "interface_loss": m["interface_loss"],
                   "u_peak": float(np.max(obs["cfl"])) * h_e / dt,
                   "max_residual": float(np.max(obs["solve_residual"])),
                   "coupling_stride": list(stride), "kernel": setup.kernel,
                   "refresh": config.solid_update.refresh,
                   "refinements": getattr(config.solid_update, "refinements", None)}
            records = _load()["accuracy"] + [rec]
            _save("accuracy", records)
            print(json.dumps(rec), flush=True)


#: ``turning-calibrated``: the default swimmer turning under a fixed bias, and swimming
#: unbiased, over dt: (h_E, alpha0, beta) -> k (dt = 0.02 / k, k = 320 the reference).
TURNING_CALIBRATED = {(128, 0.15, 0.1): (320, 200, 100, 50), (128, 0.15, 0.0): (320, 200, 100, 50),
                      (192, 0.15, 0.1): (320, 200, 100, 50)}


def turning_calibrated(grids=(128, 192)):
    """The closed loop's dt error is in its heading (docs/method.md 3.4), so: the default
    swimmer's yaw over dt, open loop (part ``turning_calibrated``, resumable). t = 8 from
    rest as in the accuracy sweep; over t = 4-8, with the beat averaged out over a period
    (:func:`fishjax.gait.turning`): the turn rate d(heading)/dt and the path curvature 1/R
    under a bias beta, and for beta = 0 the mean heading of the period-averaged chord and
    the CoM's lateral drift ``y(8) - y(4)`` (from the start-up, the symmetric gait's only
    asymmetry), with U and E."""
    import numpy as np
    from fishjax.gait import turning
    from fishjax.runner import describe
    from fishjax.scene import SwimSetup, build

    recs = _load().get("turning_calibrated", [])
    done = {(r["cells_per_length"], r["alpha0"], r["beta"], r["k"]) for r in recs}
    for (n, a, b), ks in TURNING_CALIBRATED.items():
        for k in ks:
            if n not in grids or (n, a, b, k) in done:
                continue
            setup = SwimSetup(box=(3.0, 1.5), cells_per_length=n, alpha0=a, beta=b, dt=0.02 / k)
            config, params = build(setup)
            status, obs, wall, U, E = _run_t8(config, params, k)
            t, com = obs["t"], obs["com"]
            turn = turning(t, com, obs["head"], obs["tail"], setup.period, t_from=4.0)
            i, j = int(np.argmin(np.abs(t - 4.0))), int(np.argmin(np.abs(t - 8.0)))
            rec = {"cells_per_length": n, "alpha0": a, "beta": b, "k": k, "dt": 0.02 / k,
                   "status": describe(status, 0.02 / k), "wall_s": wall, "U": U, "E": E,
                   "turn_rate": turn["turn_rate"], "curvature": turn["curvature"],
                   "heading_deg": -float(np.degrees(turn["heading"])),
                   "drift_y": float(com[j, 1] - com[i, 1]),
                   "refresh": config.solid_update.refresh}
            recs = _load().get("turning_calibrated", []) + [rec]
            _save("turning_calibrated", recs)
            print(json.dumps(rec), flush=True)


REFRESH_SCENES = {(64, 0.15): (1, 6, 12, 24, 48), (64, 0.25): (1, 6, 12, 24, 48),
                  (128, 0.15): (1, 23), (128, 0.25): (1, 23)}


def refresh():
    from fishjax.runner import describe
    from fishjax.scene import H005, SwimSetup, build
    from fishjax.solid_update import Implicit

    data = _load()
    recs = data.setdefault("refresh", [])
    done = {(r["cells_per_length"], r["alpha0"], r["refresh"]) for r in recs}
    for (n, a), rs in REFRESH_SCENES.items():
        for r in rs:
            if (n, a, r) in done:
                continue
            k = {64: 46, 128: 92}[n]                    # the default dt to within 0.1%
            setup = SwimSetup(**{**H005, "box": (3.0, 1.5), "cells_per_length": n, "alpha0": a,
                                 "dt": 0.02 / k})
            config, params = build(setup)
            config = dataclasses.replace(config, solid_update=Implicit(refresh=r))
            status, obs, wall, U, E = _run_t8(config, params, k)
            recs.append({"cells_per_length": n, "thickness": 0.05, "alpha0": a, "refresh": r,
                         "dt": float(params.dt), "status": describe(status, float(params.dt)),
                         "wall_s": wall, "U": U, "E": E,
                         "work_fluid": float(obs["work_fluid"][-1])})
            _save("refresh", recs)
            print(json.dumps(recs[-1]), flush=True)


#: The default swimmer at the larger time steps with fewer steps per factorisation:
#: (h_E, alpha0, k) -> refreshes (dt = 0.02 / k; the accuracy sweep has the default
#: refresh, round(0.005 / dt)).
REFRESH_CALIBRATED = {(128, 0.2, 40): (1, 4), (128, 0.2, 20): (1, 4), (128, 0.15, 20): (1,),
                      (192, 0.2, 40): (1, 4), (192, 0.2, 20): (1, 4)}


def refresh_calibrated(grids=(128, 192)):
    """:data:`REFRESH_CALIBRATED` on the grids named (part ``refresh_calibrated``), t = 8
    as the accuracy sweep, each record appended as the file is re-read just before."""
    import numpy as np
    from fishjax.runner import describe
    from fishjax.scene import SwimSetup, build

    for (n, a, k), rs in REFRESH_CALIBRATED.items():
        for r in rs:
            done = {(q["cells_per_length"], q["alpha0"], q["k"], q["refresh"])
                    for q in _load().get("refresh_calibrated", [])}
            if n not in grids or (n, a, k, r) in done:
                continue
            setup = SwimSetup(box=(3.0, 1.5), cells_per_length=n, alpha0=a, dt=0.02 / k,
                              tangent_refresh=r)
            config, params = build(setup)
            status, obs, wall, U, E = _run_t8(config, params, k)
            rec = {"cells_per_length": n, "thickness": setup.thickness, "alpha0": a, "k": k,
                   "dt": 0.02 / k, "refresh": r, "status": describe(status, 0.02 / k),
                   "U": U, "E": E, "max_residual": float(np.nanmax(obs["solve_residual"])),
                   "wall_s": wall}
            _save("refresh_calibrated", _load().get("refresh_calibrated", []) + [rec])
            print(json.dumps(rec), flush=True)


def stability(calibrated=False, per_period=None, refresh=None):
    """The stiff and extreme scenes at the default dt and 2x it: the h = 0.05 swimmer at
    h_E = 1/64, or (`calibrated`, part ``stability_calibrated``) the default swimmer at the
    quick preset's h_E = 1/128 in the study's box; with `per_period` N (part
    ``stability_calibrated_per_period``) at ``dt = T / N`` within the flow's limits instead
    of the default (a candidate default tried and not adopted: docs/method.md 3.4), and
    with `refresh` R one factorisation per R steps (part ``..._refresh{R}``) instead of
    one per 0.005 time units."""
    import jax.numpy as jnp
    from fishjax.material import Material
    from fishjax.solid import max_frequency
    from fishjax.scene import H005, SwimSetup, build, stable_dt
    sys.path.insert(0, HERE)
    from stability import ENERGY_TOLERANCE, _scenes, probe

    part = ("stability" if not calibrated else "stability_calibrated" if per_period is None
            else "stability_calibrated_per_period") + (f"_refresh{refresh}" if refresh else "")
    data = _load()
    recs = data.setdefault(part, [])
    done = {r["scene"] for r in recs}
    base = (SwimSetup(box=(3.0, 1.5), cells_per_length=128) if calibrated
            else SwimSetup(**{**H005, "box": (3.0, 1.5)}))
    for name, kw in _scenes():
        if name in done:
            continue
        setup = dataclasses.replace(base, **kw)
        config, params = build(setup)
        omega = float(max_frequency(config.mesh, Material(G=jnp.asarray(setup.G),
                                                          K0=jnp.asarray(setup.K0))))
        dt = float(params.dt)
        if per_period is not None:
            dt = min(0.8 * stable_dt(config, setup.re, setup.G, setup.K0, omega=omega),
                     setup.period / per_period)
        if refresh is not None:
            setup = dataclasses.replace(setup, tangent_refresh=refresh)
        probes = [probe(setup, f * dt * omega, 4.0, omega) for f in (1.0, 2.0)]
        ratios = [y / x for x, y in zip(probes[0]["period_max_energy"], probes[1]["period_max_energy"])]
        stable = all(p["status"] == "ok" for p in probes) and all(
            abs(q - 1) <= ENERGY_TOLERANCE for q in ratios)
        recs.append({"scene": name, **kw, "omega_max": omega, "dt_default": dt,
                     "probes": probes, "energy_ratios": ratios, "stable": stable})
        _save(part, recs)
        print(name, stable, [p["status"] for p in probes], ratios, flush=True)


def table():
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section
    data = _load()
    rows = ["| solid update | refresh | stride | grid | nodes (coupled) | dt | coupled ms | flow ms "
            "| ratio | wall s per time unit |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["timing"]:
        rows.append(f"| {r['impl']} | {r.get('refresh') or '-'} | {' x '.join(map(str, _stride(r)))} "
                    f"| {r['nx']} x {r['ny']} | {r['nodes']} ({r.get('coupling_points', r['nodes'])}) "
                    f"| {r['dt']:.3g} "
                    f"| {r['coupled_ms']:.3f} | {r['fluid_ms']:.3f} | {r['ratio']:.2f} "
                    f"| {r['wall_s_per_time_unit']:.3f} |")
    tcal = ["| step | grid | nodes (coupled) | dt | refresh | refinements | coupled ms | flow ms "
            "| ratio | wall s per time unit |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data.get("timing_calibrated", []):
        tcal.append(f"| {r['impl']} | {r['nx']} x {r['ny']} "
                    f"| {r['nodes']} ({r['coupling_points']}) | {r['dt']:.3g} | {r['refresh']} "
                    f"| {r['refinements']} | {r['coupled_ms']:.3f} "
                    f"| {r['fluid_ms']:.3f} | {r['ratio']:.2f} | {r['wall_s_per_time_unit']:.3f} |")
    ref = {}
    scene = lambda r: (_stride(r), r["cells_per_length"], -r["thickness"], r["alpha0"])
    for r in data["accuracy"]:                 # the smallest dt of each scene
        if scene(r) not in ref or r["dt"] < ref[scene(r)]["dt"]:
            ref[scene(r)] = r
    acc = ["| stride | kernel | h_E | h | alpha0 | dt | U | E | C_ot | interface loss | U err | E err "
           "| C_ot err | u_peak | max residual | status | wall s |", "|" + "---|" * 17]
    for r in sorted(data["accuracy"], key=lambda r: scene(r) + (-r["dt"],)):
        base = ref.get(scene(r))
        ok = r["status"] == "ok"
        err = lambda q: ("ref" if r is base else f"{100 * (r[q] / base[q] - 1):+.2f}%" if ok else "-")
        val = lambda q, f: format(r[q], f) if ok else "-"
        acc.append(f"| {' x '.join(map(str, _stride(r)))} | {r.get('kernel', 'peskin4')} "
                   f"| 1/{r['cells_per_length']} | {r['thickness']:g} | {r['alpha0']:g} | {r['dt']:.3g} "
                   f"| {val('U', '.5f')} | {val('E', '.5f')} | {val('C_ot', '.4g')} | {100 * r['interface_loss']:.1f}% "
                   f"| {err('U')} | {err('E')} | {err('C_ot')} | {r['u_peak']:.3f} "
                   f"| {r['max_residual']:.1e} | {r['status']} | {r['wall_s']:.1f} |")
    base = {(r["cells_per_length"], r["alpha0"]): r for r in data.get("refresh", []) if r["refresh"] == 1}
    lag = ["| h_E | alpha0 | dt | refresh R | R dt | U | E | work on the fluid | U err | E err "
           "| work err | status | wall s |", "|" + "---|" * 13]
    for r in sorted(data.get("refresh", []), key=lambda r: (r["cells_per_length"], r["alpha0"], r["refresh"])):
        b = base.get((r["cells_per_length"], r["alpha0"]))
        err = lambda q: "ref" if r is b else f"{100 * (r[q] / b[q] - 1):+.2f}%" if b else "-"
        lag.append(f"| 1/{r['cells_per_length']} | {r['alpha0']:g} | {r['dt']:.3g} | {r['refresh']} "
                   f"| {r['refresh'] * r['dt']:.3g} | {r['U']:.5f} | {r['E']:.5f} | {r['work_fluid']:.4f} "
                   f"| {err('U')} | {err('E')} | {err('work_fluid')} | {r['status']} | {r['wall_s']:.1f} |")
    calib = {(r["cells_per_length"], r["alpha0"], r["k"]): r for r in data["accuracy"]
             if r["thickness"] == 0.025 and r.get("kernel") == "bilinear"}
    rc = ["| h_E | alpha0 | dt | refresh R | U | E | U err | E err | max residual | status |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for n, a, k in sorted({(r["cells_per_length"], r["alpha0"], r["k"])
                           for r in data.get("refresh_calibrated", [])}):
        base = calib.get((n, a, 320))
        same = ([dict(calib[(n, a, k)], refresh=_time_refresh(0.02 / k))]   # as they ran
                if (n, a, k) in calib else [])
        for r in same + sorted((q for q in data["refresh_calibrated"]
                                if (q["cells_per_length"], q["alpha0"], q["k"]) == (n, a, k)),
                               key=lambda q: -q["refresh"]):
            ok = r["status"] == "ok" and base is not None
            err = lambda q: f"{100 * (r[q] / base[q] - 1):+.2f}%" if ok else "-"
            rc.append(f"| 1/{n} | {a:g} | {r['dt']:.3g} | {r['refresh']} | {r['U']:.5f} "
                      f"| {r['E']:.5f} | {err('U')} | {err('E')} | {r['max_residual']:.1e} "
                      f"| {r['status']} |")

    from stability import _scenes
    order = [name for name, _ in _scenes()]

    def stab(part):
        rows = ["| scene | dt at 1x | 1x: status, E_max per period | 2x: status, E_max per "
                "period | ratio 2x / 1x | verdict |", "|---|---|---|---|---|---|"]
        for r in sorted(data.get(part, []), key=lambda r: order.index(r["scene"])):
            cell = lambda p: f"{p['status']}, {' / '.join(f'{e:.3g}' for e in p['period_max_energy'])}"
            rows.append(f"| {r['scene']} | {r['dt_default']:.3g} | {cell(r['probes'][0])} "
                        f"| {cell(r['probes'][1])} | {' / '.join(f'{q:.2f}' for q in r['energy_ratios'])} "
                        f"| {'stable' if r['stable'] else '**UNSTABLE**'} |")
        return "\n".join(rows)
    grid = {}                                  # the seed's swimmer at dt = 1.25e-4 over grids
    for r in data["accuracy"]:
        if (r["k"], r["thickness"], r["alpha0"], r["status"]) == (160, 0.05, 0.15, "ok"):
            grid.setdefault(r["cells_per_length"], {})[_stride(r)] = r
    value = lambda r, q: f"{r[q]:.5f}" if r else "-"
    study = ["| h_E | cells across h | U, every node | U, stride 2 x 2 | E, every node "
             "| E, stride 2 x 2 | interface loss (every node / 2 x 2) | wall s (every node / 2 x 2) |",
             "|---|---|---|---|---|---|---|---|"]
    for n in sorted(grid):
        a, b = grid[n].get((1, 1)), grid[n].get((2, 2))
        loss = " / ".join(f"{100 * r['interface_loss']:.1f}%" if r else "-" for r in (a, b))
        wall = " / ".join(f"{r['wall_s']:.0f}" if r else "-" for r in (a, b))
        study.append(f"| 1/{n} | {0.05 * n:.1f} | {value(a, 'U')} | {value(b, 'U')} "
                     f"| {value(a, 'E')} | {value(b, 'E')} | {loss} | {wall} |")
    turn = ["| grid | beta | dt | U | turn rate (rad per time unit) | its error | 1/R "
            "| mean heading (deg) |",
            "|---|---|---|---|---|---|---|---|"]
    ref = {(r["cells_per_length"], r["beta"]): r for r in data.get("turning_calibrated", [])
           if r["k"] == 320}
    for r in sorted(data.get("turning_calibrated", []),
                    key=lambda r: (r["cells_per_length"], -r["beta"], -r["k"])):
        q = ref.get((r["cells_per_length"], r["beta"]))
        err = "-" if q is None or r is q else f"{r['turn_rate'] - q['turn_rate']:+.4f}"
        turn.append(f"| 1/{r['cells_per_length']} | {r['beta']:g} | {r['dt']:.3g} | {r['U']:.4f} "
                    f"| {r['turn_rate']:.4f} | {err} | {r['curvature']:.3f} "
                    f"| {r['heading_deg']:+.2f} |")
    where = ["| variant | h = 0.05 body, 1/64: ms | ratio | default swimmer, 1/128: ms | ratio |",
             "|---|---|---|---|---|"]
    cal = {r["variant"]: r for r in data.get("parts_calibrated", [])}
    for r in data.get("parts", []):
        c = cal.get(r["variant"])
        where.append(f"| {r['variant']} | {r['ms']:.3f} | {r['ratio_to_flow']:.2f}x | "
                     + (f"{c['ms']:.3f} | {c['ratio_to_flow']:.2f}x |" if c else "- | - |"))
    pw = ["| body | h_E | kernel | stride | grid | points | windows / nodes | flow ms "
          "| on the grid ms | at the points ms | points / grid | the step's choice |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in data.get("power", []):
        pw.append(f"| {r['body']} | 1/{r['cells_per_length']} | {r['kernel']} "
                  f"| {' x '.join(map(str, r['coupling_stride']))} | {r['nx']} x {r['ny']} "
                  f"| {r['points']} | {100 * r['window_fraction']:.1f}% | {r['flow_ms']:.3f} "
                  f"| {r['grid_ms']:.3f} | {r['points_ms']:.3f} | {r['points_over_grid']:.3f} "
                  f"| {r['chosen']} |")
    write_readme_section("coupled_step", (
        "## Coupled step (`benchmarks/coupled_step.py`)\n\n"
        "The h = 0.05 swimmer (fishjax.scene.H005), box 3 x 1.5, float32, one core, each "
        "solid update at its default dt (8 / omega_max with the multiplier at every node, "
        "T / 5000 at stride 2 x 2); "
        f"measured {data.get('timing_measured', '?')} on {data.get('timing_device', '?')}.\n\n" + "\n".join(rows)
        + "\n\nWork-precision in dt (t = 8; U, E over t = 4-8; errors against the smallest dt "
        "of the same scene and grid):\n\n" + "\n".join(acc)
        + "\n\nGrid study of the seed's swimmer (h = 0.05, alpha0 = 0.15, dt = 1.25e-4, t = 8; "
        "U, E over t = 4-8) with every node and with the multiplier at stride 2 x 2:\n\n"
        + "\n".join(study)
        + "\n\nThe default swimmer (h = 0.025, bilinear, stride 2 x 2) at larger dt with "
        "fewer steps per factorisation (t = 8; U, E over t = 4-8, the last two only up to "
        "a failure; errors against dt = 6.25e-5 of the same grid and alpha0; the first row "
        "of each dt the default refresh, round(0.005 / dt)):\n\n" + "\n".join(rc)
        + "\n\nIts step at the default (dt = T / 5000, `refresh_for` steps per factorisation, "
        "one refinement) and at the previous default (8 / omega_max, one factorisation per "
        "0.005 time units, no refinement): one core, float32, box 3 x 1.5, 200-step rollouts, "
        "best of 7 interleaved rounds; `timing-calibrated`, measured "
        f"{data.get('timing_calibrated_measured', '?')}:\n\n" + "\n".join(tcal)
        + "\n\nWhere the step's time goes (`parts`, measured "
        f"{data.get('parts_measured', '?')}; `parts-calibrated`, measured "
        f"{data.get('parts_calibrated_measured', '?')}): the step, then with pieces replaced "
        "by stand-ins of the same shapes, each its own compiled program (indicative: two runs "
        "differ by up to 20%):\n\n" + "\n".join(where)
        + "\n\nThe power on the fluid summed at the points or on the grid (`power`, measured "
        f"{data.get('power_measured', '?')}: one core, float32, box 3 x 1.5, 200 steps from "
        "t = 0.19, best of 7 interleaved rounds; the step takes the points while their "
        "windows cover at most 1/8 of the grid's nodes, "
        "`fishjax.coupling.POWER_AT_POINTS_MAX`):\n\n" + "\n".join(pw)
        + "\n\nThe default swimmer's yaw over dt, open loop (`turning-calibrated`: alpha0 = "
        "0.15 under a fixed bias beta, t = 8 from rest; over t = 4-8 with the beat averaged "
        "out, turn rate and path curvature positive to the right, mean heading of the chord "
        "counter-clockwise from +x; errors against dt = 6.25e-5 of the same grid):\n\n"
        + "\n".join(turn)
        + "\n\nOne factorisation of the implicit system for R steps (default dt, t = 8; U, E over "
        "t = 4-8, the work on the fluid over the run; errors against R = 1):\n\n" + "\n".join(lag)
        + "\n\nStability at the default dt and 2x it (h = 0.05 swimmer, h_E = 1/64, t = 0-4, one "
        "factorisation per 0.005 time units):\n\n" + stab("stability")
        + "\n\nThe same for the default swimmer (h = 0.025, bilinear, stride 2 x 2) at "
        "h_E = 1/128, at its default step (dt = T / 5000 within the flow's limits and at most "
        "30 / omega_max, `refresh_for` steps per factorisation, one refinement of each "
        "solve):\n\n" + stab("stability_calibrated")
        + "\n\nBefore: at the previous default dt (8 / omega_max, one factorisation per 0.005 "
        "time units, no refinement):\n\n" + stab("stability_calibrated_8_omega")
        + "\n\nBefore: at dt = T / 5000 within the flow's limits, uncapped, one factorisation "
        "per 0.005 time units, no refinement:\n\n" + stab("stability_calibrated_per_period")
        + "\n\nBefore: the same with one factorisation every step (refresh 1):\n\n"
        + stab("stability_calibrated_per_period_refresh1")))


if __name__ == "__main__":
    if sys.argv[1:2] == ["subset"]:             # subset [GRID ...]: the (2, 2) sweeps
        accuracy((2, 2), tuple(int(g) for g in sys.argv[2:]) or (64, 96, 128, 192, 256))
    elif sys.argv[1:2] == ["calibrated"]:       # calibrated [GRID ...] [--alpha A ...]
        rest = sys.argv[2:]
        cut = rest.index("--alpha") if "--alpha" in rest else len(rest)
        accuracy(grids=tuple(int(g) for g in rest[:cut]) or (128, 192), calibrated=True,
                 alphas=tuple(float(a) for a in rest[cut + 1:]) or None)
    elif sys.argv[1:2] == ["turning-calibrated"]:     # [GRID ...]
        turning_calibrated(tuple(int(g) for g in sys.argv[2:]) or (128, 192))
    elif sys.argv[1:2] == ["parts-calibrated"]:
        parts(calibrated=True)
    elif sys.argv[1:2] == ["power"]:
        power()
    elif sys.argv[1:2] == ["jump"]:
        jump()
    elif sys.argv[1:2] == ["timing-calibrated"]:
        timing(calibrated=True)
    elif sys.argv[1:2] == ["refresh-calibrated"]:     # [GRID ...]
        refresh_calibrated(tuple(int(g) for g in sys.argv[2:]) or (128, 192))
    elif sys.argv[1:2] == ["stability-calibrated"]:   # [N [R]]: at dt = T / N, refresh R
        n_r = [int(a) for a in sys.argv[2:]] + [None, None]
        stability(calibrated=True, per_period=n_r[0] or None, refresh=n_r[1])
    else:
        for part in sys.argv[1:] or ["timing", "accuracy", "stability", "table"]:
            globals()[part]()
