"""The seed's optimisation study (section 4.2, Figs. 6-9; issue 5 section 6), at a stated
reduced scale, resumable.

    python benchmarks/tracking_study.py                       # the reduced CPU study, all scenes
    python benchmarks/tracking_study.py --preset paper        # the seed's scale (a GPU)
    python benchmarks/tracking_study.py --only straight-v0.1 re250
    python benchmarks/tracking_study.py --table               # only redo the report
    python benchmarks/tracking_study.py --regrid calibrated-v0.1  # its front at the converged setting
    python benchmarks/tracking_study.py --replay calibrated-v0.1 0  # generation 0 again, as it ran
    python benchmarks/tracking_study.py --replay calibrated-v0.1 0 --alone 7 --around 31.46
    python benchmarks/tracking_study.py --replay converged-v0.1 0 --alone 7 --around 27.72 \
        --set 'dtype="float64"' t_end=30     # a float32 failure again in float64
    python benchmarks/tracking_study.py --replay calibrated-v0.1-lag 1 --alone 3 --set dt=4e-4
                                 # one genome at another dt: e and its terms e1, e2
    python benchmarks/tracking_study.py --replay calibrated-v0.1-lag 2 --set dt=4e-4
                                 # a generation at another dt: its ranking against the log's
    python benchmarks/tracking_study.py --cost converged-v0.1   # a genome's cost, float32 and 64
    python benchmarks/tracking_study.py --locate converged-v0.1 0 3 --substeps 2 4 \
        --set t_end=34           # where genome 3 fails; its failing interval at dt / 2, dt / 4
    python benchmarks/tracking_study.py --motion converged-v0.1 0 3 30.5 --set t_end=34
                                 # its body's motion from t = 30.5, and the figure
    python benchmarks/tracking_study.py --pair calibrated-v0.1 calibrated-v0.1-lag 0
                                 # the same genomes with and without the muscles' lag

Scenes: straight and sinusoidal targets at the seed's v = 0.1, 0.2, 0.3 (Re = 500) and
Re = 250, 1000 at v = 0.2 (straight), each with the target's speed (and the sinusoid's
amplitude and start distance) scaled by ``SPEED_SCALE`` = 1/5 to the h = 0.05 swimmer at
h_E = 1/64 (``fishjax.scene.H005``, fishjax's default body until the calibrated one
replaced it), one straight scene at the seed's unscaled v = 0.2 (``seed-speed``), and the
calibrated h = 0.025 body on the unscaled v = 0.1 (``calibrated-v0.1``: h_E = 1/128,
t = 40, about 45 minutes a generation of 8 on one core), and the same at the presets'
converged setting as it was before the jump correction (``converged-v0.1``: bilinear at
1/192, the kernel's constraint, about 1.5 hours a generation on two idle cores; at t = 80,
``converged-v0.1-t80``), the same at t = 80 on today's ``study`` preset, jump-corrected
(``jump-v0.1-t80``), and calibrated-v0.1 with the muscles' activation lag
(``calibrated-v0.1-lag``: tau = 0.1, its first generation the same genomes). Each is one
`fishjax optimize` run (U-NSGA-III over the six PID gains, the population evaluated by
one batched rollout) whose HDF5 log goes to
``benchmarks/results/tracking/``; a scene whose log is complete is skipped, one that was
interrupted resumes where it stopped (the log keeps each finished batch). The report (``docs/tracking_study.md``
table, ``benchmarks/results/tracking_study.json``) checks the seed's claims S10-S13 of
docs/validation.md (the seed's claims) on each scene's non-dominated set, with the scale stated.
"""

from __future__ import annotations

import argparse
import json
import os
import time
import tomllib

import numpy as np

from fishjax.evaluation import make_population_evaluator
from fishjax.optimize import optimize, progress
from fishjax.params import use_dtype
from fishjax.tracking import (BEFORE_SETTING, H005_RUN, resume_setup, run_setup, stored_dtype,
                             tracking_setup)
from fishjax.report import make_report, summarize
from fishjax.verification import agreement, pick_members

HERE = os.path.dirname(os.path.abspath(__file__))
#: The target's path scaled by 1/5 (speed, the sinusoid's amplitude, the start distance):
#: fishjax's h = 0.05 swimmer peaks at U of about 0.05 (alpha_max = 0.25,
#: docs/free_swimming.md), a fifth of what the seed's targets need, so at the seed's
#: speeds every controller saturates at alpha_max and the front collapses (the
#: ``seed-speed`` scene shows it); scaled, the three speeds are 0.4, 0.8 and 1.2 times
#: the top speed (one the swimmer catches, one it barely can, one out of its reach), and
#: the 0.2 L start gap is one the swimmer can close within the run.
SPEED_SCALE = 0.2
SCENES = {f"{path}-v{v}": {**H005_RUN, "target": path,
                           "target_speed": round(SPEED_SCALE * v, 6),
                           "target_amplitude": SPEED_SCALE * 2.0,
                           "target_offset": [SPEED_SCALE * 1.0, 0.0]}
          for path in ("straight", "sinusoidal") for v in (0.1, 0.2, 0.3)}
SCENES.update({f"re{re:.0f}": {**SCENES["straight-v0.2"], "re": re} for re in (250.0, 1000.0)})
SCENES["seed-speed"] = {**H005_RUN, "target_speed": 0.2}     # straight, v = 0.2 unscaled
#: The calibrated body (h = 0.025, docs/free_swimming.md) on the seed's v = 0.1 straight
#: target, unscaled: its production grid, alpha_max = 0.2 (its speed peaks there), t = 40.
with open(os.path.join(HERE, "configs", "seed_calibrated_tracking.toml"), "rb") as _f:
    SCENES["calibrated-v0.1"] = tomllib.load(_f)
