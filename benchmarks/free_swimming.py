"""The seed's free-swimming and turning sweeps (Figs. 3c and 4), resumable.

    python benchmarks/free_swimming.py alpha      # alpha in {0.03, ..., 0.35}, beta = 0
    python benchmarks/free_swimming.py beta       # alpha0 = 0.2, beta in {-0.1, ..., 0.1}
    python benchmarks/free_swimming.py alpha --t-end 12 --only 0.15
    python benchmarks/free_swimming.py G --set alpha0=0.15   # tail flexibility: G in {125, ..., 1000}
    python benchmarks/free_swimming.py thickness              # h in {0.03, 0.04, 0.05, 0.06}, alpha = 3 h
    python benchmarks/free_swimming.py bias                   # alpha0 = 0, beta = 0.1, 0.2 (S7)
    python benchmarks/free_swimming.py alpha --body default --t-end 10  # on SwimSetup()
    python benchmarks/free_swimming.py alpha --claims         # S1, S3-S7 on those runs
    python benchmarks/free_swimming.py alpha --refit          # redo gait / turning from the files
    python benchmarks/free_swimming.py alpha --figures        # docs/img/ figures of all sweeps
    python benchmarks/free_swimming.py thickness --t-end 10 --only 0.025 0.03 \
        --set alpha0=0.15 box=[3,1.5] coupling_stride=[2,2] cells_per_length=192 dt=1.6667e-4
                                  # the thickness calibration (docs/free_swimming.md)
    python benchmarks/free_swimming.py thickness --calibration  # its table and figure
    python benchmarks/free_swimming.py thickness --top-speed    # U against alpha and h

Each run is a `fishjax swim` scene (Re = 500, G = 1e3, K0 = 1e4, T = 2, delta = 0.4; by
default the h = 0.05 body at h_E = 1/64, implicit solid update at its default dt, the
records marked ``"solid_update": "explicit"`` the runs of the previous default; with
``--body default`` and records with ``"body": "default"`` the calibrated body at
``SwimSetup()``'s production setting) whose HDF5 file goes to
``benchmarks/results/swim/``; the summary (U, E_mean, P_mean, C_ot, path length) is
appended to ``benchmarks/results/free_swimming.json`` as soon as a run ends, so an
interrupted sweep loses at most the run in progress.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import h5py  # noqa: E402
import numpy as np  # noqa: E402

from fishjax.gait import run_gait, turning  # noqa: E402
from fishjax.scene import H005, MIN_CELLS_ACROSS, SwimSetup
from fishjax.analysis import wake_metrics  # noqa: E402
from fishjax.swim import run_swim  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
# sweep name -> (SwimSetup field, values, fixed fields of that sweep)
SWEEPS = {"alpha": ("alpha0", [0.03, 0.05, 0.08, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35], {}),
          "beta": ("beta", [-0.1, -0.05, -0.025, 0.0, 0.025, 0.05, 0.1], {"alpha0": 0.2}),
          "bias": ("beta", [0.1, 0.2], {"alpha0": 0.0}),          # S7: bias alone
          "G": ("G", [125.0, 250.0, 500.0, 1000.0], {"alpha0": 0.15}),
          "thickness": ("thickness", [0.03, 0.04, 0.05, 0.06], {})}


def _setting(text):
    """``name=value`` -> (name, value parsed as JSON: 0.15, 106, [3, 1.5])."""
    name, _, value = text.partition("=")
    value = json.loads(value)
    return name, tuple(value) if isinstance(value, list) else value


#: The bodies a sweep's fields not set start from: ``"h005"`` the h = 0.05 body
#: (fishjax.scene.H005, every record without ``body``), ``"default"`` ``SwimSetup()``'s
#: own (the calibrated body at its production setting), its fields named in the records.
BODIES = {"h005": H005, "default": {f: getattr(SwimSetup(), f) for f in (*H005, "box")}}


def _fields(sweep, value, fixed, body="h005"):
    """SwimSetup fields of one run; the thickness sweep keeps alpha / h (the active
    curvature, 0.83 alpha / h) of the seed's point unless alpha0 is set, and at least
    MIN_CELLS_ACROSS cells across h (the h = 0.03 run of the report predates this rule and
    used 106 cells per length, 3.18 across). Fields neither sets are those of `body`
    (:data:`BODIES`)."""
    name, _, base = SWEEPS[sweep]
    kw = {**base, name: value, **fixed}
    if sweep == "thickness":
        kw.setdefault("alpha0", 3.0 * value)
        kw.setdefault("cells_per_length", int(np.ceil(MIN_CELLS_ACROSS / value / 2)) * 2)
    return {**BODIES[body], **kw}


def _shape_and_path(h5: str, t_end: float) -> dict:
    """The eq. 15 fit and the wake type over the last period, and the turning figures, of
    a finished run."""
    out = {"wake": wake_metrics(h5)}
    with h5py.File(h5, "r") as f:
        ser = {k: f["series"][k][...] for k in ("t", "com", "head", "tail")}
        period = float(f.attrs["period"])
    if t_end >= 3 * period:
        out["turning"] = turning(ser["t"], ser["com"], ser["head"], ser["tail"], period)
    try:
        out["gait"] = run_gait(h5)
    except ValueError as err:          # too few snapshots for a fit
        out["gait"] = str(err)
    return out


def figures(recs, t_end: float):
    """docs/img/: the alpha sweep (U, E, C_ot), the midlines of the last period beside the
    seed's eq. 15, and the turning paths and 1/R against beta."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fishjax.gait import SEED_FIT, envelope_curve, swimming_frame
    from fishjax.analysis import last_snapshots

    img = os.path.join(HERE, "..", "docs", "img")
    sweep = {}
    for r in recs:
        if r["t_end"] == t_end and r.get("beta", 0.0) == 0.0 and (
                r["sweep"] == "alpha" or (r["sweep"] == "G" and r["value"] == 1000.0)):
            sweep.setdefault((r["solid_update"], r.get("thickness", 0.05)), {})[r["alpha0"]] = r
    if sweep:
        fig, axs = plt.subplots(1, 3, figsize=(11, 3.2))
        for (update, h), style in ((("implicit", 0.05), "o-"), (("implicit", 0.03), "^-"),
                                   (("explicit", 0.05), "s--")):
            at = sorted(sweep.get((update, h), {}).values(), key=lambda r: r["alpha0"])
            for ax, key, lab in zip(axs, ("U", "E_mean", "C_ot"), ("U (last 2 periods)", "mean E", "C_ot")):
                if at:
                    ax.plot([r["alpha0"] for r in at], [r[key] for r in at], style,
                            label=f"h = {h:g}, {update} solid update")
                ax.set(xlabel="alpha", title=lab)
        axs[0].legend(fontsize=7)
        fig.suptitle(f"fishjax free swimming, Re = 500, G = 1e3, T = 2, t = {t_end:g} "
                     "(h = 0.03: h_E = 1/108, box 3 x 1.5)", fontsize=9)
        fig.tight_layout()
        fig.savefig(os.path.join(img, "alpha_sweep.png"), dpi=120)
        plt.close(fig)
    # the alpha = 0.15 swimmer at both thicknesses, implicit update
    shown = sorted((r for r in recs if r["solid_update"] == "implicit" and r["t_end"] == t_end
                    and r.get("alpha0") == 0.15 and r.get("beta", 0.0) == 0.0
                    and r["sweep"] in ("alpha", "thickness")),
                   key=lambda r: -r.get("thickness", 0.05))
    if shown:
        fig, axs = plt.subplots(1, len(shown) + 1, figsize=(3.6 * (len(shown) + 1), 3.2), sharey=True)
        xx = np.linspace(0, 1, 101)
        for ax, r in zip(axs, shown):
            _, config, snaps = last_snapshots(os.path.join(HERE, r["h5"]))
            x, y = swimming_frame(config.mesh.midline(snaps["x"]))
            ax.plot(x.T, y.T, color="C0", lw=0.7)
            ax.plot(xx, np.abs(envelope_curve(SEED_FIT, xx)), "k--", lw=1, label="seed |envelope|")
            ax.plot(xx, -np.abs(envelope_curve(SEED_FIT, xx)), "k--", lw=1)
            ax.set(title=f"G = {r.get('G', 1e3):g}, h = {r.get('thickness', 0.05):g} ({r['solid_update']})",
                   xlabel="x / L (from the head)")
            ax.set_aspect("equal")
        ax = axs[-1]
        for tt in np.arange(20) / 20:
            ax.plot(xx, envelope_curve(SEED_FIT, xx) * np.sin(2 * np.pi * (0.4 * xx + tt) + 0.5),
                    color="C1", lw=0.7)
        ax.set(title="seed eq. 15 (Fig. 3b coefficients)", xlabel="x / L")
        ax.set_aspect("equal")
        axs[0].set_ylabel("lateral deflection / L")
        axs[0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(img, "midlines.png"), dpi=120)
        plt.close(fig)
    turns = {(r.get("thickness", 0.05), r["alpha0"], r.get("beta", 0.0)): {**r, "beta": r.get("beta", 0.0)}
             for r in recs if "turning" in r and r["solid_update"] == "implicit"
             and r["t_end"] == t_end and r["sweep"] in ("beta", "bias")}
    turns = sorted(turns.values(), key=lambda r: (r["alpha0"], r["beta"]))
    if len(turns) >= 2:                        # the straight run alone is no turning sweep
        fig, axs = plt.subplots(1, 2, figsize=(10, 4))
        for r in (r for r in turns if r.get("thickness", 0.05) == 0.05):
            with h5py.File(os.path.join(HERE, r["h5"]), "r") as f:
                com = f["series/com"][...]
            axs[0].plot(com[:, 0] - com[0, 0], com[:, 1] - com[0, 1],
                        label=f"alpha0 = {r['alpha0']:g}, beta = {r['beta']:+g}")
        axs[0].set(aspect="equal", xlabel="x / L", ylabel="y / L",
                   title=f"CoM paths, h = 0.05, t = 0-{t_end:g}")
        axs[0].legend(fontsize=6)
        for h, m in ((0.05, "o"), (0.03, "^")):
            b = [r for r in turns if r["alpha0"] == 0.2 and r.get("thickness", 0.05) == h]
            if b:
                axs[1].plot([r["beta"] for r in b], [r["turning"]["curvature"] for r in b], m + "-",
                            label=f"h = {h:g}: 1/R = d(heading)/ds")
                axs[1].plot([r["beta"] for r in b], [r["turning"]["turn_rate"] for r in b], m + "--",
                            label=f"h = {h:g}: turn rate d(heading)/dt")
        axs[1].axhline(0, color="0.7", lw=0.8)
        axs[1].set(xlabel="beta (alpha0 = 0.2)", title="turning (positive = right)")
        axs[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(os.path.join(img, "turning.png"), dpi=120)
        plt.close(fig)


def _kernel(r) -> str:
    """A record's kernel; the records without one were run when the default was Peskin-4
    (SwimSetup's default became bilinear on 2026-12-20, and every record since names it)."""
    return r.get("kernel", "peskin4")


def _grid_family(r, stride, kernel="peskin4", jump=False) -> bool:
    """Whether a calibration run belongs to the grid study of a multiplier stride, kernel
    and constraint (`jump`: the jump-corrected one): box 3 x 1.5 and dt = 0.032 h_E."""
    return (tuple(r["coupling_stride"]) == tuple(stride) and r["box"] == [3, 1.5]
            and _kernel(r) == kernel and bool(r.get("jump_correction", False)) == jump
            and abs(r["dt"] * r["cells_per_length"] - 0.032) < 1e-3)


#: The calibrated body's grids of docs/img/calibrated_alpha.png: (kernel, h_E, marker,
#: label); the first is the production grid, drawn with its grid error.
ALPHA_FIGURE_SERIES = (("peskin4", 128, "o-", "Peskin-4, 1/128 (production)"),
                       ("peskin4", 192, "s", "Peskin-4, 1/192"),
                       ("bilinear", 192, "D-", "bilinear, 1/192 (within 5% at alpha = 0.15)"))


def _alpha_figure(recs):
    """docs/img/calibrated_alpha.png: U, E, C_ot of the calibrated body (h = 0.025, stride
    2 x 2, t = 10) against alpha on the grids of :data:`ALPHA_FIGURE_SERIES`, the
    production grid's points with an error bar to its Richardson limit at alpha = 0.15
    (the same relative error at every alpha: an estimate, measured at 0.15 only), the
    seed's target speeds on the U panel."""
    import matplotlib.pyplot as plt

    from work_precision import richardson

    body = [r for r in recs if r.get("thickness") == 0.025
            and r["t_end"] == 10 and r.get("beta", 0.0) == 0.0
            and r["sweep"] in ("alpha", "thickness")
            and _grid_family(r, (2, 2), _kernel(r))]
    fam = {r["cells_per_length"]: r for r in body if _kernel(r) == "peskin4"
           and r["alpha0"] == 0.15}
    keys = (("U", "U"), ("E_mean", "mean E"), ("C_ot", "C_ot"))
    rel = {k: fam[128][k] / richardson([1 / 128, 1 / 192, 1 / 256],
                                       [fam[n][k] for n in (128, 192, 256)])[0] - 1
           for k, _ in keys}
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.3))
    for kernel, n, style, label in ALPHA_FIGURE_SERIES:
        at = {r["alpha0"]: r for r in body if r["cells_per_length"] == n
              and _kernel(r) == kernel}
        alphas = sorted(at)
        for ax, (k, title) in zip(axs, keys):
            v = np.array([at[a][k] for a in alphas])
            if n == 128 and kernel == "peskin4":
                _bar_to_limit(ax, alphas, v, rel[k], style, f"{label}, bar to the limit")
            else:
                ax.plot(alphas, v, style, ms=4, label=label)
            ax.set(xlabel="alpha", title=title)
    _save_alpha_figure(fig, axs, "the calibrated body (h = 0.025, multiplier at stride 2 x 2)",
                       "calibrated_alpha.png")


