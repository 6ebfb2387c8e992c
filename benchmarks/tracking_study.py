"""The seed's optimisation study (section 4.2, Figs. 6-9; issue 5 section 6), at a stated
reduced scale, resumable.

    python benchmarks/tracking_study.py                       # the reduced CPU study, all scenes
    python benchmarks/tracking_study.py --preset paper        # the seed's scale (a GPU)
    python benchmarks/tracking_study.py --only straight-v0.1 re250
    python benchmarks/tracking_study.py --table               # only redo the report

Scenes: straight and sinusoidal targets at the seed's v = 0.1, 0.2, 0.3 (Re = 500) and
Re = 250, 1000 at v = 0.2 (straight), each with the target's speed (and the sinusoid's
amplitude) scaled by ``SPEED_SCALE`` = 1/5 to fishjax's slower swimmer, and one straight
scene at the seed's unscaled v = 0.2 (``seed-speed``). Each is one `fishjax optimize` run (U-NSGA-III over the six PID
gains, the population evaluated by one batched rollout) whose HDF5 log goes to
``benchmarks/results/tracking/``; a scene whose log is complete is skipped, one that was
interrupted resumes from its last complete generation. The report (``docs/tracking_study.md``
table, ``benchmarks/results/tracking_study.json``) checks the seed's claims S10-S13 of
design/validation.md section 6 on each scene's non-dominated set, with the scale stated.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from fishjax.optimize import make_population_evaluator, optimize, tracking_setup
from fishjax.report import make_report, summarize

HERE = os.path.dirname(os.path.abspath(__file__))
#: The seed's target speeds scaled by 1/5 (and the sinusoid's amplitude with them):
#: fishjax's h = 0.05 swimmer peaks at U of about 0.05 (alpha_max = 0.25,
#: docs/free_swimming.md), a fifth of what the seed's targets need, so at the seed's
#: speeds every controller saturates at alpha_max and the front collapses (the
#: ``seed-speed`` scene shows it); scaled, the three speeds are 0.4, 0.8 and 1.2 times
#: the top speed: one the swimmer catches, one it barely can, one out of its reach.
SPEED_SCALE = 0.2
SCENES = {f"{path}-v{v}": {"target": path, "target_speed": round(SPEED_SCALE * v, 6),
                           "target_amplitude": SPEED_SCALE * 2.0}
          for path in ("straight", "sinusoidal") for v in (0.1, 0.2, 0.3)}
SCENES.update({f"re{re:.0f}": {**SCENES["straight-v0.2"], "re": re} for re in (250.0, 1000.0)})
SCENES["seed-speed"] = {"target_speed": 0.2}     # straight, v = 0.2 unscaled


def run_scene(name: str, preset: str, overrides: dict) -> str:
    cfg = tracking_setup(preset, **{**SCENES[name], **overrides})
    out = os.path.join(HERE, "results", "tracking", f"{preset}_{name}.h5")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    evaluate = make_population_evaluator(cfg)
    t0 = time.time()
    optimize(evaluate, out, pop_size=cfg["pop_size"], n_gen=cfg["n_gen"], seed=cfg["seed"],
             config={**cfg, "dt": evaluate.dt}, progress=False)
    evaluate.close()
    print(f"{name}: {time.time() - t0:.0f} s on {evaluate.processes} processes", flush=True)
    return out


def claims(summaries: dict) -> dict:
    """S10-S13 on the scenes' non-dominated sets (design/validation.md section 6)."""
    out = {}
    rho = {k: s["pearson"] for k, s in summaries.items()}
    out["S10 rho(e, E) < -0.9 in every dataset"] = {
        k: (r["error_energy"], bool(r["error_energy"] < -0.9)) for k, r in rho.items()}
    out["S11 rho(e, C_ot) ~ -rho(C_ot, E): signs opposite, magnitudes within 0.2"] = {
        k: ((r["error_cot"], r["cot_energy"]),
            bool(np.sign(r["error_cot"]) == -np.sign(r["cot_energy"])
                 and abs(abs(r["error_cot"]) - abs(r["cot_energy"])) <= 0.2))
        for k, r in rho.items()}
    med = lambda k, j: float(np.median(summaries[k]["F"][:, j])) if k in summaries else float("nan")
    re_keys = [k for k in ("re250", "straight-v0.2", "re1000") if k in summaries]
    if len(re_keys) == 3:
        cot, energy = [med(k, 1) for k in re_keys], [med(k, 2) for k in re_keys]
        out["S12 C_ot and E decrease with Re (medians of the fronts, Re 250/500/1000)"] = {
            "C_ot": (cot, bool(np.all(np.diff(cot) < 0))),
            "E": (energy, bool(np.all(np.diff(energy) < 0)))}
    s13 = {}
    for k, s in summaries.items():
        F, X, triv = s["F"], s["X"], s["trivial_mask"]
        if len(F) >= 3 and np.std(F[:, 0]) > 0 and np.std(X[:, 0]) > 0:
            r = float(np.corrcoef(F[:, 0], X[:, 0])[0, 1])
            s13[k] = ({"rho(e, k_p,position)": r, "trivial": int(triv.sum())}, bool(r < 0))
    out["S13 k_p,position largest near minimum error (rho(e, k_p) < 0)"] = s13
    return out


def table(preset: str):
    files = sorted(f for f in os.listdir(os.path.join(HERE, "results", "tracking"))
                   if f.startswith(preset + "_") and f.endswith(".h5"))
    summaries = {}
    for f in files:
        name = f[len(preset) + 1:-3]
        path = os.path.join(HERE, "results", "tracking", f)
        summaries[name] = summarize(path)
        make_report(path, out_dir=os.path.join(HERE, "results", "tracking", f"{preset}_{name}_report"))
    checks = claims(summaries)
    cfg = next(iter(summaries.values()))["config"] if summaries else {}
    scale = {k: cfg.get(k) for k in ("pop_size", "n_gen", "t_end", "t_forward", "t_heading", "box",
                                     "cells_per_length", "alpha_max", "delta")}
    rows = ["| scene | evaluated | infeasible | non-dominated | trivial | rho(e,C_ot) | rho(e,E) | "
            "rho(C_ot,E) | min e | min C_ot | min E |", "|---" * 11 + "|"]
    for k, s in summaries.items():
        p, F = s["pearson"], s["F"]
        rows.append(f"| {k} | {s['evaluated']} | {s['infeasible']} | {s['non_dominated']} | "
                    f"{s['trivial']} | {p['error_cot']:.2f} | {p['error_energy']:.2f} | "
                    f"{p['cot_energy']:.2f} | {F[:, 0].min():.3g} | {F[:, 1].min():.3g} | "
                    f"{F[:, 2].min():.3g} |")
    json.dump({"preset": preset, "scale": scale, "claims": checks,
               "scenes": {k: {kk: vv for kk, vv in s.items() if kk not in ("X", "F", "trivial_mask", "config")}
                          for k, s in summaries.items()}},
              open(os.path.join(HERE, "results", "tracking_study.json"), "w"), indent=1, default=float)
    print(f"scale: {scale}\n" + "\n".join(rows))
    for claim, res in checks.items():
        print(f"\n{claim}:\n  " + json.dumps(res, default=float))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="study")
    ap.add_argument("--only", nargs="*", choices=sorted(SCENES))
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="optimisation settings for every scene, e.g. pop_size=8 n_gen=3")
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        k, _, v = item.partition("=")
        overrides[k] = json.loads(v)
    if not args.table:
        for name in args.only or SCENES:
            run_scene(name, args.preset, overrides)
    table(args.preset)


if __name__ == "__main__":
    main()