#: The same scene at the ``study`` preset's body and grid as it was before the jump
#: correction (bilinear, stride 2 x 2, h_E = 1/192, default dt, the kernel's constraint:
#: U 9% low), t = 40: about 2 hours a generation of 8 on two otherwise idle cores
#: (docs/tracking_study.md), so each genome is its own batch: the log keeps every finished
#: batch, and a stop loses at most the genomes in flight.
SCENES["converged-v0.1"] = {"t_end": 40.0, "batch": 1, "jump_correction": False}
#: The same at the seed's t = 80, population 16 over 9 generations (144 rollouts): sized
#: as six hours of two cores by the step of 2026-12-24 (25 genome-rollouts of t = 80 an
#: hour at h_E = 1/192, benchmarks/README.md); its generations took 1.0-1.6 hours
#: (docs/tracking_study.md), so it is twice that. Stopped after three generations.
SCENES["converged-v0.1-t80"] = {"t_end": 80.0, "pop_size": 16, "n_gen": 9, "batch": 1,
                                "jump_correction": False}
#: The study at the seed's t = 80 on today's ``study`` preset (the jump-corrected
#: constraint: U -3%, E +3% against the grid-converged values), population 16 over 5
#: generations (80 rollouts), sized as six hours of two cores by converged-v0.1-t80's
#: measured 13 rollouts an hour; its generation 0 is converged-v0.1-t80's (same seed),
#: so the two pair genome by genome with and without the correction.
SCENES["jump-v0.1-t80"] = {"t_end": 80.0, "pop_size": 16, "n_gen": 5, "batch": 1}
#: calibrated-v0.1 with the muscles' activation lag (tau = 0.1 = T / 20, [R]): the same
#: first generation (same seed), so its genomes pair with calibrated-v0.1's, with and
#: without the lag; two batches of 4, so that a stop keeps a finished half.
SCENES["calibrated-v0.1-lag"] = {**SCENES["calibrated-v0.1"], "activation_time": 0.1, "batch": 4}


def run_scene(name: str, preset: str, overrides: dict) -> str:
    """Run (or resume) one scene's optimisation; a scene whose log holds its n_gen
    generations is skipped as it is (files older than a setting cannot be resumed)."""
    import h5py

    use_dtype(overrides.get("dtype", SCENES[name].get("dtype")))
    out = os.path.join(HERE, "results", "tracking", f"{preset}_{name}.h5")
    cfg = resume_setup(out, tracking_setup(preset, **{**SCENES[name], **overrides}))
    if os.path.exists(out):
        with h5py.File(out, "r") as f:
            if int(f.attrs["complete"]) >= cfg["n_gen"]:
                print(f"{name}: complete ({out})", flush=True)
                return out
    os.makedirs(os.path.dirname(out), exist_ok=True)
    evaluate = make_population_evaluator(cfg)
    t0 = time.time()
    optimize(evaluate, out, pop_size=cfg["pop_size"], n_gen=cfg["n_gen"], seed=cfg["seed"],
             config={**cfg, "dt": evaluate.dt}, progress=False, before=BEFORE_SETTING)
    evaluate.close()
    print(f"{name}: {time.time() - t0:.0f} s on {evaluate.workers} workers", flush=True)
    return out


def _below(interval, bound: float):
    """Whether a 95% interval lies below `bound`: True (below), False (above), None (it
    straddles the bound: the run cannot tell at that confidence)."""
    lo, hi = interval
    if not (np.isfinite(lo) and np.isfinite(hi)):
        return None
    return True if hi < bound else False if lo > bound else None


def claims(summaries: dict) -> dict:
    """S10-S13 on the scenes' non-dominated sets (the seed's claims, docs/validation.md)."""
    out = {}
    rho = {k: s["pearson"] for k, s in summaries.items()}
    for label, which in (("S10 rho(e, E) < -0.9 in every dataset", "pearson"),
                         ("S10 on every evaluated genome: rho(e, E) < -0.9", "pearson_all")):
        out[label] = {k: (s[which]["error_energy"], bool(s[which]["error_energy"] < -0.9),
                          _below(s[which + "_ci"]["error_energy"], -0.9))
                      for k, s in summaries.items()}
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
    shift, flat = {}, {}
    for path in ("straight", "sinusoidal"):
        keys = [f"{path}-v{v}" for v in (0.1, 0.2, 0.3)]
        if all(k in summaries for k in keys):
            e, energy, cot = ([med(k, j) for k in keys] for j in (0, 2, 1))
            shift[path] = ({"e": e, "E": energy},
                           bool(np.all(np.diff(e) > 0) and np.all(np.diff(energy) > 0)))
            flat[path] = (cot, bool(np.max(np.abs(np.asarray(cot) / np.mean(cot) - 1)) <= 0.25))
    if shift:
        out["S12 the E(e) front shifts up and right with v (medians of e and E rise)"] = shift
        out["S12 C_ot nearly independent of v (medians within 25% of their mean)"] = flat
    s13 = {}
    for k, s in summaries.items():
        F, X, triv = s["F"], s["X"], s["trivial_mask"]
        if len(F) >= 3 and np.std(F[:, 0]) > 0 and np.std(X[:, 0]) > 0:
            r = float(np.corrcoef(F[:, 0], X[:, 0])[0, 1])
            s13[k] = ({"rho(e, k_p,position)": r, "trivial": int(triv.sum())}, bool(r < 0))
    out["S13 k_p,position largest near minimum error (rho(e, k_p) < 0)"] = s13
    return out


#: Scenes whose two controllers of [S] Fig. 5 are re-simulated for the report.
FIG5 = ("straight-v0.2", "sinusoidal-v0.2")


def _fmt(x) -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else f"{x:.3g}"