def _bar_to_limit(ax, x, v, rel: float, style: str, label: str):
    """Points `v` at `x` with a bar to ``v / (1 + rel)``, the value a grid error `rel`
    puts them off (no bar where `rel` is NaN)."""
    limit = v / (1 + rel) if np.isfinite(rel) else v
    ax.errorbar(x, v, yerr=[np.maximum(v - limit, 0), np.maximum(limit - v, 0)], fmt=style,
                ms=4, capsize=2, label=label)


def _save_alpha_figure(fig, axs, body: str, name: str):
    """An alpha sweep's U, E, C_ot figure finished: the seed's target speeds on the U
    panel, the title naming `body`, saved as docs/img/`name`."""
    import matplotlib.pyplot as plt

    for v in (0.1, 0.2, 0.3):
        axs[0].axhline(v, color="0.6", lw=0.8, ls=":")
    axs[0].text(0.03, 0.205, "the seed's target speeds", fontsize=7, color="0.4")
    axs[0].legend(fontsize=6)
    fig.suptitle(f"{body}, Re = 500, G = 1e3, T = 2, t = 10", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "..", "docs", "img", name), dpi=120)
    plt.close(fig)


def calibration(recs):
    """The thickness calibration (issue 14, docs/free_swimming.md) from the alpha = 0.15,
    t = 10 runs of the thickness sweep: a Markdown table of U, E, C_ot, the measured half
    peak-to-peak amplitudes at head / s = 0.25 / mid-body / 0.75 / tail, their errors
    against the seed's envelope under both readings of its x
    (:func:`fishjax.gait.seed_envelope`) and k in both frames; the Richardson limits of U,
    E, C_ot and the mid-body and tail amplitudes over 1/128, 1/192, 1/256 (dt = 0.032 h_E,
    box 3 x 1.5, each multiplier stride); docs/img/calibration.png, the amplitude along
    the body of that family's runs beside the two readings; and docs/img/calibrated_alpha.png
    (:func:`_alpha_figure`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fishjax.analysis import last_snapshots
    from fishjax.gait import seed_envelope, swimming_frame
    from work_precision import richardson             # benchmarks/work_precision.py

    runs = sorted((r for r in recs if r["sweep"] == "thickness" and r.get("alpha0") == 0.15
                   and r["t_end"] == 10 and isinstance(r.get("gait"), dict)),
                  key=lambda r: (r["thickness"], r["coupling_stride"],
                                 _kernel(r), r["box"],
                                 r["cells_per_length"], r["dt"]))
    stations = ("0", "0.25", "0.5", "0.75", "1")
    print("| h | stride, kernel | box | h_E | cells across h | dt | U | E | C_ot "
          "| amplitude at s = 0 / 0.25 / 0.5 / 0.75 / 1 "
          "| error head / mid / tail, x from the head | the same, x from the tail "
          "| k (x from head / tail) | rel. rms of the fit | wall s |")
    print("|" + "---|" * 15)
    for r in runs:
        amp = np.array([r["gait"]["amplitude"][q] for q in stations])
        err = {end: 100 * (amp[[0, 2, 4]] / seed_envelope([0.0, 0.5, 1.0], end) - 1)
               for end in ("head", "tail")}
        n = r["cells_per_length"]
        print(f"| {r['thickness']:g} | {' x '.join(map(str, r['coupling_stride']))}, "
              f"{_kernel(r)} "
              f"| {' x '.join(f'{b:g}' for b in r['box'])} | 1/{n} | {r['thickness'] * n:.1f} "
              f"| {r['dt']:.3g} | {r['U']:.4f} | {r['E_mean']:.4f} | {r['C_ot']:.2f} | "
              + " / ".join(f"{a:.3f}" for a in amp) + " | "
              + " | ".join(" / ".join(f"{e:+.0f}%" for e in err[end]) for end in ("head", "tail"))
              + f" | {r['gait']['k']:+.2f} / {r['gait']['from_tail']['k']:+.2f} "
              f"| {r['gait']['rel_rms']:.2f} | {r['wall_s']:.0f} |")
    # Richardson over the three finest grids at dt = 0.032 h_E, box 3 x 1.5
    print("\n| h | stride, kernel | quantity | 1/128, 1/192, 1/256 | fitted order | limit "
          "| error at 1/128 / 1/192 / 1/256 |")
    print("|---|---|---|---|---|---|---|")
    for h, stride, kernel in sorted({(r["thickness"], tuple(r["coupling_stride"]),
                                      _kernel(r)) for r in runs}):
        fam = {r["cells_per_length"]: r for r in runs if r["thickness"] == h
               and _grid_family(r, stride, kernel)}
        if not all(n in fam for n in (128, 192, 256)):
            continue
        for key, value in (("U", lambda r: r["U"]), ("E", lambda r: r["E_mean"]),
                           ("C_ot", lambda r: r["C_ot"]),
                           ("mid-body amplitude", lambda r: r["gait"]["amplitude"]["0.5"]),
                           ("tail amplitude", lambda r: r["gait"]["amplitude"]["1"])):
            v = [value(fam[n]) for n in (128, 192, 256)]
            limit, order = richardson([1 / 128, 1 / 192, 1 / 256], v)
            print(f"| {h:g} | {stride[0]} x {stride[1]}, {kernel} | {key} | "
                  + ", ".join(f"{x:.4f}" for x in v) + " | "
                  + (f"{order:.2f} | {limit:.4f} | "
                     + " / ".join(f"{100 * (x / limit - 1):+.1f}%" for x in v)
                     if np.isfinite(order) else "no order in [0.2, 6] | - | -") + " |")
    _alpha_figure(recs)
    drawn = [r for r in runs if _grid_family(r, (2, 2))]
    missing = [r["h5"] for r in drawn if not os.path.exists(os.path.join(HERE, r["h5"]))]
    if missing:        # run files are not committed (.gitignore): keep the committed figure
        print(f"\ndocs/img/calibration.png not redrawn: {len(missing)} run files missing, "
              f"e.g. {missing[0]}")
        return
    thick = sorted({r["thickness"] for r in runs})
    cols = int(np.ceil(len(thick) / 2))
    fig, axs = plt.subplots(2, cols, figsize=(3.4 * cols, 5.6), sharey=True, squeeze=False)
    ss = np.linspace(0, 1, 101)
    for ax, h in zip(axs.ravel(), thick):
        for r in (r for r in drawn if r["thickness"] == h):
            _, config, snaps = last_snapshots(os.path.join(HERE, r["h5"]))
            _, y = swimming_frame(config.mesh.midline(snaps["x"]))
            ax.plot(np.linspace(0, 1, y.shape[1]), 0.5 * np.ptp(y, axis=0),
                    label=f"h_E = 1/{r['cells_per_length']}")
        ax.plot(ss, seed_envelope(ss, "head"), "k--", lw=1, label="seed, x from the head")
        ax.plot(ss, seed_envelope(ss, "tail"), "k:", lw=1, label="seed, x from the tail")
        ax.set(title=f"h = {h:g}", xlabel="s / L (from the head)")
        ax.legend(fontsize=6)
    for ax in axs.ravel()[len(thick):]:
        ax.axis("off")
    for ax in axs[:, 0]:
        ax.set_ylabel("half peak-to-peak deflection / L")
    fig.suptitle("alpha = 0.15, Re = 500, G = 1e3, T = 2: amplitude over the last period "
                 "(t = 8-10), multiplier at stride 2 x 2", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "..", "docs", "img", "calibration.png"), dpi=120)
    plt.close(fig)


#: The setting of the top-speed map: within 5% of the grid limits at h = 0.025 (bilinear,
#: stride 2 x 2, h_E = 1/192), kept at the same cells across h for the other thicknesses.
TOP_SPEED_CELLS_ACROSS = 4.8


def _top_speed_family(r, jump=False) -> bool:
    """Whether a record is a straight (beta = 0), t = 10 run of the top-speed map's grid
    family: bilinear, stride 2 x 2, dt = 0.032 h_E, box 3 x 1.5, any grid; the kernel's
    constraint, or with `jump` the jump-corrected one."""
    return (r["t_end"] == 10 and r.get("beta", 0.0) == 0.0 and r.get("thickness") is not None
            and r["sweep"] in ("alpha", "thickness")
            and _grid_family(r, (2, 2), "bilinear", jump))


def _top_speed_runs(recs, jump=False) -> dict:
    """{h: {alpha: record}} of the top-speed map: the runs of :func:`_top_speed_family` at
    TOP_SPEED_CELLS_ACROSS cells across h."""
    out = {}
    for r in recs:
        if (_top_speed_family(r, jump)
                and abs(r["thickness"] * r["cells_per_length"] - TOP_SPEED_CELLS_ACROSS) < 0.05):
            out.setdefault(r["thickness"], {})[r["alpha0"]] = r
    return out


def _top_speed_grids(recs, runs, jump=False):
    """The grid error of the top-speed map: for each of its gaits also run on other grids
    of the same family (:func:`_top_speed_family`, with `jump` the jump-corrected one), U
    and E on each grid and, over three or more, the Richardson limit of the three finest."""
    from work_precision import richardson             # benchmarks/work_precision.py

    label = "The jump-corrected constraint" if jump else "The kernel's constraint"
    print(f"\n{label}:\n\n| h | alpha | h_E (cells across h) | U | E "
          "| U, E against the limit of the three finest |")
    print("|---|---|---|---|---|---|")
    for h in sorted(runs):
        for a in sorted(runs[h]):
            fam = {r["cells_per_length"]: r for r in recs if _top_speed_family(r, jump)
                   and r["thickness"] == h and r["alpha0"] == a}
            if len(fam) < 2:
                continue
            grids = sorted(fam)
            fits = {}
            if len(grids) >= 3:
                fine = grids[-3:]
                fits = {k: richardson([1 / n for n in fine], [fam[n][k] for n in fine])
                        for k in ("U", "E_mean")}
            for n in grids:
                err = " / ".join(f"{100 * (fam[n][k] / lim - 1):+.1f}%" if np.isfinite(p) else "-"
                                 for k, (lim, p) in fits.items())
                print(f"| {h:g} | {a:g} | 1/{n} ({h * n:.1f}) | {fam[n]['U']:.4f} "
                      f"| {fam[n]['E_mean']:.4f} | {err or '-'} |")
            if fits:
                cell = lambda lim, p: f"{lim:.4f} (order {p:.2f})" if np.isfinite(p) else "-"
                print(f"| {h:g} | {a:g} | the limit | {cell(*fits['U'])} "
                      f"| {cell(*fits['E_mean'])} | |")


def top_speed(recs):
    """Can a body the seed's parameters allow catch the seed's targets (v = 0.1, 0.2, 0.3)?
    The thickness is the seed's one free geometric parameter, so this maps U (the last two
    periods of t = 10 from rest), E, C_ot, the wake and the path's curvature against alpha
    for each thickness on one setting (:func:`_top_speed_runs`), as a Markdown table with
    each thickness's fastest gait, the runs of the same setting with the jump-corrected
    constraint beside the kernel's, and draws docs/img/top_speed.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = _top_speed_runs(recs)
    print("| h | h_E | alpha | U | E | C_ot | reverse street | path curvature | k, x from the tail "
          "| wall s |")
    print("|" + "---|" * 10)
    for h in sorted(runs):
        for a in sorted(runs[h]):
            r = runs[h][a]
            print(f"| {h:g} | 1/{r['cells_per_length']} | {a:g} | {r['U']:.4f} "
                  f"| {r['E_mean']:.4f} | {r['C_ot']:.2f} "
                  f"| {'yes' if r['wake']['reverse_karman'] else 'no'} "
                  f"| {r.get('turning', {}).get('curvature', float('nan')):.2f} "
                  f"| {r['gait']['from_tail']['k']:+.2f} | {r['wall_s']:.0f} |")
    print("\n| h | fastest alpha run | U there |")
    print("|---|---|---|")
    for h in sorted(runs):
        a = max(runs[h], key=lambda a: runs[h][a]["U"])
        print(f"| {h:g} | {a:g} | {runs[h][a]['U']:.4f} |")
    jump = _top_speed_runs(recs, jump=True)
    print("\n| h | alpha | U jump-corrected | U kernel's constraint | ratio | E jump-corrected | "
          "reverse street | wall s |")
    print("|" + "---|" * 8)
    for h in sorted(jump):
        for a in sorted(jump[h]):
            r, k = jump[h][a], runs.get(h, {}).get(a)
            print(f"| {h:g} | {a:g} | {r['U']:.4f} | {k['U'] if k else float('nan'):.4f} "
                  f"| {r['U'] / k['U'] if k else float('nan'):.3f} | {r['E_mean']:.4f} "
                  f"| {'yes' if r['wake']['reverse_karman'] else 'no'} | {r['wall_s']:.0f} |")
    _top_speed_grids(recs, runs)
    _top_speed_grids(recs, jump, jump=True)
    fig, ax = plt.subplots(figsize=(6.6, 3.4))
    for h in sorted(runs):
        alphas = sorted(runs[h])
        line, = ax.plot(alphas, [runs[h][a]["U"] for a in alphas], "o-", ms=4,
                        label=f"h = {h:g} (h_E = 1/{runs[h][alphas[0]]['cells_per_length']})")
        if h in jump:
            ax.plot(sorted(jump[h]), [jump[h][a]["U"] for a in sorted(jump[h])], "*--", ms=8,
                    color=line.get_color(), label=f"h = {h:g}, jump-corrected")
    for v in (0.1, 0.2, 0.3):
        ax.axhline(v, color="0.6", lw=0.8, ls=":")
    ax.text(0.1, 0.285, "the seed's target speeds", fontsize=7, color="0.4")
    ax.set(xlabel="alpha", ylabel="U (t = 8-10)", ylim=(0, 0.32),
           title=f"bilinear, stride 2 x 2, {TOP_SPEED_CELLS_ACROSS:g} cells across h")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "..", "docs", "img", "top_speed.png"), dpi=120)
    plt.close(fig)


