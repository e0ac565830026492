"""The held-out gain's z score: calibrated against the noise it claims to measure.

The reference is Monte Carlo: fixed model predictions, fresh noise draws (white and
AR(1)), and the z score's spread and mean compared with N(0, 1) and with the true gain.
"""

import math

import numpy as np
import pytest

from tissue_sim_ros.core.identification.diagnosis import HeldOut


def _ar1(rng, n, sigma, rho):
    e = rng.normal(0.0, sigma * math.sqrt(1.0 - rho * rho), n)
    out = np.empty(n)
    out[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        out[i] = rho * out[i - 1] + e[i]
    return out


def _held(residuals):
    return HeldOut(float(np.sqrt(np.mean(residuals ** 2))), np.array([0.0]), residuals)


@pytest.mark.parametrize('rho', [0.0, 0.7])
def test_z_is_standard_normal_when_neither_model_predicts_better(rho):
    # two predictions equally far from the truth, on opposite sides: no true gain
    rng = np.random.default_rng(3)
    n, sigma = 3000, 0.004
    t = np.linspace(0.0, 6.0, n)
    truth = np.sin(t)
    bump = 0.002 * np.exp(-((t - 3.0) / 0.3) ** 2)  # the models differ in one region only
    zs = []
    for _ in range(400):
        y = truth + _ar1(rng, n, sigma, rho)
        zs.append(_held(y - (truth + bump)).improvement_z(_held(y - (truth - bump)), sigma, rho))
    zs = np.array(zs)
    assert abs(zs.mean()) < 0.15
    assert 0.85 < zs.std() < 1.15
    assert np.mean(zs > 2.0) < 0.05


def test_z_grows_as_the_true_gain_over_its_noise_sd():
    rng = np.random.default_rng(4)
    n, sigma = 3000, 0.004
    truth = np.zeros(n)
    lag = np.zeros(n)
    lag[1000:1040] = 0.005  # what the base misses, in 40 samples only (a lag after a step)
    # the candidate predicts it; its z: sum(lag^2) / (2 sigma |lag|) on average
    expected = float(np.sum(lag ** 2)) / (2.0 * sigma * math.sqrt(np.sum(lag ** 2)))
    zs = [_held(y - (truth + lag)).improvement_z(_held(y - truth), sigma)
          for y in (truth + lag + rng.normal(0.0, sigma, n) for _ in range(300))]
    assert abs(np.mean(zs) - expected) < 0.15
    assert 0.85 < np.std(zs) < 1.15
    # the same gain, concentrated in few blocks, is where the paired t is weak: the z score
    # is unchanged by where the gain lies (the case the sensor-lag cells failed)
    assert expected > 3.0


def test_z_is_nan_without_residuals_and_zero_for_identical_models():
    r = np.ones(5)
    assert math.isnan(HeldOut(1.0, np.ones(2)).improvement_z(_held(r), 0.1))
    assert _held(r).improvement_z(_held(r.copy()), 0.1) == 0.0
