"""The ``fishjax`` command line: ``demo``, ``swim``, ``optimize``, ``refine``, ``verify``,
``report``, ``validate``."""

from __future__ import annotations

import argparse
import contextlib
import json
import re
import sys

import numpy as np

from .params import use_dtype


ALL_CORES_HELP = ("let XLA split each operation over every core (default on a CPU-only "
                  "host: the run is pinned to one core, which is faster for one simulation; "
                  "see fishjax.workers.one_core)")


def _cores(all_cores: bool):
    """The context a single-simulation command runs in: :func:`fishjax.workers.one_core`,
    or nothing with ``--all-cores``."""
    from .workers import one_core

    return contextlib.nullcontext() if all_cores else one_core()


def _validate(args, extra) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from .validation import CASES, run_case

    if args.list or not args.case:
        for name, c in CASES.items():
            print(f"{name:24s} {c.summary}")
        return 0
    if args.case not in CASES:
        import difflib

        near = difflib.get_close_matches(args.case, list(CASES), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        print(f"fishjax validate: unknown case {args.case!r}{hint}; `fishjax validate --list` "
              f"names the cases", file=sys.stderr)
        return 2
    c = CASES[args.case]
    p = argparse.ArgumentParser(prog=f"fishjax validate {args.case}")
    for opt, (typ, help_) in c.options.items():
        flag = f"--{opt.replace('_', '-')}"
        if typ is bool:
            p.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                           help=help_, dest=opt)
        elif typ is tuple:
            p.add_argument(flag, type=int, nargs=2, help=help_, dest=opt)
        else:
            p.add_argument(flag, type=typ, help=help_, dest=opt)
    kw = {k: v for k, v in vars(p.parse_args(extra)).items() if v is not None}
    try:
        with _cores(args.all_cores):
            res = run_case(args.case, **kw)
    except ValueError as e:
        print(f"fishjax validate {args.case}: {e}", file=sys.stderr)
        return 2
    print(json.dumps(res))
    return 0


def _demo(args, extra) -> int:
    from .demo import run_demo

    if extra:
        print(f"fishjax demo: unknown arguments {extra}", file=sys.stderr)
        return 2
    try:
        with _cores(args.all_cores):
            out = run_demo(out_dir=args.out, n=args.n, t_end=args.t_end)
    except ValueError as e:
        print(f"fishjax demo: {e}", file=sys.stderr)
        return 2
    print(json.dumps(out))
    return 0


def _toml(path) -> dict:
    """The settings of a TOML file (keys as the command's flags), or {} without one;
    ``ValueError`` for a missing or malformed file."""
    if not path:
        return {}
    import tomllib

    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as e:
        raise ValueError(f"config must be a readable TOML file; got {path!r} ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config must be valid TOML; {path!r}: {e}") from None


_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)


def _negative_values(argv: list[str]) -> list[str]:
    """``--flag -1e-4`` as ``--flag=-1e-4``: argparse takes a negative number in exponent
    form (or -inf, -nan) for an option, not a value."""
    out, i = [], 0
    while i < len(argv):
        tok = argv[i]
        if (tok.startswith("--") and "=" not in tok and i + 1 < len(argv)
                and _NUMBER.match(argv[i + 1])):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
        else:
            out.append(tok)
            i += 1
    return out