def table(preset: str):
    """Summaries, figures, claims; ``benchmarks/results/tracking_study.json`` and the
    generated section of ``docs/tracking_study.md``."""
    import h5py
    import sys

    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    folder = os.path.join(HERE, "results", "tracking")
    names = []
    for name in SCENES:
        path = os.path.join(folder, f"{preset}_{name}.h5")
        if not os.path.exists(path):
            continue
        with h5py.File(path, "r") as f:
            complete = int(f.attrs["complete"])
        if complete:
            names.append(name)
        else:
            print(f"{name}: {progress(path)}; not in the report until a generation is complete")
    summaries, wall = {}, {}
    for name in names:
        path = os.path.join(folder, f"{preset}_{name}.h5")
        summaries[name] = summarize(path)
        summaries[name]["config"] = run_setup(path)     # a setting an older file lacks: its value then
        with h5py.File(path, "r") as f:
            wall[name] = float(np.sum(f["seconds"][: int(f.attrs["complete"])]))
        make_report(path, out_dir=os.path.join(folder, f"{preset}_{name}_report"),
                    trajectories=name in FIG5)
    checks = claims(summaries)
    cfg = summaries[names[0]]["config"] if names else {}
    scale = {k: cfg.get(k) for k in ("pop_size", "n_gen", "t_end", "t_forward", "t_heading", "box",
                                     "cells_per_length", "alpha_max", "delta", "dt")}
    rows = ["| scene | target | v | Re | body h, h_E, t, alpha_max | evaluated | infeasible "
            "| non-dominated | trivial | rho(e,C_ot) | rho(e,E) [95%] | rho(C_ot,E) | "
            "same, all evaluated | e range | median C_ot | E range | wall s |",
            "|---" * 17 + "|"]
    for k, s in summaries.items():
        p, pa, F, c = s["pearson"], s["pearson_all"], s["F"], s["config"]
        ci = s["pearson_ci"]["error_energy"]
        rows.append(f"| {k} | {c['target']} | {c['target_speed']:g} | {c['re']:g} | "
                    f"{c['thickness']:g}, 1/{c['cells_per_length']}, {c['t_end']:g}, "
                    f"{c['alpha_max']:g} | "
                    f"{s['evaluated']} | {s['infeasible']} | {s['non_dominated']} | "
                    f"{s['trivial']} | {_fmt(p['error_cot'])} | {_fmt(p['error_energy'])} "
                    f"[{_fmt(ci[0])}, {_fmt(ci[1])}] | "
                    f"{_fmt(p['cot_energy'])} | {_fmt(pa['error_cot'])}, "
                    f"{_fmt(pa['error_energy'])}, {_fmt(pa['cot_energy'])} | "
                    f"{F[:, 0].min():.3g}-{F[:, 0].max():.3g} | {np.median(F[:, 1]):.3g} | "
                    f"{F[:, 2].min():.3g}-{F[:, 2].max():.3g} | {wall[k]:.0f} |")
    verdicts = ["| claim | scene | value | holds |", "|---|---|---|---|"]
    confident = {True: "yes", False: "no", None: "undecided"}
    for claim, res in checks.items():
        for scene, (value, ok, *at95) in res.items():
            verdicts.append(f"| {claim} | {scene} | {json.dumps(value, default=_fmt)} | "
                            f"{'yes' if ok else '**no**'}"
                            + (f" (at 95%: {confident[at95[0]]})" if at95 else "") + " |")
    json.dump({"preset": preset, "scale": scale, "speed_scale": SPEED_SCALE, "claims": checks,
               "wall_s": wall,
               "scenes": {k: {kk: vv for kk, vv in s.items() if kk not in ("X", "F", "trivial_mask", "config")}
                          for k, s in summaries.items()}},
              open(os.path.join(HERE, "results", "tracking_study.json"), "w"), indent=1, default=float)
    body = "\n".join([
        f"Preset `{preset}`: " + ", ".join(f"{k} = {v}" for k, v in scale.items()) +
        f"; the target's speed, the sinusoid's amplitude (2 -> {2 * SPEED_SCALE:g}) and its "
        f"start distance (1 -> {SPEED_SCALE:g}) scaled by {SPEED_SCALE:g} except in "
        "`seed-speed` and `calibrated-v0.1`; the scenes' own body, grid, t and alpha_max "
        "in their row. Correlations over each scene's non-trivial "
        "non-dominated set of all logged generations, with Fisher's 95% interval "
        "(`fishjax.report.correlation_interval`); \"at 95%\" says whether that interval "
        "lies on the claim's side of its bound (yes), on the other (no) or across it "
        "(undecided). Generated by "
        "`python benchmarks/tracking_study.py --table`.", "", *rows, "", *verdicts])
    write_readme_section("tracking", body, os.path.join(HERE, "..", "docs", "tracking_study.md"))
    print(body)


#: The discretisation `--regrid` re-evaluates a front at: the presets' converged setting
#: (bilinear, stride 2 x 2, jump-corrected, h_E = 1/192, default dt; free swimming U -3%,
#: E +3%). The record of results/tracking_regrid.json ran before the correction (its
#: `setting` names no jump_correction, so it took the scene file's, the kernel's
#: constraint): without the correction the same setting is 9% slow in U.
REGRID = {"kernel": "bilinear", "coupling_stride": [2, 2], "jump_correction": True,
          "cells_per_length": 192, "dt": None}


def _append(name: str, rec: dict) -> dict:
    """Append `rec` to the JSON list ``results/<name>`` (made if missing), print it and
    return it."""
    out = os.path.join(HERE, "results", name)
    recs = json.load(open(out)) if os.path.exists(out) else []
    json.dump(recs + [rec], open(out, "w"), indent=1)
    print(json.dumps(rec), flush=True)
    return rec


