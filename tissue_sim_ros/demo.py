"""The main job on an embedded default: the seed's protocols with the seed's parameters.

Simulates the takacs-nonlinear and takacs-linear Wiechert models through the seed's
step-hold (4 mm, 60 s) and 20/100 mm/min ramps (3.6 mm), checks each curve against an
independent solve_ivp integration, runs the distributed verification (6 mm at 5-40 mm/s,
Table 10.2), prints a summary and writes the plots.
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
from .core.transfer import ramp_response, step_response

DAQ_RATE_HZ = 62.5  # the seed's force DAQ sampling rate


def _say(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, flush=True)


def seed_protocols() -> list[P.Protocol]:
    """Step-hold 4 mm / 60 s and the 20 and 100 mm/min ramps to 3.6 mm."""
    return [P.step_hold(4e-3, 60.0), P.ramp(20 * P.MM_PER_MIN), P.ramp(100 * P.MM_PER_MIN)]


def run_point_models(quiet: bool = False) -> dict:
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


def run_distributed(quiet: bool = False) -> dict:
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


def main(out_dir: str = "tissue-sim-demo", quiet: bool = False) -> int:
    outp = Path(out_dir)
    t_start = time.perf_counter()
    _say("tissue_sim_ros demo: nonlinear Wiechert tissue model (Takacs, Rudas, Haidegger)", quiet)
    _say("[1/3] point model: seed protocols with Table 10.1 parameters, checked against solve_ivp "
         "(first run compiles the kernels, ~10 s)...", quiet)
    point = run_point_models(quiet)
    _say(f"{'parameter set':<18} {'protocol':<28} {'peak N':>8} {'end N':>8} {'max|sim-ref|/peak':>18}", quiet)
    for (set_name, proto), r in point.items():
        _say(f"{set_name:<18} {proto:<28} {r['peak_N']:8.4f} {r['final_N']:8.4f} {r['max_rel_dev']:18.2e}", quiet)
    _say("[2/3] distributed contact (Eq. 10.19-10.20), 6 mm, Table 10.2 parameters as printed...", quiet)
    dist = run_distributed(quiet)
    for rate, r in dist.items():
        _say(f"  {rate:>3} mm/s: force at 6 mm {r['force'][-1]:7.3f} N, run {r['run_s'] * 1e3:7.2f} ms "
             f"(seed: 0.5-1.5 s per run)", quiet)
    _say("[3/3] plots...", quiet)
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
    for p in paths:
        _say(f"  wrote {p}", quiet)
    worst = max(r["max_rel_dev"] for r in point.values())
    _say(f"done in {time.perf_counter() - t_start:.1f} s; worst deviation from the independent integration: "
         f"{worst:.2e} of peak force", quiet)
    return 0 if worst < 1e-2 else 1


if __name__ == "__main__":
    sys.exit(main())
