"""The main job on an embedded default (``tissue-sim demo``, the README's first command).

The demo is :data:`STEPS`, run in order on one :class:`DemoRun`:

0. Physics check: takacs-nonlinear/-linear through the seed's step-hold (4 mm, 60 s) and
   20/100 mm/min ramps (3.6 mm) against an independent solve_ivp; the distributed run.
1. Live loop: tissue_force_node and two delay_node links (intercontinental) as processes,
   a scripted palpation at 1 kHz, recorded into a rosbag2 MCAP bag; rate, jitter, delays.
2. Replay of that bag against the core (exact, from the node's step record).
3. Diagnosis of bundled data with two hidden effects, from wiechert-linear, until the
   residual is noise.
4. The same on the real silicone phantom data.
5. Model-mediated teleoperation at 200 ms one way, in simulated time.
6. An HTML report.
"""

from __future__ import annotations

from pathlib import Path
import sys
import time

import numpy as np

from tissue_sim_ros.core import compile_model, parameter_set_named, preset, simulate
from tissue_sim_ros.core.io.plots import curves_png, markers_png
from tissue_sim_ros.core.mechanics import trajectories as P
from tissue_sim_ros.core.mechanics.distributed import DistributedModel
from tissue_sim_ros.core.mechanics.models import linear_foster
from tissue_sim_ros.core.mechanics.reference import reference_parallel
from tissue_sim_ros.core.mechanics.transfer import ramp_response
from tissue_sim_ros.demo.background import BackgroundStep
from tissue_sim_ros.errors import TissueSimError


DATA_DIR = (
    Path(__file__).resolve().parents[1] / 'data'
)  # the package data shipped with tissue_sim_ros

DAQ_RATE_HZ = 62.5  # the seed's force DAQ sampling rate


def seed_protocols() -> list[P.Protocol]:
    """Step-hold 4 mm / 60 s and the 20 and 100 mm/min ramps to 3.6 mm."""
    return [P.step_hold(4e-3, 60.0), P.ramp(20 * P.MM_PER_MIN), P.ramp(100 * P.MM_PER_MIN)]


def run_point_models() -> dict:
    """Simulate both seed sets on the seed protocols; compare with independent references."""
    out = {}
    cases = [('wiechert-nonlinear', 'takacs-nonlinear'), ('wiechert-linear', 'takacs-linear')]
    for model_name, set_name in cases:
        compiled = compile_model(preset(model_name), parameter_set_named(set_name))
        for proto in seed_protocols():
            t, depth = proto.sample(DAQ_RATE_HZ)
            res = simulate(compiled, None, t, depth)
            ref = reference_parallel(compiled, proto, t)
            closed = None
            if model_name == 'wiechert-linear':
                form = linear_foster(compiled)
                if proto.name.startswith('ramp'):
                    closed = ramp_response(form, t, proto.knots_m[-1] / proto.knots_s[-1])
            peak = float(np.max(ref))
            out[set_name, proto.name] = {
                't': t,
                'depth': depth,
                'force': res.force_N,
                'reference': ref,
                'closed_form': closed,
                'peak_N': float(np.max(res.force_N)),
                'final_N': float(res.force_N[-1]),
                'max_rel_dev': float(np.max(np.abs(res.force_N - ref)) / peak),
            }
    return out


def run_distributed() -> dict:
    """Run the seed's nonuniform verification: 6 mm at 5/10/20/40 mm/s, Table 10.2 parameters."""
    dm = DistributedModel(preset('wiechert-nonlinear'), parameter_set_named('takacs-specific'))
    out = {}
    for rate_mm_s in (5, 10, 20, 40):
        proto = P.ramp(rate_mm_s * 1e-3, 6e-3, name=f'{rate_mm_s} mm/s')
        t, depth = proto.sample(1000.0)
        dm.simulate(t[:3], depth[:3])  # warm (compile) outside the timing
        t0 = time.perf_counter()
        force = dm.simulate(t, depth)
        out[rate_mm_s] = {
            't': t,
            'depth': depth,
            'force': force,
            'run_s': time.perf_counter() - t0,
        }
    return out