def regrid(name: str, preset: str, count: int, overrides: dict | None = None) -> dict:
    """Re-evaluate `count` members of a scene's non-dominated set (the lowest e, C_ot and
    E first, then by e) at :data:`REGRID` with `overrides` (``dt``, say: the tracking
    error's dt error, docs/method.md 3.4), one batch in this process: how far the study's
    objectives sit from those of the converged setting. Appends to
    ``results/tracking_regrid.json``."""
    from fishjax.evaluation import local_evaluator
    from fishjax.optimize import load_run, non_dominated

    path = os.path.join(HERE, "results", "tracking", f"{preset}_{name}.h5")
    _, X, F, flags = load_run(path)
    X, F = X[flags == 0], F[flags == 0]
    nd = np.where(non_dominated(F))[0]
    picks = nd[pick_members(F[nd], count)]
    setting = {**REGRID, **(overrides or {})}
    cfg = run_setup(path, **setting, batch=len(picks))
    evaluate = local_evaluator(cfg)
    t0 = time.time()
    F_new, flags_new, when = evaluate.run_batch(X[picks])
    rec = {"scene": name, "file": os.path.relpath(path, HERE), "setting": setting,
           "dt": evaluate.dt, "wall_s": time.time() - t0, "genomes": X[picks].tolist(),
           "F_study": F[picks].tolist(), "F_regrid": F_new.tolist(),
           "flags": flags_new.tolist(),
           "failed_at": [None if np.isnan(w) else float(w) for w in when],
           "change": (F_new / F[picks] - 1).tolist()}
    return _append("tracking_regrid.json", rec)


def _generation(path: str, generation: int) -> dict:
    """One generation of a run file, complete or in progress (its ``partial`` group):
    ``X`` (pop, 6) and the logged ``F`` (pop, 3), ``flags`` (pop,), ``failed_at`` (pop,;
    NaN where healthy or not recorded) and ``finished`` (pop,) bool (every genome of a
    complete generation; F NaN where not finished)."""
    import h5py

    with h5py.File(path, "r") as f:
        n = int(f.attrs["complete"])
        if generation < n:
            out = {k: f[k][generation] for k in ("X", "F", "flags")}
            out["failed_at"] = (f["failed_at"][generation] if "failed_at" in f
                                else np.full(len(out["flags"]), np.nan))
            out["finished"] = np.ones(len(out["flags"]), bool)
            return out
        node = f.get("partial")
        if node is None or int(node.attrs["generation"]) != generation:
            raise SystemExit(f"{path}: generation {generation} is neither complete ({n} are) "
                             f"nor the one in progress")
        return {k: node[k][...] for k in ("X", "F", "flags", "failed_at", "finished")}


def replay(name: str, preset: str, generation: int, alone: int | None = None,
           around: float = 0.0, overrides: dict | None = None) -> dict:
    """Re-evaluate one logged generation of a scene as it ran (its stored settings, its
    batches) in this process: whether its objectives and flags come back bit for bit, and
    when each flagged genome fails (the log may predate ``failed_at``). The generation in
    progress counts: its genomes are in the file's ``partial`` group, and only its kept
    genomes have logged objectives. With `alone`, only that genome, unbatched, with what
    the health check watches at every control interval
    (``make_tracking_rollout(health=True)``): its extremes over the run and within 1.5 of
    time `around`, and its tracking error split into its position and heading terms
    (``tracking_split``: the means of ``|e1|`` and ``|e2|``, which sum to e); a whole
    generation gets its :func:`~fishjax.verification.agreement` with the logged
    objectives. `overrides`: settings changed for the replay (``dtype="float64"`` asks
    whether a float32 failure is the arithmetic's; ``t_end`` shortens the run, whose
    trajectory up to then is the same; ``dt``). Appends to ``results/tracking_replay.json``."""
    import jax.numpy as jnp

    from fishjax.evaluation import batches, local_evaluator
    from fishjax.population import make_tracking_rollout
    from fishjax.runner import jit_rollout
    from fishjax.tracking import tracking_scene

    path = os.path.join(HERE, "results", "tracking", f"{preset}_{name}.h5")
    overrides = overrides or {}
    use_dtype(overrides.get("dtype") or stored_dtype(path))
    cfg = run_setup(path, **overrides)
    logged = _generation(path, generation)
    X, F0, flags0 = logged["X"], logged["F"], logged["flags"]
    rec = {"scene": name, "file": os.path.relpath(path, HERE), "generation": generation,
           "overrides": overrides, "flags_logged": flags0.tolist()}
    t0 = time.time()
    if alone is None:
        evaluate = local_evaluator(cfg)
        F, flags, when = (np.concatenate(a)
                          for a in zip(*map(evaluate.run_batch, batches(X, cfg["batch"]))))
        rec.update(batch=cfg["batch"], dt=evaluate.dt, flags=flags.tolist(),
                   failed_at=[None if np.isnan(w) else float(w) for w in when],
                   same_bits=bool(np.array_equal(F, F0)), F=F.tolist(),
                   against_logged=agreement(F0, flags0, F, flags))
    else:
        scene, dt = tracking_scene(cfg)
        dtype = jnp.dtype(cfg["dtype"])
        args = [jnp.asarray(v, dtype) for v in (X[alone], cfg["re"], dt, cfg["G"], cfg["K0"])]
        F, seen, status = jit_rollout(make_tracking_rollout(scene, health=True,
                                                             keep_state=True))(*args)
        t_end = scene.n_control * cfg["dt_c"]
        split = {"e1": float(seen["controller"].abs_e1) / t_end,
                 "e2": float(seen["controller"].abs_e2) / t_end}
        seen = {k: np.asarray(v, float) for k, v in seen.items()
                if k in ("j_min", "cfl", "solve_residual", "node_speed", "multiplier")}
        t = (np.arange(scene.n_control) + 1) * cfg["dt_c"]
        near = np.abs(t - around) <= 1.5
        rec.update(alone=alone, dt=dt, flags=[int(status.code)], F=np.asarray(F).tolist(),
                   tracking_split=split,
                   failed_at=float(status.step) * dt if int(status.code) else None,
                   run={k: [float(v.min()), float(v.max())] for k, v in seen.items()},
                   around=around,
                   near={k: [float(v[near].min()), float(v[near].max())] for k, v in seen.items()})
    rec["wall_s"] = time.time() - t0
    return _append("tracking_replay.json", rec)


