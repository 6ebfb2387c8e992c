"""Cost of one periodic flow step, in nanoseconds per cell per time step, side by side.

    python benchmarks/fluid_step.py            # full run, 3 rounds (about 15 minutes on 2 cores)
    python benchmarks/fluid_step.py --quick --rounds 1    # fewer repeats, one round

Implementations, all float32, grids 128^2, 256^2, 512x256, batch 1 and 16 (vmap):

- ``fishjax-cn``: fishjax's default step (AB2 + Crank-Nicolson, projection in Fourier
  space, two FFT pairs);
- ``fishjax-explicit``: fishjax with explicit viscosity (one FFT pair);
- ``*-1core`` (batch 1): one simulation in a process pinned to one core before JAX starts,
  as the command line runs a single simulation (:func:`fishjax.workers.one_core`);
- ``*-processes`` (batch 16): the batch split over one process pinned per core, each
  running its share with ``lax.map``, as fishjax runs a population on a CPU;
- ``numpy-cn`` / ``numpy-explicit``: the same two steps in NumPy + scipy.fft;
- ``jax-cfd``: jax-cfd 0.2.1's ``semi_implicit_navier_stokes`` (staggered FVM, van Leer,
  ``solve_fast_diag``), in its own virtual environment with the JAX it supports (0.4.28);
  ``jax-cfd-1core``: the same pinned to one core; ratios use the faster of the two;
- ``fft-pair``: one ``jnp.fft.rfft2`` + ``irfft2`` of a scalar field (``fft-pair-1core``:
  in a pinned process);
- ``limit-*``: the FFT- and memory-bound estimate for each fishjax step,
  ``pairs * t(fft-pair) + bytes / bandwidth`` with the copy bandwidth measured in the same
  run (``limit-*-1core`` from the pinned FFT pair).

Writes ``benchmarks/results/fluid_step.json`` (a list of records ``{"impl", "nx", "ny",
"batch", "dtype", "ns_per_cell_step"}``) and the table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.fft as sfft

from fishjax import fluid
from fishjax.grid import Grid
from fishjax.runner import jit_rollout
from fishjax.validation.flow_cases import random_solenoidal
from fishjax.workers import idlest_core, pinned_popen, usable_cores

HERE = os.path.dirname(os.path.abspath(__file__))
GRIDS = [(128, 128), (256, 256), (512, 256)]
BATCHES = [1, 16]
# unavoidable non-FFT memory traffic per cell (bytes, float32 fields): explicit = tendency
# (read u, n_prev; write g, r: 8 fields) + divergence (read r, write div: 3) + gradient
# update (read r, phi; write u: 5); CN = tendency (8) + spectral multiply of the two
# complex half-spectra (read and write 2 x 2 x 1/2-size complex = 4) + halo of u (4)
TRAFFIC = {"fishjax-explicit": 4 * 16, "fishjax-cn": 4 * 16}
PAIRS = {"fishjax-explicit": 1, "fishjax-cn": 2}


def _best(f, x, repeats):
    jax.block_until_ready(f(x))
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(x))
        out.append(time.perf_counter() - t)
    return min(out)


def _flow_run(nx, ny, viscous, n_steps, batch=None):
    """``(run, state)``: an ``n_steps`` scan of fishjax's flow step for one simulation and
    a random solenoidal initial state, with a leading axis of ``batch`` copies if given."""
    grid = Grid(nx, ny, 2 * np.pi * nx / ny, 2 * np.pi)
    config = fluid.FlowConfig(grid, viscous=viscous)
    params = fluid.FlowParams(re=jnp.asarray(1e3, jnp.float32),
                              dt=jnp.asarray(0.2 * grid.hx, jnp.float32))
    state = fluid.init_flow_state(config, random_solenoidal(grid, dtype="float32"), params)
    step = fluid.make_flow_step(config)
    run = lambda s: jax.lax.scan(lambda s, _: (step(s, params), None), s, None, length=n_steps)[0]
    if batch is not None:
        state = jax.tree.map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape), state)
    return run, state


def fishjax_step(nx, ny, batch, viscous, n_steps, repeats):
    run, state = _flow_run(nx, ny, viscous, n_steps, batch if batch > 1 else None)
    f = jit_rollout(jax.vmap(run) if batch > 1 else run)
    return _best(f, state, repeats) / (n_steps * nx * ny * batch) * 1e9


def fishjax_step_pinned(nx, ny, batch, viscous, n_steps, repeats, cores):
    """Per-simulation cost of ``batch`` simulations split over one process pinned to each
    of ``cores`` before JAX starts (fishjax's CPU population layout, :mod:`fishjax.workers`,
    or with one core and batch 1 its single-simulation layout), each running its share with
    ``lax.map``; all start together, the slowest sets the time."""
    share = batch // len(cores)
    procs = [pinned_popen([sys.executable, __file__, "--worker", str(nx), str(ny), str(share),
                           viscous, str(n_steps), str(repeats)], core,
                          stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
             for core in cores]
    for p in procs:
        assert p.stdout.readline().strip() == "ready"
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    elapsed = max(float(p.communicate()[0]) for p in procs)
    return elapsed / (n_steps * nx * ny * share * len(cores)) * 1e9


def _worker(nx, ny, share, viscous, n_steps, repeats):
    """Child of :func:`fishjax_step_pinned` (``viscous = "fft"``: the bare FFT pair):
    compile, wait for "go", print the fastest of ``repeats`` runs (seconds)."""
    if viscous == "fft":
        run, state = _fft_run(nx, ny, share, n_steps)
    else:
        one, state = _flow_run(nx, ny, viscous, n_steps, share if share > 1 else None)
        run = jit_rollout(lambda s: jax.lax.map(one, s) if share > 1 else one(s))
    jax.block_until_ready(run(state))
    print("ready", flush=True)
    sys.stdin.readline()
    print(_best(run, state, repeats), flush=True)


def _fft_run(nx, ny, batch, n_steps):
    """``(run, c)``: ``n_steps`` rfft2 + irfft2 pairs of a (batch, nx, ny) field, jitted."""
    c = jnp.asarray(np.random.default_rng(0).standard_normal((batch, nx, ny)), jnp.float32)
    pair = lambda c: jnp.fft.irfft2(jnp.fft.rfft2(c) * 0.5, s=(nx, ny))
    return jax.jit(lambda c: jax.lax.fori_loop(0, n_steps, lambda i, c: pair(c), c)), c


def fft_pair(nx, ny, batch, n_steps, repeats):
    run, c = _fft_run(nx, ny, batch, n_steps)
    return _best(run, c, repeats) / (n_steps * nx * ny * batch) * 1e9


def copy_bandwidth(repeats):
    """Read+write bytes per second of a fused elementwise update of a 64 MiB array."""
    x = jnp.ones((16 * 1024 * 1024,), jnp.float32)
    f = jax.jit(lambda x: jax.lax.fori_loop(0, 10, lambda i, y: y * 1.0001 + 1e-7, x))
    return 10 * 2 * x.nbytes / _best(f, x, repeats)


def numpy_step(nx, ny, batch, viscous, n_steps, repeats):
    """fishjax's step in NumPy + scipy.fft: same stencils, same projection, same AB2."""
    grid = Grid(nx, ny, 2 * np.pi * nx / ny, 2 * np.pi)
    hx, hy = grid.hx, grid.hy
    dx, dy, inv_dg, lap_sym = fluid.symbols(grid, np.float32)
    u = np.broadcast_to(np.asarray(random_solenoidal(grid, dtype="float32")),
                        (batch, 2, nx, ny)).copy()
    n_prev = np.zeros_like(u)
    dt, re = np.float32(0.2 * hx), np.float32(1e3)
    sh = lambda f, i, ax: np.roll(f, -i, axis=ax)

    def tendency(u):
        ax, ay = u[:, :1], u[:, 1:]
        g = -((sh(ax * u, 1, -2) - sh(ax * u, -1, -2)) / (2 * hx)
              + (sh(ay * u, 1, -1) - sh(ay * u, -1, -1)) / (2 * hy))
        lap = ((sh(u, 1, -2) - 2 * u + sh(u, -1, -2)) / hx**2
               + (sh(u, 1, -1) - 2 * u + sh(u, -1, -1)) / hy**2)
        return g, lap

    def step(u, n_prev):
        g, lap = tendency(u)
        if viscous == "explicit":
            g = g + lap / re
            r = u + dt * (1.5 * g - 0.5 * n_prev)
            ux, uy = r[:, 0], r[:, 1]
            sx, sy = ux + sh(ux, 1, -1), uy + sh(uy, 1, -2)
            div = (sh(sx, 1, -2) - sx) / (2 * hx) + (sh(sy, 1, -1) - sy) / (2 * hy)
            phi = sfft.irfft2(sfft.rfft2(div) * inv_dg, s=(nx, ny))
            cy, cx = phi + sh(phi, -1, -1), phi + sh(phi, -1, -2)
            r[:, 0] -= (cy - sh(cy, -1, -2)) / (2 * hx)
            r[:, 1] -= (cx - sh(cx, -1, -1)) / (2 * hy)
            return r, g
        a = dt / (2 * re)
        r = u + dt * (1.5 * g - 0.5 * n_prev) + a * lap
        w = sfft.rfft2(r) / (1 - a * lap_sym)
        phi = (dx * w[:, 0] + dy * w[:, 1]) * inv_dg
        w[:, 0] += np.conj(dx) * phi
        w[:, 1] += np.conj(dy) * phi
        return sfft.irfft2(w, s=(nx, ny)).astype(np.float32), g

    def run(_):
        s = (u, n_prev)
        for _ in range(n_steps):
            s = step(*s)
        return s

    run(None)
    best = min(_time_np(run) for _ in range(repeats))
    return best / (n_steps * nx * ny * batch) * 1e9


