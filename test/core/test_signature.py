"""The residual's shares along the shapes effects leave: each shape is found as itself."""

import numpy as np
import pytest

from tissue_sim_ros.core.identification.effects import ModelSpec
from tissue_sim_ros.core.identification.signature import describe_shares, residual_shares, SHAPES
from tissue_sim_ros.core.identification.synth import synthesize


@pytest.fixture(scope='module')
def data():
    exps, _ = synthesize(ModelSpec('wiechert-linear'), noise_N=0.0, seed=1)
    return exps


def _shape(ex, shape_id):
    from tissue_sim_ros.core.identification.signature import _shapes_of

    return _shapes_of(ex, ex.force_N)[shape_id]


@pytest.mark.parametrize('shape_id', [s.id for s in SHAPES])
def test_a_residual_of_one_shape_has_all_its_share_there(data, shape_id):
    # the synthetic force is the model's; measured = model + 0.5 x shape (of that model)
    measured, residuals = [], []
    for ex in data:
        r = 0.5 * _shape(ex, shape_id)
        measured.append(ex.with_force(ex.force_N + r, 'test'))
        residuals.append(r)
    shares = residual_shares(measured, residuals)
    mine = next(c for c in shares if c['shape'] == shape_id)
    assert mine['share'] == pytest.approx(1.0, abs=1e-9)
    assert shares[0]['share'] == pytest.approx(1.0, abs=1e-9)  # none can exceed it
    assert all(0.0 <= c['share'] <= 1.0 + 1e-12 for c in shares)
    others = [c for c in shares if c['shape'] != shape_id and c['share'] > 0.999]
    assert not others or shape_id in ('constant', 'out_of_contact', 'time'), others


def test_noise_has_a_small_share_everywhere(data):
    rng = np.random.default_rng(3)
    residuals = [rng.normal(0, 0.01, ex.time_s.size) for ex in data]
    shares = residual_shares(data, residuals)
    assert shares[0]['share'] < 0.02  # ~1/n of the sum of squares per shape, n ~ 5000
    text = describe_shares(shares, top=2)
    assert text.startswith('Of the simple shapes, the residual is most like ')
    assert text.count('%') == 2
