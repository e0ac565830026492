"""``tissue-sim`` command line: simulate | demo (more subcommands arrive with later issues)."""

from __future__ import annotations

import argparse
import sys

from .core.data import DataError, read_trajectory_csv, write_csv
from .core.params import ParameterError
from .core.simulate import DEFAULT_STEP_S, InputError

USER_ERRORS = (DataError, ParameterError, InputError, KeyError, ValueError, OSError)


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .core import default_parameters, preset, simulate
    from .core.paramfile import load_parameters

    model = preset(args.model)
    params = load_parameters(args.params, model) if args.params else default_parameters(model)
    t, depth, _ = read_trajectory_csv(args.input)
    res = simulate(model, params, t, depth, max_step_s=args.max_step_s)
    write_csv(args.out, {"time_s": t, "depth_m": depth, "force_N": res.force_N})
    if not args.quiet:
        print(f"{args.out}: {t.size} samples, {model.name} with '{params.name}', peak force "
              f"{res.force_N.max():.6g} N")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from . import demo

    return demo.main(args.out_dir, quiet=args.quiet)


def build_parser() -> argparse.ArgumentParser:
    from .core.presets import PARAMETER_SET_NAMES, PRESET_NAMES

    p = argparse.ArgumentParser(prog="tissue-sim", description="Soft-tissue force models: simulate, demo.")
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("simulate", help="force for a depth history (CSV time_s,depth_m -> + force_N)")
    s.add_argument("--model", default="wiechert-nonlinear", help=f"preset: {', '.join(PRESET_NAMES)}")
    s.add_argument("--params", help=f"parameter set ({', '.join(PARAMETER_SET_NAMES)}) or YAML file")
    s.add_argument("--input", required=True, help="CSV with columns time_s,depth_m (or time_ms, depth_mm)")
    s.add_argument("--out", required=True, help="output CSV: time_s,depth_m,force_N")
    s.add_argument("--max-step-s", type=float, default=DEFAULT_STEP_S, help="largest model step (s)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_cmd_simulate)
    d = sub.add_parser("demo", help="the main job on an embedded default (no arguments needed)")
    d.add_argument("--out-dir", default="tissue-sim-demo", help="where plots go")
    d.add_argument("--quiet", action="store_true")
    d.set_defaults(func=_cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except USER_ERRORS as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"tissue-sim {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