def _physics_check(outp: Path, say) -> tuple[list[Path], float]:
    """Step 0: the seed's protocols and the distributed run, against independent integration."""
    point = run_point_models()
    say(
        f'    {"parameter set":<18} {"protocol":<28} {"peak N":>8} {"end N":>8}'
        f' {"max|sim-ref|/peak":>18}'
    )
    for (set_name, proto), r in point.items():
        say(
            f'    {set_name:<18} {proto:<28} {r["peak_N"]:8.4f} {r["final_N"]:8.4f}'
            f' {r["max_rel_dev"]:18.2e}'
        )
    dist = run_distributed()
    for rate, r in dist.items():
        say(
            f'    distributed, {rate:>2} mm/s: force at 6 mm {r["force"][-1]:6.3f} N in'
            f' {r["run_s"] * 1e3:5.1f} ms (seed: 0.5-1.5 s per run)'
        )
    paths = []
    sh = [k for k in point if k[1].startswith('step-hold')]
    paths.append(
        curves_png(
            outp / 'step_hold.png',
            'Step-hold 4 mm, 60 s (relaxation)',
            'time [s]',
            'force [N]',
            [
                {'x': point[k]['t'], 'y': point[k]['force'], 'label': f'{k[0]} (stepper)'}
                for k in sh
            ],
            [
                {
                    'x': point[k]['t'][::40],
                    'y': point[k]['reference'][::40],
                    'label': f'{k[0]} (solve_ivp)',
                }
                for k in sh
            ],
        )
    )
    rp = [k for k in point if k[1].startswith('ramp')]
    paths.append(
        curves_png(
            outp / 'ramps.png',
            'Constant-rate compression to 3.6 mm: linear is concave, nonlinear convex',
            'depth [mm]',
            'force [N]',
            [
                {
                    'x': point[k]['depth'] * 1e3,
                    'y': point[k]['force'],
                    'label': f'{k[0]}, {k[1][5:15]}',
                }
                for k in rp
            ],
            [
                {
                    'x': point[k]['depth'][::8] * 1e3,
                    'y': point[k]['reference'][::8],
                    'label': f'{k[0]} solve_ivp',
                }
                for k in rp
            ],
        )
    )
    paths.append(
        curves_png(
            outp / 'distributed.png',
            'Line indentation, Table 10.2 (distributed model)',
            'depth [mm]',
            'force [N]',
            [
                {'x': r['depth'] * 1e3, 'y': r['force'], 'label': f'{rate} mm/s'}
                for rate, r in dist.items()
            ],
        )
    )
    return paths, max(r['max_rel_dev'] for r in point.values())


def _timing_png(path: Path, gaps_ms) -> Path:
    from tissue_sim_ros.core.io.plots import _pyplot, save_png

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.4), dpi=100)
    ax.hist(np.clip(gaps_ms, 0, 5), bins=100, color='C0')
    ax.set_yscale('log')
    ax.set_xlabel('time between wrench messages at the recorder [ms] (clipped at 5)')
    ax.set_ylabel('count')
    ax.set_title('tissue_force_node timing (1 kHz target)')
    return save_png(fig, path)


class DemoRun:
    """What the steps share: the output folder, the printer, the report parts and the verdict."""

    def __init__(self, out_dir: str, quiet: bool) -> None:
        self.outp = Path(out_dir)
        self.outp.mkdir(parents=True, exist_ok=True)
        self.quiet = quiet
        self.t_start = time.perf_counter()
        self.html: list[str] = []
        self.ok = True
        self.results: dict = {}

    def say(self, msg: str) -> None:
        if not self.quiet:
            print(msg, flush=True)

    def progress(self):
        """Return a progress callback for long core calls (None when quiet)."""
        return None if self.quiet else (lambda m: print('    ' + m, flush=True))

    def clock(self) -> str:
        return f'[{time.perf_counter() - self.t_start:5.1f} s]'