def claims(recs):
    """The seed's claims S1, S3-S7 on the default swimmer at its production setting (the
    records with ``"body": "default"``, t = 10): Markdown tables of the alpha sweep (U, E,
    C_ot at the body's and at the fluid's work, the amplitudes, k, the eq. 15 residual, the
    wake), the beta sweep at alpha0 = 0.2 and the bias alone (U, 1/R, turn rate) with S6's
    linear fit, and docs/img/default_alpha.png, U, E and C_ot (body's work) against alpha,
    each point with a bar to the grid-converged value that the alpha = 0.15 grid study of
    benchmarks/jump_swim.py gives (the same relative error at every alpha: an estimate,
    measured at 0.15 only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jump_swim import _load as grid_study, richardson      # benchmarks/jump_swim.py

    mine = [r for r in recs if r.get("body") == "default" and r["t_end"] == 10]
    if not mine:
        print("no runs with --body default --t-end 10 yet")
        return
    body_cot = lambda s: {**s, "C_ot_body": s["E_f_body"] / s["path_length"]}
    mine = [body_cot(r) for r in mine]
    grid = {r["cells_per_length"]: body_cot(r["summary"]) for r in grid_study()
            if r["jump_correction"]}
    keys = (("U", "U"), ("E_mean", "mean E"), ("C_ot_body", "C_ot at the body's work"))
    n = SwimSetup.cells_per_length
    rel = {k: grid[n][k] / richardson({c: s[k] for c, s in grid.items()})[1] - 1
           for k, _ in keys}
    spread = {k: np.ptp([s[k] for s in grid.values()]) / grid[n][k] for k, _ in keys}
    print(f"grid error at alpha = 0.15, 1/{n}: " + ", ".join(
        f"{k} {100 * v:+.1f}%" if np.isfinite(v) else
        f"{k} not monotone in the grid (spread {100 * spread[k]:.1f}%, no bar)"
        for k, v in rel.items()))
    alpha = sorted((r for r in mine if r["sweep"] == "alpha"), key=lambda r: r["alpha0"])
    print("\n| alpha | U | E | C_ot (body's work / fluid's) | amplitude head / mid / tail "
          "| k, x from the tail "
          "| eq. 15 rel. rms | wake: axial jet, vorticity left / right | reverse street |")
    print("|" + "---|" * 9)
    for r in alpha:
        g, w = r["gait"], r["wake"]
        amp = " / ".join(f"{g['amplitude'][q]:.3f}" for q in ("0", "0.5", "1"))
        print(f"| {r['alpha0']:g} | {r['U']:.4f} | {r['E_mean']:.4f} "
              f"| {r['C_ot_body']:.3f} / {r['C_ot']:.3f} "
              f"| {amp} | {g['from_tail']['k']:+.2f} | {g['rel_rms']:.2f} "
              f"| {w['axial_velocity']:+.3f}, {w['vorticity_left']:+.3f} / "
              f"{w['vorticity_right']:+.3f} | {'yes' if w['reverse_karman'] else 'no'} |")
    print("\n| sweep | alpha0 | beta | U | 1/R = d(heading)/ds | turn rate | radius of the "
          "fitted circle |")
    print("|" + "---|" * 7)
    for r in sorted((r for r in mine if r["sweep"] in ("beta", "bias")),
                    key=lambda r: (r["sweep"], r["beta"])):
        t = r["turning"]
        print(f"| {r['sweep']} | {r['alpha0']:g} | {r['beta']:+g} | {r['U']:.4f} "
              f"| {t['curvature']:+.2f} | {t['turn_rate']:+.3f} "
              f"| {1 / abs(t['curvature_circle']):.2f} |")
    turns = sorted((r for r in mine if r["sweep"] == "beta"), key=lambda r: r["beta"])
    if len(turns) >= 3:                                # S6: 1/R against beta, a line?
        b = np.array([r["beta"] for r in turns])
        for what in ("curvature", "turn_rate"):
            y = np.array([r["turning"][what] for r in turns])
            fit = np.polyfit(b, y, 1)
            r2 = 1 - np.sum((y - np.polyval(fit, b)) ** 2) / np.sum((y - y.mean()) ** 2)
            print(f"S6, {what} against beta: slope {fit[0]:.2f}, R^2 = {r2:.3f}")
    fig, axs = plt.subplots(1, 3, figsize=(11, 3.3))
    a = np.array([r["alpha0"] for r in alpha])
    for ax, (k, title) in zip(axs, keys):
        _bar_to_limit(ax, a, np.array([r[k] for r in alpha]), rel[k], "o-",
                      f"1/{n}, jump-corrected (the default), bar to the grid-converged value")
        ax.set(xlabel="alpha", title=title)
    _save_alpha_figure(fig, axs, "the default swimmer (h = 0.025, SwimSetup())",
                       "default_alpha.png")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", choices=sorted(SWEEPS))
    ap.add_argument("--t-end", type=float, default=12.0)
    ap.add_argument("--only", type=float, nargs="*")
    ap.add_argument("--set", type=_setting, nargs="*", default=[], metavar="NAME=VALUE",
                    help="fixed SwimSetup fields for every run, e.g. alpha0=0.15 box=...")
    ap.add_argument("--body", choices=sorted(BODIES), default="h005",
                    help="the fields no sweep or --set gives: h005 (the earlier default, "
                         "every record without 'body') or default (SwimSetup()'s)")
    ap.add_argument("--snapshot-every", type=float, default=0.1,
                    help="time between stored midline/vorticity snapshots (midline fit)")
    ap.add_argument("--figures", action="store_true", help="draw the report's figures and stop")
    ap.add_argument("--calibration", action="store_true",
                    help="print the thickness calibration table, draw its figure and stop")
    ap.add_argument("--top-speed", action="store_true",
                    help="print U against alpha for each thickness (the seed's targets), "
                         "draw its figure and stop")
    ap.add_argument("--claims", action="store_true",
                    help="print the seed's claims on the default swimmer (the --body default "
                         "runs), draw docs/img/default_alpha.png and stop")
    ap.add_argument("--refit", action="store_true",
                    help="recompute the gait fit and turning figures of the finished runs")
    args = ap.parse_args()
    out = os.path.join(HERE, "results", "free_swimming.json")
    recs = json.load(open(out)) if os.path.exists(out) else []
    if args.figures:
        figures(recs, args.t_end)
        return
    if args.calibration:
        calibration(recs)
        return
    if args.top_speed:
        top_speed(recs)
        return
    if args.claims:
        claims(recs)
        return
    if args.refit:
        for r in recs:
            if os.path.exists(os.path.join(HERE, r["h5"])):
                r.update(_shape_and_path(os.path.join(HERE, r["h5"]), r["t_end"]))
        json.dump(recs, open(out, "w"), indent=1)
        return
    os.makedirs(os.path.join(HERE, "results", "swim"), exist_ok=True)
    fixed = dict(args.set)
    for value in args.only or SWEEPS[args.sweep][1]:
        kw = _fields(args.sweep, value, fixed, args.body)
        update = fixed.get("solid_update", SwimSetup.solid_update)
        body = {} if args.body == "h005" else {"body": args.body}
        key = json.loads(json.dumps({"sweep": args.sweep, "value": value, "t_end": args.t_end,
                                     "solid_update": update, **fixed, **body}))
        if any(all(r.get(k) == v for k, v in key.items()) and r.get("body") == body.get("body")
               for r in recs):
            continue
        tag = "".join(f"_{k}" + (v if isinstance(v, str) else
                                 "x".join(f"{x:g}" for x in np.atleast_1d(v)))
                      for k, v in sorted({**fixed, **body}.items()))
        h5 = os.path.join(HERE, "results", "swim", f"{args.sweep}_{value:+.3f}{tag}_{update}.h5")
        t0 = time.time()
        summary = run_swim(SwimSetup(t_end=args.t_end, out=h5, snapshot_every=args.snapshot_every,
                                     **kw), progress=False)
        rec = {**kw, **summary, **key, "t_sim": summary["t_end"], "wall_s": time.time() - t0, "h5": os.path.relpath(h5, HERE),
               **_shape_and_path(h5, args.t_end)}
        recs = json.load(open(out)) if os.path.exists(out) else []   # another sweep may have written
        recs.append(rec)
        json.dump(recs, open(out, "w"), indent=1)
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
