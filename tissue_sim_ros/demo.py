"""The main job on an embedded default (``tissue-sim demo``, the README's first command).

0. Physics check: takacs-nonlinear/-linear through the seed's step-hold (4 mm, 60 s) and
   20/100 mm/min ramps (3.6 mm) against an independent solve_ivp; the distributed run.
1. Live loop: tissue_force_node and two delay_node links (intercontinental) as processes,
   a scripted palpation at 1 kHz, recorded into a rosbag2 MCAP bag; rate, jitter, delays.
2. Replay of that bag against the core.
3. Diagnosis of bundled data with two hidden effects, from wiechert-linear, until the
   residual is noise.
4. The same on the real silicone phantom data.
5. An HTML report.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .core import compile_model, parameter_set_named, preset, simulate
from .core import protocols as P
from .core.distributed import DistributedModel
from .core.models import linear_foster
from .core.plots import curves_png
from .core.reference import reference_parallel
from .core.transfer import ramp_response

DAQ_RATE_HZ = 62.5  # the seed's force DAQ sampling rate


def seed_protocols() -> list[P.Protocol]:
    """Step-hold 4 mm / 60 s and the 20 and 100 mm/min ramps to 3.6 mm."""
    return [P.step_hold(4e-3, 60.0), P.ramp(20 * P.MM_PER_MIN), P.ramp(100 * P.MM_PER_MIN)]


def run_point_models() -> dict:
    """Simulate both seed sets on the seed protocols; compare with independent references."""
    out = {}
    cases = [("wiechert-nonlinear", "takacs-nonlinear"), ("wiechert-linear", "takacs-linear")]
    for model_name, set_name in cases:
        compiled = compile_model(preset(model_name), parameter_set_named(set_name))
        for proto in seed_protocols():
            t, depth = proto.sample(DAQ_RATE_HZ)
            res = simulate(compiled, None, t, depth)
            ref = reference_parallel(compiled, proto, t)
            closed = None
            if model_name == "wiechert-linear":
                form = linear_foster(compiled)
                if proto.name.startswith("ramp"):
                    closed = ramp_response(form, t, proto.knots_m[-1] / proto.knots_s[-1])
            peak = float(np.max(ref))
            out[(set_name, proto.name)] = {
                "t": t, "depth": depth, "force": res.force_N, "reference": ref, "closed_form": closed,
                "peak_N": float(np.max(res.force_N)), "final_N": float(res.force_N[-1]),
                "max_rel_dev": float(np.max(np.abs(res.force_N - ref)) / peak),
            }
    return out


def run_distributed() -> dict:
    """The seed's nonuniform verification: 6 mm at 5/10/20/40 mm/s, Table 10.2 parameters."""
    dm = DistributedModel(preset("wiechert-nonlinear"), parameter_set_named("takacs-specific"))
    out = {}
    for rate_mm_s in (5, 10, 20, 40):
        proto = P.ramp(rate_mm_s * 1e-3, 6e-3, name=f"{rate_mm_s} mm/s")
        t, depth = proto.sample(1000.0)
        dm.simulate(t[:3], depth[:3])  # warm (compile) outside the timing
        t0 = time.perf_counter()
        force = dm.simulate(t, depth)
        out[rate_mm_s] = {"t": t, "depth": depth, "force": force, "run_s": time.perf_counter() - t0}
    return out


