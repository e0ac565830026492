"""``tissue-sim`` command line: simulate | replay | record | golden | demo."""

from __future__ import annotations

import argparse
import sys

from .core.bag_read import BagError
from .core.data import DataError, read_trajectory_csv, write_csv
from .core.params import ParameterError
from .core.simulate import DEFAULT_STEP_S, InputError

USER_ERRORS = (DataError, ParameterError, InputError, BagError, KeyError, ValueError, OSError)


def _is_bag(path: str) -> bool:
    from pathlib import Path

    p = Path(path)
    return p.suffix == ".mcap" or (p.is_dir() and (any(p.glob("*.mcap")) or (p / "metadata.yaml").exists()))


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .core import default_parameters, preset, simulate
    from .core.paramfile import load_parameters

    model = preset(args.model)
    params = load_parameters(args.params, model) if args.params else default_parameters(model)
    columns = {}
    if _is_bag(args.input):  # a measurement bag: tool pose + measured wrench, like a measurement CSV
        from .core.replay import read_measurement_bag

        t, depth, measured = read_measurement_bag(args.input)
        columns["measured_force_N"] = measured
    else:
        t, depth, _ = read_trajectory_csv(args.input)
    res = simulate(model, params, t, depth, max_step_s=args.max_step_s)
    write_csv(args.out, {"time_s": t, "depth_m": depth, "force_N": res.force_N, **columns})
    if not args.quiet:
        print(f"{args.out}: {t.size} samples, {model.name} with '{params.name}', peak force "
              f"{res.force_N.max():.6g} N")
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    import json

    from .core.replay import plot_replay, replay_bag

    res = replay_bag(args.bag, tolerance_N=args.tolerance_n)
    print(f"{args.bag}: {res.summary()}")
    if args.plot:
        print(f"plot: {plot_replay(res, args.plot)}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"bag": str(args.bag), "passed": res.passed, "max_abs_N": res.max_abs_N, "rms_N": res.rms_N,
                       "first_divergence_s": res.first_divergence_s, "tolerance_N": res.tolerance_N,
                       "wrenches": int(res.time_s.size)}, fh, indent=2)
    return 0 if res.passed else 1


def _cmd_record(args: argparse.Namespace) -> int:
    import signal
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from .core.bag_write import BagWriter
    from .recorder import DEFAULT_TOPICS, Recorder, fetch_node_config

    rclpy.init()
    writer = BagWriter(args.out)
    node = Recorder(writer, args.topic or DEFAULT_TOPICS, flush_period_s=args.flush_period_s)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        cfg = fetch_node_config(node, ex, args.node, timeout_s=args.wait_node_s)
        if cfg is not None:
            writer.custom_data = cfg.custom_data()
        elif not args.quiet:
            print(f"tissue-sim record: {args.node} not found: no model in the bag (replay needs it)", flush=True)
        if not args.quiet:
            print(f"recording {', '.join(args.topic or DEFAULT_TOPICS)} -> {args.out} (Ctrl-C to stop)", flush=True)
        end = time.monotonic() + args.duration_s if args.duration_s else float("inf")
        while not stop and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
    except KeyboardInterrupt:
        pass
    finally:
        writer.close()
        node.destroy_node()
        rclpy.try_shutdown()
    if not args.quiet:
        print(f"{args.out}: {sum(node.counts.values())} messages ({node.counts})")
    return 0


def _cmd_golden(args: argparse.Namespace) -> int:
    from .golden import generate

    if not args.quiet:
        print(f"recording golden bags from tissue_force_node (sim time) into {args.out}")
    generate(args.out, args.only or None, quiet=args.quiet)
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
    s.add_argument("--input", required=True,
                   help="CSV with columns time_s,depth_m (or time_ms, depth_mm), or a measurement bag "
                        "(/tool/pose + /tissue/wrench)")
    s.add_argument("--out", required=True, help="output CSV: time_s,depth_m,force_N")
    s.add_argument("--max-step-s", type=float, default=DEFAULT_STEP_S, help="largest model step (s)")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=_cmd_simulate)
    r = sub.add_parser("replay", help="replay a bag against the core; exit 1 beyond tolerance")
    r.add_argument("bag", help="bag directory or .mcap file recorded by tissue-sim record / golden")
    r.add_argument("--tolerance-n", type=float, default=1e-6, help="largest |replayed - recorded| force (N)")
    r.add_argument("--plot", help="write a PNG of recorded vs replayed force")
    r.add_argument("--json", help="write the comparison as JSON")
    r.set_defaults(func=_cmd_replay)
    rc = sub.add_parser("record", help="record the live tool/wrench/link topics into a rosbag2 MCAP bag")
    rc.add_argument("--out", required=True, help="bag directory to create")
    rc.add_argument("--topic", action="append", help="topic to record (repeatable); default: tool, wrench, links")
    rc.add_argument("--duration-s", type=float, default=0.0, help="stop after this long (0: until Ctrl-C)")
    rc.add_argument("--node", default="/tissue_force_node", help="node whose configuration goes into the bag")
    rc.add_argument("--wait-node-s", type=float, default=2.0)
    rc.add_argument("--flush-period-s", type=float, default=0.25, help="chunk flush period (s)")
    rc.add_argument("--quiet", action="store_true")
    rc.set_defaults(func=_cmd_record)
    g = sub.add_parser("golden", help="(re)generate the golden regression bags from the real node")
    g.add_argument("--out", default="test/data/golden")
    g.add_argument("--only", action="append", help="scenario name (repeatable)")
    g.add_argument("--quiet", action="store_true")
    g.set_defaults(func=_cmd_golden)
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
