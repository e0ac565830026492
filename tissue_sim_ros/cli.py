"""``tissue-sim`` command line.

Simulate | fit | diagnose | synth | replay | record | golden | demo.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys

from tissue_sim_ros.errors import ConfigurationError, OutputError, TissueSimError


def _say(args: argparse.Namespace, text: str, flush: bool = False) -> None:
    """Print ``text`` unless ``--quiet``."""
    if not args.quiet:
        print(text, flush=flush)


def _write_json(path: str, doc: dict, **options) -> None:
    """Write ``doc`` to ``path``; OutputError when it cannot be written."""
    import json

    try:
        with open(path, 'w', encoding='utf-8') as fh:
            json.dump(doc, fh, indent=2, **options)
    except OSError as exc:
        raise OutputError(f'{path}: cannot write: {exc.strerror or exc}') from None


def _is_bag(path: str) -> bool:
    from pathlib import Path

    p = Path(path)
    return p.suffix == '.mcap' or (
        p.is_dir() and (any(p.glob('*.mcap')) or (p / 'metadata.yaml').exists())
    )


def _cmd_simulate(args: argparse.Namespace) -> int:
    from tissue_sim_ros.core import default_parameters, preset, simulate
    from tissue_sim_ros.core.io.data import read_trajectory_csv, write_csv
    from tissue_sim_ros.core.io.paramfile import load_parameters

    model = preset(args.model)
    params = load_parameters(args.params, model) if args.params else default_parameters(model)
    columns = {}
    if _is_bag(
        args.input
    ):  # a measurement bag: tool pose + measured wrench, like a measurement CSV
        from tissue_sim_ros.core.io.replay import read_measurement_bag

        t, depth, measured = read_measurement_bag(args.input)
        columns['measured_force_N'] = measured
    else:
        t, depth, _ = read_trajectory_csv(args.input)
    if args.add or args.set:
        return _simulate_with_effects(args, params, t, depth, columns)
    res = simulate(model, params, t, depth, max_step_s=args.max_step_s)
    write_csv(args.out, {'time_s': t, 'depth_m': depth, 'force_N': res.force_N, **columns})
    _say(args, f"{args.out}: {t.size} samples, {model.name} with '{params.name}', "
               f'peak force {res.force_N.max():.6g} N')
    return 0


def _name_values(pairs: list[str] | None) -> dict:
    """``["tau_sensor=0.05", ...]`` -> ``{"tau_sensor": 0.05}``; a clear error otherwise."""
    out = {}
    for text in pairs or ():
        name, sep, value = text.partition('=')
        try:
            out[name.strip()] = float(value)
        except ValueError:
            sep = ''
        if not sep or not name.strip():
            raise ConfigurationError(f'--set {text!r}: expected NAME=VALUE (SI units)')
    return out


def _simulate_with_effects(args: argparse.Namespace, params, t, depth, columns: dict) -> int:
    """``simulate --add EFFECT``: the preset's (or --params) values, effects at their starts.

    ``t``, ``depth`` and ``columns`` (a bag's measured force) as ``_cmd_simulate`` read them.
    """
    from tissue_sim_ros.core.identification.effect_api import DataScale, declared_parameter
    from tissue_sim_ros.core.identification.effects import ModelSpec, parameters_for
    from tissue_sim_ros.core.io.data import write_csv
    from tissue_sim_ros.core.io.experiment import Experiment
    import numpy as np

    spec = ModelSpec(args.model, tuple(args.add or ()))
    built = spec.build()
    ex = Experiment('S1', Path(args.input).stem, 0, t, depth,
                    columns.get('measured_force_N', np.zeros_like(t)), args.input)
    values = dict(params.values())
    scale = DataScale.of([ex])
    for n in built.parameter_names:
        if n not in values and declared_parameter(n) is not None:
            values[n] = declared_parameter(n).start_value(scale)
    given = _name_values(args.set)
    unknown = sorted(set(given) - set(built.parameter_names))
    if unknown:
        raise ConfigurationError(f'--set {unknown}: not parameters of {spec.name} (it has'
                                 f' {", ".join(built.parameter_names)})')
    values.update(given)
    missing = [n for n in built.parameter_names if n not in values]
    if missing:
        raise ConfigurationError(f'{spec.name} needs values for {missing}: give them with'
                                 ' --set NAME=VALUE')
    ps = parameters_for(built, values, spec.name)
    (force,) = built.simulate(ps, [ex], max_step_s=args.max_step_s)
    write_csv(args.out, {'time_s': t, 'depth_m': depth, 'force_N': force, **columns})
    _say(args, f'{args.out}: {t.size} samples, {spec.name} with '
               + ', '.join(f'{n}={values[n]:.4g}' for n in built.parameter_names)
               + f'; peak force {force.max():.6g} N')
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from tissue_sim_ros.batch.report import write_batch_report
    from tissue_sim_ros.batch.runner import run_batch
    from tissue_sim_ros.batch.summary import rows, write_tables

    out = Path(args.out)
    res = run_batch(args.batch_command, args.inputs, out, args.extra, args.scheduler,
                    args.workers, None if args.quiet else (lambda m: print(m, flush=True)))
    table = rows(res.records)
    written = write_tables(table, out)
    how = (f'{len(res.records)} inputs, {res.skipped} skipped as current, '
           f'{len(res.failed)} failed' + (f', {len(res.diverged)} diverged'
                                          if args.batch_command == 'replay' else '')
           + f'; {res.cluster or "nothing to run"}; {res.seconds:.1f} s')
    page = write_batch_report(table, args.batch_command, out, how)
    print(f'batch {args.batch_command}: {how}')
    for rec in res.failed:
        print(f'  failed: {rec["input"]}: {rec["error"]}')
    for rec in res.diverged:
        print(f'  diverged: {rec["input"]} (log {rec["log"]})')
    print(f'table: {", ".join(str(p) for p in written)}; report: {page}')
    return 1 if res.failed or res.diverged else 0


def _cmd_replay(args: argparse.Namespace) -> int:
    # the effect layer makes the presets know PRESET+EFFECT models a node ran
    from tissue_sim_ros.core.identification import effects  # noqa: F401
    from tissue_sim_ros.core.io.replay import plot_replay, replay_bag

    res = replay_bag(args.bag, tolerance_N=args.tolerance_n, mode=args.mode)
    print(f'{args.bag}: {res.summary()}')
    for note in res.notes:
        print(f'  note: {note}')
    if args.plot:
        print(f'plot: {plot_replay(res, args.plot)}')
    if args.json:
        _write_json(args.json, {'bag': str(args.bag), **res.as_dict()})
    return 0 if res.passed else 1


def _cmd_link_report(args: argparse.Namespace) -> int:
    from tissue_sim_ros.core.io.link_report import link_config, read_link_events, write_link_report

    topic, events = read_link_events(args.bag, args.topic)
    config = (link_config(args.preset, args.params)
              if args.preset is not None or args.params is not None else None)
    doc = write_link_report(events, args.out, config, title=f'{Path(args.bag).name} {topic}')
    got, want = doc['delivered'], doc['configured']
    print(f'{args.bag} {topic}: {got["messages"]} messages, delivered {got["mean_ms"]:.1f}'
          f' +- {got["sd_ms"]:.1f} ms (p99 {got["p99_ms"]:.1f}), loss {100 * got["loss"]:.2f} %'
          f' in {got["loss_runs"]} runs, {got["order_violations"]} order violations')
    if want is not None:
        from tissue_sim_ros.core.runtime.link_stats import agreement_lines

        print(f'  configured: {want["mean_ms"]:.1f} +- {want["sd_ms"]:.1f} ms'
              f' (p99 {want["p99_ms"]:.1f}), loss {100 * want["loss"]:.2f} %')
        span = events[-1, 1] - events[0, 1]
        for line in agreement_lines(doc['agreement'], span):
            print('  ' + line)
    print(f'report: {Path(args.out) / "link_report.png"}')
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    import signal
    import time

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from tissue_sim_ros.core.io.bag_write import BagWriter
    from tissue_sim_ros.nodes.common.params import spin_resiliently
    from tissue_sim_ros.nodes.common.realtime import make_executor
    from tissue_sim_ros.nodes.recorder import DEFAULT_TOPICS, fetch_node_config, Recorder

    rclpy.init()
    writer = BagWriter(args.out)
    node = Recorder(writer, args.topic or DEFAULT_TOPICS, flush_period_s=args.flush_period_s)
    # the EventsExecutor where rclpy has it: a take and callback cost ~22 us there, ~112 us in
    # the SingleThreadedExecutor (bench_messages), and the recorder takes ~3 kHz; under the
    # exact-replay test's two CPU hogs it received 1 932 of ~3 300 wrenches with the latter
    ex = make_executor('auto')
    ex.add_node(node)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    try:
        cfg, until = None, time.monotonic() + args.wait_node_s
        while cfg is None and time.monotonic() < until:  # a busy node may miss one request
            cfg = fetch_node_config(node, ex, args.node,
                                    timeout_s=max(0.1, until - time.monotonic()))
        if cfg is not None:
            writer.custom_data.update(cfg.custom_data())
        elif not args.quiet:
            print(
                f'tissue-sim record: {args.node} not found: no model in the bag (replay needs it)',
                flush=True,
            )
        _say(args, f'recording {", ".join(args.topic or DEFAULT_TOPICS)} -> {args.out} '
                   '(Ctrl-C to stop)', flush=True)
        end = time.monotonic() + args.duration_s if args.duration_s else float('inf')
        spin_resiliently(node, ex, until=lambda: bool(stop) or time.monotonic() >= end)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        writer.close()
        node.destroy_node()
        rclpy.try_shutdown()
    _say(args, f'{args.out}: {sum(node.counts.values())} messages ({node.counts})')
    return 0


def _cmd_golden(args: argparse.Namespace) -> int:
    if args.from_bag:
        from tissue_sim_ros.core.io.regression import case_from_bag

        if not args.name:
            raise ConfigurationError('golden --from BAG needs --name NAME (the case to write)')
        _say(args, f'checking {args.from_bag} and writing the regression case '
                   f'{args.out}/{args.name} ...')
        case = case_from_bag(args.from_bag, args.out, args.name, span_s=args.span_s,
                             start_s=args.start_s, overwrite=args.overwrite)
        _say(args, case.summary())
        return 0
    from tissue_sim_ros.demo.golden import generate

    _say(args, f'recording golden bags from tissue_force_node (sim time) into {args.out}')
    generate(args.out, args.only or None, quiet=args.quiet)
    return 0


def _phantom_folders(paths: list[str]) -> list:
    """Phantom folders among ``paths``: a folder with test CSVs, or a root holding such."""
    from pathlib import Path

    from tissue_sim_ros.core.io.data import DataError

    out = []
    for p in map(Path, paths):
        if not p.is_dir():
            raise DataError(f'{p}: not a folder (a phantom folder or the database root)')
        if any(p.glob('*.csv')):
            out.append(p)
        else:
            subs = sorted(d for d in p.iterdir() if d.is_dir() and any(d.glob('*.csv')))
            if not subs:
                raise DataError(f'{p}: no test CSVs in it or in its sub-folders')
            out.extend(subs)
    return out


def _cmd_materials(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    from tissue_sim_ros.core.identification.materials import characterise, STRESS_MEASURES
    from tissue_sim_ros.core.io.data import DataError
    from tissue_sim_ros.core.io.phantom import read_stress_strain_folder

    published = None
    pub_path = args.published
    if pub_path is None:  # the database's own table beside the phantom folders
        for d in map(Path, args.dirs):
            for cand in (d / 'hyperelastic_parameters.json',
                         d.parent / 'hyperelastic_parameters.json'):
                if cand.is_file():
                    pub_path = str(cand)
                    break
            if pub_path:
                break
    if pub_path:
        try:
            published = json.loads(Path(pub_path).read_text(encoding='utf-8'))
        except (OSError, json.JSONDecodeError) as exc:
            raise DataError(f'{pub_path}: cannot read the published table: {exc}') from None
    measures = STRESS_MEASURES if args.stress == 'both' else (args.stress,)
    doc = {'stress': args.stress, 'published': pub_path, 'phantoms': {}}
    folders = _phantom_folders(args.dirs)
    for i, folder in enumerate(folders, 1):
        tests = read_stress_strain_folder(folder)
        entry = {}
        for m in measures:
            r = characterise(tests, m, published, name=folder.name)
            entry[m] = r.as_dict()
            worst = max((v.get('S_ratio_to_published', 0.0) for v in r.laws.values()),
                        default=0.0)
            repro = [v['reproduced_ratio'] for v in r.laws.values() if 'reproduced_ratio' in v]
            sel = r.selection
            held = sel['laws'][r.best_law]['held_out_kPa'] if r.best_law in sel['laws'] \
                else float('nan')
            pub_held = (f", held out {sel['published_choice']['held_out_kPa']:.3g} kPa"
                        if 'published_choice' in sel else '')
            _say(args, f'[{i}/{len(folders)}] {folder.name} ({m}, {len(tests)} tests, '
                       f'{r.seconds:.1f} s): best law {r.best_law} (held out {held:.3g} kPa;'
                       f' database: {r.best_law_published or "-"}{pub_held}; lowest AIC'
                       f' {r.best_law_by_aic}); '
                       + (f'published S reproduced {min(repro):.4f}-{max(repro):.4f}x, ours '
                          f'<= {worst:.4f}x published; ' if repro else '')
                       + f"samples CV {r.specimens.get('cv_percent', float('nan')):.1f} %",
                 flush=True)
        first = entry[measures[0]]
        refused = {k: v['refused'] for k, v in first['selection']['laws'].items() if v['refused']}
        chosen = first['selection']['laws'].get(first['best_law'])
        if chosen:
            _say(args, f"    {first['best_law']} (95 % jackknife intervals over the tests; kPa"
                       ' for moduli): ' + ', '.join(
                           f'{n} {v:.4g} [{lo:.4g}, {hi:.4g}]' for (n, v), (lo, hi) in zip(
                               chosen['parameters'].items(), chosen['interval_95'].values())))
        if refused:
            _say(args, '    refused: ' + '; '.join(
                f'{k} ({", ".join(v)})' for k, v in refused.items()))
        _say(args, f"    specimens: {first['specimens']['summary']}")
        if first['identifiability']['not_identifiable']:
            _say(args, '    not identifiable from this protocol ('
                       f"{first['identifiability']['protocol']}): "
                       + '; '.join(f'{k} (needs {v})' for k, v in
                                   first['identifiability']['not_identifiable'].items()))
        doc['phantoms'][folder.name] = entry[measures[0]] if len(measures) == 1 else entry
        if args.report:
            from tissue_sim_ros.core.identification.report import materials_png

            png = materials_png(tests, entry, Path(args.report) / f'{folder.name}.png')
            _say(args, f'    figure: {png}')
    _write_json(args.json, doc)
    _say(args, f'wrote {args.json}')
    return 0


def _load_data(path: str):
    from pathlib import Path

    from tissue_sim_ros.core.io.data import read_measurements_csv
    from tissue_sim_ros.core.io.experiment import Experiment

    if _is_bag(path):
        from tissue_sim_ros.core.io.replay import read_measurement_bag

        t, d, f = read_measurement_bag(path)
        return [Experiment(Path(path).name, 'bag', 0, t, d, f, str(path))]
    if Path(path).is_dir():
        from tissue_sim_ros.core.io.phantom import read_phantom_folder
        from tissue_sim_ros.core.io.uniaxial import is_uniaxial_folder, read_uniaxial_folder

        if is_uniaxial_folder(path):  # clamped stretch tests: strain and stress, per unit
            return read_uniaxial_folder(path)
        return read_phantom_folder(path)
    return read_measurements_csv(path)


def _spec(args):
    from tissue_sim_ros.core.identification.effects import ModelSpec

    spec = ModelSpec.from_yaml(args.spec) if args.spec else ModelSpec(args.model)
    for e in args.add or ():
        spec = spec.plus(e)
    return spec


def _progress(args):
    return None if args.quiet else (lambda msg: print(msg, flush=True))


def _cmd_fit(args: argparse.Namespace) -> int:
    from tissue_sim_ros.core.identification.fitting import check_optimum, fit
    from tissue_sim_ros.core.identification.starts import describe_starts

    data = _load_data(args.data)
    spec = _spec(args)
    res = fit(spec, data, cost=args.cost, starts=args.starts, progress=_progress(args))
    if not args.quiet:
        print(
            f'{spec.name}: RMSE {res.rmse_N:.4g} N (mean of per-experiment RMSE) in'
            f' {res.elapsed_s:.1f} s; {describe_starts(res.starts)}'
        )
        for p in res.params:
            print(
                f'  {p.name:<10} {p.value:12.5g} {p.unit:<8} +-'
                f' {res.std_error.get(p.name, float("nan")):.3g}'
            )
        for f in res.flags:
            print(f'  ! {f}')
    out = res.to_json()
    if args.check_optimum:
        if not args.quiet:
            print(f'checking the optimum from {args.check_optimum} starts ...', flush=True)
        check = check_optimum(res, data, starts=args.check_optimum, cost=args.cost)
        out['optimum_check'] = check.as_dict()
        print(f'optimum check: {check.describe()}')
    if args.json:
        _write_json(args.json, out)
    if args.report:
        from tissue_sim_ros.core.identification.diagnosis import Diagnosis
        from tissue_sim_ros.core.identification.report import write_report

        d = Diagnosis(spec, res, float('nan'), [], [], {}, [], None, f'fit of {spec.name}')
        print(f'report: {write_report(args.report, data, [d])}')
    return 0


def _cmd_diagnose(args: argparse.Namespace) -> int:
    from tissue_sim_ros.core.identification.diagnosis import diagnose, diagnose_iteratively

    data = _load_data(args.data)
    spec = _spec(args)
    focus = {'only': _effect_ids(args.only_effects), 'skip': _effect_ids(args.skip_effects)}
    if args.iterate:
        rounds = diagnose_iteratively(spec, data, starts=args.starts, progress=_progress(args),
                                      **focus)
    else:
        rounds = [diagnose(spec, data, starts=args.starts, progress=_progress(args), **focus)]
    d = rounds[-1] if args.iterate else rounds[0]
    if not args.quiet:
        for i, r in enumerate(rounds):
            print(
                f'round {i}: {r.spec.name}: RMSE {r.baseline.rmse_N:.4g} N -> recommended'
                f' {r.recommended}'
            )
            if r.residual_signature:
                top = r.residual_signature[0]
                print(f'  its residual is most like {top["text"]}'
                      f' ({100 * top["share"]:.0f} % of its sum of squares)')
    if args.json:
        doc = rounds[0].to_json()
        if args.iterate:
            doc['rounds'] = [r.to_json() for r in rounds]
        _write_json(args.json, doc, default=float)
    if args.report:
        from tissue_sim_ros.core.identification.report import write_report

        print(f'report: {write_report(args.report, data, rounds)}')
    del d
    return 0


def _effect_ids(texts: list[str] | None) -> frozenset | None:
    """Ids of ``--only-effects``/``--skip-effects`` (comma-separated, repeatable), or None."""
    from tissue_sim_ros.core.identification.effects import EFFECTS, split_effect

    if not texts:
        return None
    ids = {split_effect(x.strip())[0] for t in texts for x in t.split(',') if x.strip()}
    unknown = sorted(ids - set(EFFECTS))
    if unknown:
        raise ConfigurationError(f'unknown effect(s) {unknown}; registered: {", ".join(EFFECTS)}'
                                 ' (a user effect needs --effects FILE.py)')
    return frozenset(ids)


def _cmd_synth(args: argparse.Namespace) -> int:
    from tissue_sim_ros.core.identification import grid
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.synth import synthesize, true_parameters
    from tissue_sim_ros.core.io.data import write_measurements_csv

    model, base_values = args.model, None
    if args.regime:
        regime_model, make_values, _ = grid.REGIMES[args.regime]
        if args.model not in (None, regime_model):
            raise ConfigurationError(f'--regime {args.regime} is a {regime_model} tissue; '
                                     f'--model {args.model} contradicts it')
        model, base_values = regime_model, make_values()
    spec = ModelSpec(model or 'wiechert-linear', tuple(args.hidden_effect or ()))
    truth = true_parameters(spec, base_values=base_values)
    given = _name_values(args.set)
    unknown = sorted(set(given) - set(truth.names))
    if unknown:
        raise ConfigurationError(f'--set {unknown}: not parameters of {spec.name} (it has'
                                 f' {", ".join(truth.names)})')
    truth = truth.with_values(dict(truth.values(), **given)) if given else truth
    protocols = grid.PROTOCOLS[args.protocol]()
    data, truth = synthesize(spec, noise_N=args.noise, seed=args.seed, params=truth,
                             protocols=protocols, rate_hz=args.rate_hz,
                             noise_rho=args.noise_rho)
    write_measurements_csv(args.out, data)
    hidden = ', '.join(spec.effects) or 'none'
    colour = f', lag-1 correlation {args.noise_rho:g}' if args.noise_rho else ''
    _say(args, f'{args.out}: {len(data)} experiments ({args.protocol}), '
               f'{sum(e.time_s.size for e in data)} samples at {args.rate_hz:g} Hz of '
               f'{spec.name} + noise {args.noise:g} N{colour} (hidden: {hidden})')
    return 0


def _cmd_teleop_bench(args: argparse.Namespace) -> int:
    from tissue_sim_ros.core.teleop.bench import SCHEMES, teleop_bench, TeleopConfig
    from tissue_sim_ros.core.teleop.interface import PredictorConfig
    from tissue_sim_ros.core.teleop.report import result_to_json, write_teleop_report

    if args.delay_ms < 0 or not math.isfinite(args.delay_ms):
        raise ConfigurationError(f'--delay-ms {args.delay_ms!r}: expected a finite delay >= 0 ms')
    schemes = tuple(args.scheme or SCHEMES)
    if not (math.isfinite(args.tissue_stiffness) and args.tissue_stiffness > 0):
        raise ConfigurationError(f'--tissue-stiffness {args.tissue_stiffness!r}: expected a'
                                 " finite multiple > 0 of the nominal tissue's springs")
    cfg = TeleopConfig(
        delay_s=args.delay_ms / 1e3,
        duration_s=args.duration_s,
        jitter_s=None if args.jitter_ms is None else args.jitter_ms / 1e3,
        loss_probability=args.loss,
        max_damping_ns_per_m=args.max_damping,
        seed=args.seed,
        tissue_stiffness_scale=args.tissue_stiffness,
        predictor=PredictorConfig(prior_set=args.prior_set,
                                  prior_scale_range=tuple(args.prior_scale_range)),
    )
    say = (lambda m: None) if args.quiet else (lambda m: print(m, flush=True))
    result = teleop_bench(cfg, schemes, progress=say)
    doc = result_to_json(result)
    if args.json:
        _write_json(args.json, doc)
    if not args.quiet:
        print(f'{"scheme":<20} {"RMS [mN]":>9} {"peak [mN]":>9} {"injected [mJ]":>13}  notes')
        for s, m in result['schemes'].items():
            note = ''
            if m.get('converged_after_contact_s', math.nan) < 0:
                note = (f'a prior from the first step; {m["fallbacks"]} fallbacks')
            elif 'converged_after_contact_s' in m:
                note = (
                    f'model in use {m["converged_after_contact_s"]:.2f} s after contact, then RMS '
                    f'{m["rms_after_convergence_N"] * 1e3:.2f} mN; {m["fallbacks"]} fallbacks'
                )
            if s.endswith('passive'):
                note += f'{"; " if note else ""}PC active {m["passivity_active_steps"]} steps'
            print(
                f'{s:<20} {m["rms_N"] * 1e3:9.2f} {m["peak_N"] * 1e3:9.1f}'
                f' {m["energy_J"] * 1e3:13.4f}  {note}'
            )
        if 'predictor_vs_direct_rms_ratio' in result:
            print(
                'predictor vs delayed direct feedback:'
                f' {result["predictor_vs_direct_rms_ratio"]:.2f}x lower RMS error'
            )
        if 'prior_first_contact_ratio' in result:
            fc = {k: result['schemes'][k]['first_contact_rms_N'] * 1e3
                  for k in ('predictor', 'predictor_prior')}
            print(f'first palpation cycle: {fc["predictor_prior"]:.1f} mN with the prior against'
                  f' {fc["predictor"]:.1f} without ({result["prior_first_contact_ratio"]:.2f}x'
                  ' lower)')
        if args.json:
            print(f'wrote {args.json}')
    if args.report:
        index = write_teleop_report(args.report, result)
        _say(args, f'report: {index}')
    return 0


def _cmd_effects(args: argparse.Namespace) -> int:
    """List every registered effect (the catalog's, then those of --effects files)."""
    from tissue_sim_ros.core.identification.effects import EFFECTS

    for e in EFFECTS.values():
        if args.user and e.source == 'catalog':
            continue
        forms = f' forms: {", ".join(e.forms)}' if e.forms else ''
        print(f'{e.id} ({e.kind}, {e.source}): {e.title}.{forms}')
        if args.user:
            print(f'  physics: {e.physics}\n  signature: {e.signature}\n'
                  f'  literature: {e.literature}')
        for p in e.parameters if len(e.parameters) <= 4 else e.parameters[:2]:
            start = 'from the data' if callable(p.start) else f'{p.start:g}'
            print(f'  {p.name} [{p.unit}] in [{p.lower:g}, {p.upper:g}], start {start}:'
                  f' {p.description}')
        if len(e.parameters) > 4:
            print(f'  ... {len(e.parameters) - 2} more of the same kind')
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from tissue_sim_ros.demo import story

    return story.main(args.out_dir, quiet=args.quiet)


def _effect_argument(text: str) -> str:
    """Return a catalog effect id with an optional form; argparse's error otherwise."""
    from tissue_sim_ros.core.identification.effects import EFFECTS, split_effect

    if split_effect(text)[0] not in EFFECTS:
        raise argparse.ArgumentTypeError(
            f'unknown effect {text!r}; registered: {", ".join(EFFECTS)} (forms as ID:FORM;'
            ' a user effect needs --effects FILE.py before it)')
    return text


def _load_effect_files(argv: list[str]) -> None:
    """Register installed packages' effects and every ``--effects FILE.py`` of ``argv``.

    Done before the parser is built, so that ``--add`` and ``--hidden-effect`` know them.
    """
    from tissue_sim_ros.core.identification.effect_api import (
        load_effect_file,
        load_entry_point_effects,
    )

    load_entry_point_effects()
    for i, a in enumerate(argv):
        if a == '--effects' and i + 1 < len(argv):
            load_effect_file(argv[i + 1])
        elif a.startswith('--effects='):
            load_effect_file(a.split('=', 1)[1])


def _add_effects_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        '--effects', action='append', metavar='FILE.py',
        help='a Python file of your own effects (its EFFECTS list; repeatable): their ids'
             " work in --add like the catalog's")


def _positive_int(text: str) -> int:
    """Return an integer >= 1; argparse's error otherwise."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f'{text!r}: expected an integer >= 1')
    return n


def _starts_argument(text: str) -> int | str:
    """Return ``"auto"`` or a start count >= 1; argparse's error otherwise."""
    if text == 'auto':
        return text
    try:
        return _positive_int(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"starts {text!r}: expected an integer >= 1 or 'auto'") from None


#: the commands that never read the effect registry (and the bare ``tissue-sim --help``):
#: no effect file or installed package's effects is loaded for them
NO_EFFECTS = ('', 'record', 'golden', 'link-report')


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Return the command line's parser; with ``only``, that command's options alone.

    Every subcommand is there with its help line; ``only`` (a command's name, or ``""``
    for none) leaves the others' options out, and with them the imports their choices and
    defaults need (numba, scipy): ``tissue-sim --help`` and ``record --help`` take 0.1 s
    instead of 1.3 s. None (the default) builds every option.
    """

    def want(command: str) -> bool:
        return only is None or only == command

    p = argparse.ArgumentParser(
        prog='tissue-sim', description='Soft-tissue force models: simulate, demo.'
    )
    sub = p.add_subparsers(dest='command', required=True)
    s = sub.add_parser(
        'simulate', help='force for a depth history (CSV time_s,depth_m -> + force_N)'
    )
    if want('simulate'):
        from tissue_sim_ros.core.mechanics.presets import PARAMETER_SET_NAMES, PRESET_NAMES
        from tissue_sim_ros.core.mechanics.simulate import DEFAULT_STEP_S

        s.add_argument(
            '--model', default='wiechert-nonlinear', help=f'preset: {", ".join(PRESET_NAMES)}'
        )
        s.add_argument(
            '--params', help=f'parameter set ({", ".join(PARAMETER_SET_NAMES)}) or YAML file'
        )
        s.add_argument(
            '--input',
            required=True,
            help=(
                'CSV with columns time_s,depth_m (or time_ms, depth_mm), or a measurement bag '
                '(/tool/pose + /tissue/wrench)'
            ),
        )
        s.add_argument('--out', required=True, help='output CSV: time_s,depth_m,force_N')
        s.add_argument('--add', action='append', type=_effect_argument, metavar='ID[:FORM]',
                       help='effect to add to the preset (repeatable; its parameters at their'
                            ' starts unless --set)')
        s.add_argument('--set', action='append', metavar='NAME=VALUE',
                       help="a parameter's value (SI units; repeatable)")
        _add_effects_option(s)
        s.add_argument(
            '--max-step-s', type=float, default=DEFAULT_STEP_S, help='largest model step (s)'
        )
        s.add_argument('--quiet', action='store_true')
    s.set_defaults(func=_cmd_simulate)
    mt = sub.add_parser('materials', help='fit the 11 finite-strain laws to phantom data, '
                        'the database way; reproduce and compare with its published table')
    if want('materials'):
        mt.add_argument('dirs', nargs='+', metavar='DIR',
                        help='phantom folder(s) of the database layout, or the database root')
        mt.add_argument('--published', metavar='JSON', help="the database's "
                        'hyperelastic_parameters.json (default: found beside the folders)')
        mt.add_argument('--stress', choices=('engineering', 'true', 'both'), default='engineering')
        mt.add_argument('--json', required=True, metavar='OUT', help='write the results here')
        mt.add_argument('--report', metavar='DIR', help='write a figure per phantom here')
        mt.add_argument('--quiet', action='store_true')
    mt.set_defaults(func=_cmd_materials)
    bt = sub.add_parser(
        'batch', help='one command over many inputs on a dask cluster (the batch extra)',
        description='Run diagnose, fit, materials or replay on every input, each exactly the '
        'single-input command (its JSON in OUT/results), on an embedded dask LocalCluster or '
        'a running scheduler. Options after -- go to every single command, e.g. '
        '`tissue-sim batch diagnose data/*.csv --out runs -- --model wiechert-nonlinear '
        '--iterate`. Exit status 1 when an input failed or a replayed bag diverged.')
    if want('batch'):
        bt.add_argument('batch_command', metavar='COMMAND',
                        choices=('diagnose', 'fit', 'materials', 'replay'),
                        help='diagnose, fit, materials or replay')
        bt.add_argument('inputs', nargs='+', metavar='INPUT',
                        help='files, folders (their inputs one level down) or globs')
        bt.add_argument('--out', required=True, metavar='DIR',
                        help='results/, logs/, tasks/, summary.csv/.parquet and index.html here')
        bt.add_argument('--scheduler', metavar='tcp://HOST:PORT',
                        help='a running dask scheduler (default: an embedded LocalCluster)')
        bt.add_argument('--workers', type=_positive_int, metavar='N',
                        help='LocalCluster worker processes (default: one per core)')
        bt.add_argument('--quiet', action='store_true')
    bt.set_defaults(func=_cmd_batch)
    r = sub.add_parser('replay', help='replay a bag against the core; exit 1 beyond tolerance')
    if want('replay'):
        r.add_argument(
            'bag', help='bag directory or .mcap file recorded by tissue-sim record / golden'
        )
        r.add_argument(
            '--tolerance-n', type=float, default=1e-6,
            help='largest |replayed - recorded| force (N)'
        )
        r.add_argument('--plot', help='write a PNG of recorded vs replayed force')
        r.add_argument('--json',
                       help='write the comparison as JSON (mode, max/RMS, first divergence)')
        r.add_argument('--mode', choices=('auto', 'record', 'approximate'), default='auto',
                       help='record: from the per-step record (exact; fail without one); '
                            'approximate: from the recorded poses; auto (default): record where '
                            'the bag has one')
        _add_effects_option(r)
    r.set_defaults(func=_cmd_replay)
    lr = sub.add_parser('link-report', help='what a delay_node delivered (its ~/events in a '
                        'bag) against what it was configured to')
    if want('link-report'):
        lr.add_argument('bag',
                        help='bag directory or .mcap file holding a delay_node ~/events topic')
        lr.add_argument('--topic', help='the events topic (default: the one named .../events)')
        link = lr.add_mutually_exclusive_group()
        link.add_argument('--preset', help='the configured link: a preset (lan, intercontinental, '
                          'space)')
        link.add_argument('--params', help='the configured link: a ROS 2 parameter file')
        lr.add_argument('--out', default='link_report', help='output directory (PNG and JSON)')
    lr.set_defaults(func=_cmd_link_report)
    rc = sub.add_parser(
        'record', help='record the live tool/wrench/link topics into a rosbag2 MCAP bag'
    )
    if want('record'):
        rc.add_argument('--out', required=True, help='bag directory to create')
        rc.add_argument(
            '--topic',
            action='append',
            help='topic to record (repeatable); default: tool, wrench, links',
        )
        rc.add_argument(
            '--duration-s', type=float, default=0.0, help='stop after this long (0: until Ctrl-C)'
        )
        rc.add_argument(
            '--node', default='/tissue_force_node',
            help='node whose configuration goes into the bag'
        )
        rc.add_argument('--wait-node-s', type=float, default=10.0,
                        help='how long to wait for the node (its configuration goes into the'
                             ' bag; s)')
        rc.add_argument('--flush-period-s', type=float, default=0.25,
                        help='chunk flush period (s)')
        rc.add_argument('--quiet', action='store_true')
    rc.set_defaults(func=_cmd_record)
    g = sub.add_parser('golden', help='(re)generate the golden regression bags from the real node')
    if want('golden'):
        g.add_argument('--out', default='test/data/golden')
        g.add_argument('--only', action='append', help='scenario name (repeatable)')
        g.add_argument('--from', dest='from_bag', metavar='BAG',
                       help='make a regression case from this live bag (tissue-sim record)'
                            ' instead')
        g.add_argument('--name', help='name of the case --from writes')
        g.add_argument('--span-s', type=float,
                       help='keep this much model time of the --from bag (s; default all)')
        g.add_argument('--start-s', type=float, default=0.0,
                       help='start the --from case at the first state snapshot after this much '
                            'model time (s)')
        g.add_argument('--overwrite', action='store_true', help='replace a case of that name')
        g.add_argument('--quiet', action='store_true')
    g.set_defaults(func=_cmd_golden)

    for name, func, helptext in (
        ('fit', _cmd_fit, 'fit a model (+ effects) to measurements'),
        ('diagnose', _cmd_diagnose, 'find what physics the model lacks'),
    ):
        q = sub.add_parser(name, help=helptext)
        if want(name):
            from tissue_sim_ros.core.identification.effects import EFFECT_IDS
            from tissue_sim_ros.core.identification.fitting import CHECK_STARTS

            q.add_argument(
                'data',
                help=(
                    'measurement CSV (specimen,experiment,time_s,depth_m,force_N), a measurement '
                    'bag, a phantom folder, or a folder of uniaxial stretch tests (Time,L,F: s,'
                    ' L/L0, kPa; read per unit: strain as depth, stress in Pa as force)'
                ),
            )
            q.add_argument('--model', default='wiechert-linear', help='base preset')
            q.add_argument(
                '--add', action='append', type=_effect_argument, metavar='ID[:FORM]',
                help='effect to add (repeatable): ' + ', '.join(EFFECT_IDS)
            )
            q.add_argument(
                '--spec',
                help="YAML with 'model: PRESET' and 'effects: [ID, ...]' (instead of --model)",
            )
            q.add_argument(
                '--starts', type=_starts_argument, default='auto' if name == 'fit' else 3,
                help=('optimiser starts: a count, or auto (more with more free parameters, '
                      'stopping once two reach the best within 1 %%)' if name == 'fit' else
                      'optimiser starts of the baseline fit (candidates: one fewer, plus the '
                      'starts chosen from the data)'))
            _add_effects_option(q)
            q.add_argument('--json', help='write the result as JSON')
            q.add_argument('--report', help='directory for PNG figures and index.html')
            q.add_argument('--quiet', action='store_true')
            if name == 'fit':
                q.add_argument(
                    '--cost',
                    choices=('lsq', 'rmse_sum'),
                    default='lsq',
                    help="normalised least squares, or the seed's sum of per-experiment RMSE",
                )
                q.add_argument(
                    '--check-optimum', nargs='?', type=_positive_int, const=CHECK_STARTS,
                    metavar='STARTS',
                    help=f'refit from STARTS starts (default {CHECK_STARTS}) and say whether the '
                    'reported optimum is the best found',
                )
            else:
                q.add_argument(
                    '--iterate', action='store_true', help='add the recommended effect and repeat'
                )
                q.add_argument('--only-effects', action='append', metavar='ID[,ID...]',
                               help='try only these effects (catalog or your own; repeatable)')
                q.add_argument('--skip-effects', action='append', metavar='ID[,ID...]',
                               help='do not try these effects (repeatable)')
        q.set_defaults(func=func)
    y = sub.add_parser('synth', help='measurement-like data with hidden effects')
    if want('synth'):
        from tissue_sim_ros.core.identification.grid import PROTOCOLS as GRID_PROTOCOLS
        from tissue_sim_ros.core.identification.grid import REGIMES as GRID_REGIMES

        y.add_argument('--model', default=None, help='base model (default wiechert-linear, or '
                       "the regime's)")
        y.add_argument('--regime', choices=sorted(GRID_REGIMES),
                       help='base values: '
                       + '; '.join(f'{k}: {v[2]}' for k, v in GRID_REGIMES.items()))
        y.add_argument('--protocol', default='seed', choices=sorted(GRID_PROTOCOLS),
                       help='four experiments of one specimen (default: the seed protocols)')
        y.add_argument('--hidden-effect', action='append', type=_effect_argument,
                       metavar='ID[:FORM]', help='effect hidden in the data (repeatable)')
        y.add_argument('--set', action='append', metavar='NAME=VALUE',
                       help="a true parameter's value (SI units; repeatable), e.g. a hidden"
                            " effect's")
        _add_effects_option(y)
        y.add_argument('--noise', type=float, default=0.005, help='noise standard deviation (N)')
        y.add_argument('--noise-rho', type=float, default=0.0,
                       help='lag-1 correlation of the noise between samples (0: white; AR(1))')
        y.add_argument('--rate-hz', type=float, default=62.5, help='sampling rate (Hz)')
        y.add_argument('--seed', type=int, default=0)
        y.add_argument('--out', required=True)
        y.add_argument('--quiet', action='store_true')
    y.set_defaults(func=_cmd_synth)
    tb = sub.add_parser(
        'teleop-bench', help='closed-loop teleoperation benchmark (headless, simulated time)'
    )
    if want('teleop-bench'):
        tb.add_argument(
            '--delay-ms', type=float, required=True, help='one-way delay of both links (ms)'
        )
        tb.add_argument(
            '--duration-s', type=float, default=60.0,
            help='length of the run (s of palpation cycles)'
        )
        tb.add_argument(
            '--jitter-ms', type=float, help='jitter sd (ms); default min(10 %% of delay, 20 ms)'
        )
        tb.add_argument(
            '--loss', type=float, default=0.01,
            help='loss probability of each link (correlated 0.5)'
        )
        tb.add_argument(
            '--max-damping',
            type=float,
            default=200.0,
            help='passivity controller damping bound (N*s/m)',
        )
        tb.add_argument(
            '--scheme',
            action='append',
            choices=(
                'direct',
                'direct_passive',
                'direct_two_port',
                'predictor',
                'predictor_passive',
                'predictor_two_port',
                'predictor_recursive',
                'predictor_prior',
            ),
            help=(
                'scheme to run (repeatable); default the five of the JSON (direct, direct_passive,'
                ' predictor, predictor_passive, predictor_two_port); predictor_recursive: the RLS'
                ' polynomial baseline, direct_two_port: delayed direct feedback through the'
                ' two-port layer, for comparison; predictor_prior: the predictor shown a prior'
                ' from the first step (--prior-set, else the nominal tissue)'
            ),
        )
        tb.add_argument('--tissue-stiffness', type=float, default=1.0,
                        help="the real tissue's springs as a multiple of the nominal ones (what a"
                             ' prior gets wrong)')
        tb.add_argument('--prior-set', default='',
                        help="predictor_prior's named parameter set (e.g. takacs-nonlinear);"
                             " default: the nominal tissue's own springs")
        tb.add_argument('--prior-scale-range', type=float, nargs=2, default=(0.5, 1.5),
                        metavar=('LOW', 'HIGH'),
                        help='how much softer / stiffer than the prior the tissue may be (its'
                             " force as a multiple of the prior's; default 0.5 1.5)")
        tb.add_argument('--seed', type=int, default=1, help='link seed (same seed, same network)')
        tb.add_argument('--json', help='write the figures as JSON')
        tb.add_argument('--report', help='directory for PNG figures and index.html')
        tb.add_argument('--quiet', action='store_true')
    tb.set_defaults(func=_cmd_teleop_bench)
    ef = sub.add_parser('effects', help='list the registered effects; with --effects FILE.py,'
                                        ' check your file (it is loaded and tried)')
    if want('effects'):
        _add_effects_option(ef)
        ef.add_argument('--user', action='store_true',
                        help="only the users' effects, with their whole text")
    ef.set_defaults(func=_cmd_effects)
    d = sub.add_parser('demo', help='the main job on an embedded default (no arguments needed)')
    if want('demo'):
        d.add_argument('--out-dir', default='tissue-sim-demo', help='where plots go')
        d.add_argument('--quiet', action='store_true')
    d.set_defaults(func=_cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if argv[:1] == ['batch'] and '--' in argv:  # the single command's own options
        cut = argv.index('--')
        argv, extra = argv[:cut], argv[cut + 1:]
    # the command named first (argparse's own options come only before it): its options
    # alone are built, so a command that needs no mechanics never imports it
    command = next((a for a in argv if not a.startswith('-')), '')
    if command not in NO_EFFECTS:
        try:
            _load_effect_files(argv)
        except TissueSimError as exc:  # a user's effect file: one clear line, no traceback
            print(f'tissue-sim: error: {exc}', file=sys.stderr)
            return 2
    args = build_parser(command).parse_args(argv)
    args.extra = extra
    try:
        return args.func(args)
    except TissueSimError as exc:  # bad input; anything else is a bug and shows its traceback
        print(f'tissue-sim {args.command}: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
