"""Error against run time for the seed's alpha = 0.15 swimmer (issue 4, section 5).

    python benchmarks/work_precision.py           # all runs (about 30 min on 2 cores), resumable
    python benchmarks/work_precision.py --table   # redo the analysis and table only

Runs the free swimmer (Re = 500, G = 1e3, K0 = 1e4, T = 2, delta = 0.4, h = 0.05, Peskin-4
kernel, box 3 x 1.5 with fringe) from rest to t = 8 and measures, over the last two periods
(t in [4, 8]), the mean CoM speed U and the mean strain energy E.

Each run is ``(solid update, 1/h_E, c = dt omega_max, dtype)``. The implicit solid update
(the default) is run at c = 8 (its default) for h_E = 1/48 ... 1/128, so dt ~ h_E and one
Richardson order covers both; c = 4 and 16 at 1/64 give the time-step sensitivity, and
float32 the rounding. The explicit update at its default (c = 0.44) is the previous
default, for comparison. Reference: Richardson extrapolation of the float64 implicit
1/80, 1/96, 1/128 sequence (order fitted from the three values); when the three are not
monotone, the finest run (and it is then left out of the "cheapest" choice). Error =
|value / reference - 1|; work = wall seconds per simulated time unit on this machine
(compile included, about 2-5%). Results: ``benchmarks/results/work_precision.json``,
``docs/img/work_precision.png`` and a table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import h5py
import jax
import numpy as np

jax.config.update("jax_enable_x64", True)

from fishjax.material import Material  # noqa: E402
from fishjax.solid import max_frequency  # noqa: E402
from fishjax.scene import H005, SwimSetup, build, cg_iterations_for
from fishjax.swim import run_swim  # noqa: E402

from fluid_step import write_readme_section  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "work_precision.json")
REF_GRIDS = (80, 96, 128)
RUNS = ([("implicit", n, 8.0, "float64") for n in (48, 64) + REF_GRIDS]
        + [("implicit", 64, c, "float64") for c in (4.0, 16.0)]
        + [("implicit", n, 8.0, "float32") for n in (48, 64)]
        + [("explicit", 64, 0.44, "float32")])
T_END, WINDOW = 8.0, (4.0, 8.0)
QUANTITIES = ("U", "E")
KEY = ("solid_update", "cells_per_length", "dt_omega", "dtype")


def measure(path: str) -> dict:
    """U and E over ``WINDOW`` from a run file's time series."""
    with h5py.File(path, "r") as f:
        t, com = f["series/t"][...], f["series/com"][...]
        strain = f["series/strain_integral"][...]
    i, j = (int(np.argmin(np.abs(t - w))) for w in WINDOW)
    return {"U": float(np.linalg.norm(com[j] - com[i]) / (t[j] - t[i])),
            "E": float((strain[j] - strain[i]) / (t[j] - t[i]))}


def run(update: str, n: int, c: float, dtype: str) -> dict:
    setup = SwimSetup(**{**H005, "box": (3.0, 1.5), "cells_per_length": n, "t_end": T_END,
                         "snapshot_every": 0.5, "dtype": dtype, "solid_update": update})
    omega = max_frequency(build(setup)[0].mesh, Material(G=setup.G, K0=setup.K0))
    setup = dataclasses.replace(setup, dt=c / omega,
                                out=os.path.join(HERE, "results", "swim", f"wp_{update}_{n}_{c:g}_{dtype}.h5"))
    t0 = time.time()
    summary = run_swim(setup, progress=False)
    wall = time.time() - t0
    return {"solid_update": update, "cells_per_length": n, "dt_omega": c, "dtype": dtype,
            "dt": c / omega, "cg_iterations": cg_iterations_for(c) if update == "implicit" else 0,
            "status": summary["status"], "wall_s": wall, "wall_per_time": wall / T_END,
            **measure(setup.out)}


def richardson(h, f):
    """Extrapolate f(h) = f0 + C h^p from three (h, f) points; returns (f0, p)."""
    (h1, h2, h3), (f1, f2, f3) = np.asarray(h, float), np.asarray(f, float)
    ratio = (f1 - f2) / (f2 - f3)

    def g(p):                      # (h1^p - h2^p) / (h2^p - h3^p) - ratio
        return (h1**p - h2**p) / (h2**p - h3**p) - ratio

    ps = np.linspace(0.2, 6.0, 2901)
    vals = np.array([g(p) for p in ps])
    sign = np.where(np.diff(np.sign(vals)) != 0)[0]
    if not len(sign):
        return float("nan"), float("nan")
    p = float(ps[sign[0]])
    c = (f1 - f2) / (h1**p - h2**p)
    return float(f1 - c * h1**p), p


def _is_ref(r):
    return (r["solid_update"] == "implicit" and r["dt_omega"] == 8.0 and r["dtype"] == "float64"
            and r["cells_per_length"] in REF_GRIDS)


def analyse(recs):
    base = sorted(filter(_is_ref, recs), key=lambda r: r["cells_per_length"])
    ref = {}
    for q in QUANTITIES:
        f0, p = (richardson([1 / r["cells_per_length"] for r in base], [r[q] for r in base])
                 if len(base) == 3 else (float("nan"), float("nan")))
        kind = "richardson"
        if not np.isfinite(f0) and base:       # no monotone 3-grid sequence: finest run
            f0, kind = base[-1][q], f"finest run (1/{base[-1]['cells_per_length']}), not converged"
        ref[q] = {"value": f0, "order": p, "kind": kind}
    for r in recs:
        r["error"] = {q: abs(r[q] / ref[q]["value"] - 1) for q in QUANTITIES}
    cheapest = {}
    # against a finest-run reference, that run's zero error proves nothing: leave it out
    own = base[-1] if base and any(v["kind"] != "richardson" for v in ref.values()) else None
    for tol in (0.05, 0.01):
        ok = [r for r in recs if max(r["error"].values()) <= tol and r is not own]
        cheapest[f"{tol:g}"] = (min(ok, key=lambda r: r["wall_per_time"]) if ok else None)
    return ref, cheapest