def _swim(args, extra) -> int:
    import dataclasses

    from .params import check_known
    from .scene import SwimSetup, field_help
    from .plots import plot_swim
    from .swim import run_swim, stored_setup

    fields = {f.name: f for f in dataclasses.fields(SwimSetup)}
    p = argparse.ArgumentParser(prog="fishjax swim", description="Run a free-swimming or "
                                "fixed-bias scene; writes HDF5, a wake PNG and a trajectory PNG.")
    p.add_argument("--config", help="TOML file whose keys are the options below")
    p.add_argument("--restart", help="continue this HDF5 run file from its last snapshot, with "
                   "its stored parameters (only --t-end and --out may change; it writes into "
                   "the file itself unless --out names a new one)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--allow-unstable-dt", action="store_true",
                   help="warn instead of failing when dt exceeds the preflight estimate")
    p.add_argument("--no-plots", action="store_true", help="skip the wake and trajectory PNGs")
    p.add_argument("--all-cores", action="store_true", help=ALL_CORES_HELP)
    for name, f in fields.items():
        if name == "box":
            p.add_argument("--box", type=float, nargs=2, metavar=("LX", "LY"), help=field_help(name))
        elif name == "coupling_stride":
            p.add_argument("--coupling-stride", type=int, nargs=2, metavar=("ALONG", "WITHIN"),
                           dest=name, help=field_help(name))
        elif f.type == "bool":
            p.add_argument(f"--{name.replace('_', '-')}", action=argparse.BooleanOptionalAction,
                           dest=name, help=field_help(name))
        else:
            typ = {"int": int, "float": float, "str": str}.get(
                str(f.type).split("|")[0].strip(), float)
            p.add_argument(f"--{name.replace('_', '-')}", type=typ, dest=name,
                           help=field_help(name))
    ns = p.parse_args(_negative_values(extra))
    try:
        values = _toml(ns.config)
        check_known(f"config keys in {ns.config} (options of fishjax swim)", values, fields)
        values.update({k: v for k, v in vars(ns).items() if k in fields and v is not None})
        for pair in ("box", "coupling_stride"):
            if pair in values:
                values[pair] = tuple(values[pair])
        if ns.restart:
            values = {**dataclasses.asdict(stored_setup(ns.restart)), "dt": None,
                      "cg_iterations": None, "out": ns.restart, **values}
        use_dtype(values.get("dtype"))
        setup = SwimSetup(**values)
        with _cores(ns.all_cores):
            summary = run_swim(setup, restart=ns.restart, strict_dt=not ns.allow_unstable_dt,
                               overwrite=ns.overwrite)
    except ValueError as e:
        print(f"fishjax swim: {e}", file=sys.stderr)
        return 2
    if not ns.no_plots:
        summary["plots"] = plot_swim(setup.out)
    summary["h5"] = setup.out
    print(json.dumps(summary))
    return 0


def _optimize(args, extra) -> int:
    from .tracking import (BEFORE_SETTING, INTEGER_SETTINGS, PRESETS, SETTING_HELP, resume_setup,
                           tracking_setup)
    from .evaluation import make_population_evaluator
    from .optimize import optimize
    from .scene import FIELD_HELP

    p = argparse.ArgumentParser(prog="fishjax optimize", description="U-NSGA-III over the six "
                                "PID gains; the whole population is one batched rollout.")
    p.add_argument("--preset", default="quick", choices=sorted(PRESETS),
                   help="quick: the study's scene at h_E = 1/128, about 8 minutes on 2 CPU "
                        "cores; study: the reduced tracking study of docs/tracking_study.md; "
                        "paper: the seed's scale (a GPU's work)")
    p.add_argument("--out", default="fishjax-out/run.h5", help="HDF5 run file (resumed if it exists)")
    p.add_argument("--config", help="TOML file of settings (keys as the flags below)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes on this machine (a local Dask cluster, one worker "
                        "pinned per core; default: every usable core on a CPU-only host, 1 on "
                        "a GPU host; 1: evaluate in this process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="evaluate on an existing Dask cluster, e.g. tcp://host:8786 (a "
                        "dask-jobqueue SLURMCluster's; docs/cluster.md)")
    p.add_argument("--cpu-devices", type=int, default=None,
                   help="split the population over N CPU devices (threads); set before JAX "
                        "starts, ignored on GPU hosts, where all GPUs are used")
    for name, value in tracking_setup().items():      # one flag per setting, typed by its default
        if name == "preset":
            continue
        what = f"{SETTING_HELP.get(name) or FIELD_HELP[name]}; default: the preset's"
        if isinstance(value, list):
            integer = all(isinstance(v, int) for v in value)
            p.add_argument(f"--{name.replace('_', '-')}", type=int if integer else float,
                           nargs=2, dest=name, help=what,
                           metavar=("ALONG", "WITHIN") if integer else ("X", "Y"))
        elif isinstance(value, bool):
            p.add_argument(f"--{name.replace('_', '-')}", action=argparse.BooleanOptionalAction,
                           dest=name, help=what)
        else:
            typ = (str if isinstance(value, str) else
                   int if isinstance(value, int) or name in INTEGER_SETTINGS else float)
            p.add_argument(f"--{name.replace('_', '-')}", type=typ, dest=name, help=what)
    ns = p.parse_args(_negative_values(extra))
    if ns.cpu_devices:
        import os
        flag = f"--xla_force_host_platform_device_count={ns.cpu_devices}"
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()
    try:
        over = _toml(ns.config)
        over.update({k: v for k, v in vars(ns).items()
                     if v is not None and k not in ("preset", "out", "config", "no_progress",
                                                    "cpu_devices", "workers",
                                                    "scheduler")})
        use_dtype(over.get("dtype"))
        cfg = resume_setup(ns.out, tracking_setup(ns.preset, **over))
        if ns.workers is not None and ns.scheduler is not None:
            raise ValueError("--workers and --scheduler choose two ways to evaluate; give one")
        if ns.scheduler is not None:
            from distributed import Client

            from .evaluation import dask_evaluator

            client = Client(ns.scheduler)
            evaluate = dask_evaluator(cfg, client)
            evaluate.close = client.close
        else:
            evaluate = make_population_evaluator(cfg, workers=ns.workers)
        import os
        os.makedirs(os.path.dirname(os.path.abspath(ns.out)), exist_ok=True)
        try:
            X, F, infeasible = optimize(evaluate, ns.out, pop_size=cfg["pop_size"],
                                        n_gen=cfg["n_gen"], seed=cfg["seed"],
                                        config={**cfg, "dt": evaluate.dt},
                                        progress=not ns.no_progress,
                                        before=BEFORE_SETTING)
        finally:
            evaluate.close()
    except ValueError as e:
        print(f"fishjax optimize: {e}", file=sys.stderr)
        return 2
    best = int(np.argmin(np.where(infeasible == 0, F[:, 0], np.inf)))
    print(json.dumps({"out": ns.out, "final_population": len(X), "infeasible": int(infeasible.sum()),
                      "min_tracking_error": float(F[best, 0]), "best_genome": X[best].tolist()}))
    return 0