def _physics_check(outp: Path, say) -> tuple[list[Path], float]:
    """Step 0: the seed's protocols and the distributed run, against independent integration."""
    point = run_point_models()
    say(f"    {'parameter set':<18} {'protocol':<28} {'peak N':>8} {'end N':>8} {'max|sim-ref|/peak':>18}")
    for (set_name, proto), r in point.items():
        say(f"    {set_name:<18} {proto:<28} {r['peak_N']:8.4f} {r['final_N']:8.4f} {r['max_rel_dev']:18.2e}")
    dist = run_distributed()
    for rate, r in dist.items():
        say(f"    distributed, {rate:>2} mm/s: force at 6 mm {r['force'][-1]:6.3f} N in {r['run_s'] * 1e3:5.1f} ms "
            "(seed: 0.5-1.5 s per run)")
    paths = []
    sh = [k for k in point if k[1].startswith("step-hold")]
    paths.append(curves_png(
        outp / "step_hold.png", "Step-hold 4 mm, 60 s (relaxation)", "time [s]", "force [N]",
        [{"x": point[k]["t"], "y": point[k]["force"], "label": f"{k[0]} (stepper)"} for k in sh],
        [{"x": point[k]["t"][::40], "y": point[k]["reference"][::40], "label": f"{k[0]} (solve_ivp)"} for k in sh]))
    rp = [k for k in point if k[1].startswith("ramp")]
    paths.append(curves_png(
        outp / "ramps.png", "Constant-rate compression to 3.6 mm: linear is concave, nonlinear convex",
        "depth [mm]", "force [N]",
        [{"x": point[k]["depth"] * 1e3, "y": point[k]["force"], "label": f"{k[0]}, {k[1][5:15]}"} for k in rp],
        [{"x": point[k]["depth"][::8] * 1e3, "y": point[k]["reference"][::8], "label": f"{k[0]} solve_ivp"}
         for k in rp]))
    paths.append(curves_png(
        outp / "distributed.png", "Line indentation, Table 10.2 (distributed model)", "depth [mm]", "force [N]",
        [{"x": r["depth"] * 1e3, "y": r["force"], "label": f"{rate} mm/s"} for rate, r in dist.items()]))
    return paths, max(r["max_rel_dev"] for r in point.values())


def _timing_png(path: Path, gaps_ms) -> Path:
    from .core.plots import _pyplot, save_png

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.4), dpi=100)
    ax.hist(np.clip(gaps_ms, 0, 5), bins=100, color="C0")
    ax.set_yscale("log")
    ax.set_xlabel("time between wrench messages at the recorder [ms] (clipped at 5)")
    ax.set_ylabel("count")
    ax.set_title("tissue_force_node timing (1 kHz target)")
    return save_png(fig, path)