def _label(r):
    return (f"{r['solid_update']}, h_E = 1/{r['cells_per_length']}, dt omega_max = "
            f"{r['dt_omega']:g} (dt = {r['dt']:.3g}), {r['dtype']}")


def report(recs):
    ref, cheapest = analyse(recs)
    rows = ["| solid update | h_E | dt omega_max | dt | CG its | dtype | U (t 4-8) | E (t 4-8) "
            "| error U | error E | wall s / time unit |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(recs, key=lambda r: tuple(r[k] for k in KEY)):
        rows.append(f"| {r['solid_update']} | 1/{r['cells_per_length']} | {r['dt_omega']:g} "
                    f"| {r['dt']:.3g} | {r['cg_iterations'] or '-'} | {r['dtype']} | {r['U']:.5f} "
                    f"| {r['E']:.5f} | {r['error']['U']:.1%} | {r['error']['E']:.1%} "
                    f"| {r['wall_per_time']:.1f} |")
    rows.append(f"| reference: {ref['U']['kind']} / {ref['E']['kind']} | | 8 | | | float64 | "
                f"{ref['U']['value']:.5f} (p = {ref['U']['order']:.2f}) "
                f"| {ref['E']['value']:.5f} (p = {ref['E']['order']:.2f}) | | | |")
    lines = [f"- cheapest within {float(tol):.0%} (both U and E): "
             + (f"{_label(r)}: {r['wall_per_time']:.1f} s per time unit" if r else "none of these runs")
             for tol, r in cheapest.items()]
    body = ("## Error against run time, alpha = 0.15 swimmer (`benchmarks/work_precision.py`)\n\n"
            "Box 3 x 1.5, from rest to t = 8, U and E over t in [4, 8]; 2 CPU cores; errors "
            "against the reference row (Richardson over the float64 implicit runs at 1/80, "
            "1/96, 1/128 and dt omega_max = 8, dt ~ h_E, when the three are monotone, else the "
            "finest run).\n\n" + "\n".join(rows) + "\n\n" + "\n".join(lines))
    write_readme_section("work_precision", body)
    json.dump({"runs": recs, "reference": ref,
               "cheapest": {k: (v and {q: v[q] for q in KEY + ("dt",)}) for k, v in cheapest.items()}},
              open(OUT, "w"), indent=1)
    plot(recs, ref)
    print(body)


def plot(recs, ref):
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    families = {"implicit, dt omega = 8, float64": lambda r: (
                    r["solid_update"] == "implicit" and r["dt_omega"] == 8.0 and r["dtype"] == "float64"),
                "implicit, dt omega = 8, float32": lambda r: (
                    r["solid_update"] == "implicit" and r["dt_omega"] == 8.0 and r["dtype"] == "float32"),
                "implicit, 1/64, dt omega = 4 / 16": lambda r: (
                    r["solid_update"] == "implicit" and r["dt_omega"] != 8.0),
                "explicit (previous default), float32": lambda r: r["solid_update"] == "explicit"}
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True)
    for ax, q in zip(axes, QUANTITIES):
        for (name, sel), m in zip(families.items(), "osD^"):
            rs = sorted((r for r in recs if sel(r) and r["error"][q] > 0), key=lambda r: r["wall_per_time"])
            if rs:
                ax.loglog([r["wall_per_time"] for r in rs], [max(r["error"][q], 1e-4) for r in rs],
                          m + "-", label=name)
                for r in rs:
                    ax.annotate(f"1/{r['cells_per_length']}, {r['dt_omega']:g}",
                                (r["wall_per_time"], max(r["error"][q], 1e-4)), fontsize=6)
        for tol in (0.05, 0.01):
            ax.axhline(tol, color="0.6", lw=0.8, ls="--")
        ax.set_xticks([3, 5, 10, 20, 50])
        ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("wall seconds per simulated time unit (2 CPU cores)")
        ax.set_title(f"{q} over t = 4-8, alpha = 0.15", fontsize=9)
    kinds = {"richardson": "Richardson extrapolation"}
    axes[0].set_ylabel("relative error vs the " + " / ".join(
        sorted({kinds.get(v["kind"], v["kind"]) for v in ref.values()})), fontsize=8)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "..", "docs", "img", "work_precision.png"), dpi=120)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--only", nargs="*", default=None, metavar="UPDATE:N:C:DTYPE",
                    help="runs to do, e.g. implicit:64:8:float64 (default: all of RUNS)")
    args = ap.parse_args()
    recs = json.load(open(OUT))["runs"] if os.path.exists(OUT) else []
    recs = [r for r in recs if all(k in r for k in KEY)]
    os.makedirs(os.path.join(HERE, "results", "swim"), exist_ok=True)
    todo = RUNS if args.only is None else [(u, int(n), float(c), d) for u, n, c, d in
                                           (x.split(":") for x in args.only)]
    if not args.table:
        for spec in todo:
            if any(tuple(r[k] for k in KEY) == spec for r in recs):
                continue
            recs.append(run(*spec))
            json.dump({"runs": recs}, open(OUT, "w"), indent=1)
            print(json.dumps(recs[-1]), flush=True)
    report(recs)


if __name__ == "__main__":
    main()
