"""The ``fishjax`` command line: ``fishjax demo``, ``fishjax validate``."""

from __future__ import annotations

import argparse
import json
import sys


def _validate(args, extra) -> int:
    import jax

    jax.config.update("jax_enable_x64", True)
    from .validation import CASES, run_case

    if args.list or not args.case:
        for name, c in CASES.items():
            print(f"{name:24s} {c.summary}")
        return 0
    if args.case not in CASES:
        print(f"fishjax validate: unknown case {args.case!r}; `fishjax validate --list` "
              f"names the cases", file=sys.stderr)
        return 2
    c = CASES[args.case]
    p = argparse.ArgumentParser(prog=f"fishjax validate {args.case}")
    for opt, (typ, help_) in c.options.items():
        p.add_argument(f"--{opt.replace('_', '-')}", type=typ, help=help_, dest=opt)
    kw = {k: v for k, v in vars(p.parse_args(extra)).items() if v is not None}
    try:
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
    out = run_demo(out_dir=args.out, n=args.n, t_end=args.t_end)
    print(json.dumps(out))
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="fishjax", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="flow demo: double shear layer -> PNG + HDF5")
    d.add_argument("--out", default="fishjax-out", help="output folder")
    d.add_argument("--n", type=int, default=256, help="grid cells per side (even)")
    d.add_argument("--t-end", type=float, default=1.0, help="final time")
    d.set_defaults(func=_demo)
    v = sub.add_parser("validate", help="run a validation case and print its JSON result",
                       add_help=False)
    v.add_argument("case", nargs="?", help="case name (see --list)")
    v.add_argument("--list", action="store_true", help="list the cases")
    v.set_defaults(func=_validate)
    args, extra = parser.parse_known_args(argv)
    if args.command == "validate" and ("-h" in extra or "--help" in extra) and not args.case:
        v.print_help()
        return 0
    return args.func(args, extra)


if __name__ == "__main__":
    sys.exit(main())
