"""Dynamic FSI benchmarks: error against run time over grids, kernels and solid updates.

    python benchmarks/fsi.py slab        # the slab in oscillatory shear (resumable)
    python benchmarks/fsi.py profile     # where the slab's error sits: docs/img/slab_error.png
    python benchmarks/fsi.py cfd2        # Turek & Hron's rigid CFD2 test (resumable)
    python benchmarks/fsi.py cfd3        # Turek & Hron's rigid CFD3 test (resumable)
    python benchmarks/fsi.py cfd3-threshold  # CFD3's channel: where its wake starts to shed
    python benchmarks/fsi.py cfd2-retracted  # CFD2 with the rigid faces retracted (resumable)
    python benchmarks/fsi.py fringe      # the channel's loads against the inflow fringe's rate
    python benchmarks/fsi.py fsi3        # Turek & Hron's FSI3 test (resumable)
    python benchmarks/fsi.py fsi2        # Turek & Hron's FSI2 test (resumable)
    python benchmarks/fsi.py slab-subset # the slab, the multiplier on every other row (resumable)
    python benchmarks/fsi.py slab-jump   # the slab, the jump-corrected constraint against none
    python benchmarks/fsi.py fsi3-subset # FSI3, the bar's multiplier at stride 2 x 2 (resumable)
    python benchmarks/fsi.py fsi3-jump [P ...]  # FSI3, the bar jump-corrected, against none
    python benchmarks/fsi.py fsi2-jump   # FSI2, the same
    python benchmarks/fsi.py cfd-jump    # CFD2 and CFD3 with the cylinder's face jump-corrected
    python benchmarks/fsi.py cylinder-jump  # the cylinder alone (2D-2), corrected and not
    python benchmarks/fsi.py fsi2-subset # FSI2 likewise (the heavy bar: the excess-mass path)
    python benchmarks/fsi.py fsi3-fringe # FSI3, Peskin-4, with the inflow fringe at 5000/s
    python benchmarks/fsi.py fsi3-re     # FSI3 at 20 cells at Re = FSI3_RE (resumable)
    python benchmarks/fsi.py fsi3-retracted  # FSI3 with every face retracted (resumable)
    python benchmarks/fsi.py fsi3-placement [P ...]  # FSI3 retracted, the scene moved up
    python benchmarks/fsi.py fsi2-placement [P ...]  # FSI2 at 30 cells, the scene moved up
    python benchmarks/fsi.py fsi2-dt     # FSI2 at 30 cells at half its default dt
    python benchmarks/fsi.py fsi3-dt     # FSI3 at 10 and 20 cells at 1/2 and 1/4 of its dt
    python benchmarks/fsi.py fsi3-explicit  # FSI3 with the explicit update (resumable)
    python benchmarks/fsi.py cylinder-windows  # the cylinder alone to t = 20 s, 2 s windows
    python benchmarks/fsi.py cylinder-layouts  # the cylinder alone on other point layouts
    python benchmarks/fsi.py cylinder-placement [KERNEL ...]  # the cylinder moved on the grid
    python benchmarks/fsi.py fsi2-fringe # FSI2 with the inflow fringe at 5000/s (resumable)
    python benchmarks/fsi.py cfd2-fringe # CFD2, bilinear, with the inflow fringe at 5000/s
    python benchmarks/fsi.py fsi2-retracted  # FSI2 with every face retracted (resumable)
    python benchmarks/fsi.py table       # redraw the tables from the JSON

**slab**: ``fishjax validate slab-shear`` (exact time-periodic solution) for the four
(rho_r, G, Re) of the benchmark at 32, 64 and 128 cells per box height, both kernels and
both solid updates at their default dt (the implicit one to 64 cells:
:data:`IMPLICIT_MAX_CELLS`), one process on one core, float64. One record per
run and metric: ``{case, kernel, solid_update, h_E, metric, value, reference, rel_error,
wall_s, default}`` with ``default: true`` for fishjax's defaults (peskin4, implicit);
``reference`` is 0 for the error metrics (the exact solution), ``rel_error`` the error
itself. A killed run resumes where it stopped.

The channel sweeps run at the inflow fringe rate their records were made at,
:data:`FRINGE_BEFORE` (200/s, the channel's default until 2026-12-24); the ``-fringe``
modes at :data:`FRINGE_CONVERGED` (5000/s, the default since). A record's ``default``
marks today's default setting (:func:`mark_defaults`, run by ``table``).

**cfd2**: ``fishjax validate turek-hron-cfd2`` at :data:`CFD2_CELLS` cells per cylinder
diameter with the bilinear (the rigid default) and Peskin-4 kernels, float32, one core:
drag and lift against Turek & Hron's 136.7 and 10.53 N/m.

**cfd3**: ``fishjax validate turek-hron-cfd3`` (Re = 200, the flow that drives FSI3's bar)
at :data:`CFD3_CELLS` cells per diameter, both kernels, t = 20 s: drag mean, lift mean,
amplitude and frequency over the last 2 s against the published periodic shedding.

**cfd3-threshold**: ``turek-hron-cfd3`` at the grids, kernels, Reynolds numbers ``re_d``
(the viscosity changed, the inflow kept) and face retractions of :data:`THRESHOLD_RUNS`,
t = 20 s: whether and how strongly fishjax's wake behind cylinder and bar sheds, where
the benchmark's sheds at Re = 200. Stored under ``cfd3_threshold`` in the JSON, the lift
amplitude's ``drift`` (its change from the window before) telling a growing oscillation
from a decaying one.

**cfd2-retracted**: CFD2 at 20 and 30 cells per D with every rigid face retracted by the
kernel's widening (:data:`RETRACTIONS`: bilinear a third of a cell, Peskin-4 one cell at 30
cells: the corrections with which CFD3's wake sheds), records as ``cfd2``'s with
``retraction``.

**fsi3-placement**: FSI3 with faces retracted (:data:`FSI3_PLACEMENTS`: the bilinear
kernel at 30, 40 and 50 cells, and 60 at half a cell; Peskin-4 at 40), the whole scene
moved up against the grid by a fraction of a cell (``placement``): how the answer depends
on where the faces sit in their cells (on the grids of fsi3-retracted they sit alike, a
third of a cell inside a grid line), and its average over placements (the table's
:data:`PLACEMENT_WEIGHTS`). ``fsi3-placement P ...``: only the runs at those placements.
**fsi2-placement**: the same for FSI2 (:data:`FSI2_PLACEMENTS`). **fsi2-dt**: FSI2 with
Peskin-4 at 30 cells at :data:`FSI2_DT_SCALES` times its default dt (records with
``dt_scale``); **fsi3-dt** the same for FSI3 (:data:`FSI3_DT_RUNS`), **fsi3-explicit**
with the explicit update (:data:`FSI3_EXPLICIT_CELLS`). **fsi2-retracted**:
FSI2 with every face retracted (:data:`FSI2_RETRACTIONS`). **fsi2-fringe**: FSI2 with
the inflow fringe at :data:`FRINGE_CONVERGED` (:data:`FSI2_FRINGE_RUNS`).

**fsi3-retracted**: FSI3 with the same corrections (:data:`FSI3_RETRACTIONS`), the bar
thinned by them on each face with its bending stiffness and mass per length kept
(``turek_hron_fsi(retraction=)``).

**fringe**: the rigid channel at 20 cells per diameter, bilinear kernel, against the inflow
fringe's rate (:data:`FRINGE_RATES`): the cylinder alone at Re = 100 (Schafer & Turek's
unsteady test 2D-2, whose channel is 2.2 long against Turek & Hron's 2.5: peak drag and lift
coefficients ``2 F / (rho U^2 D)`` and the Strouhal number ``f D / U``), the cylinder alone
at Re = 200, and CFD3's cylinder with its bar at the largest rate to t = 40 s. Stored under
``fringe`` in the JSON.

**fsi3**, **fsi2**: ``fishjax validate turek-hron-fsi3`` / ``-fsi2`` (implicit update,
to the test's default final time) at :data:`FSI_CELLS` cells per diameter with Peskin-4
(the elastic default) and bilinear: the tip's u_y and u_x amplitudes and frequencies,
drag mean and lift amplitude against the published values.

**slab-subset**, **fsi3-subset**, **fsi2-subset**: the same with the body's multiplier on a
coarser subset of its nodes (``coupling_stride``, docs/method.md 3.4): the slab's every
other row across the layer (stride 2 x 1, implicit, 32 and 64 cells), the FSI3 and FSI2
bars at 2 x 2 (15 and 20 cells), each with both kernels. Their records carry
``coupling_stride``.

**fsi3-re**: FSI3 at 20 cells per D, Peskin-4, at ``re_d`` = :data:`FSI3_RE` instead of 200
(the viscosity lowered, the inflow kept): the Reynolds number at which fishjax's rigid
CFD3 wake sheds as the benchmark's does at 200 (``cfd3-threshold``). Its records carry
``re_d``.

**profile**: cases (1, 1, 10) and (1, 100, 100) at 64 cells, explicit update, both kernels:
the largest error of the grid velocity over the third period at each height, against the
distance from the slab (stored under ``profiles`` in the JSON, drawn to
docs/img/slab_error.png).
"""

from __future__ import annotations