def _refine(args, extra) -> int:
    from .gradients import METHODS, MODES, refine_run
    from .tracking import stored_dtype

    p = argparse.ArgumentParser(prog="fishjax refine", description="Refine the front of a run "
                                "file by gradient steps (optax) through the closed-loop rollout; "
                                "appends every step to the file (resumable).")
    p.add_argument("run", help="HDF5 run file written by fishjax optimize")
    p.add_argument("--method", default="mgd", choices=METHODS,
                   help="mgd: along a direction that lowers all three objectives (default); "
                        "weighted: weighted sum; chebyshev: augmented Chebyshev; both with "
                        "each member's own weights, toward the ideal point")
    p.add_argument("--steps", type=int, default=10, help="gradient steps (default 10; >= 0)")
    p.add_argument("--learning-rate", type=float, default=0.02, dest="learning_rate",
                   help="step in gains scaled to [0, 1] by their bounds (default 0.02; > 0)")
    p.add_argument("--clip", type=float, default=1.0,
                   help="clip of each member's gradient norm (default 1; > 0)")
    p.add_argument("--mode", default="forward", choices=MODES,
                   help="forward (jacfwd, default) or reverse (jacrev, checkpointed) mode")
    p.add_argument("--group", default="refine",
                   help="HDF5 group of the file the refinement goes to (default refine, the "
                        "one fishjax report draws)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--all-cores", action="store_true", help=ALL_CORES_HELP)
    ns = p.parse_args(_negative_values(extra))
    use_dtype(stored_dtype(ns.run))
    try:
        with _cores(ns.all_cores):
            summary = refine_run(ns.run, method=ns.method, steps=ns.steps,
                                 learning_rate=ns.learning_rate, clip=ns.clip, mode=ns.mode,
                                 group=ns.group, progress=not ns.no_progress)
    except ValueError as e:
        print(f"fishjax refine: {e}", file=sys.stderr)
        return 2
    print(json.dumps(summary))
    return 0


