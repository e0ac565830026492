"""The noise of a measured force: white (second differences) and AR(1) (ROS-free).

The diagnosis scales its evidence by it, and a fit's ``starts="auto"`` stops early only
where its best reaches it.
"""

from __future__ import annotations

import math

import numpy as np

from tissue_sim_ros.core.io.experiment import Experiment


__all__ = ['estimate_noise', 'coloured_noise', 'noise_sd', 'NOISE_CONSISTENT', 'RHO_COLOURED']

NOISE_CONSISTENT = 1.15  # an RMSE within this factor of the noise: nothing left to explain


def estimate_noise(experiments: list[Experiment]) -> float:
    """Return the noise standard deviation (N) of the measured force.

    Robust MAD of second differences, median over experiments.
    """
    vals = []
    for e in experiments:
        d2 = np.diff(e.force_N, 2)
        if d2.size >= 5:
            vals.append(1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) / math.sqrt(6.0))
    return float(np.median(vals)) if vals else math.nan


RHO_COLOURED = 0.2  # lag-1 correlation of the noise above which it is treated as coloured


SLOPE_WINDOW = 21  # samples of the running median that takes the signal's slope out
SLOPE_CORRECTION = 1.0272  # white noise: MAD of first differences / MAD of them minus the median


def coloured_noise(experiments: list[Experiment],
                   residuals: list[np.ndarray] | None = None) -> tuple[float, float]:
    """Return (sigma N, lag-1 correlation rho) of AR(1) noise in the measured forces.

    For AR(1) noise ``e`` of standard deviation sigma, ``var(de) = 2 sigma^2 (1 - rho)`` and
    ``var(d2e) = 2 sigma^2 (1 - rho)(3 - rho)``: their ratio is ``3 - rho`` (3 for white
    noise, which the second-difference estimate of :func:`estimate_noise` assumes; for
    rho = 0.7 that estimate is 0.48 sigma). Robust (MAD) variances of the second
    differences and of the first differences with the local slope (a running median)
    taken out, of the measured forces or, better, of a fit's ``residuals`` (measured -
    model: the signal's curvature gone, a missing effect's slow part taken out by the
    running median); rho clipped to [0, 0.95].
    """
    from numpy.lib.stride_tricks import sliding_window_view

    d1s, d2s = [], []
    series = residuals if residuals is not None else [e.force_N for e in experiments]
    for f in series:
        if f.size < 3 * SLOPE_WINDOW:
            continue
        d1 = np.diff(f)
        slope = np.median(sliding_window_view(d1, SLOPE_WINDOW), axis=1)
        half = SLOPE_WINDOW // 2
        d1s.append(d1[half:half + slope.size] - slope)
        d2s.append(np.diff(f, 2))
    if not d1s:
        return math.nan, 0.0
    d1, d2 = np.concatenate(d1s), np.concatenate(d2s)
    s1 = 1.4826 * float(np.median(np.abs(d1 - np.median(d1))))
    s2 = 1.4826 * float(np.median(np.abs(d2 - np.median(d2))))
    if s1 <= 0.0:
        return 0.0, 0.0
    # the running median also takes out a little of the noise's own first difference:
    # calibrated on white noise (ratio 3 -> rho 0), see the tests
    rho = min(max(3.0 - (s2 / (s1 * SLOPE_CORRECTION)) ** 2, 0.0), 0.95)
    return s1 * SLOPE_CORRECTION / math.sqrt(2.0 * (1.0 - rho)), rho


def noise_sd(experiments: list[Experiment]) -> float:
    """Return the noise sd (N) of the measured forces: the AR(1) figure where correlated.

    :func:`estimate_noise` assumes white noise and reads 0.48 sigma for rho = 0.7; where
    the measured forces' lag-1 correlation exceeds RHO_COLOURED, :func:`coloured_noise`'s
    larger sigma is taken (as the diagnosis does with its residuals).
    """
    white = estimate_noise(experiments)
    sigma, rho = coloured_noise(experiments)
    if rho > RHO_COLOURED and math.isfinite(sigma) and sigma > white:
        return sigma
    return white
