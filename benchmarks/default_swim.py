"""`fishjax swim` with no flags, the default swimmer from rest to t = 10 (h = 0.025, h_E =
1/192, bilinear kernel at stride 2 x 2 with the jump correction, box 4 x 2, float32, the
default dt), timed, and its U, E and C_ot against the grid-converged limits of the grid
study to 1/384.

    python benchmarks/default_swim.py        # about 4 minutes of one core

Writes ``benchmarks/results/default_swim.json``: the command, the setup as run, the run's
summary, its wall time and host, and the errors against :data:`LIMITS`.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "results", "default_swim.json")

#: The calibrated body's grid-converged U, E and C_ot in the default box (docs/free_swimming.md,
#: "The grid study at 1/384"): Richardson over 1/192-1/384 of the default swimmer itself,
#: the jump-corrected constraint (benchmarks/jump_swim.py; the kernel's constraint's limits
#: agree within 0.9% in U, E to four digits and C_ot within 0.2%). C_ot is the body's
#: work: the flow's leaves out the sub-grid layer's dissipation (1-3%). Until the
#: correction became the default (2026-12-24) the limits were the kernel's (U 0.1891,
#: E 0.02204, C_ot 0.3178), and before that those of a study to 1/256 in box 3 x 1.5
#: (U 0.1773, E 0.0223, C_ot 0.335), which 1/384 contradicts.
LIMITS = {"U": 0.1874, "E": 0.02204, "C_ot_body": 0.3191,
          "source": "jump_swim.py, the jump-corrected constraint (the default), Richardson "
                    "over 1/192, 1/256, 1/384 with the fitted order, box 4 x 2, t = 10"}


def main():
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["fishjax", "swim", "--out", os.path.join(tmp, "swim.h5"), "--no-plots"]
        t0 = time.time()
        done = subprocess.run([os.path.join(os.path.dirname(sys.executable), cmd[0])] + cmd[1:],
                              capture_output=True, text=True, check=True)
        wall = time.time() - t0
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    summary["C_ot_body"] = summary["E_f_body"] / summary["path_length"]
    from fishjax.scene import SwimSetup
    setup = SwimSetup()
    rec = {"command": "fishjax swim (the defaults)",
           "setup": {"thickness": setup.thickness, "cells_per_length": setup.cells_per_length,
                     "kernel": setup.kernel, "coupling_stride": list(setup.coupling_stride),
                     "jump_correction": setup.jump_correction,
                     "box": list(setup.box), "alpha0": setup.alpha0, "t_end": setup.t_end,
                     "dtype": setup.dtype, "dt": summary["dt"]},
           "summary": {k: v for k, v in summary.items() if k not in ("h5", "plots")},
           "wall_s": round(wall, 1),
           "host": f"this {os.cpu_count()}-core machine, the command pinned to one core "
                   "(fishjax.workers.one_core)",
           "date": time.strftime("%Y-%m-%d"), "limits": LIMITS,
           "error": {"U": summary["U"] / LIMITS["U"] - 1, "E": summary["E_mean"] / LIMITS["E"] - 1,
                     "C_ot_body": summary["C_ot_body"] / LIMITS["C_ot_body"] - 1}}
    json.dump(rec, open(OUT, "w"), indent=1)
    print(json.dumps(rec))


if __name__ == "__main__":
    main()
