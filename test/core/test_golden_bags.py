"""Golden bags recorded from the real node replay against the current core.

Golden bags recorded from the real node replay against the current core; a 1 % change of
any model constant is caught.
"""

from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from tissue_sim_ros.core.io.replay import replay_bag


GOLDEN = Path(__file__).resolve().parents[1] / 'data' / 'golden'
BAGS = sorted(p for p in GOLDEN.iterdir() if p.is_dir())


def test_golden_set_is_complete_and_small():
    names = {p.name for p in BAGS}
    assert {'ramp', 'step_hold', 'sine', 'recontact', 'recontact_latency'} <= names
    for p in BAGS:
        assert sum(f.stat().st_size for f in p.glob('*.mcap')) <= 200 * 1024


@pytest.mark.parametrize('bag', BAGS, ids=lambda p: p.name)
def test_golden_bag_replays_within_tolerance(bag):
    res = replay_bag(bag, tolerance_N=1e-6)
    assert res.passed, res.summary()
    assert res.time_s.size >= 800 and res.recorded_N.max() > 0.2


@pytest.mark.parametrize('name', ['k0', 'k1', 'kappa0', 'kappa1', 'b1'])
@pytest.mark.parametrize('bag', BAGS, ids=lambda p: p.name)
def test_one_percent_perturbation_fails(bag, name):
    res = replay_bag(bag)
    cfg = res.config.with_params({name: res.config.params.value(name) * 1.01})
    perturbed = replay_bag(bag, config=cfg)
    assert not perturbed.passed, f'{name} +1% went unnoticed in {bag.name}: {perturbed.summary()}'


def test_replay_cli_exit_codes(tmp_path):
    bag = GOLDEN / 'sine'
    ok = subprocess.run(
        [
            sys.executable,
            '-m',
            'tissue_sim_ros.cli',
            'replay',
            str(bag),
            '--plot',
            str(tmp_path / 'r.png'),
            '--json',
            str(tmp_path / 'r.json'),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert 'OK' in ok.stdout and (tmp_path / 'r.png').stat().st_size > 10_000
    bad = subprocess.run(
        [sys.executable, '-m', 'tissue_sim_ros.cli', 'replay', str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert bad.returncode == 2 and 'no .mcap files' in bad.stderr


def test_the_tolerance_decides_the_verdict_and_locates_the_first_divergence():
    bag = GOLDEN / 'ramp'
    cfg = replay_bag(bag).config
    cfg = cfg.with_params({'k0': cfg.params.value('k0') * 1.01})
    worst = replay_bag(bag, config=cfg).max_abs_N
    assert worst > 1e-4
    assert replay_bag(bag, tolerance_N=1.01 * worst, config=cfg).passed
    strict = replay_bag(bag, tolerance_N=0.5 * worst, config=cfg)
    assert not strict.passed and strict.tolerance_N == 0.5 * worst
    beyond = np.abs(strict.replayed_N - strict.recorded_N) > 0.5 * worst
    assert strict.first_divergence_s == strict.time_s[np.argmax(beyond)]
