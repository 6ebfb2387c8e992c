"""The seed's free-swimming and turning sweeps (Figs. 3c and 4), resumable.

    python benchmarks/free_swimming.py alpha      # alpha in {0.03, ..., 0.35}, beta = 0
    python benchmarks/free_swimming.py beta       # alpha0 = 0.2, beta in {-0.1, ..., 0.1}
    python benchmarks/free_swimming.py alpha --t-end 12 --only 0.15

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

from fishjax.swim import SwimSetup, run_swim  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SWEEPS = {"alpha": [0.03, 0.05, 0.08, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35],
          "beta": [-0.1, -0.05, -0.025, 0.0, 0.025, 0.05, 0.1]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sweep", choices=sorted(SWEEPS))
    ap.add_argument("--t-end", type=float, default=12.0)
    ap.add_argument("--only", type=float, nargs="*")
    args = ap.parse_args()
    out = os.path.join(HERE, "results", "free_swimming.json")
    recs = json.load(open(out)) if os.path.exists(out) else []
    os.makedirs(os.path.join(HERE, "results", "swim"), exist_ok=True)
    for value in args.only or SWEEPS[args.sweep]:
        kw = {"alpha0": value} if args.sweep == "alpha" else {"alpha0": 0.2, "beta": value}
        key = {"sweep": args.sweep, "value": value, "t_end": args.t_end}
        if any(all(r.get(k) == v for k, v in key.items()) for r in recs):
            continue
        h5 = os.path.join(HERE, "results", "swim", f"{args.sweep}_{value:+.3f}.h5")
        t0 = time.time()
        summary = run_swim(SwimSetup(t_end=args.t_end, out=h5, **kw), progress=False)
        rec = {**key, **kw, **summary, "wall_s": time.time() - t0, "h5": os.path.relpath(h5, HERE)}
        recs.append(rec)
        json.dump(recs, open(out, "w"), indent=1)
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
