"""Cost of the objectives' gradients through the closed-loop rollout against the forward
rollout: wall time and peak memory of a reverse-mode gradient (one scalar, the sum of the
three objectives), of the 3 x 6 Jacobian in reverse mode (three cotangents) and in forward
mode (six tangents), with reverse mode's checkpoint policy varied.

    python benchmarks/gradients.py                       # t = 12, batch 1: ~25 min, one core
    python benchmarks/gradients.py --t-end 3 --batch 4   # adds rows
    python benchmarks/gradients.py --table               # README table from the JSON

Scene: the tracking study's straight scene (``results/tracking/study_straight-v0.2.h5``:
h_E = 1/64, box 3 x 1.5, float32, implicit solid update, its dt), genomes from its logged
population. Every measurement runs in a fresh process pinned to one core, so that its peak
resident memory (``ru_maxrss``) is its own: compile, then one timed call. XLA's own
account of the compiled program's temporary buffers is recorded beside it. Writes
``benchmarks/results/gradients.json`` (records ``{t_end, batch, mode, checkpoint,
forward_s, grad_s, ratio, forward_peak_mb, grad_peak_mb, ...}``) and the table in
``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "gradients.json")
RUN = os.path.join(HERE, "results", "tracking", "study_straight-v0.2.h5")
KINDS = ("forward", "reverse-gradient", "reverse-jacobian", "forward-jacobian")


def measure(kind: str, t_end: float, batch: int, checkpoint: int | None) -> dict:
    """One measurement, in this process (run by :func:`in_subprocess`)."""
    import resource
    import threading
    import time

    import h5py
    import jax
    import jax.numpy as jnp
    import numpy as np

    from fishjax.gradients import default_checkpoint, make_objective_jacobian
    from fishjax.tracking import run_setup, tracking_scene
    from fishjax.population import make_tracking_rollout
    from fishjax.runner import jit_rollout

    with h5py.File(RUN, "r") as f:
        X = np.asarray(f["X"][-1], float)[:batch]
    cfg = run_setup(RUN, t_end=t_end)
    scene, dt = tracking_scene(cfg)
    if kind in ("reverse-gradient", "reverse-jacobian") and checkpoint is None:
        checkpoint = default_checkpoint(scene, cfg["dtype"])
    if kind == "forward":
        run = make_tracking_rollout(scene)
        one = lambda g, *a: run(g, *a)[0]
    elif kind == "reverse-gradient":
        run = make_tracking_rollout(scene, checkpoint)
        one = jax.grad(lambda g, *a: jnp.sum(run(g, *a)[0]))
    else:
        jac = make_objective_jacobian(scene, kind.split("-")[0], checkpoint)
        one = lambda g, *a: jac(g, *a)[1]
    fun = jit_rollout(jax.vmap(one, in_axes=(0, None, None, None, None)))
    args = (jnp.asarray(X, cfg["dtype"]),) + tuple(
        jnp.asarray(v, cfg["dtype"]) for v in (cfg["re"], dt, cfg["G"], cfg["K0"]))
    t0 = time.time()
    compiled = fun.lower(*args).compile()
    compile_s = time.time() - t0
    mem = compiled.memory_analysis()
    before, during = _rss_mb(), [0.0]
    sampling = threading.Event()

    def sample():                       # the resident set while the compiled call runs
        while not sampling.is_set():
            during[0] = max(during[0], _rss_mb())
            time.sleep(0.005)

    thread = threading.Thread(target=sample)
    thread.start()
    t0 = time.time()
    out = np.asarray(jax.block_until_ready(compiled(*args)))
    seconds = time.time() - t0
    sampling.set()
    thread.join()
    return {"kind": kind, "t_end": t_end, "batch": batch, "checkpoint": checkpoint,
            "n_control": scene.n_control, "steps": scene.n_control * scene.steps_per_control,
            "seconds": seconds, "compile_s": compile_s,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "rss_before_call_mb": before, "rss_during_call_mb": during[0],
            "xla_temp_mb": None if mem is None else mem.temp_size_in_bytes / 2 ** 20,
            "finite": bool(np.all(np.isfinite(out))), "norm": float(np.linalg.norm(out))}


def _rss_mb() -> float:
    """This process's resident set now, MB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def in_subprocess(kind, t_end, batch, checkpoint, core: int) -> dict:
    cmd = ["taskset", "-c", str(core), sys.executable, __file__, "--measure", kind,
           str(t_end), str(batch), str(checkpoint)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def _load() -> dict:
    return json.load(open(OUT)) if os.path.exists(OUT) else {"device": None, "measurements": []}


def records(data: dict) -> list[dict]:
    """Each gradient measurement beside the forward rollout of the same t_end and batch."""
    fwd = {(m["t_end"], m["batch"]): m for m in data["measurements"] if m["kind"] == "forward"}
    out = []
    for m in data["measurements"]:
        f = fwd.get((m["t_end"], m["batch"]))
        if m["kind"] == "forward" or f is None:
            continue
        out.append({"t_end": m["t_end"], "batch": m["batch"], "mode": m["kind"],
                    "checkpoint": ("none" if m["checkpoint"] is None else
                                   "the state at every control interval" if m["checkpoint"] == 1
                                   else f"two levels, segments of {m['checkpoint']} intervals"),
                    "forward_s": f["seconds"], "grad_s": m["seconds"],
                    "ratio": m["seconds"] / f["seconds"], "forward_peak_mb": f["peak_mb"],
                    "grad_peak_mb": m["peak_mb"], "memory_ratio": m["peak_mb"] / f["peak_mb"],
                    "forward_call_rss_mb": f["rss_during_call_mb"],
                    "grad_call_rss_mb": m["rss_during_call_mb"],
                    "forward_xla_temp_mb": f["xla_temp_mb"], "grad_xla_temp_mb": m["xla_temp_mb"],
                    "compile_s": m["compile_s"], "finite": m["finite"]})
    return out


def table(data: dict) -> str:
    rows = ["| t_end | batch | mode | reverse-mode checkpoint | forward s | gradient s | "
            "time ratio | forward peak MB | gradient peak MB | memory ratio | XLA temp MB "
            "(fwd / grad) |", "|" + "---|" * 11]
    for r in records(data):
        ck = r["checkpoint"] if r["mode"].startswith("reverse") else "-"
        rows.append(f"| {r['t_end']:g} | {r['batch']} | {r['mode']} | {ck} | "
                    f"{r['forward_s']:.1f} | {r['grad_s']:.1f} | {r['ratio']:.2f} | "
                    f"{r['forward_peak_mb']:.0f} | {r['grad_peak_mb']:.0f} | "
                    f"{r['memory_ratio']:.2f} | {r['forward_xla_temp_mb']:.0f} / "
                    f"{r['grad_xla_temp_mb']:.0f} |")
    return "\n".join(rows)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--measure", nargs=4, metavar=("KIND", "T_END", "BATCH", "CHECKPOINT"))
    ap.add_argument("--t-end", type=float, default=12.0)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--checkpoints", type=int, nargs="*", default=[1, 0],
                    help="reverse-mode policies to measure (0 = the default two-level one)")
    ap.add_argument("--core", type=int, default=1)
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    if args.measure:
        kind, t_end, batch, ck = args.measure
        print(json.dumps(measure(kind, float(t_end), int(batch),
                                 None if ck == "None" else int(ck))))
        return
    data = _load()
    if not args.table:
        import jax

        data["device"] = f"{jax.devices()[0].device_kind} (one core pinned, float32)"
        plan = [("forward", None), ("forward-jacobian", None)]
        plan += [("reverse-gradient", c or None) for c in args.checkpoints]
        plan += [("reverse-jacobian", None)]
        for kind, ck in plan:
            m = in_subprocess(kind, args.t_end, args.batch, ck, args.core)
            data["measurements"] = [d for d in data["measurements"] if
                                    (d["kind"], d["t_end"], d["batch"], d["checkpoint"]) !=
                                    (m["kind"], m["t_end"], m["batch"], m["checkpoint"])] + [m]
            data["records"] = records(data)
            json.dump(data, open(OUT, "w"), indent=1)
            print(json.dumps(m), flush=True)
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    head = ("## Gradients through the closed-loop rollout (`benchmarks/gradients.py`)\n\n"
            f"Study scene (straight target, h_E = 1/64, box 3 x 1.5, float32, implicit "
            f"solid update, 23 steps per control interval); {data['device']}; each row a "
            f"fresh process, peak = its resident-memory high-water mark (compilation "
            f"included); XLA temp = the compiled program's temporary buffers (what the "
            f"checkpoint policy sets). Gradient = of one scalar (the objectives' sum), "
            f"Jacobian = all 3 x 6.\n\n")
    write_readme_section("gradients", head + table(data))


if __name__ == "__main__":
    main()