def _verify(args, extra) -> int:
    from .tracking import stored_dtype
    from .verification import verify_run

    p = argparse.ArgumentParser(prog="fishjax verify", description="Re-evaluate the front of "
                                "a run file at a smaller time step (and optionally another grid): "
                                "how far its objectives are from converged; appended to the file "
                                "(resumable).")
    p.add_argument("run", help="HDF5 run file written by fishjax optimize")
    p.add_argument("--dt-factor", type=float, default=4.0, dest="dt_factor",
                   help="the run's dt over the verification's (default 4; > 0)")
    p.add_argument("--count", type=int, default=None,
                   help="members to re-evaluate: the lowest e, C_ot and E first, then by e "
                        "(default: the whole front; >= 1)")
    p.add_argument("--cells-per-length", type=int, default=None, dest="cells_per_length",
                   help="another grid for the verification (default: the run's)")
    p.add_argument("--dtype", default=None, choices=("float32", "float64"),
                   help="another dtype for the verification (default: the run's)")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes (default 1: this process; as fishjax optimize's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--all-cores", action="store_true", help=ALL_CORES_HELP)
    ns = p.parse_args(_negative_values(extra))
    overrides = {k: getattr(ns, k) for k in ("cells_per_length", "dtype")
                 if getattr(ns, k) is not None}
    use_dtype(ns.dtype or stored_dtype(ns.run))
    try:
        with _cores(ns.all_cores or ns.workers > 1):
            summary = verify_run(ns.run, ns.dt_factor, overrides, ns.count, ns.workers,
                                 progress=not ns.no_progress)
    except (OSError, KeyError, ValueError) as e:
        print(f"fishjax verify: {e}", file=sys.stderr)
        return 2
    print(f"{'member':>7} " + " ".join(f"{n + ' run':>10} {n:>10} {'change':>8}"
                                       for n in ("e", "C_ot", "E")), file=sys.stderr)
    for k, a, b, c in zip(summary["members"], summary["F_run"], summary["F"],
                          summary["change"]):
        print(f"{k:>7} " + " ".join(f"{x:10.4g} {y:10.4g} {100 * z:+7.2f}%"
                                   for x, y, z in zip(a, b, c)), file=sys.stderr)
    print(json.dumps(summary))
    return 0


def _report(args, extra) -> int:
    from .report import make_report
    from .tracking import stored_dtype

    p = argparse.ArgumentParser(prog="fishjax report", description="Figures of a run file "
                                "(Pareto front, correlations, k_p vs error, trajectories).")
    p.add_argument("run", help="HDF5 run file written by fishjax optimize")
    p.add_argument("--out", help="output folder (default: RUN_report next to the file)")
    p.add_argument("--trajectories", action="store_true",
                   help="re-simulate the min-error and min-energy controllers (Fig. 5)")
    p.add_argument("--all-cores", action="store_true", help=ALL_CORES_HELP)
    ns = p.parse_args(extra)
    use_dtype(stored_dtype(ns.run))
    try:
        with _cores(ns.all_cores or not ns.trajectories):
            summary = make_report(ns.run, ns.out, trajectories=ns.trajectories)
    except (OSError, KeyError, ValueError) as e:
        print(f"fishjax report: cannot read {ns.run}: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in summary.items() if k != "config"}))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="fishjax", description="fishjax: soft robotic fish with muscle-like active strain in "
        "incompressible flow, and multi-objective PID controller optimisation. "
        "`fishjax COMMAND --help` describes each command's options.")
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="flow demo: double shear layer -> PNG + HDF5")
    d.add_argument("--out", default="fishjax-out", help="output folder (default fishjax-out)")
    d.add_argument("--n", type=int, default=256, help="grid cells per side (default 256; even, >= 16)")
    d.add_argument("--t-end", type=float, default=1.0, help="final time (default 1.0; > 0)")
    d.add_argument("--all-cores", action="store_true", help=ALL_CORES_HELP)
    d.set_defaults(func=_demo)
    r = sub.add_parser("report", help="figures of an optimisation run file", add_help=False)
    r.set_defaults(func=_report)
    f = sub.add_parser("refine", help="gradient refinement of a run file's front (appended)",
                       add_help=False)
    f.set_defaults(func=_refine)
    c = sub.add_parser("verify", help="a run file's front at a smaller dt (appended)",
                       add_help=False)
    c.set_defaults(func=_verify)
    o = sub.add_parser("optimize", help="U-NSGA-III over the PID gains -> HDF5 run file",
                       add_help=False)
    o.set_defaults(func=_optimize)
    w = sub.add_parser("swim", help="free-swimming / fixed-bias scene -> HDF5 + PNGs",
                       add_help=False)
    w.set_defaults(func=_swim)
    v = sub.add_parser("validate", help="run a validation case and print its JSON result",
                       add_help=False)
    v.add_argument("case", nargs="?", help="case name (see --list)")
    v.add_argument("--list", action="store_true", help="list the cases")
    v.add_argument("--all-cores", action="store_true", help=ALL_CORES_HELP)
    v.set_defaults(func=_validate)
    args, extra = parser.parse_known_args(argv)
    if args.command == "validate" and ("-h" in extra or "--help" in extra) and not args.case:
        v.print_help()
        return 0
    if args.command in ("swim", "optimize", "refine", "report", "verify"):
        rest = list(argv if argv is not None else sys.argv[1:])
        rest.remove(args.command)
        return args.func(args, rest)
    return args.func(args, extra)


if __name__ == "__main__":
    sys.exit(main())