def _logged(run: dict, k: int) -> dict:
    """Genome `k`'s log in a :func:`_generation`: ``F``, ``flags``, ``failed_at`` (None
    where not finished, or for a healthy genome's time)."""
    if not run["finished"][k]:
        return {"F": None, "flags": None, "failed_at": None}
    t = run["failed_at"][k]
    return {"F": run["F"][k].tolist(), "flags": int(run["flags"][k]),
            "failed_at": None if np.isnan(t) else float(t)}


def pair(first: str, second: str, preset: str, generation: int) -> dict:
    """The same generation of two scenes that share its genomes (a first generation of the
    same seed, population and bounds: e.g. ``calibrated-v0.1`` and ``calibrated-v0.1-lag``)
    side by side: each genome's objectives and flags in both, the settings that differ, and
    over the genomes healthy in both the median ratio of each objective (second / first)
    with how many genomes it lowers. Appends to ``results/tracking_pair.json``."""
    paths = [os.path.join(HERE, "results", "tracking", f"{preset}_{n}.h5")
             for n in (first, second)]
    a, b = (_generation(p, generation) for p in paths)
    if not np.array_equal(a["X"], b["X"]):
        raise SystemExit(f"{first} and {second} do not share generation {generation}'s genomes")
    cfg_a, cfg_b = (run_setup(p) for p in paths)
    both = a["finished"] & b["finished"] & (a["flags"] == 0) & (b["flags"] == 0)
    ratio = b["F"][both] / a["F"][both]
    rec = {"scenes": [first, second], "generation": generation,
           "files": [os.path.relpath(p, HERE) for p in paths],
           "settings": {k: [cfg_a.get(k), cfg_b.get(k)] for k in sorted(set(cfg_a) | set(cfg_b))
                        if cfg_a.get(k) != cfg_b.get(k)},
           "genomes": [{"genome": k, "X": a["X"][k].tolist(),
                        **{f"{tag}_{q}": v for tag, run in (("first", a), ("second", b))
                           for q, v in _logged(run, k).items()}}
                       for k in range(len(a["X"]))],
           "healthy_in_both": int(both.sum()),
           "failed": [int(np.sum(run["finished"] & (run["flags"] != 0))) for run in (a, b)],
           "median_ratio": dict(zip(("e", "C_ot", "E"), np.median(ratio, axis=0).tolist())),
           "lowered": dict(zip(("e", "C_ot", "E"), np.sum(ratio < 1, axis=0).tolist()))}
    print(f"| genome | {first}: e, C_ot, E | {second}: e, C_ot, E |\n|---|---|---|")
    for g in rec["genomes"]:
        cells = [("-" if g[f"{t}_F"] is None else
                  "failed" + ("" if g[f"{t}_failed_at"] is None
                              else f" at t = {g[f'{t}_failed_at']:.4g}") if g[f"{t}_flags"] else
                  ", ".join(f"{v:.3g}" for v in g[f"{t}_F"])) for t in ("first", "second")]
        print(f"| {g['genome']} | {cells[0]} | {cells[1]} |")
    return _append("tracking_pair.json", rec)


#: ``--locate``'s history: control intervals per recorded extreme (0.1 time units).
HISTORY_WINDOW = 10


def _replay_in_batch(name: str, preset: str, generation: int, genome: int,
                     overrides: dict | None, **rollout_options):
    """Replay one genome in its batch as the run made it (a batch of ``batch`` genomes as
    its ``vectorize`` ran them, vmapped in the study's files: a lone rollout rounds
    differently, and a float32 closed loop carries the difference to another trajectory;
    `overrides` as for :func:`replay`, ``t_end`` shortens it). `rollout_options` go to
    :func:`fishjax.population.make_tracking_rollout` (``health``, ``keep_state``,
    ``record``). Returns ``(cfg, scene, args, diag, status,
    rec)``: ``args`` the rollout's (re, dt, G, K0), ``diag`` and ``status`` the genome's,
    ``rec`` the replay's record so far."""
    import jax
    import jax.numpy as jnp

    from fishjax.evaluation import batches
    from fishjax.population import make_batch_rollout
    from fishjax.runner import jit_rollout
    from fishjax.tracking import tracking_scene

    path = os.path.join(HERE, "results", "tracking", f"{preset}_{name}.h5")
    overrides = overrides or {}
    use_dtype(overrides.get("dtype") or stored_dtype(path))
    cfg = run_setup(path, **overrides)
    X = _generation(path, generation)["X"]
    scene, dt = tracking_scene(cfg)
    dtype = jnp.dtype(cfg["dtype"])
    args = [jnp.asarray(v, dtype) for v in (cfg["re"], dt, cfg["G"], cfg["K0"])]
    batch, member = divmod(genome, cfg["batch"])
    run = make_batch_rollout(scene, cfg["vectorize"], **rollout_options)
    t0 = time.time()
    out = jit_rollout(run)(jnp.asarray(batches(X, cfg["batch"])[batch], dtype), *args)
    _, diag, status = jax.tree.map(lambda a: a[member], out)
    rec = {"scene": name, "file": os.path.relpath(path, HERE), "generation": generation,
           "genome": genome, "batch": cfg["batch"], "overrides": overrides, "dt": dt,
           "rollout_code": int(status.code), "rollout_failed_at": float(status.step) * dt,
           "replay_s": time.time() - t0}
    return cfg, scene, args, diag, status, rec