import itertools
import json
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "fsi.json")
SLAB_CELLS = (32, 64, 128)
#: The implicit update's solve on the strip inverts station blocks 2 n_x wide (160 at 128
#: cells: about 0.1 s a step on one core), so it runs to 64 cells only.
IMPLICIT_MAX_CELLS = 64


CFD2_CELLS = (10, 15, 20, 30, 40)
CFD3_CELLS = (20, 30)
#: CFD3's metrics: result metric -> index in the (mean, amplitude, frequency) of
#: :data:`~fishjax.validation.channel_cases.CFD3_REFERENCE`'s drag or lift.
CFD3_METRICS = {"drag_mean": ("drag", 0), "lift_mean": ("lift", 0), "lift_amplitude": ("lift", 1),
                "lift_frequency": ("lift", 2)}
#: The ``cfd3-threshold`` runs: (cells per D, kernel, re_d, retraction in cells).
THRESHOLD_RUNS = ([(20, "bilinear", re, 0.0) for re in (200.0, 210.0, 220.0, 230.0, 240.0, 250.0,
                                                         300.0)]
                  + [(30, "bilinear", re, 0.0) for re in (210.0, 220.0)]
                  + [(20, "peskin4", re, 0.0) for re in (220.0, 250.0)]
                  + [(cells, "bilinear", 200.0, 1.0 / 3.0) for cells in (20, 30, 40)]
                  + [(30, "peskin4", 200.0, 1.0)])
#: The face retractions (kernel, retraction in cells, grids) of ``cfd2-retracted``:
#: each kernel's widening of a rigid body (bilinear about h/3; Peskin-4 over a cell, one
#: cell at 30 cells per D, where its retracted CFD3 wake sheds).
RETRACTIONS = (("bilinear", 1.0 / 3.0, (20, 30)), ("peskin4", 1.0, (30,)))
#: ``fsi3-retracted``'s: the same, the bilinear one also at 40-60 cells (its retracted CFD3
#: wake sheds from 30 cells, and the flutter's deficit falls with it; 50 and 60 test
#: whether the first order fitted to 20-40 is asymptotic: neither bears it out, and 50
#: gives the same amplitude as 40, so the five grids follow no order).
FSI3_RETRACTIONS = (("bilinear", 1.0 / 3.0, (20, 30, 40, 50, 60)), ("peskin4", 1.0, (30,)))
#: ``fsi3-placement``'s runs: (kernel, retraction in cells, cells per D, placements in
#: cells); Peskin-4's retraction as in :data:`FSI3_RETRACTIONS`.
FSI3_PLACEMENTS = (("bilinear", 1.0 / 3.0, (30, 40, 50), (0.25, 0.5)),
                   ("bilinear", 1.0 / 3.0, (60,), (0.5,)),
                   ("peskin4", 1.0, (40,), (0.0, 0.25, 0.5)))
#: ``fsi2-placement``: FSI2 (faces not retracted) at 30 cells moved up by half a cell.
FSI2_PLACEMENTS = (("peskin4", 0.0, (30,), (0.5,)), ("bilinear", 0.0, (30,), (0.5,)))
#: ``fsi2-retracted``: FSI2 with every face retracted (as :data:`FSI3_RETRACTIONS`).
FSI2_RETRACTIONS = (("peskin4", 1.0, (30,)),)
#: ``fsi2-dt``: FSI2 with Peskin-4 at 30 cells at these multiples of its default dt.
FSI2_DT_SCALES = (0.5,)
#: ``fsi2-fringe``: FSI2 with the inflow fringe at FRINGE_CONVERGED (1/s), the rate from
#: which the rigid channel's loads move by under 0.3% (the ``fringe`` table): (kernel, cells
#: per D, placement in cells, multiple of the default dt) of each group of runs.
FSI2_FRINGE_RUNS = (("peskin4", (15, 20, 30, 40, 50), 0.0, 1.0), ("bilinear", (30,), 0.0, 1.0),
                    ("peskin4", (30,), 0.25, 1.0), ("peskin4", (30,), 0.5, 1.0),
                    ("peskin4", (30, 40, 50), 0.0, 0.5))
FRINGE_CONVERGED = 5000.0
#: ``fsi3-dt``: FSI3 with Peskin-4 at the converged fringe: (cells per D, multiple of the
#: default dt 8 / omega_max) of each run: whether the damped tip amplitude is the time
#: step's (the solid's linearised backward Euler, the split step), which would then move
#: toward the benchmark's as dt falls.
FSI3_DT_RUNS = ((10, 0.5), (10, 0.25), (20, 0.5), (20, 0.25))
#: ``fsi3-explicit``: FSI3 with Peskin-4 at the converged fringe and the explicit update
#: (dt 0.4 / omega_max, 20x the implicit update's steps) at these cells per D: whether the
#: implicit update's damping of the bar's fast modes is what keeps the flutter low.
FSI3_EXPLICIT_CELLS = (20, 10)
#: The Reynolds number of the ``fsi3-re`` run: Peskin-4's rigid CFD3 wake at 20 cells sheds
#: there at 448 N/m and 4.29 Hz, the benchmark's at Re = 200 at 438 N/m and 4.40 Hz.
FSI3_RE = 250.0
#: Inflow fringe rates (1/s) of the ``fringe`` sweep.
FRINGE_RATES = (200.0, 1000.0, 5000.0, 25000.0)
#: Schafer & Turek (1996), unsteady test 2D-2 (Re = 100): the published ranges of the peak
#: drag and lift coefficients and of the Strouhal number.
ST_2D2 = {"cd_max": (3.22, 3.24), "cl_max": (0.99, 1.01), "strouhal": (0.295, 0.305)}
#: Grids of each FSI test (cells per diameter).
FSI_CELLS = {"fsi3": (10, 15, 20, 30), "fsi2": (10, 15, 20, 30, 40)}
#: The FSI tests' metrics: result metric -> (published quantity, index in its (mean,
#: amplitude, frequency)).
FSI_METRICS = {"uy_amplitude": ("uy", 1), "uy_frequency": ("uy", 2), "ux_amplitude": ("ux", 1),
                "ux_frequency": ("ux", 2), "drag_mean": ("drag", 0), "lift_amplitude": ("lift", 1)}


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


def _stride(r) -> tuple:
    """A record's multiplier stride (records before it existed: every node)."""
    return tuple(r.get("coupling_stride", (1, 1)))


#: The channel scenes' inflow fringe rate (1/s) until 2026-12-24 (and before it was an
#: option): the rate of every channel record without ``fringe_strength``.
FRINGE_BEFORE = 200.0


def _setting(r) -> tuple:
    """A channel record's (multiplier stride, fringe rate, Reynolds number if not the
    test's, face retraction in cells, placement in cells, time step over the default, the
    explicit solid update or not)."""
    return (_stride(r), r.get("fringe_strength", FRINGE_BEFORE), r.get("re_d"),
            r.get("retraction", 0.0), r.get("placement", 0.0), r.get("dt_scale", 1.0),
            r.get("solid_update") == "explicit")


#: The kernel each channel case defaults to (``fishjax validate``).
CHANNEL_KERNEL = {"turek-hron-cfd2": "bilinear", "turek-hron-cfd3": "bilinear",
                  "turek-hron-fsi2": "peskin4", "turek-hron-fsi3": "peskin4"}


def _setting_is_default(setting) -> bool:
    """Whether a channel record's :func:`_setting` is the one ``fishjax validate`` runs by
    default: every node, the default fringe rate, the test's Reynolds number, no
    retraction or placement, the default dt and solid update."""
    from fishjax.validation.channel_cases import FRINGE_STRENGTH

    return setting == ((1, 1), FRINGE_STRENGTH, None, 0.0, 0.0, 1.0, False)


def mark_defaults():
    """Set every channel record's ``default`` from today's defaults (:data:`CHANNEL_KERNEL`,
    :func:`_setting_is_default`): the default moved with the fringe rate (200 -> 5000/s
    on 2026-12-24), and a record is marked by the setting fishjax recommends now."""
    records = _load()["records"]
    for r in records:
        if r["case"] in CHANNEL_KERNEL:
            r["default"] = r["kernel"] == CHANNEL_KERNEL[r["case"]] and _setting_is_default(
                _setting(r))
    _save("records", records)


