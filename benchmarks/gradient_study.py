"""Gradients beside evolution: sanity checks of the tracking study's fronts and gradient
refinement against more generations of U-NSGA-III (report: docs/gradients.md).

    python benchmarks/gradient_study.py fd              # J against central differences
    python benchmarks/gradient_study.py fd_fine         # the same at smaller steps
    python benchmarks/gradient_study.py norm            # |J| against the rollout length
    python benchmarks/gradient_study.py norm_no_derivative   # the same, k_d = 0
    python benchmarks/gradient_study.py precision       # float32 and reverse mode at t = 12
    python benchmarks/gradient_study.py stationarity    # Pareto stationarity of two fronts
    python benchmarks/gradient_study.py refine          # hypervolume per rollout spent
    python benchmarks/gradient_study.py table           # the tables of docs/gradients.md

Each part appends to ``benchmarks/results/gradient_study.json`` item by item (resumable:
finished items are skipped). Scenes: the run files of benchmarks/tracking_study.py
(``results/tracking/``), re-evaluated with the current code; ``fd`` in float64 on the
study scene cut to t = 6 (both loops on from t = 4), the others in the run's float32.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "gradient_study.json")
RUNS = os.path.join(HERE, "results", "tracking")
SCENES = ("straight-v0.2", "sinusoidal-v0.2")
STEPS = (1e-1, 3e-2, 1e-2, 3e-3, 1e-3, 1e-4)     # central-difference steps, normalised gains
FINE_STEPS = (3e-4, 3e-5, 1e-5)                   # the `fd` part's second pass


def _load() -> dict:
    return json.load(open(OUT)) if os.path.exists(OUT) else {}


def _save(part: str, key: str, value) -> None:
    """Add one item, under a lock: the parts may run at once, one per core."""
    import fcntl

    with open(OUT + ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        data = _load()
        data.setdefault(part, {})[key] = value
        with open(OUT + ".tmp", "w") as f:
            json.dump(data, f, indent=1)
        os.replace(OUT + ".tmp", OUT)


def _run(scene: str) -> str:
    return os.path.join(RUNS, f"study_{scene}.h5")


def _bounds(path):
    import h5py

    with h5py.File(path, "r") as f:
        cfg = json.loads(f.attrs["config_json"])
    return np.asarray(cfg["lower"], float), np.asarray(cfg["upper"], float)


def _forward(cfg):
    """``objectives(X (N, 6)) -> F (N, 3), flags`` of a configuration, one vmapped call."""
    from fishjax.evaluation import local_evaluator

    return local_evaluator(cfg)


def fd(steps=STEPS, part="fd"):
    """Directional derivatives ``J v`` (forward mode) against central differences of the
    rollout along v, for a sweep of step sizes, at the minimum-error front member of each
    scene; directions: k_p,position, k_p,heading and a fixed random one (normalised gains)."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from fishjax.gradients import front, jacobian_evaluator
    from fishjax.tracking import run_setup

    done = _load().get(part, {})
    for scene in SCENES:
        if scene in done:
            continue
        path = _run(scene)
        lo, hi = _bounds(path)
        cfg = run_setup(path, t_end=6.0, dtype="float64")
        _, X, F = front(path)
        x0 = X[np.argmin(F[:, 0])]
        t0 = time.time()
        first = _load().get("fd", {}).get(scene)
        if first is None:
            F0, J, flags = jacobian_evaluator(cfg, "forward")(x0[None])
            J, F0, flags = J[0], F0[0], int(flags[0])
        else:                            # the first pass's Jacobian, from its J v
            J = None
            F0, flags = np.asarray(first["F"]), first["flags"]
            known = {r["direction"]: np.asarray(r["jv"]) for r in first["rows"]}
        jac_s = time.time() - t0
        rng = np.random.default_rng(0)
        rand = rng.normal(size=6)
        dirs = {"kp_position": np.eye(6)[0], "kp_heading": np.eye(6)[3],
                "random": rand / np.linalg.norm(rand)}
        # a step in normalised gains, clipped so that both sides stay inside the bounds
        z0 = (x0 - lo) / (hi - lo)
        evaluate = _forward(cfg)
        rows, pts = [], []
        for name, v in dirs.items():
            for h in steps:
                pts += [z0 + h * v, z0 - h * v]
                rows.append((name, h))
        Z = np.clip(np.asarray(pts), 0, 1)
        t0 = time.time()
        Fp, fl = evaluate(lo + Z * (hi - lo))
        fd_s = time.time() - t0
        out = {"genome": x0.tolist(), "F": np.asarray(F0).tolist(), "flags": int(flags),
               "jacobian_s": jac_s, "fd_rollouts": len(Z), "fd_s": fd_s, "rows": []}
        for i, (name, h) in enumerate(rows):
            zp, zm = Z[2 * i], Z[2 * i + 1]
            step = (zp - zm) @ dirs[name] / 2          # the step actually taken
            fdv = (Fp[2 * i] - Fp[2 * i + 1]) / (2 * step)
            jv = known[name] if J is None else J @ (dirs[name] * (hi - lo))
            rel = np.abs(fdv - jv) / np.maximum(np.abs(jv), 1e-300)
            out["rows"].append({"direction": name, "h": h, "step": step, "fd": fdv.tolist(),
                                "jv": jv.tolist(), "rel_error": rel.tolist(),
                                "flags": [int(fl[2 * i]), int(fl[2 * i + 1])]})
            print(scene, name, h, rel, flush=True)
        _save(part, scene, out)


