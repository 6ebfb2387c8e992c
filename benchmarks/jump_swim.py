"""The default swimmer over four grids with the kernel's constraint and with the
jump-corrected one (``--jump-correction``, docs/method.md 3.6): U, E and C_ot at h_E =
1/128, 1/192, 1/256, 1/384, each grid's run exactly ``fishjax swim`` with its defaults but
the grid (box 4 x 2, t = 10, the default dt, float32, one core), and a Richardson limit
with the order fitted to the three finest grids.

    python benchmarks/jump_swim.py                # the runs not yet recorded (2 h, one core)
    python benchmarks/jump_swim.py --ingest H5 ...  # record finished `fishjax swim` run files
    python benchmarks/jump_swim.py --table        # redraw the table

Writes ``benchmarks/results/jump_swim.json`` (one record per run: the grid, the
constraint, the run's summary as its file stores it, the wall time where it was timed)
and the table ``jump-swim`` in benchmarks/README.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "jump_swim.json")
GRIDS = (128, 192, 256, 384)
QUANTITIES = (("U", "U"), ("E", "E_mean"), ("C_ot", "C_ot"),
              ("C_ot at the body's work", "C_ot_body"))


def _load() -> list:
    return json.load(open(OUT)) if os.path.exists(OUT) else []


def _record(path: str, wall_s=None) -> dict:
    """A run file's record: its grid and constraint from its stored setup, its summary."""
    import h5py

    with h5py.File(path, "r") as f:
        cfg = json.loads(f.attrs["config_json"])
        summary = json.loads(f.attrs["summary_json"])
    summary["C_ot_body"] = summary["E_f_body"] / summary["path_length"]
    return {"cells_per_length": cfg["cells_per_length"],
            "jump_correction": bool(cfg.get("jump_correction", False)),
            "summary": summary, "wall_s": wall_s, "date": time.strftime("%Y-%m-%d")}


def _save(records):
    json.dump(sorted(records, key=lambda r: (r["jump_correction"], r["cells_per_length"])),
              open(OUT, "w"), indent=1)


def run_missing():
    """Run each grid and constraint not yet recorded, one ``fishjax swim`` at a time."""
    exe = os.path.join(os.path.dirname(sys.executable), "fishjax")
    for jump in (False, True):
        for n in GRIDS:
            records = _load()
            if any(r["cells_per_length"] == n and r["jump_correction"] == jump for r in records):
                continue
            with tempfile.TemporaryDirectory() as tmp:
                out = os.path.join(tmp, "swim.h5")
                cmd = [exe, "swim", "--cells-per-length", str(n), "--t-end", "10", "--out", out,
                       "--no-plots"] + (["--jump-correction"] if jump else [])
                t0 = time.time()
                subprocess.run(cmd, check=True, capture_output=True)
                rec = _record(out, round(time.time() - t0, 1))
            _save(records + [rec])
            print(json.dumps(rec), flush=True)


def richardson(values: dict):
    """``(order, limit)`` from the three finest grids of `values` (cells -> value): the
    order p solving ``(f1 - f2) / (f2 - f3) = (h1^p - h2^p) / (h2^p - h3^p)`` by bisection
    on [0.2, 6] (NaN where no p there does), the limit ``f3 + (f3 - f2) h3^p / (h2^p -
    h3^p)``."""
    n1, n2, n3 = sorted(values)[-3:]
    f1, f2, f3 = values[n1], values[n2], values[n3]
    if (f1 - f2) * (f2 - f3) <= 0:
        return float("nan"), float("nan")
    target = (f1 - f2) / (f2 - f3)
    ratio = lambda p: (n1**-p - n2**-p) / (n2**-p - n3**-p)
    lo, hi = 0.2, 6.0
    if not min(ratio(lo), ratio(hi)) <= target <= max(ratio(lo), ratio(hi)):
        return float("nan"), float("nan")
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if (ratio(mid) - target) * (ratio(lo) - target) > 0 else (lo, mid)
    p = 0.5 * (lo + hi)
    return p, f3 + (f3 - f2) * n3**-p / (n2**-p - n3**-p)


def table():
    sys.path.insert(0, HERE)
    from fluid_step import write_readme_section

    records = _load()
    rows = ["| constraint | quantity | 1/128, 1/192, 1/256, 1/384 | fitted order (three finest) "
            "| limit | error at each grid | wall s at each grid |",
            "|---|---|---|---|---|---|---|"]
    for jump in (False, True):
        runs = {r["cells_per_length"]: r for r in records if r["jump_correction"] == jump}
        if not runs:
            continue
        walls = ", ".join("-" if runs[n]["wall_s"] is None else f"{runs[n]['wall_s']:.0f}"
                          for n in sorted(runs))
        for label, key in QUANTITIES:
            values = {n: runs[n]["summary"][key] for n in sorted(runs)}
            p, limit = richardson(values) if len(values) >= 3 else (float("nan"),) * 2
            errors = ", ".join(f"{100 * (v / limit - 1):+.1f}%" for v in values.values())
            rows.append(f"| {'jump-corrected' if jump else 'kernel'} | {label} "
                        f"| {', '.join(f'{v:.4g}' for v in values.values())} | {p:.2f} "
                        f"| {limit:.4g} | {errors} | {walls} |")
    write_readme_section("jump-swim", "\n".join(rows))


if __name__ == "__main__":
    if sys.argv[1:2] == ["--ingest"]:
        _save(_load() + [_record(p) for p in sys.argv[2:]])
    elif sys.argv[1:2] != ["--table"]:
        run_missing()
    table()