def step_physics(run: DemoRun) -> None:
    """[0] The seed's protocols and the distributed run against independent integration."""
    paths, worst = _physics_check(run.outp, run.say)
    run.ok &= worst < 1e-2
    run.html += [
        f'<p>Physics check: worst deviation from an independent integration {worst:.2e} of the'
        ' peak force.</p>'
    ] + [f'<img src="{p.name}">' for p in paths]


def _have_ros() -> bool:
    import importlib.util

    return importlib.util.find_spec('rclpy') is not None


def _configured_link(preset_name: str) -> str:
    """Return a link preset as configured: delay, jitter and how it is drawn (demo lines)."""
    from tissue_sim_ros.nodes.delay_node import preset_values  # the live loop has rclpy

    v = preset_values(preset_name)
    jitter = (f'in time, {v.get("jitter_correlation_s", 0.1) * 1e3:g} ms correlation'
              if v.get('jitter_model', 'time') == 'time' else 'per message')
    return (f'{v.get("delay_s", 0.0) * 1e3:g} +- {v.get("jitter_s", 0.0) * 1e3:g} ms '
            f'({v.get("jitter_distribution", "uniform")}, {jitter})')


def step_live_loop(run: DemoRun) -> None:
    """[1] tissue_force_node and two delay_node links as processes, recorded to a bag."""
    if not _have_ros():
        run.say("    skipped: rclpy is not installed (install the 'ros' extra for the live loop)")
        return
    import shutil

    from tissue_sim_ros.demo.live_loop import run_live

    bag = run.outp / 'palpation_bag'
    if bag.exists():
        shutil.rmtree(bag)
    run.say(f'    recording to {bag}')
    live = run.results['live'] = run_live(bag, run.say)
    run.say(
        f'    tissue_force_node: {live["wrenches"]} wrenches published at {live["rate_hz"]:.1f} Hz'
        f' of model time ({live["arrival_rate_hz"]:.1f} Hz at the recorder; the model itself steps'
        f' at 1 kHz, late ticks catch up); period at the recorder p50 {live["period_ms_p50"]:.3f}'
        f' ms, p99 {live["period_ms_p99"]:.3f} ms, sd {live["period_ms_sd"]:.3f} ms'
    )
    if 'model_steps' in live:
        run.say(f'    step record: {live["model_steps"]} model steps, {live["resynced_steps"]} '
                f'resynced, {live["unpublished_steps"]} not on the wire (a catch-up beyond '
                'publish_catchup_steps)')
    from tissue_sim_ros.core.identification.parallel import parallel_map
    from tissue_sim_ros.core.io.link_report import link_config, read_link_events
    from tissue_sim_ros.core.runtime.link_stats import agreement_lines

    configured = _configured_link('intercontinental')
    config = link_config('intercontinental')
    links = (
        ('forward link /master/pose -> /tool/pose', '/forward_link/events', 'forward_link'),
        ('return link /tissue/wrench -> /master/wrench', '/return_link/events', 'return_link'),
    )
    # each report runs the core for its reference (seconds of work): one link per core; the
    # bag is read here, once (a child forked while the loop's nodes still waited for the
    # collector hung in the read: live_loop.run_live now destroys them)
    events = [read_link_events(bag, topic)[1] for _, topic, _ in links]
    reports = parallel_map(_link_report, [(ev, run.outp / folder, config, name)
                                          for (name, _, folder), ev in zip(links, events)],
                           len(links))
    link_html = []
    for (name, _, folder), (doc, span_s) in zip(links, reports):
        got, want = doc['delivered'], doc['configured']
        run.say(
            f'    {name}: {got["messages"]} messages, {got["dropped"]} dropped'
            f' ({100 * got["loss"]:.1f} %), {got["order_violations"]} order violations\n'
            f'      delivered  {got["mean_ms"]:.1f} +- {got["sd_ms"]:.1f} ms (p99'
            f' {got["p99_ms"]:.1f} ms) in {span_s:.1f} s, only'
            f' {span_s / config.jitter_correlation_s:.0f} correlation times (measured'
            f' {got["correlation_s"] * 1e3:.0f} ms)\n'
            f'      configured {want["mean_ms"]:.1f} +- {want["sd_ms"]:.1f} ms (p99'
            f' {want["p99_ms"]:.1f} ms), loss {100 * want["loss"]:.1f} %: {configured}'
        )
        for line in agreement_lines(doc['agreement'], span_s):
            run.say('      ' + line)
        link_html.append(f'<img src="{folder}/link_report.png" style="max-width:100%">')
    run.html.append(
        f'<h2>Live loop</h2><pre>{live_summary(live)}</pre>'
        f'<img src="{_timing_png(run.outp / "node_timing.png", live["gaps_ms"]).name}">'
        '<h3>The links: delivered beside configured (tissue-sim link-report)</h3>'
        + ''.join(link_html)
    )