def _time_np(f):
    t = time.perf_counter()
    f(None)
    return time.perf_counter() - t


def jaxcfd_records(cases, core=None):
    """Run jax-cfd in its own virtual environment (built on first use), pinned to ``core``
    from its start if given (records named ``jax-cfd-1core``)."""
    venv = os.path.join(HERE, ".venv-jaxcfd")
    py = os.path.join(venv, "bin", "python")
    if not os.path.exists(py):
        subprocess.run([sys.executable, "-m", "venv", venv], check=True)
        subprocess.run([py, "-m", "pip", "install", "-q", "jax[cpu]==0.4.28", "jax-cfd==0.2.1"],
                       check=True)
    args = [py, os.path.join(HERE, "_jaxcfd_step.py"), json.dumps(cases)]
    if core is None:
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
    else:
        proc = pinned_popen(args, core, stdout=subprocess.PIPE, text=True)
    out, _ = proc.communicate()
    if proc.returncode:
        raise RuntimeError(f"jax-cfd benchmark failed (exit {proc.returncode})")
    recs = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    for r in recs:
        r["impl"] += "" if core is None else "-1core"
    return recs


def table(records) -> str:
    impls = ["fishjax-explicit", "fishjax-explicit-1core", "fishjax-explicit-processes",
             "fishjax-cn", "fishjax-cn-1core", "fishjax-cn-processes", "jax-cfd",
             "jax-cfd-1core", "numpy-explicit", "numpy-cn", "fft-pair", "fft-pair-1core",
             "limit-fishjax-explicit", "limit-fishjax-explicit-1core", "limit-fishjax-cn",
             "limit-fishjax-cn-1core"]
    cols = [(nx, ny, b) for nx, ny in GRIDS for b in BATCHES]
    idx = {(r["impl"], r["nx"], r["ny"], r["batch"]): r["ns_per_cell_step"] for r in records}
    for c in cols:     # the faster of jax-cfd's two layouts
        both = [idx[k] for k in (("jax-cfd", *c), ("jax-cfd-1core", *c)) if k in idx]
        if both:
            idx[("jax-cfd-best", *c)] = min(both)
    head = "| implementation | " + " | ".join(f"{nx}x{ny} B={b}" for nx, ny, b in cols) + " |"
    lines = [head, "|---" * (len(cols) + 1) + "|"]
    for impl in impls:
        vals = [idx.get((impl, *c)) for c in cols]
        if any(v is not None for v in vals):
            lines.append(f"| {impl} | " + " | ".join("-" if v is None else f"{v:.2f}" for v in vals)
                         + " |")
    def ratio_row(label, num, den):
        vals = [idx[(num, *c)] / idx[(den, *c)] if (num, *c) in idx and (den, *c) in idx
                else None for c in cols]
        if any(v is not None for v in vals):
            lines.append(f"| {label} | " + " | ".join("-" if v is None else f"{v:.2f}" for v in vals)
                         + " |")

    for impl in ("fishjax-explicit", "fishjax-cn"):
        for layout in ("", "-1core", "-processes"):
            ratio_row(f"{impl}{layout} / jax-cfd (faster layout)", f"{impl}{layout}",
                      "jax-cfd-best")
        for layout in ("", "-1core"):
            ratio_row(f"{impl}{layout} / its limit", f"{impl}{layout}", f"limit-{impl}{layout}")
    return "\n".join(lines)