def main(out_dir: str = "tissue-sim-demo", quiet: bool = False) -> int:
    """The whole story: physics check, live loop with latency, replay, two diagnoses,
    model-mediated teleoperation, report."""
    from .core.data import read_measurements_csv
    from .core.diagnosis import diagnose_iteratively
    from .core.effects import ModelSpec
    from .core.phantom import PHANTOM_CREDIT, read_phantom_folder
    from .core.replay import plot_replay, replay_bag
    from .core.report import write_report

    outp = Path(out_dir)
    outp.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    clock = lambda: f"[{time.perf_counter() - t_start:5.1f} s]"  # noqa: E731
    say = (lambda msg: None) if quiet else (lambda msg: print(msg, flush=True))
    ok = True
    say("tissue_sim_ros demo: the nonlinear Wiechert tissue of Takacs, Rudas and Haidegger, end to end")
    say(f"{clock()} [0/6] physics check: seed protocols (Table 10.1) vs independent solve_ivp; distributed run "
        "(first run compiles the kernels) ...")
    paths, worst = _physics_check(outp, say)
    ok &= worst < 1e-2
    html_parts = [f"<p>Physics check: worst deviation from an independent integration {worst:.2e} of the peak "
                  "force.</p>"] + [f'<img src="{p.name}">' for p in paths]

    bag = outp / "palpation_bag"
    live = None
    import importlib.util

    have_ros = importlib.util.find_spec("rclpy") is not None
    if have_ros:
        from .live_demo import run_live

        if bag.exists():
            import shutil

            shutil.rmtree(bag)
        say(f"{clock()} [1/6] live teleoperation loop: tissue_force_node + two delay_node links, recorded to {bag}")
        live = run_live(bag, say)
        f, r = live["forward"], live["return"]
        say(f"    tissue_force_node: {live['wrenches']} wrenches published at {live['rate_hz']:.1f} Hz of model time "
            f"({live['arrival_rate_hz']:.1f} Hz at the recorder; the model itself steps at 1 kHz, late ticks catch "
            f"up); period at the recorder p50 {live['period_ms_p50']:.3f} ms, p99 {live['period_ms_p99']:.3f} ms, "
            f"sd {live['period_ms_sd']:.3f} ms")
        for name, l in (("forward link /master/pose -> /tool/pose", f), ("return link /tissue/wrench -> "
                                                                          "/master/wrench", r)):
            say(f"    {name}: {l['messages']} messages, {l['dropped']} dropped, delay {l['delay_ms_mean']:.1f} "
                f"+- {l['delay_ms_sd']:.1f} ms (p99 {l['delay_ms_p99']:.1f} ms)")
        html_parts.append(f'<h2>Live loop</h2><pre>{live_summary(live)}</pre>'
                          f'<img src="{_timing_png(outp / "node_timing.png", live["gaps_ms"]).name}">')
        say(f"{clock()} [2/6] replay against the core: this live bag, then the golden regression bags ...")
        res = replay_bag(bag, tolerance_N=1e-2)
        say(f"    live bag (wall clock): {res.summary()}")
        say("    (approximate by nature: the recorder logs a pose a little before or after the node used it, "
            "so a fast change can shift by a tick)")
        png = plot_replay(res, outp / "replay.png")
        html_parts.append(f"<h2>Replay</h2><p>Live bag: {res.summary()}</p><img src='{png.name}'>")
        golden = Path(__file__).resolve().parents[1] / "test" / "data" / "golden"
        if golden.is_dir():
            for g in sorted(p for p in golden.iterdir() if p.is_dir()):
                gr = replay_bag(g, tolerance_N=1e-6)
                say(f"    golden {g.name:<18} {gr.summary()}")
                html_parts.append(f"<p>golden {g.name}: {gr.summary()}</p>")
                ok &= gr.passed
    else:
        say(f"{clock()} [1/6] [2/6] skipped: rclpy is not installed (install the 'ros' extra for the live loop)")

    data_path = Path(__file__).with_name("data") / "palpation_hidden_effects.csv"
    data = read_measurements_csv(data_path)
    say(f"{clock()} [3/6] diagnosis of {data_path.name} ({len(data)} experiments, hidden effects) "
        "starting from wiechert-linear ...")
    rounds = diagnose_iteratively(ModelSpec("wiechert-linear"), data, starts=2,
                                  progress=None if quiet else (lambda m: print("    " + m, flush=True)))
    say("    " + " -> ".join(f"{r.spec.name} ({r.baseline.rmse_N * 1e3:.1f} mN)" for r in rounds)
        + f"; noise {rounds[0].noise_N * 1e3:.1f} mN")
    synth_html = write_report(outp / "diagnosis_synthetic", data, rounds, "Diagnosis: bundled data, hidden effects")
    ok &= rounds[-1].recommended is None and len(rounds) >= 3

    phantom = read_phantom_folder(Path(__file__).with_name("data") / "phantom" / "EF30_0T", every=4)
    say(f"{clock()} [4/6] diagnosis of the real silicone phantom (Ecoflex 00-30, {len(phantom)} tests, CC BY 4.0) "
        "from wiechert-linear ...")
    prounds = diagnose_iteratively(ModelSpec("wiechert-linear"), phantom, starts=2, max_rounds=3,
                                   progress=None if quiet else (lambda m: print("    " + m, flush=True)))
    say("    " + " -> ".join(f"{r.spec.name} ({r.baseline.rmse_N:.2f} N)" for r in prounds)
        + f"; error cut by a factor {prounds[0].baseline.rmse_N / prounds[-1].baseline.rmse_N:.0f}")
    phantom_html = write_report(outp / "diagnosis_phantom", phantom, prounds,
                                "Diagnosis: Ecoflex 00-30 phantom", f"<p>Data: {PHANTOM_CREDIT}</p>")
    say(f"{clock()} [5/6] model-mediated teleoperation, closed loop in simulated time: 200 ms one way, "
        "20 s of palpation, delayed direct feedback vs the predictor ...")
    from .core.teleop import TeleopConfig, teleop_bench
    from .core.teleop_report import write_teleop_report

    tele = teleop_bench(TeleopConfig(delay_s=0.2, duration_s=20.0), ("direct", "predictor"))
    td, tp = tele["schemes"]["direct"], tele["schemes"]["predictor"]
    say(f"    felt-force RMS error: direct {td['rms_N'] * 1e3:.1f} mN, predictor {tp['rms_N'] * 1e3:.1f} mN "
        f"({tele['predictor_vs_direct_rms_ratio']:.1f}x lower; {tp['rms_after_convergence_N'] * 1e3:.1f} mN once the "
        f"model is in use, {tp['converged_after_contact_s']:.2f} s after first contact); energy handed to the "
        f"operator {td['energy_J'] * 1e3:.1f} vs {tp['energy_J'] * 1e3:.2f} mJ. Full sweep with the passivity "
        "layer: tissue-sim teleop-bench / bench/bench_teleop.py")
    tele_html = write_teleop_report(outp / "teleop", tele)
    ok &= tele["predictor_vs_direct_rms_ratio"] > 1.0
    say(f"{clock()} [6/6] report ...")
    html_parts.append(f"<h2>Model-mediated teleoperation</h2><p><a href='{tele_html.relative_to(outp)}'>200 ms "
                      f"one way</a>: felt-force RMS error direct {td['rms_N'] * 1e3:.1f} mN, predictor "
                      f"{tp['rms_N'] * 1e3:.1f} mN.</p><img src='teleop/teleop_forces_200ms.png'>")
    html_parts.append(f"<h2>Diagnosis</h2><ul><li><a href='{synth_html.relative_to(outp)}'>bundled data with hidden "
                      f"effects</a>: {' -> '.join(r.spec.name for r in rounds)}</li>"
                      f"<li><a href='{phantom_html.relative_to(outp)}'>silicone phantom</a>: "
                      f"{' -> '.join(r.spec.name for r in prounds)}</li></ul>")
    for sub, rr in (("diagnosis_synthetic", rounds), ("diagnosis_phantom", prounds)):
        if len(rr) > 1:
            html_parts.append(f"<img src='{sub}/error_falling.png'>")
        html_parts.append(f"<p>{rr[0].explanation}</p>")
    index = outp / "index.html"
    index.write_text("<!doctype html><html><head><meta charset='utf-8'><title>tissue_sim_ros demo</title>"
                     "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}</style></head><body>"
                     "<h1>tissue_sim_ros demo</h1>" + "".join(html_parts) + "</body></html>", encoding="utf-8")
    say(f"{clock()} done: report {index.resolve()}")
    return 0 if ok else 1


def live_summary(live: dict) -> str:
    f, r = live["forward"], live["return"]
    return (f"wrenches {live['wrenches']}, rate {live['rate_hz']:.1f} Hz, period p50 {live['period_ms_p50']:.3f} ms "
            f"p99 {live['period_ms_p99']:.3f} ms\nforward link: {f['messages']} msgs, {f['dropped']} dropped, "
            f"delay {f['delay_ms_mean']:.1f} +- {f['delay_ms_sd']:.1f} ms\nreturn link: {r['messages']} msgs, "
            f"{r['dropped']} dropped, delay {r['delay_ms_mean']:.1f} +- {r['delay_ms_sd']:.1f} ms")


if __name__ == "__main__":
    sys.exit(main())
