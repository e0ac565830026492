"""tissue-sim simulate and demo, run as a user would (the console script in a subprocess)."""

import shutil
import subprocess
import sys

import numpy as np
import pytest

from tissue_sim_ros.core import parameter_set_named, preset, simulate
from tissue_sim_ros.core.io.data import read_csv_columns


def _tissue_sim():
    exe = shutil.which('tissue-sim')
    return [exe] if exe else [sys.executable, '-m', 'tissue_sim_ros.cli']


def run(args, cwd=None):
    return subprocess.run(
        _tissue_sim() + args, capture_output=True, text=True, timeout=600, cwd=cwd
    )


def test_simulate_cli_roundtrip(tmp_path):
    t = np.linspace(0.0, 2.0, 126)
    depth = np.minimum(t * 2e-3, 3e-3)
    inp = tmp_path / 'in.csv'
    inp.write_text(
        'time_s,depth_m\n' + ''.join(f'{float(a)!r},{float(b)!r}\n' for a, b in zip(t, depth))
    )
    out = tmp_path / 'out.csv'
    r = run(
        [
            'simulate',
            '--model',
            'wiechert-nonlinear',
            '--params',
            'takacs-nonlinear',
            '--input',
            str(inp),
            '--out',
            str(out),
        ]
    )
    assert r.returncode == 0, r.stderr
    tab = read_csv_columns(out, ('time', 'depth', 'force'))
    np.testing.assert_array_equal(tab.columns['time'], t)
    np.testing.assert_array_equal(tab.columns['depth'], depth)
    expect = simulate(
        preset('wiechert-nonlinear'), parameter_set_named('takacs-nonlinear'), t, depth
    ).force_N
    np.testing.assert_allclose(tab.columns['force'], expect, rtol=1e-15)


def test_simulate_cli_yaml_params_and_mm_units(tmp_path):
    inp = tmp_path / 'in.csv'
    inp.write_text('time_ms,depth_mm\n0,0\n1000,2\n2000,2\n')
    p = tmp_path / 'sls.yaml'
    p.write_text('model: sls\nparameters:\n  k0: 10\n  k1: 40\n  b1: 20\n')
    out = tmp_path / 'o.csv'
    r = run(
        ['simulate', '--model', 'sls', '--params', str(p), '--input', str(inp), '--out', str(out)]
    )
    assert r.returncode == 0, r.stderr
    f = read_csv_columns(out, ('force',)).columns['force']
    assert f[-1] == pytest.approx(
        10 * 2e-3 + 40 * 20 / 40 * 2e-3 * (1 - np.exp(-2.0)) * np.exp(-2.0), rel=1e-9
    )


@pytest.mark.parametrize(
    'args,needle',
    [
        (['--params', 'takacs-linear'], "model 'wiechert-nonlinear' needs parameter(s) ['kappa0'"),
        (['--model', 'wiechert'], "unknown model preset 'wiechert'"),
        (['--params', 'nope'], 'neither a parameter set'),
    ],
)
def test_simulate_cli_errors(tmp_path, args, needle):
    inp = tmp_path / 'in.csv'
    inp.write_text('time_s,depth_m\n0,0\n1,0.001\n')
    r = run(['simulate', '--input', str(inp), '--out', str(tmp_path / 'o.csv')] + args)
    assert r.returncode == 2
    assert needle in r.stderr and 'Traceback' not in r.stderr


def test_simulate_cli_bad_csv_names_line(tmp_path):
    inp = tmp_path / 'in.csv'
    inp.write_text('time_s,depth_m\n0,0\n1,x\n')
    r = run(['simulate', '--input', str(inp), '--out', str(tmp_path / 'o.csv')])
    assert r.returncode == 2 and "in.csv:3: column 'depth_m' = 'x' is not a number" in r.stderr


@pytest.fixture(scope='module')
def demo(tmp_path_factory):
    """One run of ``tissue-sim demo`` for the tests that read its output (~1 min)."""
    tmp_path = tmp_path_factory.mktemp('demo-run')
    return tmp_path, run(['demo', '--out-dir', str(tmp_path / 'demo')])


