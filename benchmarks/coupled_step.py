"""The coupled step against the flow step, and how large a time step its answers allow.

    python benchmarks/coupled_step.py timing      # ms per step, side by side, one core
    python benchmarks/coupled_step.py accuracy    # work-precision in dt (resumable)
    python benchmarks/coupled_step.py refresh     # one factorisation for R steps: error and cost (resumable)
    python benchmarks/coupled_step.py stability   # stiff and extreme scenes at 1x, 2x the default dt
    python benchmarks/coupled_step.py parts       # where the step's time goes (1/64, one core)
    python benchmarks/coupled_step.py subset [GRID ...]  # the accuracy sweep at coupling_stride (2, 2)
    python benchmarks/coupled_step.py table       # redraw the tables from the JSON

**timing**: the h = 0.05 swimmer (fishjax.scene.H005, box 3 x 1.5, float32, one process pinned to one core) at
h_E = 1/64 and 1/128; each solid update's step and the flow step alone on the same grid,
jitted rollouts of 200 steps (``fishjax.rollout``, so the implicit update's factorisation
serves ``refresh`` steps as in any rollout), compiled first, then timed in 7 interleaved
rounds (each variant once per round, the best kept). ``implicit-cg`` is the matrix-free
CG update (24 iterations), ``implicit`` the assembled tangent with the exact
block-tridiagonal solve, factorised every step (refresh 1) or at the default refresh
(``fishjax.scene.refresh_for`` the dt: 12 at 1/64, 23 at 1/128), all at the default
dt = 8 / omega_max. Records ``{impl, refresh, nx, ny, nodes,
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

**refresh**: the alpha0 = 0.15 and 0.25 swimmers (h = 0.05) at h_E = 1/64 and 1/128, the
default dt, t = 8, with one factorisation of the implicit system serving R steps
(``Implicit(refresh=R)``), U and E over t = 4-8 and the work on the fluid, each against
R = 1 (a factorisation every step) of the same scene; ``wall_s`` includes the compile.

**stability**: the G x K0 map (G 1e2-1e4, K0 1e3-1e5), alpha0 = 0.4, Re = 50, Re = 5000 at
h_E = 1/64 from rest to t = 4, at the default dt and at 2x it; stable = no health flag in
either run and their per-period peak strain energies within 25%.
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


def timing():
    if not os.path.exists("/dev/nvidiactl"):                   # a CPU host: one core, before JAX starts
        os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax
    from fishjax import fluid
    from fishjax.coupling import init_swim_state, make_swim_step
    from fishjax.runner import jit_rollout, rollout
    from fishjax.scene import H005, SwimSetup, build

    def compiled(step, state, params, n=200):
        run = jit_rollout(lambda s: rollout(step, s, params, 1, n)[0])
        jax.block_until_ready(run(state))
        return lambda: jax.block_until_ready(run(state))

    recs = []
    for n in (64, 128):
        rows = []
        for impl, refresh, stride in (("implicit-cg", None, (1, 1)), ("implicit", 1, (1, 1)),
                                      ("implicit", None, (1, 1)), ("implicit", None, (2, 2))):
            config, params = build(SwimSetup(**{**H005, "box": (3.0, 1.5), "cells_per_length": n,
                                                "solid_update": impl, "tangent_refresh": refresh,
                                                "coupling_stride": stride}))
            state = init_swim_state(config, params, dtype="float32")
            rows.append((impl, config.solid_update.refresh, config, params,
                         compiled(make_swim_step(config), state, params)))
        fstep = fluid.make_flow_step(config.flow)
        runs = [r[-1] for r in rows] + [compiled(lambda s, p: fstep(s, p.flow_params()),
                                                 state.flow, params)]
        best = [float("inf")] * len(runs)
        for _ in range(REPEATS):                      # interleaved, so that noise hits all alike
            for i, run in enumerate(runs):
                t0 = time.perf_counter()
                run()
                best[i] = min(best[i], time.perf_counter() - t0)
        fluid_ms = 1e3 * best[-1] / 200
        for (impl, refresh, config, params, _), b in zip(rows, best):
            grid = config.flow.grid
            dt = float(params.dt)
            c_ms = 1e3 * b / 200
            recs.append({"impl": impl, "refresh": refresh, "nx": grid.nx, "ny": grid.ny,
                         "nodes": config.mesh.n_nodes,
                         "coupling_stride": list(config.coupling_stride),
                         "coupling_points": len(config.coupling_points()[1]),
                         "coupled_ms": c_ms, "fluid_ms": fluid_ms, "ratio": c_ms / fluid_ms,
                         "dt": dt, "wall_s_per_time_unit": c_ms / dt / 1e3})
            print(json.dumps(recs[-1]), flush=True)
    _save("timing", recs, timing_measured=time.strftime("%Y-%m-%d"),
          timing_device=(f"a {os.cpu_count()}-core CPU" if jax.default_backend() == "cpu"
                         else jax.devices()[0].device_kind))


def parts():
    """Where the default step's time goes at h_E = 1/64 (one core, best of 7 interleaved
    rounds, 220 steps from a state at t = 0.19): the step, and the step with pieces
    replaced by stand-ins of the same shapes: no strain energy, no solid update (the body
    moves with the fluid, no factorisation), then also no spreading, then no transfer at
    all (the plumbing of a coupled step around the flow step), against the flow step
    alone. Each variant is its own compiled program."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax
    import jax.numpy as jnp
    from fishjax import coupling, fluid
    from fishjax.coupling import init_swim_state, make_swim_step
    from fishjax.runner import jit_rollout, rollout
    from fishjax.scene import H005, SwimSetup, build
    from fishjax.solid_update import Implicit

    config, params = build(SwimSetup(**{**H005, "box": (3.0, 1.5)}))
    state = init_swim_state(config, params, dtype="float32")
    state = jax.jit(lambda s: rollout(make_swim_step(config), s, params, 1, 440)[0])(state)

    def compiled(step, st, n=220):
        run = jit_rollout(lambda s: rollout(step, s, params, 1, n)[0])
        jax.block_until_ready(run(st))
        return lambda: jax.block_until_ready(run(st))

    class Moving(Implicit):                  # the body moves with the fluid, nothing solved
        def factorise(self, *a, **k):
            return None

        def __call__(self, mesh, material, stretch, x, v, lam, us, dt, dv, inertia=None, **k):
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
    best = {k: float("inf") for k in runs}
    for _ in range(REPEATS):
        for k, run in runs.items():
            t0 = time.perf_counter()
            run()
            best[k] = min(best[k], time.perf_counter() - t0)
    recs = [{"variant": k, "ms": 1e3 * b / 220, "ratio_to_flow": b / best["flow step"]}
            for k, b in best.items()]
    for r in recs:
        print(json.dumps(r), flush=True)
    _save("parts", recs, parts_measured=time.strftime("%Y-%m-%d"))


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