def write_readme_section(name: str, body: str, path: str | None = None) -> None:
    """Replace the section between ``<!-- name -->`` markers in ``path`` (default
    benchmarks/README.md), or append it."""
    path = path or os.path.join(HERE, "README.md")
    text = open(path).read() if os.path.exists(path) else "# fishjax benchmarks\n"
    start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    block = f"{start}\n{body}\n{end}"
    if start in text:
        text = text[:text.index(start)] + block + text[text.index(end) + len(end):]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    open(path, "w").write(text)


def measure(reps: int, jaxcfd: bool) -> tuple[list[dict], float]:
    """One round: every implementation on every grid and batch, jax-cfd last; returns
    the records and the copy bandwidth (bytes/s; the ``limit-*`` rows are derived later
    from the rounds' best FFT pair)."""
    records = []

    def add(impl, nx, ny, b, ns, **extra):
        records.append({"impl": impl, "nx": nx, "ny": ny, "batch": b, "dtype": "float32",
                        "ns_per_cell_step": ns, **extra})
        print(f"{impl:26s} {nx}x{ny} B={b:<3d} {ns:8.2f} ns/cell/step", flush=True)

    bw = copy_bandwidth(reps)
    print(f"copy bandwidth {bw / 1e9:.1f} GB/s", flush=True)
    for nx, ny in GRIDS:
        for b in BATCHES:
            n = max(5, int(4e6 // (nx * ny * b)))
            for viscous, impl in (("explicit", "fishjax-explicit"), ("crank-nicolson", "fishjax-cn")):
                add(impl, nx, ny, b, fishjax_step(nx, ny, b, viscous, n, reps), jax=jax.__version__)
                layout = ("-1core", [idlest_core(usable_cores())]) if b == 1 else \
                    ("-processes", usable_cores())
                add(impl + layout[0], nx, ny, b,
                    fishjax_step_pinned(nx, ny, b, viscous, n, reps, layout[1]),
                    jax=jax.__version__)
            add("fft-pair", nx, ny, b, fft_pair(nx, ny, b, n, reps))
            if b == 1:
                add("fft-pair-1core", nx, ny, b, fishjax_step_pinned(
                    nx, ny, b, "fft", n, reps, [idlest_core(usable_cores())]))
            nn = max(2, n // 10)
            add("numpy-explicit", nx, ny, b, numpy_step(nx, ny, b, "explicit", nn, max(2, reps // 2)))
            add("numpy-cn", nx, ny, b, numpy_step(nx, ny, b, "crank-nicolson", nn, max(2, reps // 2)))
    if jaxcfd:
        cases = [[nx, ny, b, max(5, int(4e6 // (nx * ny * b))), reps] for nx, ny in GRIDS
                 for b in BATCHES]
        pinned = jaxcfd_records([c for c in cases if c[2] == 1], idlest_core(usable_cores()))
        for r in jaxcfd_records(cases) + pinned:
            add(r.pop("impl"), r.pop("nx"), r.pop("ny"), r.pop("batch"), r.pop("ns_per_cell_step"),
                jax=r.get("jax_version"))
    return records, bw


def best_of_rounds(rounds: list[tuple[list[dict], float]]) -> list[dict]:
    """Per (impl, grid, batch) the fastest round (the host's speed drifts by tens of
    per cent between minutes; every round's value is kept in ``rounds``), then the
    ``limit-*`` estimates from the best FFT pair and the best copy bandwidth."""
    by_key = {}
    for rnd, _ in rounds:
        for r in rnd:
            by_key.setdefault((r["impl"], r["nx"], r["ny"], r["batch"]), []).append(r)
    out = []
    for recs in by_key.values():
        best = dict(min(recs, key=lambda r: r["ns_per_cell_step"]))
        best["rounds"] = [r["ns_per_cell_step"] for r in recs]
        out.append(best)
    bw = max(b for _, b in rounds)
    for r in [r for r in out if r["impl"] in ("fft-pair", "fft-pair-1core")]:
        layout = r["impl"].removeprefix("fft-pair")
        for impl in ("fishjax-explicit", "fishjax-cn"):
            out.append({"impl": f"limit-{impl}{layout}", "nx": r["nx"], "ny": r["ny"],
                        "batch": r["batch"], "dtype": "float32", "copy_bandwidth_gbs": bw / 1e9,
                        "ns_per_cell_step": PAIRS[impl] * r["ns_per_cell_step"]
                        + TRAFFIC[impl] / bw * 1e9})
    return out


def main():
    if sys.argv[1:2] == ["--worker"]:
        nx, ny, share, viscous, n, reps = sys.argv[2:]
        return _worker(int(nx), int(ny), int(share), viscous, int(n), int(reps))
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-jaxcfd", action="store_true")
    ap.add_argument("--rounds", type=int, default=3,
                    help="repeat the whole comparison, report each row's fastest round")
    args = ap.parse_args()
    reps = 2 if args.quick else 5
    rounds = []
    for k in range(args.rounds):
        print(f"-- round {k + 1} of {args.rounds}", flush=True)
        rounds.append(measure(reps, not args.no_jaxcfd))
    records = best_of_rounds(rounds)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "fluid_step.json"), "w") as f:
        json.dump(records, f, indent=1)
    body = ("## Flow step (`benchmarks/fluid_step.py`)\n\nns per cell per time step, float32, "
            f"2 CPU cores, JAX {jax.__version__} (jax-cfd on JAX 0.4.28); B = batch (vmap), "
            "per-simulation cost; `-1core`: pinned to one core, `-processes`: one pinned "
            f"process per core; each row the fastest of {args.rounds} interleaved rounds. "
            "Measured " + time.strftime("%Y-%m-%d") + ".\n\n" + table(records))
    write_readme_section("fluid_step", body)
    print(table(records))


if __name__ == "__main__":
    main()
