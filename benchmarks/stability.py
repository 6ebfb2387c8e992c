"""Stability of the coupled step on stiff and extreme scenes (issue 4, section 6).

    python benchmarks/stability.py            # explicit update: the G x K0 map, then alpha = 0.4, Re = 50, 5000
    python benchmarks/stability.py --t-run 1  # shorter probe runs
    python benchmarks/stability.py --implicit # the implicit update (the default) on the same scenes

**Implicit update** (``--implicit``, ``results/stability_implicit.json``, its own table):
every scene is run from rest for two periods (t = 0-4) at its default ``c = 8`` and at 4x
that, ``c = 32``; the scene counts as stable when the health check never fires in either
run and their peak strain energies agree within 25% in each period (an instability grows
at a rate that depends on dt; the start-up from rest, during which the peak energy of a
soft body still grows from the first period to the second, does not).

**Explicit update:**

For each scene the largest stable time step is found by bisection on ``c = dt omega_max``
(omega_max: the lumped-mass beam's highest frequency, the preflight's estimate): a probe
runs the seed's swimmer from rest for ``t_run`` time units (the first contraction, the
largest strain rate of a period) and counts as stable when the rollout's own health check
(non-finite value, J <= 0, CFL > 0.5) never fires **and** the peak strain energy does not
exceed the reference probe's (c = 0.3) by more than 25%. The second test is needed because
the coupled instability can stay bounded: it shows as strain energy growing to 10-400x its
value with J falling, without any value becoming non-finite. The test is one-sided: a
*lower* peak energy at a larger dt is a time-step error (large for soft, nearly
incompressible bodies: -11% to -64% at G = 100, K0 = 1e5 between c = 0.42 and 0.95), not an
instability; the ratio is recorded for every probe. Each extreme scene is then run for one
full period at 0.9x and 1.1x its measured limit, recording the flag and the time it was
raised. Results go to ``benchmarks/results/stability.json`` and the table in
``benchmarks/README.md``.

Scene: the 5% work-precision setting (h_E = 1/64, 80 x 4 Q1-SRI mesh, Peskin-4 kernel,
float32), box 3 x 1.5 with the default fringe, alpha = 0.15, Re = 500 unless varied.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from fishjax.coupling import init_swim_state, make_swim_step, observe, swim_check
from fishjax.material import Material
from fishjax.runner import describe, rollout
from fishjax.solid import max_frequency
from fishjax.scene import H005, SwimSetup, build, elastic_dt_omega

from fluid_step import write_readme_section  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
BASE = SwimSetup(**{**H005, "box": (3.0, 1.5), "solid_update": "explicit"})
IMPLICIT_CS, IMPLICIT_T = (8.0, 32.0), 4.0
MAP_G, MAP_K0 = (1e2, 1e3, 1e4), (1e3, 1e4, 1e5)
EXTREMES = {"alpha = 0.4": {"alpha0": 0.4}, "Re = 50": {"re": 50.0}, "Re = 5000": {"re": 5000.0}}


ENERGY_TOLERANCE = 0.25


def probe(setup: SwimSetup, c: float, t_run: float, omega: float, ref_energy=None) -> dict:
    """Run ``setup`` at ``dt = c / omega`` for ``t_run``; returns the status record, stable
    when the health check passes and the peak strain energy is within ``(1 +
    ENERGY_TOLERANCE)`` times ``ref_energy`` when given (growth, not loss, is the
    instability's mark); ``period_max_energy`` holds the peak of each period."""
    dt = c / omega
    config, params = build(dataclasses.replace(setup, dt=dt))
    n = int(np.ceil(t_run / dt))
    periods = max(1, int(round(t_run / setup.period)))
    chunks = 20 * periods
    every = int(np.ceil(n / chunks))
    step = make_swim_step(config)
    t0 = time.time()
    state, status, obs = jax.jit(lambda s: rollout(step, s, params, chunks, every, observe(config),
                                                   swim_check(config)))(
        init_swim_state(config, params, dtype=setup.dtype))
    healthy = not bool(status.failed)
    energy = np.asarray(obs["strain_energy"])
    e_max = float(np.nanmax(energy))
    per_period = [float(np.nanmax(e)) for e in np.array_split(energy, periods)]
    energy_ok = ref_energy is None or e_max <= (1 + ENERGY_TOLERANCE) * ref_energy
    return {"c": c, "dt": dt, "stable": healthy and energy_ok, "status": describe(status, dt),
            "period_max_energy": per_period,
            "cg_iterations": getattr(config.solid_update, "iterations", 0),
            "refresh": getattr(config.solid_update, "refresh", None),
            "t_fail": None if healthy else float(status.step) * dt, "max_strain_energy": e_max,
            "energy_ratio": None if ref_energy is None else e_max / ref_energy,
            "max_cfl": float(np.nanmax(np.asarray(obs["cfl"]))),
            "min_J": float(np.nanmin(np.asarray(obs["j_min"]))),
            "wall_s": time.time() - t0}


def limit(setup: SwimSetup, t_run: float, lo=0.3, hi=1.6, iterations=5) -> dict:
    """Bisection on ``c = dt omega_max`` between a stable ``lo`` and an unstable ``hi``."""
    omega = float(max_frequency(build(setup)[0].mesh,
                                Material(G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0))))
    ref = probe(setup, lo, t_run, omega)
    probes = [ref, probe(setup, hi, t_run, omega, ref["max_strain_energy"])]
    if not probes[0]["stable"] or probes[1]["stable"]:
        return {"omega_max": omega, "c_limit": None, "probes": probes,
                "note": f"bracket [{lo}, {hi}] does not straddle the limit"}
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        p = probe(setup, mid, t_run, omega, ref["max_strain_energy"])
        probes.append(p)
        lo, hi = (mid, hi) if p["stable"] else (lo, mid)
    return {"omega_max": omega, "c_limit": lo, "c_unstable": hi, "dt_limit": lo / omega,
            "probes": probes}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", action="store_true", help="only redraw the table")
    ap.add_argument("--t-run", type=float, default=1.0)
    ap.add_argument("--confirm-t", type=float, default=2.0)
    ap.add_argument("--implicit", action="store_true", help="the implicit solid update")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    if args.implicit:
        return implicit_main(args.table)
    out = os.path.join(HERE, "results", "stability.json")
    recs = json.load(open(out)) if os.path.exists(out) else []
    done = {r["scene"] for r in recs}
    if args.table:
        return write_table(recs)

    def save(rec):
        recs.append(rec)
        json.dump(recs, open(out, "w"), indent=1)
        print(json.dumps({k: v for k, v in rec.items() if k != "probes"}), flush=True)

    for name, kw in _scenes():
        confirm = name in EXTREMES
        if name in done:
            continue
        setup = dataclasses.replace(BASE, **kw)
        rec = {"scene": name, **kw, "t_run": args.t_run, **limit(setup, args.t_run)}
        if confirm and rec["c_limit"]:
            ref = probe(setup, 0.3, args.confirm_t, rec["omega_max"])
            rec["confirm"] = {f"{f}x": probe(setup, f * rec["c_limit"], args.confirm_t,
                                             rec["omega_max"], ref["max_strain_energy"])
                              for f in (0.9, 1.1)}
        save(rec)
    write_table(recs)