def slab(stride=(1, 1)):
    """The slab's sweep; with a `stride` other than (1, 1) the implicit update only, the
    multiplier on that subset (stations run across the layer)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax

    jax.config.update("jax_enable_x64", True)
    from fishjax.validation.fsi_cases import SLAB_PARAMETERS, slab_shear

    records = _load()["records"]
    done = {(r["case"], r["kernel"], r["solid_update"], r["h_E"], _stride(r)) for r in records
            if r["case"].startswith("slab")}
    full = stride == (1, 1)
    for name in SLAB_PARAMETERS:
        for update in ("implicit", "explicit") if full else ("implicit",):
            for kernel in ("peskin4", "bilinear"):
                for cells in SLAB_CELLS:
                    key = (f"slab-shear/{name}", kernel, update, 1 / cells, stride)
                    if key in done or (update == "implicit" and cells > IMPLICIT_MAX_CELLS):
                        continue
                    r = slab_shear(parameters=name, cells=cells, kernel=kernel, solid_update=update,
                                   coupling_stride=stride)
                    m = r["metrics"]
                    for metric in ("error", "body_error"):
                        records.append(
                            {"case": key[0], "kernel": kernel, "solid_update": update,
                             "h_E": key[3], "metric": metric, "value": m[metric],
                             "reference": 0.0, "rel_error": m[metric], "wall_s": m["wall_s"],
                             "default": kernel == "peskin4" and update == "implicit" and full,
                             "dt": r["parameters"]["dt"], "status": m["status"],
                             "error_from_face": m["error_from_face"],
                             "coupling_stride": list(stride)})
                    _save("records", records)
                    print(json.dumps(records[-2]), flush=True)
    _save("device", f"a {os.cpu_count()}-core CPU, one core")


#: The jump-corrected constraint's slab sweep: its grids.
JUMP_CELLS = (32, 40, 56, 64)
#: The slab's cases by name, with their (rho_r, G, Re) as the tables print them.
SLAB_LABELS = {"a": "(1, 1, 10)", "b": "(1, 100, 100)", "c": "(2, 10, 10)", "d": "(2, 1, 100)"}
#: The slab's default dt at a coupling stride the sweep runs at: ``"period"``, the
#: swimmer's policy (fishjax.scene.default_dt: the forcing period over STEPS_PER_PERIOD,
#: 2e-4), since 2026-12-25. The records without ``dt_rule`` ran at the earlier default,
#: ``4 / omega_max`` (6.7e-3 for the soft cases a and d at 64 cells), and those with
#: ``small_dt`` at 1e-3 beside it.
DT_RULE = "period"
#: FSI3's runs of :func:`fsi_jump`: (cells per D, jump correction, placement in cells,
#: the cylinder's face corrected too), the correction over three grids and the kernel's
#: constraint at the two finer on the same stride, in the order they ran; at placement 0
#: the bar's faces rest on grid lines (where the correction vanishes), so 30 cells ran
#: again with the scene moved up half a cell; last, the cylinder's face corrected as well.
FSI3_JUMP_RUNS = ((20, True, 0.0, False), (30, True, 0.0, False), (30, False, 0.0, False),
                  (40, True, 0.0, False), (40, False, 0.0, False), (30, True, 0.5, False),
                  (30, False, 0.5, False), (20, True, 0.0, True), (30, True, 0.0, True))
#: The corrected cylinder's layout the runs of :func:`fsi_jump`, :func:`cfd_jump` and
#: :func:`cylinder_jump` use (:func:`fishjax.rigid.disk_face_points`): the face ring alone
#: since 2026-12-24; the records without ``cylinder_layout`` (read as "rings") ran on
#: rings from the face to the centre.
CYLINDER_LAYOUT = "shell"
#: How :func:`fsi_jump`'s corrected ring treats its points under the elastic bar's end:
#: not face points since 2026-12-25 (as the rigid channel's :func:`obstacle_points`); the
#: records without ``bar_end`` held them as faces too.
BAR_END = "off face"
#: FSI2's runs of :func:`fsi_jump` (the same tuples, a fifth element the bar's node
#: spacing in cells where it is not 0.8): the correction and the kernel's constraint on
#: the same stride over three grids, then at 30 cells with the nodes 0.6 cells apart
#: (1.44 cells of area a coupling point instead of 2.56).
FSI2_JUMP_RUNS = tuple((cells, jump, 0.0, False) for cells in (20, 30, 40)
                       for jump in (True, False)) + ((30, True, 0.0, False, 0.6),
                                                     (30, False, 0.0, False, 0.6))
FSI_JUMP_RUNS = {"fsi3": FSI3_JUMP_RUNS, "fsi2": FSI2_JUMP_RUNS}


#: The tables' names of the layouts.
LAYOUT_NAMES = {"shell": "face ring", "rings": "rings to the centre"}


def _layout(r: dict) -> str:
    """The corrected cylinder's layout a record ran on (``"rings"`` before the key)."""
    return r.get("cylinder_layout", "rings")


def _constraint(r: dict) -> str:
    """A cylinder_jump record's constraint as the table names it."""
    if not r["jump_correction"]:
        return "kernel"
    return f"jump-corrected, {LAYOUT_NAMES[_layout(r)]}"