def _stride(r) -> tuple:
    return tuple(r.get("coupling_stride", (1, 1)))


def accuracy(stride=(1, 1), grids=(64, 96, 128, 192, 256)):
    """The dt sweeps at every node's multiplier (``stride = (1, 1)``, :data:`ACC_SCENES`) or
    on a coarser subset (:data:`SUBSET_SCENES`), on the grids named (two processes can share
    the sweep by grid: each record is appended to the file as re-read just before)."""
    import numpy as np
    from fishjax.runner import describe
    from fishjax.scene import H005, SwimSetup, build
    from fishjax.analysis import swim_metrics

    stride = tuple(stride)
    scenes = [(n, h, a, ACC_EXTRA.get((n, h, a), ()) + ACC_KS[n]) for n, h, a in ACC_SCENES]
    if stride != (1, 1):
        scenes = [(n, h, a, SUBSET_KS[n]) for n, h, a in SUBSET_SCENES]
    done = {(r["cells_per_length"], r["thickness"], r["alpha0"], r["k"], _stride(r))
            for r in _load()["accuracy"]}
    for n, h, a, ks in scenes:
        if n not in grids:
            continue
        for k in ks:
            if (n, h, a, k, stride) in done:
                continue
            dt = 0.02 / k
            setup = SwimSetup(**{**H005, "box": (3.0, 1.5), "cells_per_length": n, "thickness": h,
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
                   "coupling_stride": list(stride)}
            records = _load()["accuracy"] + [rec]
            _save("accuracy", records)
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


def stability():
    import jax.numpy as jnp
    from fishjax.material import Material
    from fishjax.solid import max_frequency
    from fishjax.scene import H005, SwimSetup, build
    sys.path.insert(0, HERE)
    from stability import ENERGY_TOLERANCE, _scenes, probe

    data = _load()
    done = {r["scene"] for r in data["stability"]}
    base = SwimSetup(**{**H005, "box": (3.0, 1.5)})
    for name, kw in _scenes():
        if name in done:
            continue
        setup = dataclasses.replace(base, **kw)
        config, params = build(setup)
        omega = float(max_frequency(config.mesh, Material(G=jnp.asarray(setup.G),
                                                          K0=jnp.asarray(setup.K0))))
        dt = float(params.dt)
        probes = [probe(setup, f * dt * omega, 4.0, omega) for f in (1.0, 2.0)]
        ratios = [y / x for x, y in zip(probes[0]["period_max_energy"], probes[1]["period_max_energy"])]
        stable = all(p["status"] == "ok" for p in probes) and all(
            abs(q - 1) <= ENERGY_TOLERANCE for q in ratios)
        data["stability"].append({"scene": name, **kw, "omega_max": omega, "dt_default": dt,
                                  "probes": probes, "energy_ratios": ratios, "stable": stable})
        _save("stability", data["stability"])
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
    ref = {}
    scene = lambda r: (_stride(r), r["cells_per_length"], -r["thickness"], r["alpha0"])
    for r in data["accuracy"]:                 # the smallest dt of each scene
        if scene(r) not in ref or r["dt"] < ref[scene(r)]["dt"]:
            ref[scene(r)] = r
    acc = ["| stride | h_E | h | alpha0 | dt | U | E | C_ot | interface loss | U err | E err | C_ot err "
           "| u_peak | max residual | status | wall s |", "|" + "---|" * 16]
    for r in sorted(data["accuracy"], key=lambda r: scene(r) + (-r["dt"],)):
        base = ref.get(scene(r))
        ok = r["status"] == "ok"
        err = lambda q: ("ref" if r is base else f"{100 * (r[q] / base[q] - 1):+.2f}%" if ok else "-")
        val = lambda q, f: format(r[q], f) if ok else "-"
        acc.append(f"| {' x '.join(map(str, _stride(r)))} | 1/{r['cells_per_length']} | {r['thickness']:g} | {r['alpha0']:g} | {r['dt']:.3g} "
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
    stab = ["| scene | default dt | 1x: status, E_max per period | 2x: status, E_max per period "
            "| ratio 2x / 1x | verdict |", "|---|---|---|---|---|---|"]
    for r in data["stability"]:
        cell = lambda p: f"{p['status']}, {' / '.join(f'{e:.3g}' for e in p['period_max_energy'])}"
        stab.append(f"| {r['scene']} | {r['dt_default']:.3g} | {cell(r['probes'][0])} "
                    f"| {cell(r['probes'][1])} | {' / '.join(f'{q:.2f}' for q in r['energy_ratios'])} "
                    f"| {'stable' if r['stable'] else '**UNSTABLE**'} |")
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
    write_readme_section("coupled_step", (
        "## Coupled step (`benchmarks/coupled_step.py`)\n\n"
        f"Default swimmer, box 3 x 1.5, float32, one core, each solid update at its default dt; "
        f"measured {data.get('timing_measured', '?')} on {data.get('timing_device', '?')}.\n\n" + "\n".join(rows)
        + "\n\nWork-precision in dt (t = 8; U, E over t = 4-8; errors against the smallest dt "
        "of the same scene and grid):\n\n" + "\n".join(acc)
        + "\n\nGrid study of the seed's swimmer (h = 0.05, alpha0 = 0.15, dt = 1.25e-4, t = 8; "
        "U, E over t = 4-8) with every node and with the multiplier at stride 2 x 2:\n\n"
        + "\n".join(study)
        + "\n\nOne factorisation of the implicit system for R steps (default dt, t = 8; U, E over "
        "t = 4-8, the work on the fluid over the run; errors against R = 1):\n\n" + "\n".join(lag)
        + "\n\nStability at the default dt and 2x it (h_E = 1/64, t = 0-4, one "
        "factorisation per 0.005 time units):\n\n" + "\n".join(stab)))


if __name__ == "__main__":
    if sys.argv[1:2] == ["subset"]:             # subset [GRID ...]: the (2, 2) sweeps
        accuracy((2, 2), tuple(int(g) for g in sys.argv[2:]) or (64, 96, 128, 192, 256))
    else:
        for part in sys.argv[1:] or ["timing", "accuracy", "stability", "table"]:
            globals()[part]()
