"""The seed's free-swimming and turning sweeps (Figs. 3c and 4), resumable.

    python benchmarks/free_swimming.py alpha      # alpha in {0.03, ..., 0.35}, beta = 0
    python benchmarks/free_swimming.py beta       # alpha0 = 0.2, beta in {-0.1, ..., 0.1}
    python benchmarks/free_swimming.py alpha --t-end 12 --only 0.15
    python benchmarks/free_swimming.py G --set alpha0=0.15   # tail flexibility: G in {125, ..., 1000}
    python benchmarks/free_swimming.py thickness              # h in {0.03, 0.04, 0.05, 0.06}, alpha = 3 h
    python benchmarks/free_swimming.py bias                   # alpha0 = 0, beta = 0.1, 0.2 (S7)
    python benchmarks/free_swimming.py alpha --refit          # redo gait / turning from the files

Each run is a `fishjax swim` scene (Re = 500, G = 1e3, K0 = 1e4, T = 2, delta = 0.4,
h = 0.05, h_E = 1/64, explicit solid update at the preflight dt) whose HDF5 file goes to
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

from fishjax.gait import run_gait, turning  # noqa: E402
from fishjax.swim import SwimSetup, run_swim, wake_metrics  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
# sweep name -> (SwimSetup field, values, fixed fields of that sweep)
SWEEPS = {"alpha": ("alpha0", [0.03, 0.05, 0.08, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35], {}),
          "beta": ("beta", [-0.1, -0.05, -0.025, 0.0, 0.025, 0.05, 0.1], {"alpha0": 0.2}),
          "bias": ("beta", [0.1, 0.2], {"alpha0": 0.0}),          # S7: bias alone
          "G": ("G", [125.0, 250.0, 500.0, 1000.0], {"alpha0": 0.15}),
          "thickness": ("thickness", [0.03, 0.04, 0.05, 0.06], {})}


def _setting(text):
    """``name=value`` -> (name, float value)."""
    name, _, value = text.partition("=")
    return name, float(value)


def _fields(sweep, value, fixed):
    """SwimSetup fields of one run; the thickness sweep keeps alpha / h (the active
    curvature, 0.83 alpha / h) and h / h_E (3.2 cells across) of the seed's point."""
    name, _, base = SWEEPS[sweep]
    kw = {**base, name: value, **fixed}
    if sweep == "thickness":
        kw.setdefault("alpha0", 3.0 * value)
        kw.setdefault("cells_per_length", int(round(64 * 0.05 / value / 2)) * 2)
    return kw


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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", choices=sorted(SWEEPS))
    ap.add_argument("--t-end", type=float, default=12.0)
    ap.add_argument("--only", type=float, nargs="*")
    ap.add_argument("--set", type=_setting, nargs="*", default=[], metavar="NAME=VALUE",
                    help="fixed SwimSetup fields for every run, e.g. alpha0=0.15 box=...")
    ap.add_argument("--snapshot-every", type=float, default=0.1,
                    help="time between stored midline/vorticity snapshots (midline fit)")
    ap.add_argument("--refit", action="store_true",
                    help="recompute the gait fit and turning figures of the finished runs")
    args = ap.parse_args()
    out = os.path.join(HERE, "results", "free_swimming.json")
    recs = json.load(open(out)) if os.path.exists(out) else []
    if args.refit:
        for r in recs:
            if os.path.exists(os.path.join(HERE, r["h5"])):
                r.update(_shape_and_path(os.path.join(HERE, r["h5"]), r["t_end"]))
        json.dump(recs, open(out, "w"), indent=1)
        return
    os.makedirs(os.path.join(HERE, "results", "swim"), exist_ok=True)
    fixed = dict(args.set)
    for value in args.only or SWEEPS[args.sweep][1]:
        kw = _fields(args.sweep, value, fixed)
        key = {"sweep": args.sweep, "value": value, "t_end": args.t_end, **fixed}
        if any(all(r.get(k) == v for k, v in key.items()) for r in recs):
            continue
        tag = "".join(f"_{k}{v:g}" for k, v in sorted(fixed.items()))
        h5 = os.path.join(HERE, "results", "swim", f"{args.sweep}_{value:+.3f}{tag}.h5")
        t0 = time.time()
        summary = run_swim(SwimSetup(t_end=args.t_end, out=h5, snapshot_every=args.snapshot_every,
                                     **kw), progress=False)
        rec = {**key, **kw, **summary, "wall_s": time.time() - t0, "h5": os.path.relpath(h5, HERE),
               **_shape_and_path(h5, args.t_end)}
        recs.append(rec)
        json.dump(recs, open(out, "w"), indent=1)
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