def _scenes():
    return ([(f"G = {G:g}, K0 = {K0:g}", {"G": G, "K0": K0}) for G in MAP_G for K0 in MAP_K0]
            + list(EXTREMES.items()))


def implicit_main(table_only: bool):
    out = os.path.join(HERE, "results", "stability_implicit.json")
    recs = json.load(open(out)) if os.path.exists(out) else []
    done = {r["scene"] for r in recs}
    for name, kw in ([] if table_only else _scenes()):
        if name in done:
            continue
        setup = dataclasses.replace(BASE, solid_update="implicit", **kw)
        omega = float(max_frequency(build(setup)[0].mesh,
                                    Material(G=jnp.asarray(setup.G), K0=jnp.asarray(setup.K0))))
        recs.append({"scene": name, **kw, "omega_max": omega, "t_run": IMPLICIT_T,
                     "probes": [probe(setup, c, IMPLICIT_T, omega) for c in IMPLICIT_CS]})
        json.dump(recs, open(out, "w"), indent=1)
        print(json.dumps(recs[-1]), flush=True)
    rows = ["| scene | omega_max | " + " | ".join(
                f"c = {c:g}: dt, CG its, status, E_max t = 0-2 / 2-4, min J" for c in IMPLICIT_CS)
            + " | E_max ratio c = 32 / 8 per period | verdict |",
            "|---|---|" + "---|" * (len(IMPLICIT_CS) + 2)]
    for r in recs:
        a, b = r["probes"]
        ratios = [y / x for x, y in zip(a["period_max_energy"], b["period_max_energy"])]
        healthy = a["status"] == b["status"] == "ok"
        r["stable"] = healthy and all(abs(q - 1) <= ENERGY_TOLERANCE for q in ratios)
        cells = [f"{p['dt']:.3g}, {p['cg_iterations']}, {p['status']}, "
                 f"{' / '.join(f'{e:.3g}' for e in p['period_max_energy'])}, {p['min_J']:.3f}"
                 for p in r["probes"]]
        rows.append(f"| {r['scene']} | {r['omega_max']:.4g} | " + " | ".join(cells)
                    + f" | {' / '.join(f'{q:.2f}' for q in ratios)} | "
                    + ("stable" if r["stable"] else "**UNSTABLE**") + " |")
    json.dump(recs, open(out, "w"), indent=1)
    write_readme_section("stability_implicit",
                         "## Implicit-update stability (`benchmarks/stability.py --implicit`)\n\n"
                         "Seed's swimmer, box 3 x 1.5, h_E = 1/64, float32, from rest to t = 4 "
                         "at c = dt omega_max = 8 (the default) and 32; stable = no health flag "
                         "in either run and their peak strain energies within 25% of each other "
                         "in each period.\n\n" + "\n".join(rows))


def write_table(recs):
    rows = ["| scene | omega_max | preflight dt limit | measured limit dt | "
            "c = dt omega at the limit | 0.9x limit, t = 0-2 (E_max / E_max at c = 0.3) "
            "| 1.1x limit, t = 0-2 |",
            "|---|---|---|---|---|---|---|"]
    for r in recs:
        conf = r.get("confirm", {})
        cell = lambda k: (f"{'stable' if conf[k]['stable'] else 'UNSTABLE'}: {conf[k]['status']}, "
                          f"E_max ratio {conf[k]['energy_ratio']:.3g}" if k in conf else "-")
        lim = (f"{r['dt_limit']:.3g} (unstable at {r['c_unstable'] / r['omega_max']:.3g})"
               if r.get("c_limit") else r.get("note", "-"))
        c_pre = elastic_dt_omega(r.get("G", BASE.G), r.get("re", BASE.re))
        rows.append(f"| {r['scene']} | {r['omega_max']:.4g} | {c_pre / r['omega_max']:.3g} "
                    f"| {lim} | {r.get('c_limit') or '-'} | {cell('0.9x')} | {cell('1.1x')} |")
    write_readme_section("stability", "## Coupled-step stability (`benchmarks/stability.py`)\n\n"
                         + "\n".join(rows))


if __name__ == "__main__":
    main()