def _link_report(job) -> tuple[dict, float]:
    """Write one link's report from its events (a parallel_map job); (figures, span in s)."""
    from tissue_sim_ros.core.io.link_report import write_link_report

    events, folder, config, name = job
    doc = write_link_report(events, folder, config, title=name)
    return doc, float(events[-1, 1] - events[0, 1])


def step_replay(run: DemoRun) -> None:
    """[2] Replay the live bag against the core, exactly and from its poses alone.

    (Sim-time bags recorded through a delay_node replay exactly too: the golden bags in
    test/data/golden, which ``tissue-sim golden`` records and the suite replays.)
    """
    if 'live' not in run.results:
        run.say('    skipped: no live bag (rclpy is not installed)')
        return
    from tissue_sim_ros.core.io.replay import plot_replay, replay_bag
    bag = run.outp / 'palpation_bag'
    res = replay_bag(bag, tolerance_N=1e-6)
    run.say(f'    live bag (wall clock): {res.summary()}')
    for note in res.notes:
        run.say(f'      note: {note}')
    approx = replay_bag(bag, tolerance_N=1e-6, mode='approximate')
    run.say(f'    the same bag from its poses alone (what an old bag allows): max |diff| '
            f'{approx.max_abs_N:.3g} N, RMS {approx.rms_N:.3g} N')
    run.ok &= res.passed
    png = plot_replay(res, run.outp / 'replay.png')
    run.html.append(f"<h2>Replay</h2><p>Live bag: {res.summary()}</p><img src='{png.name}'>")
    try:
        view = markers_png(bag, run.outp / 'markers.png')
        run.say(f'    what RViz/Foxglove show of /tissue/markers: {view}')
        run.html.append(f"<h2>Markers</h2><img src='{view.name}'>")
    except TissueSimError as exc:
        run.say(f'    markers: {exc}')


def step_diagnosis_synthetic(run: DemoRun) -> None:
    """[3] Bundled data with two hidden effects, from wiechert-linear, to the noise."""
    from tissue_sim_ros.core.identification.diagnosis import diagnose_iteratively
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.report import write_report
    from tissue_sim_ros.core.io.data import read_measurements_csv

    data_path = DATA_DIR / 'palpation_hidden_effects.csv'
    data = read_measurements_csv(data_path)
    run.say(f'    {data_path.name}: {len(data)} experiments, hidden effects')
    rounds = diagnose_iteratively(
        ModelSpec('wiechert-linear'), data, starts=2, progress=run.progress()
    )
    run.say(
        '    '
        + ' -> '.join(f'{r.spec.name} ({r.baseline.rmse_N * 1e3:.1f} mN)' for r in rounds)
        + f'; noise {rounds[0].noise_N * 1e3:.1f} mN'
    )
    page = write_report(
        run.outp / 'diagnosis_synthetic', data, rounds, 'Diagnosis: bundled data, hidden effects'
    )
    run.ok &= rounds[-1].recommended is None and len(rounds) >= 3
    run.results['diagnosis'] = (
        'diagnosis_synthetic',
        'bundled data with hidden effects',
        page,
        rounds,
    )


