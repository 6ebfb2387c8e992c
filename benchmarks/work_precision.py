"""Error against run time for the seed's alpha = 0.15 swimmer (issue 4, section 5).

    python benchmarks/work_precision.py           # all runs (about 30 min on 2 cores), resumable
    python benchmarks/work_precision.py --table   # redo the analysis and table only

Runs the free swimmer (Re = 500, G = 1e3, K0 = 1e4, T = 2, delta = 0.4, h = 0.05, Peskin-4
kernel, explicit solid update, float32, box 3 x 1.5 with fringe) to t = 4 at
h_E = 1/48, 1/64, 1/80, 1/96 at dt = the preflight default (0.44/omega_max, which scales
with h_E), and at half of it at 1/64. Measured quantities over the
second period (t in [2, 4]): the mean CoM speed U and the mean strain energy E.

Reference: Richardson extrapolation of the 64/80/96 sequence at the default dt (dt ~ h_E,
so one order p covers both), with p fitted from the three values; the time-step
contribution is read off the dt / 2 runs. Error = |value / reference - 1|; work = wall
seconds per simulated time unit on this machine (compile included, about 2-5%).
Results: ``benchmarks/results/work_precision.json``, ``docs/img/work_precision.png`` and a
table in ``benchmarks/README.md``.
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

from fishjax.swim import SwimSetup, build, run_swim, stable_dt  # noqa: E402

from fluid_step import write_readme_section  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "work_precision.json")
RUNS = [(48, 1.0), (64, 1.0), (64, 0.5), (80, 1.0), (96, 1.0)]
T_END, WINDOW = 4.0, (2.0, 4.0)
QUANTITIES = ("U", "E")


def measure(path: str) -> dict:
    """U and E over ``WINDOW`` from a run file's time series."""
    with h5py.File(path, "r") as f:
        t, com = f["series/t"][...], f["series/com"][...]
        strain = f["series/strain_integral"][...]
    i, j = (int(np.argmin(np.abs(t - w))) for w in WINDOW)
    return {"U": float(np.linalg.norm(com[j] - com[i]) / (t[j] - t[i])),
            "E": float((strain[j] - strain[i]) / (t[j] - t[i]))}


def run(n: int, dt_factor: float, dtype: str = "float32") -> dict:
    setup = SwimSetup(box=(3.0, 1.5), cells_per_length=n, t_end=T_END, snapshot_every=0.5,
                      dtype=dtype)
    config, _ = build(setup)
    dt = 0.8 * stable_dt(config, setup.re, setup.G, setup.K0) * dt_factor
    h5 = os.path.join(HERE, "results", "swim", f"wp_{n}_{dt_factor:g}_{dtype}.h5")
    t0 = time.time()
    summary = run_swim(dataclasses.replace(setup, dt=dt, out=h5), progress=False)
    wall = time.time() - t0
    return {"cells_per_length": n, "dt_factor": dt_factor, "dtype": dtype, "dt": dt,
            "status": summary["status"],
            "wall_s": wall, "wall_per_time": wall / T_END, **measure(h5)}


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


def analyse(recs):
    base = sorted((r for r in recs if r["dt_factor"] == 1.0 and r["cells_per_length"] >= 64
                   and r["dtype"] == "float32"), key=lambda r: r["cells_per_length"])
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
    own = base[-1] if base and ref["U"]["kind"] != "richardson" else None
    for tol in (0.05, 0.01):
        ok = [r for r in recs if max(r["error"].values()) <= tol and r is not own]
        cheapest[f"{tol:g}"] = (min(ok, key=lambda r: r["wall_per_time"]) if ok else None)
    return ref, cheapest


