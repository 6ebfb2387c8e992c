"""The effective hydrodynamic thickness of the swimmer's body (issue 14, item 2):
``fishjax validate effective-thickness`` over grids, kernels, couplings and placements.

    python benchmarks/effective_thickness.py          # the sweep (resumable), then the table
    python benchmarks/effective_thickness.py --table  # only redraw the table

A layer laid out as the swimmer's body (h = 0.025, the calibrated body; 0.05, the old
default; 0, one row of points) held in a Poiseuille gap; its effective walls from the
steady parabola (:mod:`fishjax.validation.interface_cases`). For each h_E in
:data:`CELLS`, kernel and coupling stride, three placements of the layer's mid-plane
(on a grid node, a quarter and half a cell above it): the record keeps the three
``h_eff`` and their mean. One record per run in ``benchmarks/results/effective_thickness.json``
(``{thickness, cells_per_length, kernel, coupling_stride, offset, jump_correction, h_eff,
excess_cells, curvature_error, drift, status, wall_s}``), float64, one process; a killed
sweep resumes. With the jump-corrected constraint (:data:`JUMP`) the faces' points hold
the fluid where they are (:mod:`fishjax.rigid`).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "effective_thickness.json")
CELLS = (64, 96, 128, 160, 192, 256)
THICKNESSES = (0.025, 0.05, 0.0)
KERNELS = ("peskin4", "bilinear")
STRIDES = ((1, 1), (2, 2))
OFFSETS = (0.0, 0.25, 0.5)


#: The jump-corrected constraint on the rigid layer's faces (``jump_correction``): the
#: bilinear kernel at stride 2 x 2, the bodies with faces.
JUMP = (("bilinear",), ((2, 2),), (0.025, 0.05))


def key(r: dict) -> tuple:
    return (r["thickness"], r["cells_per_length"], r["kernel"], tuple(r["coupling_stride"]),
            r["offset"], r.get("jump_correction", False))


def runs():
    """``(thickness, kernel, stride, cells, offset, jump_correction)`` of every run."""
    plain = itertools.product(THICKNESSES, KERNELS, STRIDES, CELLS, OFFSETS, (False,))
    kernels, strides, thicknesses = JUMP
    jump = itertools.product(thicknesses, kernels, strides, CELLS, OFFSETS, (True,))
    return itertools.chain(plain, jump)


def sweep(records: list[dict]) -> None:
    import jax

    jax.config.update("jax_enable_x64", True)
    from fishjax.validation import run_case

    done = {key(r) for r in records}
    for h, kernel, stride, n, off, jump in runs():
        if (h, n, kernel, stride, off, jump) in done:
            continue
        try:
            res = run_case("effective-thickness", thickness=h, cells_per_length=n, kernel=kernel,
                           coupling_stride=stride, offset=off, jump_correction=jump)
        except ValueError as err:            # the correction's rows under a cell apart
            print(f"h {h} 1/{n} {kernel} {stride} +{off} jump {jump}: refused ({err})")
            continue
        m = res["metrics"]
        records.append({"thickness": h, "cells_per_length": n, "kernel": kernel,
                        "coupling_stride": list(stride), "offset": off, "jump_correction": jump,
                        **{q: m[q] for q in ("h_eff", "excess_cells", "curvature_error",
                                             "drift", "status", "wall_s")}})
        print(f"h {h} 1/{n} {kernel} {stride} +{off} jump {jump}: h_eff {m['h_eff']:.5f} "
              f"({m['excess_cells']:+.3f} cells a face), "
              f"curvature {m['curvature_error']:.1e}", flush=True)
        json.dump(records, open(OUT, "w"), indent=1)


#: A run whose fitted curvature is further than this from ``-f Re`` stopped at ``t_max``
#: before its steady state (the every-node Peskin-4 layers' slowest modes): left out of
#: the means and counted in the table.
STEADY_CURVATURE = 1e-6


def table(records: list[dict]) -> str:
    """Mean h_eff over the steady placements and its spread, per body, kernel, stride and
    grid; the fitted order of ``h_eff - h`` over the grids from 1/128 (the asymptotic
    ones)."""
    groups = {}
    for r in records:
        kernel = r["kernel"] + (", jump-corrected" if r.get("jump_correction") else "")
        groups.setdefault((r["thickness"], kernel, tuple(r["coupling_stride"]),
                           r["cells_per_length"]), []).append(r)
    steady = lambda rs: [r for r in rs if r["curvature_error"] <= STEADY_CURVATURE
                         and r.get("status", "ok") == "ok"]
    mean = lambda rs: float(np.mean([r["h_eff"] for r in steady(rs)])) if steady(rs) else np.nan
    rows = ["| h | kernel | stride | h_E | h_eff (mean of the steady placements) | h_eff / h | "
            "excess a face, cells (min to max) | placements steady | order of h_eff - h "
            "from 1/128 |", "|---" * 9 + "|"]
    order_key = lambda kv: (-kv[0][0] if kv[0][0] else 1, kv[0][1] != "peskin4", kv[0][1],
                            kv[0][2], kv[0][3])
    for (h, kernel, stride, n), rs in sorted(groups.items(), key=order_key):
        heff, ex = mean(rs), [r["excess_cells"] for r in steady(rs)]
        series = sorted((m, mean(g) - h) for (hh, kk, ss, m), g in groups.items()
                        if (hh, kk, ss) == (h, kernel, stride) and m >= 128)
        order = ""
        if (h and n == max(m for m, _ in series) and len(series) >= 3
                and all(e > 0 for _, e in series)):
            fit = np.polyfit(np.log([m for m, _ in series]), np.log([e for _, e in series]), 1)
            order = f"{-fit[0]:.2f}"
        ratio = f"{heff / h:.2f}" if h else "-"
        spread = f"{np.mean(ex):+.2f} ({min(ex):+.2f} to {max(ex):+.2f})" if ex else "-"
        rows.append(f"| {h:g} | {kernel} | {stride[0]} x {stride[1]} | 1/{n} | {heff:.4f} | "
                    f"{ratio} | {spread} | {len(steady(rs))} of {len(rs)} | {order} |")
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    records = json.load(open(OUT)) if os.path.exists(OUT) else []
    if not args.table:
        sweep(records)
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    body = table(records)
    write_readme_section("effective_thickness", body)
    print(body)


if __name__ == "__main__":
    main()
