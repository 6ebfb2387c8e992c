"""Box-size and resolution study of the fixed cylinder at Re = 100 (`fishjax validate
cylinder-re100` runs one of these settings).

    python benchmarks/cylinder.py        # about 30 minutes on 2 cores

Writes ``benchmarks/results/cylinder.json`` and a table in ``benchmarks/README.md``.
"""

from __future__ import annotations

import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

from fishjax.validation import run_case  # noqa: E402

from fluid_step import write_readme_section  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
SETTINGS = [  # (D/h, Lx/D, Ly/D, kernel): the validation default (bilinear, 20, 32 x 16)
    # with its resolution and box neighbours, and the 4-point kernel for comparison
    (20, 32, 16, "peskin4"), (10, 32, 16, "peskin4"), (30, 32, 16, "peskin4"),
    (20, 32, 16, "bilinear"), (30, 32, 16, "bilinear"), (10, 32, 16, "bilinear"),
    (20, 24, 12, "bilinear"), (20, 48, 24, "bilinear"),
]


def main():
    out = os.path.join(HERE, "results", "cylinder.json")
    recs = json.load(open(out)) if os.path.exists(out) else []
    done = {(r["parameters"]["d_over_h"], r["parameters"]["lx"], r["parameters"]["ly"],
             r["parameters"]["kernel"]) for r in recs}
    for dh, lx, ly, kernel in SETTINGS:
        if (dh, float(lx), float(ly), kernel) in done:
            continue
        t0 = time.time()
        r = run_case("cylinder-re100", d_over_h=dh, lx=float(lx), ly=float(ly), kernel=kernel)
        r["wall_s"] = time.time() - t0
        recs.append(r)
        print(json.dumps(r), flush=True)
        json.dump(recs, open(out, "w"), indent=1)
    lines = ["## Cylinder at Re = 100 (`benchmarks/cylinder.py`)", "",
             "Fixed cylinder held by the multiplier, periodic box with a "
             "fringe on the x-edges (10% of Lx each, strength 2), t = 200 D/U, statistics over "
             "t > 100. Bands: St 0.160-0.175, C_D 1.30-1.46 (the spread of published results, docs/validation.md).", "",
             "| D/h | Lx/D x Ly/D | kernel | St | C_D mean | C_L amplitude | in bands | wall s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in recs:
        p, m = r["parameters"], r["metrics"]
        lines.append(f"| {p['d_over_h']} | {p['lx']:g} x {p['ly']:g} | {p['kernel']} | {m['strouhal']:.4f} | "
                     f"{m['cd_mean']:.3f} | {m['cl_amplitude']:.3f} | {'yes' if r['passed'] else 'no'} | "
                     f"{r['wall_s']:.0f} |")
    write_readme_section("cylinder", "\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
