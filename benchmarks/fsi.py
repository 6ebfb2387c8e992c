"""Dynamic FSI benchmarks: error against run time over grids, kernels and solid updates.

    python benchmarks/fsi.py slab        # the slab in oscillatory shear (resumable)
    python benchmarks/fsi.py profile     # where the slab's error sits: docs/img/slab_error.png
    python benchmarks/fsi.py table       # redraw the table from the JSON

**slab**: ``fishjax validate slab-shear`` (exact time-periodic solution) for the four
(rho_r, G, Re) of the benchmark at 32, 64 and 128 cells per box height, both kernels and
both solid updates at their default dt (the implicit one to 64 cells:
:data:`IMPLICIT_MAX_CELLS`), one process on one core, float64. One record per
run and metric: ``{case, kernel, solid_update, h_E, metric, value, reference, rel_error,
wall_s, default}`` with ``default: true`` for fishjax's defaults (peskin4, implicit);
``reference`` is 0 for the error metrics (the exact solution), ``rel_error`` the error
itself. A killed run resumes where it stopped.

**profile**: cases (1, 1, 10) and (1, 100, 100) at 64 cells, explicit update, both kernels:
the largest error of the grid velocity over the third period at each height, against the
distance from the slab (stored under ``profiles`` in the JSON, drawn to
docs/img/slab_error.png).
"""

from __future__ import annotations

import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "fsi.json")
SLAB_CELLS = (32, 64, 128)
#: The implicit update's solve on the strip inverts station blocks 2 n_x wide (160 at 128
#: cells: about 0.1 s a step on one core), so it runs to 64 cells only.
IMPLICIT_MAX_CELLS = 64


def _load():
    return json.load(open(OUT)) if os.path.exists(OUT) else {"records": []}


def _save(part: str, value):
    """Write one part of the results, re-reading the others (the modes can run side by
    side in two processes)."""
    data = _load()
    data[part] = value
    tmp = OUT + ".tmp"
    json.dump(data, open(tmp, "w"), indent=1)
    os.replace(tmp, OUT)


def slab():
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax

    jax.config.update("jax_enable_x64", True)
    from fishjax.validation.fsi_cases import SLAB_PARAMETERS, slab_shear

    records = _load()["records"]
    done = {(r["case"], r["kernel"], r["solid_update"], r["h_E"]) for r in records}
    for name in SLAB_PARAMETERS:
        for update in ("implicit", "explicit"):
            for kernel in ("peskin4", "bilinear"):
                for cells in SLAB_CELLS:
                    key = (f"slab-shear/{name}", kernel, update, 1 / cells)
                    if key in done or (update == "implicit" and cells > IMPLICIT_MAX_CELLS):
                        continue
                    r = slab_shear(parameters=name, cells=cells, kernel=kernel, solid_update=update)
                    m = r["metrics"]
                    for metric in ("error", "body_error"):
                        records.append(
                            {"case": key[0], "kernel": kernel, "solid_update": update,
                             "h_E": key[3], "metric": metric, "value": m[metric],
                             "reference": 0.0, "rel_error": m[metric], "wall_s": m["wall_s"],
                             "default": kernel == "peskin4" and update == "implicit",
                             "dt": r["parameters"]["dt"], "status": m["status"],
                             "error_from_face": m["error_from_face"]})
                    _save("records", records)
                    print(json.dumps(records[-2]), flush=True)
    _save("device", f"a {os.cpu_count()}-core CPU, one core")


def profile():
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from fishjax.coupling import make_swim_step, swim_check
    from fishjax.runner import jit_rollout, rollout
    from fishjax.validation.fsi_cases import (SAMPLES_PER_PERIOD, SLAB_FACES, SLAB_PARAMETERS,
                                              slab_amplitude, slab_scene)

    profiles = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=False)
    for ax, name in zip(axes, ("a", "b")):
        rho_r, G, re = SLAB_PARAMETERS[name]
        for kernel, style in (("peskin4", "-"), ("bilinear", "--")):
            config, params, state, every = slab_scene(name, 64, kernel, "explicit")
            step = make_swim_step(config)
            obs = lambda s, p: {"t": s.n * p.dt, "u": jnp.mean(s.flow.u[0], axis=0)}
            _, _, o = jit_rollout(lambda s: rollout(step, s, params, 3 * SAMPLES_PER_PERIOD, every,
                                                    obs, swim_check(config)))(state)
            o = jax.tree.map(np.asarray, o)
            y = config.flow.grid.nodes()[1][0]
            t = o["t"][-SAMPLES_PER_PERIOD:, None]
            exact = (slab_amplitude(y, rho_r, G, re)[None] * np.exp(2j * np.pi * t)).imag
            err = np.abs(o["u"][-SAMPLES_PER_PERIOD:] - exact).max(0) / np.abs(exact).max()
            profiles.append({"case": f"slab-shear/{name}", "kernel": kernel, "cells": 64,
                             "y": y.tolist(), "error": err.tolist()})
            ax.plot(y, 100 * err, style, label=kernel)
        ax.axvspan(*SLAB_FACES, color="0.85", label="slab")
        ax.set_title(f"(rho_r, G, Re) = ({rho_r:g}, {G:g}, {re:g})")
        ax.set_xlabel("y (box heights)")
        ax.set_ylabel("max |u_x - v| over a period / max |v|  (%)")
        ax.legend()
    fig.suptitle("Slab in oscillatory shear, 64 cells: where the velocity error sits")
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "..", "docs", "img", "slab_error.png"), dpi=110)
    _save("profiles", profiles)


def table():
    import numpy as np

    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    recs = [r for r in _load()["records"] if r["metric"] == "error"]
    rows = ["| case (rho_r, G, Re) | solid update | kernel | error at 1/32 | 1/64 | 1/128 "
            "| order | wall s at 1/64 |", "|---|---|---|---|---|---|---|---|"]
    labels = {"a": "(1, 1, 10)", "b": "(1, 100, 100)", "c": "(2, 10, 10)", "d": "(2, 1, 100)"}
    keys = sorted({(r["case"], r["solid_update"], r["kernel"]) for r in recs})
    for case, update, kernel in keys:
        sel = {r["h_E"]: r for r in recs if (r["case"], r["solid_update"], r["kernel"]) == (case, update, kernel)}
        hs = sorted(sel, reverse=True)
        ok = [h for h in hs if sel[h]["status"] == "ok"]
        order = (np.polyfit(np.log(ok), np.log([sel[h]["value"] for h in ok]), 1)[0]
                 if len(ok) >= 2 else float("nan"))
        cell = lambda h: (f"{100 * sel[h]['value']:.2f}%" if h in sel and sel[h]["status"] == "ok"
                          else sel[h]["status"] if h in sel else "-")
        rows.append(f"| {case.split('/')[1]} {labels[case.split('/')[1]]} | {update} | {kernel} "
                    f"| {cell(1 / 32)} | {cell(1 / 64)} | {cell(1 / 128)} | {order:.2f} "
                    f"| {sel[1 / 64]['wall_s']:.1f} |" if 1 / 64 in sel else "")
    write_readme_section("fsi-slab", "\n".join(r for r in rows if r))


if __name__ == "__main__":
    {"slab": slab, "profile": profile, "table": table}[sys.argv[1] if len(sys.argv) > 1 else "table"]()
