"""The README's and the guides' examples run as written, and print the numbers they quote."""

import contextlib
import io
import re

from cli_run import run_cli
from guides import block, commands, text


README = text('README.md')


def test_readme_python_examples_run():
    blocks = re.findall(r'```python\n(.*?)```', README, flags=re.S)
    assert blocks, 'README has no python example'
    for code in blocks:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code, 'README.md', 'exec'), {})
        for quoted in re.findall(r'print\(.*\)\s*#\s*(.+)', code):
            assert quoted.strip() in out.getvalue(), (
                f'README says {quoted!r}, example printed {out.getvalue()!r}'
            )


def test_readme_names_the_two_commands_once_in_quick_start():
    quick = README.split('## Quick start', 1)[1].split('##', 1)[0]
    cmds = re.findall(r'^bash scripts/\S+', quick, flags=re.M)
    assert cmds == ['bash scripts/demo.sh', 'bash scripts/test.sh']


def test_readme_diagnosis_commands_run_as_written(tmp_path):
    """The diagnosis block of the README, command by command, in a scratch directory."""
    import shlex

    guide = block('docs/diagnosis.md', '# Diagnosis: what is the model missing?')
    cmds = [c for c in commands(guide) if c.startswith('tissue-sim ')]
    assert [c.split()[1] for c in cmds] == ['synth', 'diagnose', 'fit']
    for cmd in cmds:
        args = shlex.split(cmd)[1:]
        r = run_cli([*args, *(['--starts', '2'] if args[0] == 'diagnose' else [])], tmp_path)
        assert r.returncode == 0, f'{cmd}\n{r.stdout}\n{r.stderr}'
    import json

    doc = json.loads((tmp_path / 'd.json').read_text())
    assert (
        doc['recommended'] == 'lateral_tension' and (tmp_path / 'report' / 'index.html').is_file()
    )
    fitted = json.loads((tmp_path / 'fit.json').read_text())
    assert fitted['rmse_N'] < 1.3 * 0.004
    assert fitted['optimum_check']['is_optimum'] and fitted['optimum_check']['starts']['run'] >= 8


def test_readme_simulate_command_runs_as_written(tmp_path):
    import shlex

    import numpy as np

    (cmd,) = commands(block('README.md', '### Command line'))
    t = np.linspace(0.0, 2.0, 201)
    np.savetxt(
        tmp_path / 'IN.csv',
        np.column_stack([t, 2e-3 * t]),
        delimiter=',',
        header='time_s,depth_m',
        comments='',
    )
    args = shlex.split(cmd)
    assert args[0] == 'tissue-sim'
    r = run_cli(args[1:], tmp_path)
    assert r.returncode == 0, r.stderr
    out = np.genfromtxt(tmp_path / 'OUT.csv', delimiter=',', names=True)
    assert out.dtype.names == ('time_s', 'depth_m', 'force_N') and out['force_N'][-1] > 0.1


def test_readme_teleop_bench_command_runs_as_written_and_matches_its_table(tmp_path):
    import json
    import shlex

    (cmd,) = commands(block('docs/teleop.md', '# Model-mediated teleoperation'))
    args = shlex.split(cmd)
    r = run_cli([*args[1:], '--quiet'], tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'tb200.json').read_text())
    assert (tmp_path / 'teleop' / 'index.html').is_file()
    # the guide's 200 ms row is what this command produces (simulated time: exactly repeatable)
    row = next(ln for ln in text('docs/teleop.md').splitlines() if ln.startswith('| 200 ms |'))
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert (
        cells[1] == f'{doc["schemes"]["direct"]["rms_N"] * 1e3:.1f} /'
        f' {doc["schemes"]["direct"]["peak_N"] * 1e3:.0f}'
    )
    assert cells[3] == f'{doc["schemes"]["predictor"]["rms_N"] * 1e3:.1f}'
    assert cells[5] == f'{doc["schemes"]["predictor_two_port"]["rms_N"] * 1e3:.1f}'
    assert cells[6] == f'{doc["predictor_vs_direct_rms_ratio"]:.2f}×'
    assert doc['predictor_vs_direct_rms_ratio'] >= 5.0


def test_teleop_guide_prior_command_runs_as_written_with_its_figures(tmp_path):
    import json
    import shlex

    (cmd,) = commands(block('docs/teleop.md', '## A prior for the first touch, on the bench'))
    args = shlex.split(cmd)
    r = run_cli(args[1:], tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'prior.json').read_text())
    fc = {k: doc['schemes'][k]['first_contact_rms_N'] * 1e3
          for k in ('predictor', 'predictor_prior')}
    line = (f'first palpation cycle: {fc["predictor_prior"]:.1f} mN with the prior against'
            f' {fc["predictor"]:.1f} without ({doc["prior_first_contact_ratio"]:.2f}x lower)')
    assert line in r.stdout
    guide = text('docs/teleop.md')
    assert f'prints `{line}`' in guide
    # and it is the users table's 0.7x row (30 s runs there)
    row = next(ln for ln in guide.splitlines() if ln.startswith('| stiffness 0.7x the prior |'))
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert cells[5].split(' / ')[1:] == [f'{fc["predictor"]:.0f}', f'{fc["predictor_prior"]:.0f}']
    assert doc['prior_first_contact_ratio'] >= 2.0