def report(recs):
    ref, cheapest = analyse(recs)
    rows = ["| h_E | dt | dtype | U (t 2-4) | E (t 2-4) | error U | error E | wall s / time unit |",
            "|---|---|---|---|---|---|---|---|"]
    for r in sorted(recs, key=lambda r: (r["cells_per_length"], -r["dt_factor"], r["dtype"])):
        rows.append(f"| 1/{r['cells_per_length']} | {r['dt']:.3g} | {r['dtype']} | {r['U']:.5f} | {r['E']:.5f} "
                    f"| {r['error']['U']:.1%} | {r['error']['E']:.1%} | {r['wall_per_time']:.1f} |")
    rows.append(f"| reference: {ref['U']['kind']} / {ref['E']['kind']} | | float32 | "
                f"{ref['U']['value']:.5f} (p = {ref['U']['order']:.2f}) "
                f"| {ref['E']['value']:.5f} (p = {ref['E']['order']:.2f}) | | | |")
    lines = []
    for tol, r in cheapest.items():
        lines.append(f"- cheapest within {float(tol):.0%} (both U and E): "
                     + (f"h_E = 1/{r['cells_per_length']}, dt = {r['dt']:.3g} "
                        f"({r['wall_per_time']:.1f} s per time unit)" if r else "none of these runs"))
    body = ("## Error against run time, alpha = 0.15 swimmer (`benchmarks/work_precision.py`)\n\n"
            "Box 3 x 1.5, t = 4, U and E over t in [2, 4]; 2 CPU cores; errors against the "
            "reference row (Richardson over 1/64, 1/80, 1/96 at the default dt when the three "
            "form a monotone sequence, else the finest run).\n\n"
            + "\n".join(rows) + "\n\n" + "\n".join(lines))
    write_readme_section("work_precision", body)
    json.dump({"runs": recs, "reference": ref,
               "cheapest": {k: (v and {"cells_per_length": v["cells_per_length"], "dt": v["dt"]})
                            for k, v in cheapest.items()}},
              open(OUT, "w"), indent=1)
    plot(recs, ref)
    print(body)


def plot(recs, ref):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for q, m in zip(QUANTITIES, "os"):
        for fac, col in ((1.0, "C0"), (0.5, "C1"), (0.25, "C2")):
            rs = sorted((r for r in recs if r["dt_factor"] == fac and r["dtype"] == "float32"
                         and max(r["error"].values()) > 0),        # not the reference itself
                        key=lambda r: r["wall_per_time"])
            if rs:
                ax.loglog([r["wall_per_time"] for r in rs], [max(r["error"][q], 1e-5) for r in rs],
                          m + "-", color=col, label=f"{q}, dt = {fac:g} x default")
                for r in rs:
                    ax.annotate(f"1/{r['cells_per_length']}", (r["wall_per_time"], max(r["error"][q], 1e-5)),
                                fontsize=6)
    for tol in (0.05, 0.01):
        ax.axhline(tol, color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("wall seconds per simulated time unit (2 CPU cores)")
    ax.set_ylabel(f"relative error vs the {ref['U']['kind']}", fontsize=8)
    ax.set_title("float32 runs, alpha = 0.15, t = 2-4", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = os.path.join(HERE, "..", "docs", "img", "work_precision.png")
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--dtype", default="float32",
                    help="float64 runs check the float32 rounding of small-dt runs")
    ap.add_argument("--only", nargs="*", default=None, metavar="N:FACTOR",
                    help="runs to do, e.g. 64:1 64:0.5 (default: all of RUNS)")
    args = ap.parse_args()
    recs = json.load(open(OUT))["runs"] if os.path.exists(OUT) else []
    os.makedirs(os.path.join(HERE, "results", "swim"), exist_ok=True)
    todo = RUNS if args.only is None else [(int(a), float(b)) for a, b in
                                           (x.split(":") for x in args.only)]
    if not args.table:
        for n, fac in todo:
            if any(r["cells_per_length"] == n and r["dt_factor"] == fac and r["dtype"] == args.dtype
                   for r in recs):
                continue
            recs.append(run(n, fac, args.dtype))
            json.dump({"runs": recs}, open(OUT, "w"), indent=1)
            print(json.dumps(recs[-1]), flush=True)
    report(recs)


if __name__ == "__main__":
    main()