@pytest.mark.xdist_group('demo')
def test_demo_runs_end_to_end_and_writes_the_report(demo):
    tmp_path, r = demo
    assert r.returncode == 0, r.stdout + r.stderr
    out = r.stdout
    for name in ('step_hold.png', 'ramps.png', 'distributed.png', 'index.html'):
        assert (tmp_path / 'demo' / name).stat().st_size > 1000
    assert '[0/6]' in out and '[6/6]' in out and 'report' in out
    assert (
        'model-mediated teleoperation' in out
        and (tmp_path / 'demo' / 'teleop' / 'index.html').is_file()
    )
    assert 'takacs-nonlinear   step-hold 4 mm, 60 s' in out
    import importlib.util

    if (
        importlib.util.find_spec('rclpy') is not None
    ):  # the live loop ran and its bag replayed exactly
        assert 'forward link /master/pose -> /tool/pose' in out and 'return link' in out
        # each link: delivered beside configured, in order, with its link report
        assert out.count('0 order violations') == 2 and out.count('      configured 150.0') == 2
        # and each judged figure by figure against what runs that long show
        assert out.count(' s show ') == 6
        assert out.count('within 2 %') + out.count('outside 2 %') == 2
        for folder in ('forward_link', 'return_link'):
            assert (tmp_path / 'demo' / folder / 'link_report.png').stat().st_size > 10_000
        assert 'live bag (wall clock): record mode' in out and 'tolerance 1e-06 N): OK' in out
        assert (tmp_path / 'demo' / 'palpation_bag' / 'metadata.yaml').is_file()
    else:
        assert 'skipped: rclpy is not installed' in out
    # the bundled data: both hidden effects found, then nothing; the phantom: a stiffening law
    # (a finite-strain form or the exponential springs) first, then its two samples differ
    assert (
        'wiechert-linear+lateral_tension+sensor_lag' in out
        or 'wiechert-linear+sensor_lag+lateral_tension' in out
    )
    assert ('wiechert-linear+finite_strain:' in out
            or 'wiechert-linear+progressive_stiffness' in out)
    assert '+specimen_stiffness:EF30_0T_A,EF30_0T_B' in out
    assert (tmp_path / 'demo' / 'diagnosis_synthetic' / 'index.html').is_file()


@pytest.mark.xdist_group('demo')
def test_demo_report_in_a_real_browser(demo):
    """docs/development.md's browser check on the demo's report: images load, nothing cut off.

    ``bash scripts/check_report.sh`` as written runs the demo first; here it checks this
    module's demo run (the same report). Chromium comes from Debian's packages (test.sh
    installs them); without it the test is skipped unless TISSUE_SIM_REQUIRE_BROWSER is set.
    """
    import os
    from pathlib import Path

    from guides import block, commands

    (cmd,) = commands(block('docs/development.md', '## The demo report in a browser'))
    assert cmd == 'bash scripts/check_report.sh'
    root = Path(__file__).resolve().parents[2]
    script = (root / 'scripts' / 'check_report.sh').read_text()
    assert 'scripts/check_report.py "$report"' in script
    have = all(Path(p).exists() for p in ('/usr/bin/chromium', '/usr/bin/chromedriver'))
    try:
        import selenium  # noqa: F401
    except ImportError:
        have = False
    if not have:
        if os.environ.get('TISSUE_SIM_REQUIRE_BROWSER'):
            pytest.fail('Chromium, chromedriver or selenium missing (scripts/check_report.sh '
                        'installs them)')
        pytest.skip('no headless Chromium here (bash scripts/check_report.sh installs it)')
    tmp_path, r = demo
    assert r.returncode == 0, r.stdout + r.stderr
    report = tmp_path / 'demo' / 'index.html'
    res = subprocess.run([sys.executable, str(root / 'scripts' / 'check_report.py'),
                          str(report)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    pages = [ln for ln in res.stdout.splitlines() if ln.startswith('OK   ')]
    assert len(pages) >= 4 and '0 problem(s)' in res.stdout, res.stdout
    assert (tmp_path / 'demo' / 'screenshot.png').stat().st_size > 10_000


def test_simulate_accepts_a_measurement_bag(tmp_path):
    from pathlib import Path

    bag = Path(__file__).resolve().parents[1] / 'data' / 'golden' / 'ramp'
    out = tmp_path / 'o.csv'
    r = run(['simulate', '--input', str(bag), '--out', str(out)])
    assert r.returncode == 0, r.stderr
    tab = read_csv_columns(out, ('time', 'depth', 'force'))
    assert tab.columns['depth'].max() > 4e-3 and tab.columns['force'].max() > 1.0
    assert 'measured_force_N' in out.read_text().splitlines()[0]


def _options(parser):
    """Return {command: sorted (option strings, default, choices, help)} of a parser's tree."""
    import argparse

    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {name: sorted((tuple(a.option_strings) or (a.dest,), repr(a.default),
                          repr(a.choices), a.help or '') for a in p._actions)
            for name, p in sub.choices.items()}


def test_each_command_alone_has_the_options_of_the_whole_parser():
    """build_parser(only=C) gives C exactly the full parser's options, the others their names.

    main() builds only the command it runs, so that `--help` and `record` skip numba and
    scipy: the options of a command built alone may not drift from the full parser's.
    """
    from tissue_sim_ros import cli

    full = _options(cli.build_parser())
    assert len(full) == 13 and all(len(opts) > 1 for opts in full.values())
    for command in full:
        alone = _options(cli.build_parser(only=command))
        assert alone.keys() == full.keys()
        assert alone[command] == full[command], command
        # the others are there (listed, with their help line) and bare: -h only
        assert all(len(alone[c]) == 1 for c in full if c != command), command
    bare = cli.build_parser(only='')
    assert bare.format_help() == cli.build_parser().format_help()
