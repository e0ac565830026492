"""What a residual looks like: its share along the shapes physical effects leave (ROS-free).

When no effect of the catalog explains a misfit, a researcher writing their own needs to
know what the residual follows. Each *shape* here is one regressor over every sample of
every experiment, built from the data and the model's own force: a constant, the tool's
depth and its square, the tool's velocity and its sign (dry friction), the model force and
its rate of change (a scale error, a sensor lag), time within the experiment (drift), and
out-of-contact samples. Its *share* is the fraction of the residual's sum of squares one
least-squares multiple of that shape removes, ``(r.x)^2 / ((x.x)(r.r))``: 1 when the
residual is that shape, 0 when orthogonal. Shares are not additive (shapes overlap); they
rank, they do not decide.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tissue_sim_ros.core.io.experiment import Experiment


__all__ = ['Shape', 'SHAPES', 'residual_shares', 'describe_shares']


@dataclass(frozen=True)
class Shape:
    """One regressor a residual is compared with.

    Attributes
    ----------
    id : str
        Stable name (JSON).
    text : str
        What the residual does when it follows the shape, and which physics leaves it.
    """

    id: str  # noqa: A003 - a stable name
    text: str


SHAPES = (
    Shape('constant', 'a constant offset (a force-sensor bias)'),
    Shape('depth', 'a force proportional to depth (a stiffness error)'),
    Shape('depth_squared', 'a force growing with depth squared (stiffening)'),
    Shape('velocity', 'a force proportional to the tool velocity (viscous)'),
    Shape('velocity_sign', 'a force of one size against the motion, in and out of contact'
                           ' (dry friction)'),
    Shape('model_force', 'a multiple of the model force (a scale error)'),
    Shape('force_rate', 'the rate of change of the model force (a lag between model and'
                        ' measurement)'),
    Shape('time', 'a force growing with time in each experiment (a drift)'),
    Shape('out_of_contact', 'a force where the tool is out of contact (which no tissue'
                            ' makes)'),
)


def _speed_scale(v: np.ndarray) -> float:
    """Return the speed (m/s) that counts as moving: a tenth of the median speed in motion."""
    moving = np.abs(v[v != 0.0])
    return 0.1 * float(np.median(moving)) if moving.size else 1.0


def _shapes_of(ex: Experiment, model_N: np.ndarray) -> dict[str, np.ndarray]:
    t, d = ex.time_s, ex.depth_m
    v = np.gradient(d, t) if t.size > 1 else np.zeros_like(d)
    return {
        'constant': np.ones_like(d),
        'depth': d,
        'depth_squared': d * d,
        'velocity': v,
        'velocity_sign': np.tanh(v / _speed_scale(v)),
        'model_force': model_N,
        'force_rate': np.gradient(model_N, t) if t.size > 1 else np.zeros_like(d),
        'time': t - t[0],
        'out_of_contact': (d <= 0.0).astype(float),
    }


def residual_shares(experiments: list[Experiment], residuals: list[np.ndarray]) -> list[dict]:
    """Return ``[{"shape", "share", "text"}, ...]``, largest share first.

    ``residuals`` are measured minus model force (N) per experiment, so the model force is
    the measurement minus the residual.
    """
    r = np.concatenate([np.asarray(x, dtype=float) for x in residuals])
    rr = float(r @ r)
    cols: dict[str, list] = {s.id: [] for s in SHAPES}
    for ex, res in zip(experiments, residuals):
        for k, x in _shapes_of(ex, ex.force_N - np.asarray(res, dtype=float)).items():
            cols[k].append(x)
    out = []
    for s in SHAPES:
        x = np.concatenate(cols[s.id])
        xx = float(x @ x)
        share = (float(r @ x) ** 2 / (xx * rr)) if xx > 0.0 and rr > 0.0 else 0.0
        out.append({'shape': s.id, 'share': share, 'text': s.text})
    return sorted(out, key=lambda c: -c['share'])


def describe_shares(shares: list[dict], top: int = 3) -> str:
    """Return one sentence naming the ``top`` shapes the residual is most like."""
    best = shares[:top]
    return ('Of the simple shapes, the residual is most like ' + '; then '.join(
        f'{c["text"]}, {100 * c["share"]:.0f} %' for c in best)
        + ' (the share of its sum of squares one multiple of the shape removes).')