def step_diagnosis_phantom(run: DemoRun) -> None:
    """[4] The real silicone phantom (Ecoflex 00-30), from wiechert-linear."""
    from tissue_sim_ros.core.identification.diagnosis import diagnose_iteratively
    from tissue_sim_ros.core.identification.effects import ModelSpec
    from tissue_sim_ros.core.identification.report import write_report
    from tissue_sim_ros.core.io.phantom import PHANTOM_CREDIT, read_phantom_folder

    phantom = read_phantom_folder(DATA_DIR / 'phantom' / 'EF30_0T', every=4)
    run.say(f'    {len(phantom)} tests of Ecoflex 00-30 (CC BY 4.0)')
    rounds = diagnose_iteratively(
        ModelSpec('wiechert-linear'), phantom, starts=2, max_rounds=3, progress=run.progress()
    )
    run.say(
        '    '
        + ' -> '.join(f'{r.spec.name} ({r.baseline.rmse_N:.2f} N)' for r in rounds)
        + f'; error cut by a factor {rounds[0].baseline.rmse_N / rounds[-1].baseline.rmse_N:.0f}'
    )
    page = write_report(
        run.outp / 'diagnosis_phantom',
        phantom,
        rounds,
        'Diagnosis: Ecoflex 00-30 phantom',
        f'<p>Data: {PHANTOM_CREDIT}</p>',
    )
    run.results['phantom'] = ('diagnosis_phantom', 'silicone phantom', page, rounds)


def step_teleop(run: DemoRun) -> None:
    """[5] Model-mediated teleoperation at 200 ms one way, closed loop in simulated time."""
    from tissue_sim_ros.core.teleop.bench import teleop_bench, TeleopConfig
    from tissue_sim_ros.core.teleop.report import write_teleop_report

    tele = teleop_bench(TeleopConfig(delay_s=0.2, duration_s=20.0), ('direct', 'predictor'))
    td, tp = tele['schemes']['direct'], tele['schemes']['predictor']
    run.say(
        f'    felt-force RMS error: direct {td["rms_N"] * 1e3:.1f} mN, predictor'
        f' {tp["rms_N"] * 1e3:.1f} mN ({tele["predictor_vs_direct_rms_ratio"]:.1f}x lower;'
        f' {tp["rms_after_convergence_N"] * 1e3:.1f} mN once the model is in use,'
        f' {tp["converged_after_contact_s"]:.2f} s after first contact); energy handed to the'
        f' operator {td["energy_J"] * 1e3:.1f} vs {tp["energy_J"] * 1e3:.2f} mJ. Full sweep with'
        ' the passivity layer: tissue-sim teleop-bench / bench/bench_teleop.py'
    )
    page = write_teleop_report(run.outp / 'teleop', tele)
    run.ok &= tele['predictor_vs_direct_rms_ratio'] > 1.0
    run.html.append(
        f"<h2>Model-mediated teleoperation</h2><p><a href='{page.relative_to(run.outp)}'>200 ms "
        f'one way</a>: felt-force RMS error direct {td["rms_N"] * 1e3:.1f} mN, predictor '
        f"{tp['rms_N'] * 1e3:.1f} mN.</p><img src='teleop/teleop_forces_200ms.png'>"
    )