def slab_jump():
    """The slab with the bilinear kernel, the implicit update and the multiplier on every
    other row (the setting the correction needs), with and without the jump-corrected
    constraint (:mod:`fishjax.interface`), at :data:`JUMP_CELLS` and the default dt
    (:data:`DT_RULE`). One record per run: the errors of the fluid
    outside the layer, of the fictitious fluid inside it (``error`` is the larger) and of
    the layer's nodes; part ``slab_jump`` of the JSON (resumable)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    import jax

    jax.config.update("jax_enable_x64", True)
    from fishjax.validation.fsi_cases import SLAB_PARAMETERS, slab_shear

    records = _load().get("slab_jump", [])
    done = {(r["case"], r["cells"], r["jump_correction"]) for r in records
            if r.get("dt_rule") == DT_RULE}
    for name in SLAB_PARAMETERS:
        for cells in JUMP_CELLS:
            for jump in (False, True):
                if (name, cells, jump) in done:
                    continue
                r = slab_shear(parameters=name, cells=cells, kernel="bilinear",
                               solid_update="implicit", coupling_stride=(2, 1),
                               jump_correction=jump)
                m = r["metrics"]
                records.append({"case": name, "cells": cells, "h_E": 1 / cells,
                                "jump_correction": jump, "small_dt": False, "dt_rule": DT_RULE,
                                "dt": r["parameters"]["dt"], "status": m["status"],
                                **{k: m[k] for k in ("error", "fluid_error", "body_error",
                                                     "wall_s")}})
        _save("slab_jump", records)
        print(json.dumps(records[-1]), flush=True)
    _jump_table()


def fsi_jump(test: str = "fsi3"):
    """FSI3 or FSI2 (`test`) with the bilinear kernel, the bar's multiplier at stride 2 x 2
    and the implicit update, the bar held by the jump-corrected constraint (cylinder and
    walls by the kernel's), at :data:`FSI_JUMP_RUNS` (cells, correction) and the channel's
    default fringe. One record per run: the tip's amplitudes and frequencies, drag and
    lift; part ``fsi3_jump`` or ``fsi2_jump`` of the JSON (resumable)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.validation.channel_cases import turek_hron_fsi

    part = f"{test}_jump"
    only = [float(a) for a in sys.argv[2:]]          # placements to run, default all
    for cells, jump, placement, rigid, *more in FSI_JUMP_RUNS[test]:
        spacing = more[0] if more else 0.8
        records = _load().get(part, [])
        if (only and placement not in only) or any(
                (r["cells"], r["jump_correction"], r.get("placement", 0.0),
                 r.get("rigid_jump", False), r.get("spacing", 0.8))
                == (cells, jump, placement, rigid, spacing)
                and (not rigid or (_layout(r), r.get("bar_end")) == (CYLINDER_LAYOUT, BAR_END))
                for r in records):
            continue
        r = turek_hron_fsi(test, cells, "bilinear", coupling_stride=(2, 2), spacing=spacing,
                           jump_correction=jump, placement=placement, rigid_jump=rigid)
        m, p = r["metrics"], r["parameters"]
        rec = {"cells": cells, "h_E": p["h"], "jump_correction": jump, "placement": placement,
               "rigid_jump": rigid,
               **({"cylinder_layout": CYLINDER_LAYOUT, "bar_end": BAR_END} if rigid else {}),
               **({"spacing": spacing} if spacing != 0.8 else {}), "dt": p["dt"],
               "nodes": p["nodes"], "fringe_strength": p["fringe_strength"],
               "status": m["status"], "wall_s": m["wall_s"],
               **{k: m[k] for k in ("uy_amplitude", "uy_amplitude_error", "uy_frequency_error",
                                    "ux_amplitude_error", "ux_frequency_error", "drag_mean",
                                    "drag_mean_error", "lift_amplitude_error")}}
        _save(part, _load().get(part, []) + [rec])
        print(json.dumps(rec), flush=True)
    _fsi_jump_table(test)


#: The rigid channel's runs of :func:`cfd_jump`: (case, cells per D).
CFD_JUMP_RUNS = (("turek-hron-cfd2", 20), ("turek-hron-cfd2", 30), ("turek-hron-cfd2", 40),
                 ("turek-hron-cfd3", 20), ("turek-hron-cfd3", 30))


def cfd_jump():
    """CFD2 and CFD3 with the cylinder's face jump-corrected (its face ring,
    :func:`fishjax.rigid.disk_face_points`; the bar's and walls' cell-centred points keep
    the kernel's constraint), bilinear, the default fringe, at :data:`CFD_JUMP_RUNS`. One
    record per run: the case's metrics; part ``cfd_jump`` of the JSON (resumable)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.validation import run_case

    for case, cells in CFD_JUMP_RUNS:
        if any((r["case"], r["cells"], _layout(r)) == (case, cells, CYLINDER_LAYOUT)
               for r in _load().get("cfd_jump", [])):
            continue
        r = run_case(case, cells_per_diameter=cells, kernel="bilinear", jump_correction=True)
        rec = {"case": case, "cells": cells, "cylinder_layout": CYLINDER_LAYOUT,
               "h": r["parameters"]["h"],
               "dt": r["parameters"]["dt"], **r["metrics"]}
        _save("cfd_jump", _load().get("cfd_jump", []) + [rec])
        print(json.dumps(rec), flush=True)
    _cfd_jump_table()


def _coefficient(velocity: float = 1.0) -> float:
    """``2 / (rho U^2 D)``: a force on the channel's cylinder (N/m) as a coefficient, at the
    mean inflow `velocity` U (m/s)."""
    from fishjax.validation.channel_cases import CYLINDER_RADIUS, FLUID_DENSITY

    return 2.0 / (FLUID_DENSITY * velocity**2 * 2 * CYLINDER_RADIUS)


def _peaks(t, forces, sel, velocity: float = 1.0) -> dict:
    """The peak drag and lift coefficients (:func:`_coefficient`) and the lift's Strouhal
    number ``f D / U`` of the channel's obstacle over the samples `sel` of `forces` (T, 2)
    at times `t`, at the mean inflow `velocity` U (m/s)."""
    from fishjax.validation.channel_cases import CYLINDER_RADIUS, oscillation

    coefficient = _coefficient(velocity)
    return {"cd_max": coefficient * float(forces[sel, 0].max()),
            "cl_max": coefficient * float(forces[sel, 1].max()),
            "strouhal": oscillation(t[sel], forces[sel, 1])[2] * 2 * CYLINDER_RADIUS / velocity}


def cylinder_jump():
    """The cylinder alone in the channel at Re = 100 (Schafer & Turek's 2D-2, :data:`ST_2D2`;
    t = 10 s, the peaks and the Strouhal number over the last 2 s), bilinear, the default
    fringe, at 20, 30 and 40 cells per D with the kernel's constraint and with the
    cylinder's face jump-corrected (its face ring); part ``cylinder_jump`` of the JSON."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.validation.channel_cases import channel_scene, run_channel
    from fishjax.runner import describe

    for cells, jump in itertools.product((20, 30, 40), (False, True)):
        if any((r["cells"], r["jump_correction"]) == (cells, jump)
               and (not jump or _layout(r) == CYLINDER_LAYOUT)
               for r in _load().get("cylinder_jump", [])):
            continue
        config = channel_scene(cells, "bilinear", bar=False, jump_correction=jump)
        t, forces, status, dt, wall = run_channel(config, 10.0, sample_every=1e-3)
        rec = {"cells": cells, "jump_correction": jump,
               **({"cylinder_layout": CYLINDER_LAYOUT} if jump else {}), "dt": dt, "wall_s": wall,
               "status": describe(status, dt), **_peaks(t, forces, t > 8.0)}
        _save("cylinder_jump", _load().get("cylinder_jump", []) + [rec])
        print(json.dumps(rec), flush=True)
    _cfd_jump_table()


#: ``cylinder-windows``: the lone cylinder's runs to t = 20 s, (cells per D, kernel, CFL
#: number of its dt at 1.5 U): the default CFL 0.25 first, then smaller time steps and
#: Peskin-4.
WINDOW_RUNS = ((20, "bilinear", 0.25), (40, "bilinear", 0.25), (20, "bilinear", 0.125),
               (20, "bilinear", 0.0625), (40, "bilinear", 0.125), (20, "peskin4", 0.25),
               (40, "peskin4", 0.25))


def cylinder_windows():
    """The cylinder alone at Re = 100 (as :func:`cylinder_jump`, the kernel's constraint)
    at :data:`WINDOW_RUNS` run to t = 20 s: the peaks and the Strouhal number over each
    2 s from t = 4, whether the shedding has saturated by the 8-10 s the tables read, and
    how they move with dt and the kernel; part ``cylinder_windows`` of the JSON
    (resumable)."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.validation.channel_cases import channel_scene, run_channel
    from fishjax.runner import describe

    run_of = lambda r: (r["cells"], r["kernel"], r["cfl"])
    for cells, kernel, cfl in WINDOW_RUNS:
        if any(run_of(r) == (cells, kernel, cfl) for r in _load().get("cylinder_windows", [])):
            continue
        config = channel_scene(cells, kernel, bar=False)
        t, forces, status, dt, wall = run_channel(config, 20.0, cfl=cfl, sample_every=1e-3)
        windows = [{"from": start, **_peaks(t, forces, (t > start) & (t <= start + 2))}
                   for start in range(4, 20, 2)]
        rec = {"cells": cells, "kernel": kernel, "cfl": cfl, "dt": dt, "wall_s": wall,
               "status": describe(status, dt), "windows": windows}
        _save("cylinder_windows", _load().get("cylinder_windows", []) + [rec])
        print(json.dumps(rec), flush=True)


#: ``cylinder-layouts``: the lone cylinder held by the kernel's constraint (bilinear) with
#: its points laid out as (layout, cells per D, CFL number of dt at 1.5 U, dtype), t = 12 s:
#: each layout of :func:`_layout_points` at the default dt, the disk and the ring at a quarter
#: of it (where the disk's peak lift drifts), the disk there in float64 (whether the drift
#: is round-off), and the disk at 40 cells.
LAYOUT_RUNS = (("disk", 20, 0.25, "float32"), ("face ring", 20, 0.25, "float32"),
               ("two rings", 20, 0.25, "float32"), ("grid nodes", 20, 0.25, "float32"),
               ("disk", 20, 0.0625, "float32"), ("face ring", 20, 0.0625, "float32"),
               ("disk", 40, 0.25, "float32"), ("disk", 20, 0.0625, "float64"))


def _layout_points(layout: str, radius: float, h: float, centre, grid):
    """The cylinder's points ``(points, dV)`` in one of ``cylinder-layouts``' layouts: the
    channel's ``disk`` (rings filling it), its ``face ring`` alone, the face ring and the
    next one in (``two rings``), or the ``grid nodes`` inside the circle, each a cell's area
    (with the bilinear kernel each holds its own node alone: a staircase body)."""
    import numpy as np
    from fishjax.rigid import disk_face_points, disk_points

    if layout == "disk":
        return disk_points(radius, h, centre)
    if layout in ("face ring", "two rings"):
        return disk_face_points(radius, h, centre, rings=1 if layout == "face ring" else 2)[:2]
    X, Y = grid.nodes()
    inside = np.hypot(X - centre[0], Y - centre[1]) < radius
    return np.stack([X[inside], Y[inside]], 1), np.full(int(inside.sum()), grid.cell_area)


def cylinder_layouts():
    """The cylinder alone at Re = 100 (as :func:`cylinder_windows`) with the points of
    :data:`LAYOUT_RUNS`: per 2 s window from t = 4 the peaks and Strouhal number, the share
    of the mean drag carried by the face layer (the points within one spacing of the
    face) and by the rest, the largest multiplier of each, the largest fluid speed more
    than two cells inside the face, and the mean volume flux through the cylinder's
    vertical chord (a held body passes none) as a fraction of the channel's; part
    ``cylinder_layouts`` of the JSON (resumable)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.runner import describe
    from fishjax.validation.channel_cases import (CHANNEL, CYLINDER_CENTRE, CYLINDER_RADIUS,
                                                  FLUID_DENSITY, channel_box, channel_config,
                                                  channel_corner, run_channel)

    R = CYLINDER_RADIUS
    for layout, cells, cfl, dtype in LAYOUT_RUNS:
        if any((r["layout"], r["cells"], r["cfl"], r.get("dtype", "float32"))
               == (layout, cells, cfl, dtype) for r in _load().get("cylinder_layouts", [])):
            continue
        jax.config.update("jax_enable_x64", dtype == "float64")
        grid, fringe, walls, h = channel_box(cells, 1.0)
        c = channel_corner(fringe) + np.asarray(CYLINDER_CENTRE)
        disk = _layout_points(layout, R, h, tuple(c), grid)
        n = len(disk[1])
        face = np.zeros(n + len(walls[1]), bool)
        face[:n] = np.hypot(*(disk[0] - c).T) > R - h
        rest = np.zeros_like(face)
        rest[:n] = ~face[:n]
        config = channel_config(grid, fringe, disk, walls)
        X, Y = grid.nodes()
        deep = jnp.asarray(np.hypot(X - c[0], Y - c[1]) < R - 2 * h)
        ix = int(round(c[0] / grid.hx))
        chord = jnp.asarray(np.abs(Y[ix] - c[1]) < R - 1.5 * h)
        dv = jnp.asarray(config.body.weights, dtype)[:, None]

        def observe(s):
            f = -FLUID_DENSITY * s.lam * dv
            size = jnp.linalg.norm(s.lam, axis=1)
            part = lambda m: jnp.sum(jnp.where(jnp.asarray(m)[:, None], f, 0.0), 0)
            peak = lambda m: jnp.max(jnp.where(jnp.asarray(m), size, 0.0), initial=0.0)
            u = s.flow.u
            return jnp.concatenate([part(face), part(rest), jnp.stack([
                peak(face), peak(rest), jnp.max(jnp.where(deep, jnp.hypot(u[0], u[1]), 0.0)),
                jnp.sum(jnp.where(chord, u[0, ix], 0.0)) * grid.hy])])

        t, o, status, dt, wall = run_channel(config, 12.0, cfl=cfl, sample_every=1e-3,
                                             dtype=dtype, observe=observe)
        o = np.asarray(o, float)
        coefficient = _coefficient()
        windows = []
        for start in range(4, 12, 2):
            sel = (t > start) & (t <= start + 2)
            windows.append({"from": start, **_peaks(t, o[:, :2] + o[:, 2:4], sel),
                            "cd_face_mean": coefficient * float(o[sel, 0].mean()),
                            "cd_rest_mean": coefficient * float(o[sel, 2].mean()),
                            "lam_face_max": float(o[sel, 4].max()),
                            "lam_rest_max": float(o[sel, 5].max()),
                            "inside_speed_max": float(o[sel, 6].max()),
                            # the channel's flux: its height times the mean inflow, 1 m/s
                            "chord_flux": float(o[sel, 7].mean()) / CHANNEL[1]})
        rec = {"layout": layout, "cells": cells, "cfl": cfl, "dtype": dtype, "points": n, "dt": dt,
               "wall_s": wall, "status": describe(status, dt), "windows": windows}
        _save("cylinder_layouts", _load().get("cylinder_layouts", []) + [rec])
        print(json.dumps(rec), flush=True)
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section
    write_readme_section("fsi-cylinder-layouts", _layouts_table())


#: ``cylinder-placement``: the lone cylinder (2D-2, t = 10 s, the kernel's constraint) moved
#: against the grid by (dx, dy) cells, the walls where they are: the corners and the centre
#: of the half cell that, by the disk's symmetry, holds every placement; per (kernel, cells
#: per D), bilinear to 40 cells, Peskin-4 and Roma's 3-point kernel to 30.
PLACEMENT_SHIFTS = ((0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5), (0.25, 0.25))
PLACEMENT_GRIDS = {"bilinear": (20, 30, 40), "peskin4": (20, 30), "roma3": (20, 30)}


def cylinder_placement(kernels=tuple(PLACEMENT_GRIDS)):
    """The cylinder alone at Re = 100 (:func:`cylinder_jump`'s run, t = 10 s, loads over
    t = 8-10 s) with its points moved by each of :data:`PLACEMENT_SHIFTS` (cells) against
    the grid, walls and inflow fixed, for `kernels` at their :data:`PLACEMENT_GRIDS`: the
    drag and lift coefficients' least, mean and largest values and the Strouhal number;
    part ``cylinder_placement`` of the JSON (resumable)."""
    import numpy as np

    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.runner import describe
    from fishjax.validation.channel_cases import (channel_box, channel_config, channel_corner,
                                                  obstacle_points, run_channel)

    run_of = lambda r: (r["kernel"], r["cells"], tuple(r["shift"]))
    for kernel in kernels:
        for cells, shift in itertools.product(PLACEMENT_GRIDS[kernel], PLACEMENT_SHIFTS):
            if any(run_of(r) == (kernel, cells, shift)
                   for r in _load().get("cylinder_placement", [])):
                continue
            grid, fringe, walls, h = channel_box(cells, 1.0)
            disk = obstacle_points(h, offset=channel_corner(fringe) + h * np.asarray(shift),
                                   bar=False)
            config = channel_config(grid, fringe, disk, walls, kernel=kernel)
            t, forces, status, dt, wall = run_channel(config, 10.0, sample_every=1e-3)
            sel, coefficient = t > 8.0, _coefficient()
            spread = lambda f: [coefficient * float(g(f[sel])) for g in (np.min, np.mean, np.max)]
            rec = {"kernel": kernel, "cells": cells, "shift": list(shift), "dt": dt,
                   "wall_s": wall, "status": describe(status, dt),
                   "cd": spread(forces[:, 0]), "cl": spread(forces[:, 1]),
                   "strouhal": _peaks(t, forces, sel)["strouhal"]}
            _save("cylinder_placement", _load().get("cylinder_placement", []) + [rec])
            print(json.dumps(rec), flush=True)
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section
    write_readme_section("fsi-cylinder-placement", _cylinder_placement_table())


def _cylinder_placement_table():
    """The lone cylinder's loads by placement (:func:`cylinder_placement`): a row per run,
    then per kernel and grid run at every shift the mean over the shifts and the spread
    (largest less smallest) of the peak coefficients, the lift's amplitude and mean and the
    Strouhal number."""
    import numpy as np

    recs = [r for r in _load().get("cylinder_placement", []) if r["status"] == "ok"]
    band = lambda m: f"{ST_2D2[m][0]}-{ST_2D2[m][1]}"
    out = [f"Schafer & Turek 2D-2: cd_max {band('cd_max')}, cl_max {band('cl_max')}, strouhal "
           f"{band('strouhal')}.", "",
           "| kernel | cells per D | shift (cells) | c_D min / mean / max "
           "| c_L min / mean / max | Strouhal | wall s |", "|---|---|---|---|---|---|---|"]
    triple = lambda v: " / ".join(f"{x:.3f}" for x in v)
    for r in recs:
        out.append(f"| {r['kernel']} | {r['cells']} | {r['shift'][0]:g}, {r['shift'][1]:g} "
                   f"| {triple(r['cd'])} | {triple(r['cl'])} | {r['strouhal']:.4f} "
                   f"| {r['wall_s']:.0f} |")
    out += ["", "| kernel | cells per D | peak c_D | peak c_L | c_L amplitude (half the "
            "peak-to-peak) | mean c_L | Strouhal |", "|---|---|---|---|---|---|---|"]
    # each: the mean over the shifts (the spread, largest less smallest)
    cell = lambda v: f"{np.mean(v):.3f} ({np.max(v) - np.min(v):.3f})"
    for kernel, cells in sorted({(r["kernel"], r["cells"]) for r in recs}):
        runs = [r for r in recs if (r["kernel"], r["cells"]) == (kernel, cells)]
        if len(runs) < len(PLACEMENT_SHIFTS):
            continue
        cl = np.array([r["cl"] for r in runs])
        out.append(f"| {kernel} | {cells} | {cell([r['cd'][2] for r in runs])} | "
                   f"{cell(cl[:, 2])} | {cell((cl[:, 2] - cl[:, 0]) / 2)} | {cell(cl[:, 1])} | "
                   f"{cell([r['strouhal'] for r in runs])} |")
    return "\n".join(out)


def _layouts_table():
    """The lone cylinder's point layouts (:func:`cylinder_layouts`) at t = 4-6 and 10-12 s."""
    out = [f"Schafer & Turek 2D-2: cd_max {ST_2D2['cd_max'][0]}-{ST_2D2['cd_max'][1]}, cl_max "
           f"{ST_2D2['cl_max'][0]}-{ST_2D2['cl_max'][1]}, strouhal "
           f"{ST_2D2['strouhal'][0]}-{ST_2D2['strouhal'][1]}.", "",
           "| layout | points | cells per D | CFL | dtype | window (s) | cd_max | cl_max "
           "| Strouhal "
           "| mean cd: face layer / rest | largest multiplier: face layer / rest "
           "| fluid speed inside | chord flux / channel's | wall s |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in _load().get("cylinder_layouts", []):
        for w in (r["windows"][0], r["windows"][-1]):
            out.append(f"| {r['layout']} | {r['points']} | {r['cells']} | {r['cfl']:g} "
                       f"| {r.get('dtype', 'float32')} | {w['from']}-{w['from'] + 2} "
                       f"| {w['cd_max']:.3f} | {w['cl_max']:.3f} "
                       f"| {w['strouhal']:.4f} | {w['cd_face_mean']:+.2f} / "
                       f"{w['cd_rest_mean']:+.2f} | {w['lam_face_max']:.3g} / "
                       f"{w['lam_rest_max']:.3g} | {w['inside_speed_max']:.2g} "
                       f"| {w['chord_flux']:+.1e} | {r['wall_s']:.0f} |")
    return "\n".join(out)


def _cfd_jump_table():
    """benchmarks/README.md's table of :func:`cfd_jump`."""
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    recs = sorted(_load().get("cfd_jump", []), key=lambda r: (r["case"], _layout(r), r["cells"]))
    if not recs:
        return
    pct = lambda v: f"{100 * v:+.1f}%"
    rows = ["| case | corrected cylinder | cells per D | drag (mean) "
            "| lift (mean; CFD3: amplitude) | status | wall s |", "|---|" + "---|" * 6]
    for r in recs:
        if r["case"] == "turek-hron-cfd2":
            drag, lift = f"{r['drag']:.1f} ({pct(r['drag_error'])})", \
                f"{r['lift']:.2f} ({pct(r['lift_error'])})"
        else:
            drag = f"{r['drag_mean']:.1f} ({pct(r['drag_mean_error'])})"
            lift = f"{r['lift_amplitude']:.3g} ({pct(r['lift_amplitude_error'])})"
        rows.append(f"| {r['case'][-4:].upper()} | {LAYOUT_NAMES[_layout(r)]} | {r['cells']} "
                    f"| {drag} | {lift} | {r['status']} | {r['wall_s']:.0f} |")
    cyl = sorted(_load().get("cylinder_jump", []),
                 key=lambda r: (r["jump_correction"], r["jump_correction"] and _layout(r),
                                r["cells"]))
    if cyl:
        ranges = ", ".join(f"{k} {lo}-{hi}" for k, (lo, hi) in ST_2D2.items())
        rows += ["", f"The cylinder alone, Re = 100 (Schafer & Turek 2D-2: {ranges}):", "",
                 "| constraint | cells per D | cd_max | cl_max | Strouhal | status | wall s |",
                 "|---|" + "---|" * 6]
        rows += [f"| {_constraint(r)} | {r['cells']} "
                 f"| {r['cd_max']:.3f} | {r['cl_max']:.3f} | {r['strouhal']:.3f} "
                 f"| {r['status']} | {r['wall_s']:.0f} |" for r in cyl]
    write_readme_section("fsi-cfd-jump", "\n".join(rows))


def _fsi_jump_table(test: str):
    """benchmarks/README.md's table of :func:`fsi_jump`'s runs of `test`."""
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    recs = sorted(_load().get(f"{test}_jump", []),
                  key=lambda r: (r.get("rigid_jump", False), -r.get("spacing", 0.8),
                                 r.get("placement", 0.0), r["jump_correction"], r["cells"]))
    if not recs:
        return
    pct = lambda v: f"{100 * v:+.1f}%"
    rows = ["| constraint | placement (cells) | cells per D | u_y amplitude | u_y frequency "
            "| u_x amplitude | u_x frequency | drag mean | lift amplitude | wall s |",
            "|---|" + "---|" * 9]
    for r in recs:
        what = "jump-corrected" if r["jump_correction"] else "kernel"
        end = "" if r.get("bar_end") else ", the bar's end as face"
        cylinder = (f", cylinder too ({LAYOUT_NAMES[_layout(r)]}{end})" if r.get("rigid_jump")
                    else "")
        nodes = f", nodes {r['spacing']:g} cells apart" if "spacing" in r else ""
        head = f"| {what + cylinder + nodes} | {r.get('placement', 0.0):g} | {r['cells']} "
        if r["status"] != "ok":                      # a diverged run has no statistics
            rows.append(head + f"| {r['status']} |" + " |" * 5 + f" {r['wall_s']:.0f} |")
            continue
        rows.append(head + f"| {1e3 * r['uy_amplitude']:.1f} mm ({pct(r['uy_amplitude_error'])}) "
                    f"| {pct(r['uy_frequency_error'])} | {pct(r['ux_amplitude_error'])} "
                    f"| {pct(r['ux_frequency_error'])} | {r['drag_mean']:.0f} "
                    f"({pct(r['drag_mean_error'])}) | {pct(r['lift_amplitude_error'])} "
                    f"| {r['wall_s']:.0f} |")
    write_readme_section(f"fsi-{test}-jump", "\n".join(rows))


def _jump_table():
    """benchmarks/README.md's table of :func:`slab_jump`."""
    import numpy as np

    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    recs = _load().get("slab_jump", [])
    if not recs:
        return
    rows = ["| case (rho_r, G, Re) | constraint | fluid outside at 1/32 / 1/40 / 1/56 / 1/64 "
            "| order | every grid node (the fictitious fluid inside too) | the layer's nodes "
            "| at 1/64, the earlier default dt 4 / omega_max: outside / every node / layer "
            "| wall s at 1/64 |",
            "|---|---|---|---|---|---|---|---|"]
    pct = lambda v: f"{100 * v:.2f}%"
    for name in SLAB_LABELS:
        for jump in (False, True):
            mine = [r for r in recs if r["case"] == name and r["jump_correction"] == jump]
            sel = {r["cells"]: r for r in mine if r.get("dt_rule") == DT_RULE}
            before = [r for r in mine if "dt_rule" not in r and not r["small_dt"]
                     and r["cells"] == 64]
            if not sel:
                continue
            ok = [c for c in JUMP_CELLS if c in sel and sel[c]["status"] == "ok"]
            order = (-np.polyfit(np.log(ok), np.log([sel[c]["fluid_error"] for c in ok]), 1)[0]
                     if len(ok) >= 2 else float("nan"))
            each = lambda key: " / ".join(pct(sel[c][key]) if c in sel else "-" for c in JUMP_CELLS)
            tail = (" / ".join(pct(before[0][k]) for k in ("fluid_error", "error", "body_error"))
                    if before else "-")
            wall = f"{sel[64]['wall_s']:.0f}" if 64 in sel else "-"
            rows.append(f"| {name} {SLAB_LABELS[name]} | {'jump-corrected' if jump else 'kernel'} "
                        f"| {each('fluid_error')} | {order:.2f} | {each('error')} "
                        f"| {each('body_error')} | {tail} | {wall} |")
    write_readme_section("fsi-slab-jump", "\n".join(rows))


def _channel(case: str, cells_list, kernels, run, reference, stride=(1, 1),
             fringe=FRINGE_BEFORE, re_d=None, retraction=0.0, placement=0.0, dt_scale=1.0,
             explicit=False):
    """Run `run(cells, kernel, fringe_strength=fringe) -> result` (at multiplier `stride`,
    the fringe rate `fringe` it is handed, Reynolds number `re_d`, None for the test's,
    face `retraction`, `placement`, `dt_scale` times the default dt and the `explicit`
    solid update or not) over grids and kernels, one record per metric of `reference`
    (metric -> published value); resumes where a killed run stopped."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    done = {(r["case"], r["kernel"], r["h_E"], _setting(r)) for r in _load()["records"]}
    for kernel in kernels:
        for cells in cells_list:
            h = 0.1 / cells
            setting = (stride, fringe, re_d, retraction, placement, dt_scale, explicit)
            if (case, kernel, h, setting) in done:
                continue
            r = run(cells, kernel, fringe_strength=fringe)
            m, update = r["metrics"], r["parameters"].get("solid_update")
            new = [{"case": case, "kernel": kernel, "h_E": h, "metric": metric,
                    "value": m[metric], "reference": ref, "rel_error": m[metric] / ref - 1,
                    "wall_s": m["wall_s"],
                    "default": kernel == CHANNEL_KERNEL[case] and _setting_is_default(setting),
                    "dt": r["parameters"]["dt"], "coupling_stride": list(stride),
                    "status": m["status"], "cells_per_diameter": cells,
                    "fringe_strength": r["parameters"]["fringe_strength"],
                    **({} if update is None else {"solid_update": update}),
                    **({} if re_d is None else {"re_d": re_d}),
                    **({} if retraction == 0.0 else {"retraction": retraction}),
                    **({} if placement == 0.0 else {"placement": placement}),
                    **({} if dt_scale == 1.0 else {"dt_scale": dt_scale})}
                   for metric, ref in reference.items()]
            # re-read: another process may have added its runs since this one started
            _save("records", _load()["records"] + new)
            print(json.dumps(new[-1]), flush=True)


def cfd2(fringe=FRINGE_BEFORE, kernels=("bilinear", "peskin4")):
    """CFD2 over :data:`CFD2_CELLS` and `kernels` at the inflow fringe rate `fringe` (1/s)."""
    from fishjax.validation.channel_cases import CFD2_REFERENCE, turek_hron_cfd2

    _channel("turek-hron-cfd2", CFD2_CELLS, kernels, turek_hron_cfd2,
             {m: CFD2_REFERENCE[m] for m in ("drag", "lift")}, fringe=fringe)


def cfd2_retracted():
    from fishjax.validation.channel_cases import CFD2_REFERENCE, turek_hron_cfd2

    reference = {m: CFD2_REFERENCE[m] for m in ("drag", "lift")}
    for kernel, retraction, cells in RETRACTIONS:
        _channel("turek-hron-cfd2", cells, (kernel,),
                 lambda c, k, **kw: turek_hron_cfd2(c, k, retraction=retraction, **kw),
                 reference, retraction=retraction)


def cfd3():
    from fishjax.validation.channel_cases import CFD3_REFERENCE, turek_hron_cfd3

    _channel("turek-hron-cfd3", CFD3_CELLS, ("bilinear", "peskin4"),
             turek_hron_cfd3,
             {m: CFD3_REFERENCE[q][i] for m, (q, i) in CFD3_METRICS.items()})


def cfd3_threshold():
    """The ``cfd3-threshold`` runs (module docstring); resumes where a killed run stopped."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.validation.channel_cases import turek_hron_cfd3

    records = _load().get("cfd3_threshold", [])
    done = {(r["cells_per_diameter"], r["kernel"], r["re_d"], r["retraction"]) for r in records}
    for cells, kernel, re_d, retraction in THRESHOLD_RUNS:
        if (cells, kernel, re_d, retraction) in done:
            continue
        r = turek_hron_cfd3(cells, kernel, re_d=re_d, retraction=retraction,
                            fringe_strength=FRINGE_BEFORE)
        m = r["metrics"]
        records.append({"cells_per_diameter": cells, "kernel": kernel, "re_d": re_d,
                        "retraction": retraction, "t_end": r["parameters"]["t_end"],
                        "dt": r["parameters"]["dt"], "status": m["status"], "wall_s": m["wall_s"],
                        **{k: m[k] for k in ("lift_amplitude", "lift_frequency", "lift_mean",
                                             "drag_mean", "drift")}})
        _save("cfd3_threshold", records)
        print(json.dumps(records[-1]), flush=True)


def fringe():
    """The ``fringe`` sweep (module docstring); resumes where a killed run stopped."""
    os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
    from fishjax.validation.channel_cases import channel_scene, oscillation, run_channel

    runs = [(False, 1.0, rate, 10.0) for rate in FRINGE_RATES]
    runs += [(False, 2.0, FRINGE_RATES[0], 10.0), (True, 2.0, FRINGE_RATES[-2], 40.0)]
    records = _load().get("fringe", [])
    done = {(r["bar"], r["mean_velocity"], r["fringe_strength"]) for r in records}
    for bar, velocity, rate, t_end in runs:
        if (bar, velocity, rate) in done:
            continue
        config = channel_scene(20, "bilinear", mean_velocity=velocity, bar=bar, strength=rate)
        t, forces, status, dt, wall = run_channel(config, t_end, sample_every=1e-3)
        last = t > t_end - 2.0
        drag, lift = (oscillation(t[last], forces[last, j]) for j in range(2))
        records.append({"bar": bar, "mean_velocity": velocity, "re": velocity * 100.0,
                        "fringe_strength": rate, "t_end": t_end, "dt": dt, "wall_s": wall,
                        "status": int(status.code), "drag_mean": drag[0],
                        "lift_amplitude": lift[1], "lift_frequency": lift[2],
                        **_peaks(t, forces, last, velocity)})
        _save("fringe", records)
        print(json.dumps(records[-1]), flush=True)


def _fsi(test: str, stride=(1, 1), re_d=None):
    """The sweep of one FSI test at :data:`FRINGE_BEFORE`; with a `stride` other than
    (1, 1), 15 and 20 cells with the bar's multiplier on that subset; with a Reynolds
    number `re_d`, 20 cells, Peskin-4."""
    single = re_d is not None
    _fsi_runs(test, (20,) if single else FSI_CELLS[test] if stride == (1, 1) else (15, 20),
              ("peskin4",) if single else ("peskin4", "bilinear"), stride, re_d=re_d)


def _fsi_runs(test: str, cells, kernels, stride=(1, 1), fringe=FRINGE_BEFORE, re_d=None,
              retraction=0.0, placement=0.0, dt_scale=1.0, explicit=False):
    """One FSI test over `cells` and `kernels` at one setting, recorded by :func:`_channel`."""
    from fishjax.validation.channel_cases import FSI_TESTS, fsi_scene, turek_hron_fsi

    spec = FSI_TESTS[test]
    shape = dict(coupling_stride=stride, retraction=retraction, placement=placement,
                 solid_update="explicit" if explicit else "implicit")
    dt = lambda c, k: (None if dt_scale == 1.0 else        # the scene's default dt, scaled
                       dt_scale * fsi_scene(test, c, k, **shape)[3])
    _channel(f"turek-hron-{test}", cells, kernels,
             lambda c, k, **kw: turek_hron_fsi(test, c, k, re_d=re_d, dt=dt(c, k), **shape,
                                               **kw),
             {m: spec[name][i] for m, (name, i) in FSI_METRICS.items()}, stride, fringe,
             re_d, retraction, placement, dt_scale, explicit)


def retracted_runs(test: str, runs):
    """An FSI test with every face retracted: `runs` of (kernel, retraction in cells, cells
    per D) (:data:`FSI3_RETRACTIONS`, :data:`FSI2_RETRACTIONS`)."""
    for kernel, retraction, cells in runs:
        _fsi_runs(test, cells, (kernel,), retraction=retraction)


def fsi2_dt():
    """FSI2 with Peskin-4 at 30 cells at :data:`FSI2_DT_SCALES` times its default dt."""
    for scale in FSI2_DT_SCALES:
        _fsi_runs("fsi2", (30,), ("peskin4",), dt_scale=scale)


def fsi3_dt():
    """FSI3 at :data:`FSI3_DT_RUNS` (records with ``dt_scale``)."""
    for cells, scale in FSI3_DT_RUNS:
        _fsi_runs("fsi3", (cells,), ("peskin4",), fringe=FRINGE_CONVERGED, dt_scale=scale)


def fsi3_explicit():
    """FSI3 with the explicit update at :data:`FSI3_EXPLICIT_CELLS`."""
    _fsi_runs("fsi3", FSI3_EXPLICIT_CELLS, ("peskin4",), fringe=FRINGE_CONVERGED,
              explicit=True)


def fsi2_fringe():
    """FSI2 with the inflow fringe at :data:`FRINGE_CONVERGED` (:data:`FSI2_FRINGE_RUNS`)."""
    for kernel, cells, placement, dt_scale in FSI2_FRINGE_RUNS:
        _fsi_runs("fsi2", cells, (kernel,), fringe=FRINGE_CONVERGED, placement=placement,
                  dt_scale=dt_scale)


def placement_runs(test: str, runs, only=None):
    """An FSI test's placement `runs` (:data:`FSI3_PLACEMENTS`, :data:`FSI2_PLACEMENTS`), or
    those at the placements `only` (a list)."""
    for kernel, retraction, cells, placements in runs:
        for placement in placements:
            if not only or placement in only:
                _fsi_runs(test, cells, (kernel,), retraction=retraction, placement=placement)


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
    keys = sorted({(r["case"], r["solid_update"], r["kernel"], _stride(r)) for r in recs})
    for case, update, kernel, stride in keys:
        sel = {r["h_E"]: r for r in recs
               if (r["case"], r["solid_update"], r["kernel"], _stride(r)) == (case, update, kernel, stride)}
        label = update if stride == (1, 1) else f"{update}, multiplier stride {stride[0]} x {stride[1]}"
        hs = sorted(sel, reverse=True)
        ok = [h for h in hs if sel[h]["status"] == "ok"]
        order = (np.polyfit(np.log(ok), np.log([sel[h]["value"] for h in ok]), 1)[0]
                 if len(ok) >= 2 else float("nan"))
        cell = lambda h: (f"{100 * sel[h]['value']:.2f}%" if h in sel and sel[h]["status"] == "ok"
                          else sel[h]["status"] if h in sel else "-")
        rows.append(f"| {case.split('/')[1]} {SLAB_LABELS[case.split('/')[1]]} | {label} | {kernel} "
                    f"| {cell(1 / 32)} | {cell(1 / 64)} | {cell(1 / 128)} | {order:.2f} "
                    f"| {sel[1 / 64]['wall_s']:.1f} |" if 1 / 64 in sel else "")
    write_readme_section("fsi-slab", "\n".join(r for r in rows if r))
    _jump_table()
    _fsi_jump_table("fsi3")
    _fsi_jump_table("fsi2")
    _cfd_jump_table()
    mark_defaults()
    write_readme_section("fsi-channel", _channel_table())
    write_readme_section("fsi-placement", _placement_table())
    write_readme_section("fsi-fringe", _fringe_table())
    write_readme_section("fsi-cylinder-windows", _windows_table())
    write_readme_section("fsi-cylinder-layouts", _layouts_table())
    write_readme_section("fsi-cylinder-placement", _cylinder_placement_table())
    write_readme_section("fsi-cfd3-threshold", _threshold_table())


def _windows_table():
    """The lone cylinder's peaks and Strouhal number over each 2 s (:func:`cylinder_windows`)."""
    recs = _load().get("cylinder_windows", [])
    out = [f"Schafer & Turek 2D-2: cd_max {ST_2D2['cd_max'][0]}-{ST_2D2['cd_max'][1]}, cl_max "
           f"{ST_2D2['cl_max'][0]}-{ST_2D2['cl_max'][1]}, strouhal "
           f"{ST_2D2['strouhal'][0]}-{ST_2D2['strouhal'][1]}.", "",
           "| cells per D | kernel | CFL | window (s) | cd_max | cl_max | Strouhal |",
           "|---|---|---|---|---|---|---|"]
    for r in recs:
        run = f"| {r['cells']} | {r['kernel']} | {r['cfl']:g} "
        out += [f"{run}| {w['from']}-{w['from'] + 2} | {w['cd_max']:.3f} | {w['cl_max']:.3f} "
                f"| {w['strouhal']:.4f} |" for w in r["windows"]
                if w["from"] in (8, 18) or r is recs[0]]
    return "\n".join(out)


def _threshold_table():
    """The ``cfd3-threshold`` runs as a table, the published CFD3 shedding in its header."""
    from fishjax.validation.channel_cases import CFD3_REFERENCE

    drag, lift = CFD3_REFERENCE["drag"], CFD3_REFERENCE["lift"]
    rows = [f"Turek & Hron CFD3 (Re = 200): lift amplitude {lift[1]:g} N/m at {lift[2]:g} Hz, "
            f"drag mean {drag[0]:g} N/m.", "",
            "| cells per D | kernel | Re | retraction (cells) | lift amplitude (N/m) "
            "| its change from the window before | lift frequency (Hz) | lift mean (N/m) "
            "| drag mean (N/m) | status | wall s |", "|---" * 11 + "|"]
    for r in sorted(_load().get("cfd3_threshold", []),
                    key=lambda r: (r["retraction"], r["kernel"], r["cells_per_diameter"], r["re_d"])):
        ok = r["status"] == "ok"
        num = lambda v, f: format(v, f) if ok else "-"
        rows.append(f"| {r['cells_per_diameter']} | {r['kernel']} | {r['re_d']:g} "
                    f"| {r['retraction']:.3g} | {num(r['lift_amplitude'], '.3g')} "
                    f"| {num(100 * r['drift'], '+.0f') + '%' * ok} | {num(r['lift_frequency'], '.3f')} "
                    f"| {num(r['lift_mean'], '.3g')} | {num(r['drag_mean'], '.4g')} "
                    f"| {r['status']} | {r['wall_s']:.0f} |")
    return "\n".join(rows)


def _fringe_table():
    """The ``fringe`` sweep as a table, Schafer & Turek's 2D-2 ranges in its header."""
    ranges = ", ".join(f"{k} {lo:g}-{hi:g}" for k, (lo, hi) in ST_2D2.items())
    rows = [f"Schafer & Turek 2D-2 (cylinder alone, Re = 100, channel 2.2 long): {ranges}.", "",
            "| obstacle | Re | fringe rate (1/s) | t (s) | cd_max | cl_max | Strouhal "
            "| lift amplitude (N/m) | drag mean (N/m) | wall s |", "|---" * 10 + "|"]
    for r in _load().get("fringe", []):
        rows.append(f"| {'cylinder and bar' if r['bar'] else 'cylinder alone'} | {r['re']:g} "
                    f"| {r['fringe_strength']:g} | {r['t_end']:g} | {r['cd_max']:.4g} "
                    f"| {r['cl_max']:.4g} | {r['strouhal']:.4g} | {r['lift_amplitude']:.4g} "
                    f"| {r['drag_mean']:.4g} | {r['wall_s']:.0f} |")
    return "\n".join(rows)


#: Weights of the placements 0, 0.25 and 0.5 cells in a placement average: 0.75 taken as
#: the mirror image of 0.25 (the bar's mid-plane lies on a grid line at placement 0).
PLACEMENT_WEIGHTS = {0.0: 0.25, 0.25: 0.5, 0.5: 0.25}


def _placement_table():
    """FSI3 averaged over where the scene sits in its cells (:data:`PLACEMENT_WEIGHTS`), per
    kernel, retraction and grid run at every placement: each metric's mean, its error
    against the published value and the spread (largest less smallest) over placements;
    with three grids or more, the order and limit fitted to the means of the finest three
    (``m = m_inf + C h^p``, benchmarks/work_precision.py's ``richardson``)."""
    import numpy as np

    sys.path.insert(0, HERE)
    from work_precision import richardson

    recs = [r for r in _load()["records"] if r["case"] == "turek-hron-fsi3"
            and r["status"] == "ok"]
    metrics = ("uy_amplitude", "ux_amplitude", "drag_mean", "lift_amplitude")
    rows = ["| kernel, retraction | cells per D | " + " | ".join(
                f"{m}: mean (error), spread" for m in metrics) + " |", "|---|---|"
            + "---|" * len(metrics)]
    fits = []
    fixed = lambda r: _setting(r)[:4] + _setting(r)[5:]        # all but the placement
    groups = {(r["kernel"], fixed(r)) for r in recs}
    for kernel, setting in sorted(groups, key=lambda g: (g[0], g[1][3])):
        by = lambda m, n: {_setting(r)[4]: r for r in recs if r["metric"] == m
                           and r["cells_per_diameter"] == n and r["kernel"] == kernel
                           and fixed(r) == setting}
        grids = sorted(n for n in {r["cells_per_diameter"] for r in recs}
                       if set(by(metrics[0], n)) >= set(PLACEMENT_WEIGHTS))
        if not grids:
            continue
        label = f"{kernel}, faces retracted {setting[3]:.3g} h"
        means = {}
        for n in grids:
            cells = []
            for m in metrics:
                runs = by(m, n)
                vals = [runs[p]["value"] for p in PLACEMENT_WEIGHTS]
                mean = sum(w * v for w, v in zip(PLACEMENT_WEIGHTS.values(), vals))
                ref = runs[0.0]["reference"]
                means.setdefault(m, []).append(mean)
                cells.append(f"{mean:.4g} ({100 * (mean / ref - 1):+.1f}%), "
                             f"{100 * (max(vals) - min(vals)) / abs(mean):.0f}%")
            rows.append(f"| {label} | {n} | " + " | ".join(cells) + " |")
        if len(grids) < 3:
            continue
        for m in metrics:                       # benchmarks/work_precision.py's fit
            limit, p = richardson([1 / n for n in grids[-3:]], means[m][-3:])
            ref = next(r["reference"] for r in recs if r["metric"] == m)
            fit = (f"p = {p:.2f}, limit {limit:.4g} ({100 * (limit / ref - 1):+.1f}%)"
                   if np.isfinite(p) else "no order fits")
            fits.append(f"{label}, {grids[-3]}-{grids[-1]} cells, {m}: {fit}")
    return "\n".join(rows + [""] + [f"- {f}" for f in fits]).rstrip()


def _channel_table():
    """One table per Turek-Hron case: each metric's value and its error against the
    published one, by kernel and grid."""
    recs = [r for r in _load()["records"] if r["case"].startswith("turek-hron")]
    out = []
    for case in sorted({r["case"] for r in recs}):
        sel = [r for r in recs if r["case"] == case]
        metrics = list(dict.fromkeys(r["metric"] for r in sel))
        out += [f"**{case}** (published: " + ", ".join(
                    f"{m} {next(r['reference'] for r in sel if r['metric'] == m):.4g}"
                    for m in metrics) + ")", "",
                "| kernel | cells per D | " + " | ".join(metrics) + " | wall s |",
                "|---|---|" + "---|" * (len(metrics) + 1)]
        rows = {(r["kernel"], _setting(r), r["cells_per_diameter"]) for r in sel}
        for kernel, setting, cells in sorted(rows, key=lambda k: (k[0], k[1][:2], k[1][2] or 0,
                                                                  *k[1][3:], k[2])):
            row = {r["metric"]: r for r in sel
                   if (r["kernel"], _setting(r), r["cells_per_diameter"]) == (kernel, setting, cells)}
            first = next(iter(row.values()))
            cell = lambda m: (f"{row[m]['value']:.4g} ({100 * row[m]['rel_error']:+.1f}%)"
                              if m in row else "-")
            cells_text = (" | ".join(cell(m) for m in metrics) if first["status"] == "ok" else
                          " | ".join([first["status"]] + [""] * (len(metrics) - 1)))
            stride, fringe, re_d, retraction, placement, dt_scale, explicit = setting
            label = "".join((
                f", multiplier stride {stride[0]} x {stride[1]}" if stride != (1, 1) else "",
                f", fringe {fringe:g}/s" if fringe != FRINGE_BEFORE else "",
                f", Re {re_d:g}" if re_d is not None else "",
                f", faces retracted {retraction:.3g} h" if retraction else "",
                f", moved up {placement:g} cells" if placement else "",
                f", dt x {dt_scale:g}" if dt_scale != 1.0 else "",
                ", explicit update" if explicit else ""))
            out.append(f"| {kernel}{label}{' (default)' if first['default'] else ''} "
                       f"| {cells} | {cells_text} | {first['wall_s']:.0f} |")
        out.append("")
    return "\n".join(out).rstrip()


if __name__ == "__main__":
    placements = lambda: [float(p) for p in sys.argv[2:]]
    {"slab": slab, "slab-subset": lambda: slab((2, 1)), "slab-jump": slab_jump,
     "profile": profile,
     "cfd2": cfd2, "cfd2-fringe": lambda: cfd2(FRINGE_CONVERGED, ("bilinear",)),
     "cfd2-retracted": cfd2_retracted, "cfd3": cfd3,
     "cfd3-threshold": cfd3_threshold, "fringe": fringe,
     "fsi3": lambda: _fsi("fsi3"), "fsi3-subset": lambda: _fsi("fsi3", (2, 2)),
     "fsi3-jump": fsi_jump, "fsi2-jump": lambda: fsi_jump("fsi2"), "cfd-jump": cfd_jump,
     "cylinder-jump": cylinder_jump, "cylinder-windows": cylinder_windows,
     "cylinder-layouts": cylinder_layouts,
     "cylinder-placement": lambda: cylinder_placement(tuple(sys.argv[2:])
                                                      or tuple(PLACEMENT_GRIDS)),
     "fsi3-fringe": lambda: _fsi_runs("fsi3", FSI_CELLS["fsi3"], ("peskin4",),
                                      fringe=FRINGE_CONVERGED),
     "fsi3-dt": fsi3_dt, "fsi3-explicit": fsi3_explicit,
     "fsi3-re": lambda: _fsi("fsi3", re_d=FSI3_RE),
     "fsi3-retracted": lambda: retracted_runs("fsi3", FSI3_RETRACTIONS),
     "fsi3-placement": lambda: placement_runs("fsi3", FSI3_PLACEMENTS, placements()),
     "fsi2": lambda: _fsi("fsi2"), "fsi2-subset": lambda: _fsi("fsi2", (2, 2)),
     "fsi2-retracted": lambda: retracted_runs("fsi2", FSI2_RETRACTIONS),
     "fsi2-placement": lambda: placement_runs("fsi2", FSI2_PLACEMENTS, placements()),
     "fsi2-dt": fsi2_dt, "fsi2-fringe": fsi2_fringe,
     "table": table}[sys.argv[1] if len(sys.argv) > 1 else "table"]()