def _healthy_intervals(rec: dict, cfg: dict, scene) -> int:
    """How many control intervals of a replay (:func:`_replay_in_batch`'s `rec`) ended
    healthy: those before the failing one, or all of them."""
    if not rec["rollout_code"]:
        return scene.n_control
    return int(round(rec["rollout_failed_at"] / cfg["dt_c"]))


def locate(name: str, preset: str, generation: int, genome: int,
           overrides: dict | None = None, substeps: tuple[int, ...] = ()) -> dict:
    """Where a genome's rollout first fails within its failing control interval.

    1. Replay it in its batch as the run made it (:func:`_replay_in_batch`), keeping its
       last healthy state, the one at the start of the failing interval
       (``make_tracking_rollout(keep_state=True)``), and the history of what the health
       watch records (extremes over each :data:`HISTORY_WINDOW` intervals).
    2. Step through that interval one coupled step at a time
       (:func:`fishjax.runner.step_through`), with the health check and the state's
       extremes after every step.
    3. For the first step that fails, name the first of its stages
       (:meth:`fishjax.coupling.SwimStep.stages`) that is non-finite, and where.
    4. For each M in `substeps`, step the same interval from the same state at ``dt / M``
       (M times the steps; the same factorisation schedule in steps): whether the
       failure is the time step's. Its extremes over the interval go to ``substeps``.

    Appends to ``results/tracking_locate.json``."""
    import equinox as eqx
    import jax.numpy as jnp

    from fishjax.coupling import SwimParams, make_swim_step, observe, swim_check
    from fishjax.material import Material
    from fishjax.runner import REASONS, step_through

    cfg, scene, args, diag, status, rec = _replay_in_batch(
        name, preset, generation, genome, overrides, health=True, keep_state=True)
    # the watched quantities' history, the largest (j_min: smallest) of each HISTORY_WINDOW
    # control intervals, up to the failing one
    k = _healthy_intervals(rec, cfg, scene) - 1                      # the failing interval
    w, n = HISTORY_WINDOW, (k + 1) // HISTORY_WINDOW * HISTORY_WINDOW
    rec["history"] = {"t_end_of_window": [(i + 1) * w * cfg["dt_c"] for i in range(n // w)]}
    for key in ("j_min", "cfl", "node_speed", "multiplier"):
        v = np.asarray(diag[key], float)[:n].reshape(-1, w)
        rec["history"][key] = (v.min(1) if key == "j_min" else v.max(1)).tolist()
    if not int(status.code):
        rec["found"] = "no failure"
        return _append("tracking_locate.json", rec)
    config = scene.swimmer
    watch = observe(config)
    p = SwimParams(re=args[0], dt=args[1], material=Material(G=args[2], K0=args[3]),
                   alpha_l=diag["alpha_l"][k], alpha_r=diag["alpha_r"][k])

    def extremes(s, p):
        return {"max_abs_u": jnp.max(jnp.abs(s.flow.u)), "max_abs_v": jnp.max(jnp.abs(s.v)),
                "max_abs_lam": jnp.max(jnp.abs(s.lam)),
                **{key: v for key, v in watch(s, p).items()
                   if key in ("j_min", "cfl", "solve_residual")}}

    step, check = make_swim_step(config), swim_check(config)
    steps, failing = step_through(step, diag["state"], p, scene.steps_per_control, check,
                                  extremes)
    rec.update(alpha=[float(p.alpha_l), float(p.alpha_r)], steps=steps, substeps={})
    for m in substeps:             # the step count times M keeps the time n dt (actuation)
        start = eqx.tree_at(lambda s: s.flow.n, diag["state"], diag["state"].flow.n * m)
        seen, bad = step_through(step, start, eqx.tree_at(lambda q: q.dt, p, p.dt / m),
                                 m * scene.steps_per_control, check, extremes)
        rec["substeps"][str(m)] = {
            "dt": rec["dt"] / m, "found": REASONS[seen[-1]["code"]] if bad is not None
            else "the stepped interval did not fail", "steps_taken": len(seen),
            **{key: (min if key == "j_min" else max)(r[key] for r in seen)
               for key in ("j_min", "cfl", "max_abs_u", "max_abs_v", "max_abs_lam")}}
    if failing is None:
        rec["found"] = "the stepped interval did not fail"
        return _append("tracking_locate.json", rec)
    rec["found"] = REASONS[steps[-1]["code"]]
    bad = [key for key, v in failing.items()                      # in the step's order
           if key != "state" and not np.all(np.isfinite(np.asarray(v)))]
    rec["first_nonfinite_stage"] = bad[0] if bad else None
    rec["nonfinite_stages"] = bad
    rec["residual"] = float(failing["residual"])
    if bad:
        where = np.argwhere(~np.isfinite(np.asarray(failing[bad[0]])))
        rec["nonfinite_count"], rec["nonfinite_first_index"] = len(where), where[0].tolist()
    return _append("tracking_locate.json", rec)


def motion(name: str, preset: str, generation: int, genome: int, t_from: float,
           overrides: dict | None = None) -> str:
    """The body's motion at the control rate from time `t_from` to the end of the replay
    (or its failure): replayed in its batch as the run made it (:func:`_replay_in_batch`),
    recording every control interval's node positions and velocities, element Jacobians,
    multiplier magnitudes, the flow's top speed and where it is (lab frame), the
    controller's ``(alpha_L, alpha_R)``. Saved (not committed: a few MB) to
    ``results/tracking/<preset>_<name>_g<generation>_<genome>_motion.npz``; returns the path."""
    import jax.numpy as jnp

    from fishjax.material import jacobians
    from fishjax.tracking import tracking_scene

    scene, _ = tracking_scene(run_setup(os.path.join(HERE, "results", "tracking",
                                                     f"{preset}_{name}.h5"), **(overrides or {})))
    mesh, grid = scene.swimmer.mesh, scene.swimmer.flow.grid
    X, Y = (jnp.asarray(a) for a in grid.nodes())

    def record(s, p):
        speed = jnp.linalg.norm(s.flow.u, axis=0)
        i = jnp.argmax(speed)
        return {"x": s.x, "v": s.v, "J": jnp.min(jacobians(mesh, s.x), axis=1),
                "lam": jnp.linalg.norm(s.lam, axis=1), "u_max": speed.ravel()[i],
                "u_max_at": s.flow.x0 + jnp.stack([X.ravel()[i], Y.ravel()[i]]).astype(s.x.dtype)}

    cfg, scene, args, diag, status, rec = _replay_in_batch(
        name, preset, generation, genome, overrides, record=record)
    t = (np.arange(scene.n_control) + 1) * cfg["dt_c"]
    k = _healthy_intervals(rec, cfg, scene)
    keep = (t >= t_from - 1e-9) & (np.arange(scene.n_control) < k)
    out = os.path.join(HERE, "results", "tracking",
                       f"{preset}_{name}_g{generation}_{genome}_motion.npz")
    np.savez_compressed(out, t=t[keep], alpha_l=np.asarray(diag["alpha_l"])[keep],
                        alpha_r=np.asarray(diag["alpha_r"])[keep],
                        com=np.asarray(diag["com"])[keep], target=np.asarray(diag["target"])[keep],
                        s=mesh.s, stations=mesh.stations, per_station=mesh.per_station,
                        **{key: np.asarray(v)[keep] for key, v in diag["recorded"].items()},
                        rec=json.dumps(rec))
    print(json.dumps(rec), out, flush=True)
    return out


def motion_report(path: str) -> dict:
    """What :func:`motion`'s record says, per control interval: where on the body
    (station ``s / L``) the fastest node relative to the body's mean velocity is, and how
    fast; how much of it is within a station (the spread of the velocity across the
    thickness, a station's own deformation, against its mean: bending); the smallest
    element Jacobian and its station; the flow's top speed and the station nearest to it
    (and how far, in cells); the controller's ``alpha``; the target's offset along its
    path, whose sign is the position error's. Draws the first two along the body against
    time, with the controller and the offset, in ``docs/img/motion_g<generation>_<genome>.png``
    and appends the per-interval series to ``results/tracking_motion.json``."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fishjax.tracking import tracking_scene

    d = np.load(path)
    rec = json.loads(str(d["rec"]))
    cfg = run_setup(os.path.join(HERE, rec["file"]), **rec["overrides"])
    scene, _ = tracking_scene(cfg)
    mesh, h = scene.swimmer.mesh, 1.0 / cfg["cells_per_length"]
    n_st, per = int(d["stations"]), int(d["per_station"])
    t, x, v = d["t"], d["x"].astype(float), d["v"].astype(float)
    area = np.asarray(mesh.area, float)
    u_body = np.einsum("n,tni->ti", area, v) / area.sum()
    rel = np.linalg.norm(v - u_body[:, None], axis=2).reshape(len(t), n_st, per)
    vs = v.reshape(len(t), n_st, per, 2)
    spread = np.linalg.norm(vs - vs.mean(2, keepdims=True), axis=3).max(2)   # (nt, stations)
    s_station = np.asarray(mesh.s, float).reshape(n_st, per)[:, 0]
    el_station = np.asarray(mesh.iso.conn).min(1) // per
    J = d["J"].astype(float)
    near = np.linalg.norm(x - d["u_max_at"][:, None].astype(float), axis=2)
    speed = rel.max(2)
    series = {
        "t": t.tolist(), "alpha_l": d["alpha_l"].tolist(), "alpha_r": d["alpha_r"].tolist(),
        "rel_speed_max": speed.max(1).tolist(),
        "rel_speed_at_s": s_station[speed.argmax(1)].tolist(),
        "spread_max": spread.max(1).tolist(),
        "spread_at_s": s_station[spread.argmax(1)].tolist(),
        "j_min": J.min(1).tolist(), "j_min_at_s": s_station[el_station[J.argmin(1)]].tolist(),
        "u_max": d["u_max"].astype(float).tolist(),
        "u_max_nearest_s": s_station[near.argmin(1) // per].tolist(),
        "u_max_distance_cells": (near.min(1) / h).tolist(),
        "multiplier_max": d["lam"].astype(float).max(1).tolist()}
    r = d["target"].astype(float) - d["com"].astype(float)
    vt = np.gradient(d["target"].astype(float), t, axis=0)      # the target's velocity
    # r . v / |v|, whose sign is e1's (0 for a target at rest)
    along = np.sum(r * vt, 1) / np.maximum(np.linalg.norm(vt, axis=1), 1e-30)
    series["target_offset"] = r.tolist()
    fig = plt.figure(figsize=(7.5, 9))
    grid = fig.add_gridspec(4, 2, width_ratios=[40, 1], height_ratios=[3, 3, 1.5, 1.5])
    ax = [fig.add_subplot(grid[0, 0])]
    ax += [fig.add_subplot(grid[i, 0], sharex=ax[0]) for i in (1, 2, 3)]
    for i, field, label in ((0, speed, "|v - <v>| (L/T),\nlargest across the body"),
                            (1, spread, "velocity spread across\nthe thickness (L/T)")):
        m = ax[i].pcolormesh(t, s_station, field.T, shading="nearest", cmap="magma",
                             vmax=np.percentile(field, 99))
        ax[i].set_ylabel("s / L (head 0, tail 1)")
        fig.colorbar(m, cax=fig.add_subplot(grid[i, 1]), label=label)
    ax[2].plot(t, d["alpha_l"], label="alpha_L")
    ax[2].plot(t, d["alpha_r"], label="alpha_R")
    ax[2].set_ylabel("alpha")
    ax[2].legend(loc="upper left", fontsize=8)
    ax[3].plot(t, along, "k")
    ax[3].axhline(0.0, color="grey", lw=0.5)
    ax[3].set_ylabel("r . v / |v| (L):\ntarget ahead by")
    ax[3].set_xlabel("t (T)")
    fig.suptitle(f"{rec['scene']}, generation {rec['generation']}, genome {rec['genome']}")
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "..", "docs", "img",
                             f"motion_g{rec['generation']}_{rec['genome']}.png"), dpi=110)
    return _append("tracking_motion.json", {**rec, "npz": os.path.relpath(path, HERE),
                                             "series": series})


#: Rollout length (time units) of the ``--cost`` measurement, and its rounds per dtype.
COST_T_END, COST_ROUNDS = 1.0, 3


def cost(name: str, preset: str, genome: int = 0) -> dict:
    """One genome's rollout cost per simulated time unit in the scene, float32 and float64
    in this process, on one core: genome `genome` of the scene's logged generation 0 (or
    in progress), run to ``COST_T_END`` alone (batch 1, as ``converged-v0.1`` runs it),
    compiled once per dtype, then timed in ``COST_ROUNDS`` rounds alternating the dtypes
    (best of them). Appends to ``results/tracking_cost.json``."""
    import h5py

    from fishjax.evaluation import local_evaluator

    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    use_dtype("float64")
    with h5py.File(os.path.join(HERE, "results", "tracking", f"{preset}_{name}.h5"), "r") as f:
        X = (f["X"][0] if int(f.attrs["complete"]) else f["partial"]["X"][...])[genome:genome + 1]
    evaluators, rec = {}, {"scene": name, "preset": preset, "genome": genome,
                           "t_end": COST_T_END, "rounds": COST_ROUNDS}
    for dtype in ("float32", "float64"):
        cfg = tracking_setup(preset, **{**SCENES[name], "t_end": COST_T_END, "dtype": dtype,
                                        "batch": 1})
        evaluators[dtype] = local_evaluator(cfg)
        t0 = time.perf_counter()
        evaluators[dtype].run_batch(X)
        rec[f"{dtype}_compile_and_run_s"] = time.perf_counter() - t0
        rec["dt"] = evaluators[dtype].dt
    best = {d: np.inf for d in evaluators}
    for _ in range(COST_ROUNDS):
        for dtype, evaluate in evaluators.items():
            t0 = time.perf_counter()
            F, flags, _ = evaluate.run_batch(X)
            best[dtype] = min(best[dtype], time.perf_counter() - t0)
            rec[f"{dtype}_flags"] = flags.tolist()
    for dtype, b in best.items():
        rec[f"{dtype}_s_per_time_unit"] = b / COST_T_END
    rec["float64_over_float32"] = best["float64"] / best["float32"]
    return _append("tracking_cost.json", rec)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="study")
    ap.add_argument("--only", nargs="*", choices=sorted(SCENES))
    ap.add_argument("--table", action="store_true")
    ap.add_argument("--regrid", metavar="SCENE", choices=sorted(SCENES),
                    help="re-evaluate that scene's front at the converged setting (REGRID; "
                         "--set changes it, e.g. dt=1.25e-4)")
    ap.add_argument("--count", type=int, default=4, help="front members --regrid evaluates")
    ap.add_argument("--replay", nargs=2, metavar=("SCENE", "GENERATION"),
                    help="re-evaluate a logged generation as it ran: same bits? when do its "
                         "flagged genomes fail?")
    ap.add_argument("--alone", type=int, help="--replay only this genome, unbatched, watched")
    ap.add_argument("--around", type=float, default=0.0,
                    help="--alone: also the extremes within 1.5 of this time")
    ap.add_argument("--locate", nargs=3, metavar=("SCENE", "GENERATION", "GENOME"),
                    help="step a failed genome's failing control interval one step at a time")
    ap.add_argument("--substeps", nargs="*", type=int, default=[], metavar="M",
                    help="--locate: step the failing interval again at dt / M too")
    ap.add_argument("--motion", nargs=4, metavar=("SCENE", "GENERATION", "GENOME", "T_FROM"),
                    help="record a genome's body motion at the control rate from T_FROM on")
    ap.add_argument("--pair", nargs=3, metavar=("FIRST", "SECOND", "GENERATION"),
                    help="one generation of two scenes with the same genomes, side by side")
    ap.add_argument("--motion-report", metavar="NPZ", help="report a saved --motion record")
    ap.add_argument("--cost", metavar="SCENE", choices=sorted(SCENES),
                    help="one genome's rollout cost per time unit, float32 and float64")
    ap.add_argument("--set", nargs="*", default=[], metavar="NAME=VALUE",
                    help="optimisation settings for every scene, e.g. pop_size=8 n_gen=3 "
                         "(--replay: settings changed for the replay, e.g. "
                         "'dtype=\"float64\"' t_end=30)")
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        k, _, v = item.partition("=")
        overrides[k] = json.loads(v)
    if args.regrid:
        regrid(args.regrid, args.preset, args.count, overrides)
        return
    if args.locate:
        scene, gen, genome = args.locate
        locate(scene, args.preset, int(gen), int(genome), overrides, tuple(args.substeps))
        return
    if args.pair:
        pair(args.pair[0], args.pair[1], args.preset, int(args.pair[2]))
        return
    if args.motion_report:
        motion_report(args.motion_report)
        return
    if args.motion:
        scene, gen, genome, t_from = args.motion
        motion_report(motion(scene, args.preset, int(gen), int(genome), float(t_from),
                             overrides))
        return
    if args.cost:
        cost(args.cost, args.preset)
        return
    if args.replay:
        replay(args.replay[0], args.preset, int(args.replay[1]), args.alone, args.around,
               overrides)
        return
    if not args.table:
        for name in args.only or SCENES:
            run_scene(name, args.preset, overrides)
    table(args.preset)


if __name__ == "__main__":
    main()