def step_report(run: DemoRun) -> None:
    """[6] The HTML report that links every page."""
    diagnoses = [run.results[k] for k in ('diagnosis', 'phantom') if k in run.results]
    items = ''.join(
        f"<li><a href='{page.relative_to(run.outp)}'>{title}</a>: "
        f'{" -> ".join(r.spec.name for r in rounds)}</li>'
        for _, title, page, rounds in diagnoses
    )
    run.html.append(f'<h2>Diagnosis</h2><ul>{items}</ul>')
    for sub, _, _, rounds in diagnoses:
        if len(rounds) > 1:
            run.html.append(f"<img src='{sub}/error_falling.png'>")
        run.html.append(f'<p>{rounds[0].explanation}</p>')
    index = run.outp / 'index.html'
    index.write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>tissue_sim_ros demo</title>"
        '<style>body{font-family:sans-serif;max-width:1100px;margin:auto}</style></head><body>'
        '<h1>tissue_sim_ros demo</h1>' + ''.join(run.html) + '</body></html>',
        encoding='utf-8',
    )
    run.results['index'] = index


#: The demo, in order: (what the line says, the step).
STEPS = (
    (
        (
            'physics check: seed protocols (Table 10.1) vs independent solve_ivp; distributed run '
            '(first run compiles the kernels)'
        ),
        step_physics,
    ),
    (
        'live teleoperation loop: tissue_force_node + two delay_node links (intercontinental)',
        step_live_loop,
    ),
    ('replay of the live bag against the core', step_replay),
    (
        'diagnosis of bundled data with hidden effects, from wiechert-linear',
        step_diagnosis_synthetic,
    ),
    (
        'diagnosis of the real silicone phantom (Ecoflex 00-30), from wiechert-linear',
        step_diagnosis_phantom,
    ),
    (
        (
            'model-mediated teleoperation, closed loop in simulated time: 200 ms one way, 20 s of'
            ' palpation, delayed direct feedback vs the predictor'
        ),
        step_teleop,
    ),
    ('report', step_report),
)


#: Steps that depend on nothing the others make: started in forked processes once the live
#: loop is done, shown in their turn (background.py). Side by side, the phantom's diagnosis
#: fits while the bundled data's is in a serial stage, and the bench fills the gaps.
BACKGROUND = (step_diagnosis_phantom, step_teleop)


def main(out_dir: str = 'tissue-sim-demo', quiet: bool = False) -> int:
    """Run every step of :data:`STEPS`; exit status 0 when every check held."""
    run = DemoRun(out_dir, quiet)
    run.say(
        'tissue_sim_ros demo: the nonlinear Wiechert tissue of Takacs, Rudas and Haidegger, end'
        ' to end'
    )
    started: dict = {}
    for number, (title, step) in enumerate(STEPS):
        if STEPS[number - 1][1] is step_live_loop:  # the 1 kHz nodes are done: share the cores
            started = {s: BackgroundStep(s, run) for _, s in STEPS if s in BACKGROUND}
        if step in started:
            run.say(f'{run.clock()} [{number}/{len(STEPS) - 1}] {title} (ran beside the steps'
                    ' before it) ...')
            started.pop(step).show(run)
        else:
            run.say(f'{run.clock()} [{number}/{len(STEPS) - 1}] {title} ...')
            step(run)
    run.say(f'{run.clock()} done: report {run.results["index"].resolve()}')
    return 0 if run.ok else 1


def live_summary(live: dict) -> str:
    f, r = live['forward'], live['return']
    return (
        f'wrenches {live["wrenches"]}, rate {live["rate_hz"]:.1f} Hz, period p50'
        f' {live["period_ms_p50"]:.3f} ms p99 {live["period_ms_p99"]:.3f} ms\nforward link:'
        f' {f["messages"]} msgs, {f["dropped"]} dropped, delay {f["delay_ms_mean"]:.1f} +-'
        f' {f["delay_ms_sd"]:.1f} ms\nreturn link: {r["messages"]} msgs, {r["dropped"]} dropped,'
        f' delay {r["delay_ms_mean"]:.1f} +- {r["delay_ms_sd"]:.1f} ms'
    )


if __name__ == '__main__':
    sys.exit(main())