def norm(part="norm", zero=(), lengths=(5.0, 8.0, 12.0)):
    """|J| (normalised, :func:`fishjax.gradients.normalised_jacobian`) of the straight
    scene's minimum-error member against the rollout length, with the gains `zero`
    (indices) set to zero."""
    from fishjax.gradients import front, jacobian_evaluator, normalised_jacobian
    from fishjax.tracking import run_setup

    path = _run(SCENES[0])
    lo, hi = _bounds(path)
    _, X, F = front(path)
    x0 = X[np.argmin(F[:, 0])].copy()
    x0[list(zero)] = 0.0
    for t_end in lengths:
        if str(t_end) in _load().get(part, {}):
            continue
        cfg = run_setup(path, t_end=t_end)
        t0 = time.time()
        F0, J, flags = jacobian_evaluator(cfg, "forward")(x0[None])
        Jn = normalised_jacobian(F0, J, lo, hi)[0]
        _save(part, str(t_end), {"F": F0[0].tolist(), "J": J[0].tolist(),
                                   "row_norms": np.linalg.norm(Jn, axis=1).tolist(),
                                   "flags": int(flags[0]), "seconds": time.time() - t0})
        print(t_end, np.linalg.norm(Jn, axis=1), flush=True)


def precision():
    """The t = 12 Jacobian of the `norm` part's genome again: in float64 (forward mode)
    and in float32 by reverse mode, against the float32 forward-mode one."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from fishjax.gradients import front, jacobian_evaluator
    from fishjax.tracking import run_setup

    path = _run(SCENES[0])
    _, X, F = front(path)
    x0 = X[np.argmin(F[:, 0])]
    for name, dtype, mode in (("float64-forward", "float64", "forward"),
                              ("float32-reverse", "float32", "reverse")):
        if name in _load().get("precision", {}):
            continue
        t0 = time.time()
        F0, J, flags = jacobian_evaluator(run_setup(path, t_end=12.0, dtype=dtype), mode)(x0[None])
        _save("precision", name, {"F": F0[0].tolist(), "J": J[0].tolist(),
                                  "flags": int(flags[0]), "seconds": time.time() - t0})
        print(name, F0[0], flush=True)


def stationarity():
    """Pareto stationarity and local correlations at every front member of the scenes."""
    from fishjax.gradients import (front, jacobian_evaluator, normalised_jacobian,
                                   pareto_stationarity)
    from fishjax.tracking import run_setup

    for scene in SCENES:
        if scene in _load().get("stationarity", {}):
            continue
        path = _run(scene)
        lo, hi = _bounds(path)
        idx, X, F_log = front(path)
        t0 = time.time()
        F, J, flags = jacobian_evaluator(run_setup(path), "forward")(X)
        seconds = time.time() - t0
        st = pareto_stationarity(X, F, J, lo, hi)
        Jn = normalised_jacobian(F, J, lo, hi)
        cos = lambda a, b: float(a @ b / max(np.linalg.norm(a) * np.linalg.norm(b), 1e-300))
        _save("stationarity", scene, {
            "members": idx.tolist(), "X": X.tolist(), "F_logged": F_log.tolist(),
            "F": F.tolist(), "J": J.tolist(), "flags": flags.tolist(), "seconds": seconds,
            "norm": st["norm"].tolist(), "lam": st["lam"].tolist(),
            "direction": st["direction"].tolist(), "gradient_norms": st["gradient_norms"].tolist(),
            "de_dkp": J[:, 0, 0].tolist(),
            "cos_e_E": [cos(j[0], j[2]) for j in Jn], "cos_e_C": [cos(j[0], j[1]) for j in Jn],
            "cos_C_E": [cos(j[1], j[2]) for j in Jn]})
        print(scene, st["norm"], flush=True)


def _hypervolume(F, ref):
    from pymoo.indicators.hv import HV

    F = np.asarray(F, float)
    F = F[np.all(F < ref, axis=1)]
    return float(HV(ref_point=ref)(F)) if len(F) else 0.0


REFINE_SETTING = dict(t_end=3.0, t_forward=1.0, t_heading=2.0, target_speed=0.04,
                      target_offset=(0.2, 0.0), pop_size=8, seed=0)
NSGA_GENS, START_GEN, REFINE_STEPS = 12, 4, 2


def refine_study(only=None):
    """U-NSGA-III for NSGA_GENS generations against START_GEN generations followed by
    gradient refinement of the front (``mgd`` and ``chebyshev``) and, for comparison,
    of random genomes; hypervolume against rollout-equivalents spent."""
    from fishjax.gradients import refine
    from fishjax.gradients import jacobian_evaluator
    from fishjax.optimize import DEFAULT_LOWER, DEFAULT_UPPER, optimize
    from fishjax.tracking import H005_RUN, tracking_setup
    from fishjax.optimize import load_run, non_dominated

    lo, hi = np.asarray(DEFAULT_LOWER), np.asarray(DEFAULT_UPPER)
    cfg = tracking_setup("quick", **{**H005_RUN, **REFINE_SETTING}, n_gen=NSGA_GENS)
    os.makedirs(os.path.join(RUNS, "..", "gradients"), exist_ok=True)
    path = os.path.join(RUNS, "..", "gradients", "nsga_quick.h5")
    evaluate = _forward(cfg)
    jacobian = jacobian_evaluator(cfg, "forward")
    # the cost of a Jacobian in forward rollouts, for batches of the front's size
    data = _load().get("refine", {})
    if "nsga" not in data:
        t0 = time.time()
        optimize(evaluate, path, pop_size=cfg["pop_size"], n_gen=NSGA_GENS, seed=cfg["seed"],
                 config={**cfg, "dt": evaluate.dt}, progress=False)
        _, X, F, flags = load_run(path)
        _save("refine", "nsga", {"X": X.tolist(), "F": F.tolist(), "flags": flags.tolist(),
                                 "seconds": time.time() - t0})
    data = _load()["refine"]
    X, F, flags = (np.asarray(data["nsga"][k]) for k in ("X", "F", "flags"))
    n0 = START_GEN * cfg["pop_size"]
    ok = flags[:n0] == 0
    nd = np.where(ok)[0][non_dominated(F[:n0][ok])]
    starts = {"front": X[nd], "random": np.random.default_rng(1).uniform(lo, hi, (len(nd), 6))}
    if "cost" not in data:
        Xs = starts["front"]
        evaluate(Xs), jacobian(Xs)                     # compile both at this batch
        t0 = time.time()
        evaluate(Xs)
        fwd = time.time() - t0
        t0 = time.time()
        jacobian(Xs)
        _save("refine", "cost", {"batch": len(Xs), "forward_s": fwd,
                                 "jacobian_s": time.time() - t0})
    for name, method in (("front-mgd", "mgd"), ("front-chebyshev", "chebyshev"),
                         ("random-mgd", "mgd")):
        if name in _load()["refine"] or (only and name not in only):
            continue
        t0 = time.time()
        out = refine(jacobian, starts[name.split("-")[0]], lo, hi, method=method,
                     steps=REFINE_STEPS, learning_rate=0.05)
        _save("refine", name, {k: np.asarray(out[k]).tolist() for k in
                               ("X", "F", "flags", "best", "weights", "F_ref", "ideal")}
              | {"seconds": time.time() - t0})
        print(name, out["F"][0], out["F"][out["best"], np.arange(len(nd))], flush=True)


def refine_summary(data: dict) -> dict:
    """Hypervolume against rollout-equivalents for NSGA alone and NSGA + refinement."""
    from fishjax.optimize import non_dominated

    r = data["refine"]
    F, flags = np.asarray(r["nsga"]["F"]), np.asarray(r["nsga"]["flags"])
    k = r["cost"]["jacobian_s"] / r["cost"]["forward_s"]
    pop = REFINE_SETTING["pop_size"]
    everything = [F[flags == 0]]
    for name in ("front-mgd", "front-chebyshev", "random-mgd"):
        Fr = np.asarray(r[name]["F"]).reshape(-1, 3)
        everything.append(Fr[np.asarray(r[name]["flags"]).ravel() == 0])
    ref = 1.1 * np.max(np.concatenate(everything), axis=0)
    nsga = [{"rollouts": pop * (g + 1), "hv": _hypervolume(
        F[: pop * (g + 1)][flags[: pop * (g + 1)] == 0], ref)} for g in range(NSGA_GENS)]
    out = {"k": k, "ref_point": ref.tolist(), "nsga": nsga}
    n0 = START_GEN * pop
    base = F[:n0][flags[:n0] == 0]
    for name in ("front-mgd", "front-chebyshev", "random-mgd"):
        Fr, fl = np.asarray(r[name]["F"]), np.asarray(r[name]["flags"])
        best = np.asarray(r[name]["best"])
        start, end = Fr[0], Fr[best, np.arange(Fr.shape[1])]
        dominate = np.all(end <= start, axis=1) & np.any(end < start, axis=1)
        curve = []
        for s in range(Fr.shape[0]):
            pts = Fr[: s + 1].reshape(-1, 3)[fl[: s + 1].ravel() == 0]
            spent = n0 + k * Fr.shape[1] * (s + 1)
            curve.append({"rollouts": spent, "hv": _hypervolume(np.concatenate([base, pts]), ref)})
        out[name] = {"members": int(Fr.shape[1]), "dominating_start": int(dominate.sum()),
                     "nd_start": int(non_dominated(start).sum()), "curve": curve,
                     "start": start.tolist(), "best": end.tolist()}
    return out


def _fmt(v) -> str:
    return f"{v:.2g}" if abs(v) < 1e-2 or abs(v) >= 1e3 else f"{v:.3f}"


def tables(data: dict) -> dict:
    """Markdown tables of each finished part, by marker name in docs/gradients.md."""
    out = {}
    if "fd" in data:
        rows = ["| scene | direction | step h | rel. error e | rel. error C_ot | rel. error E |",
                "|---|---|---|---|---|---|"]
        for scene in data["fd"]:
            both = data["fd"][scene]["rows"] + data.get("fd_fine", {}).get(scene, {}).get("rows", [])
            for row in sorted(both, key=lambda r: (r["direction"], -r["h"])):
                rows.append(f"| {scene} | {row['direction']} | {row['h']:g} | "
                            + " | ".join(_fmt(e) for e in row["rel_error"]) + " |")
        out["gradients-fd"] = "\n".join(rows)
    if "norm" in data:
        rows = ["| genome | t_end | F (e, C_ot, E) | row norms of the scaled Jacobian (e, C_ot, E) "
                "| s |", "|---|---|---|---|---|"]
        for part, what in (("norm", "as found"), ("norm_no_derivative", "k_d of both loops = 0")):
            for t, r in sorted(data.get(part, {}).items(), key=lambda kv: float(kv[0])):
                rows.append(f"| {what} | {float(t):g} | " + ", ".join(_fmt(v) for v in r["F"])
                            + " | " + ", ".join(_fmt(v) for v in r["row_norms"])
                            + f" | {r['seconds']:.0f} |")
        out["gradients-norm"] = "\n".join(rows)
    if "stationarity" in data:
        rows = ["| scene | member | F logged (e, C_ot, E) | F now | stationarity | weights (e, C_ot, E) "
                "| de/dk_p | cos(grad e, grad E) | cos(grad e, grad C_ot) |",
                "|---|---|---|---|---|---|---|---|---|"]
        for scene, r in data["stationarity"].items():
            for k in range(len(r["members"])):
                rows.append(f"| {scene} | {r['members'][k]} | "
                            + ", ".join(_fmt(v) for v in r["F_logged"][k]) + " | "
                            + ", ".join(_fmt(v) for v in r["F"][k]) + f" | {_fmt(r['norm'][k])} | "
                            + ", ".join(f"{v:.2f}" for v in r["lam"][k])
                            + f" | {_fmt(r['de_dkp'][k])} | {r['cos_e_E'][k]:.2f} | "
                            f"{r['cos_e_C'][k]:.2f} |")
        out["gradients-stationarity"] = "\n".join(rows)
    if "refine" in data and "random-mgd" in data["refine"]:
        s = refine_summary(data)
        rows = ["| run | rollout-equivalents | hypervolume | members dominating their start |",
                "|---|---|---|---|"]
        for p in s["nsga"]:
            g = p["rollouts"] // REFINE_SETTING["pop_size"]
            rows.append(f"| U-NSGA-III, {g} generation{'s' * (g > 1)} | {p['rollouts']} | "
                        f"{p['hv']:.4g} | |")
        for name in ("front-mgd", "front-chebyshev", "random-mgd"):
            c = s[name]["curve"]
            what = (f"{START_GEN} generations + {name.split('-')[1]} refinement of the front"
                    if name.startswith("front") else
                    f"{START_GEN} generations + mgd refinement of random genomes")
            for i, p in enumerate(c[1:], 1):
                dom = (f"{s[name]['dominating_start']} of {s[name]['members']}"
                       if i == len(c) - 1 else "")
                rows.append(f"| {what}, step {i} | {p['rollouts']:.0f} | {p['hv']:.4g} | {dom} |")
        out["gradients-refine"] = "\n".join(rows)
        out["_refine"] = s
    return out


def table():
    """Write the finished parts' tables into docs/gradients.md."""
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    data = _load()
    found = tables(data)
    if "_refine" in found:
        _save("summary", "refine", found.pop("_refine"))
    doc = os.path.join(HERE, "..", "docs", "gradients.md")
    for name, body in found.items():
        write_readme_section(name, body, doc)
        print(body, "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("part", choices=("fd", "fd_fine", "norm", "norm_no_derivative",
                                     "precision", "stationarity", "refine", "table"))
    ap.add_argument("--only", nargs="*", help="refine: these refinements only")
    args = ap.parse_args()
    {"fd": fd, "fd_fine": lambda: fd(FINE_STEPS, "fd_fine"), "norm": norm,
     "norm_no_derivative": lambda: norm("norm_no_derivative", (2, 5), (8.0, 12.0)), "precision": precision, "stationarity": stationarity,
     "refine": lambda: refine_study(args.only), "table": table}[args.part]()


if __name__ == "__main__":
    sys.exit(main())
