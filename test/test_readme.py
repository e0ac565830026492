"""Every Python example in the README runs, and the numbers it quotes are the numbers it prints."""

import contextlib
import io
from pathlib import Path
import re


README = (Path(__file__).resolve().parents[1] / 'README.md').read_text(encoding='utf-8')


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
    import subprocess
    import sys

    block = (
        README.split('## Diagnosis: what is the model missing?', 1)[1]
        .split('```bash\n', 1)[1]
        .split('```')[0]
    )
    commands = [line for line in block.splitlines() if line.startswith('tissue-sim ')]
    assert [c.split()[1] for c in commands] == ['synth', 'diagnose', 'fit']
    for cmd in commands:
        args = shlex.split(cmd)[1:]
        r = subprocess.run(
            [
                sys.executable,
                '-m',
                'tissue_sim_ros.cli',
                *args,
                *(['--starts', '2'] if args[0] in ('diagnose', 'fit') else []),
            ],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert r.returncode == 0, f'{cmd}\n{r.stdout}\n{r.stderr}'
    import json

    doc = json.loads((tmp_path / 'd.json').read_text())
    assert (
        doc['recommended'] == 'lateral_tension' and (tmp_path / 'report' / 'index.html').is_file()
    )
    assert json.loads((tmp_path / 'fit.json').read_text())['rmse_N'] < 1.3 * 0.004


def _block_after(heading: str, lang: str = 'bash') -> str:
    return README.split(heading, 1)[1].split(f'```{lang}\n', 1)[1].split('```')[0]


def _commands(block: str) -> list[str]:
    """Shell lines of a block with backslash continuations joined and comments removed."""
    joined = block.replace('\\\n', ' ')
    return [
        ln.split('  #')[0].split(' # ')[0].strip()
        for ln in joined.splitlines()
        if ln.strip() and not ln.lstrip().startswith('#')
    ]


def test_readme_simulate_command_runs_as_written(tmp_path):
    import shlex
    import subprocess
    import sys

    import numpy as np

    (cmd,) = _commands(_block_after('### Command line'))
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
    r = subprocess.run(
        [sys.executable, '-m', 'tissue_sim_ros.cli', *args[1:]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    out = np.genfromtxt(tmp_path / 'OUT.csv', delimiter=',', names=True)
    assert out.dtype.names == ('time_s', 'depth_m', 'force_N') and out['force_N'][-1] > 0.1


def test_readme_teleop_bench_command_runs_as_written_and_matches_its_table(tmp_path):
    import json
    import shlex
    import subprocess
    import sys

    (cmd,) = _commands(_block_after('## Model-mediated teleoperation'))
    args = shlex.split(cmd)
    r = subprocess.run(
        [sys.executable, '-m', 'tissue_sim_ros.cli', *args[1:], '--quiet'],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / 'tb200.json').read_text())
    assert (tmp_path / 'teleop' / 'index.html').is_file()
    # the README's 200 ms row is what this command produces (simulated time: exactly repeatable)
    row = next(ln for ln in README.splitlines() if ln.startswith('| 200 ms |'))
    cells = [c.strip() for c in row.strip('|').split('|')]
    assert (
        cells[1] == f'{doc["schemes"]["direct"]["rms_N"] * 1e3:.1f} /'
        f' {doc["schemes"]["direct"]["peak_N"] * 1e3:.0f}'
    )
    assert cells[3] == f'{doc["schemes"]["predictor"]["rms_N"] * 1e3:.1f}'
    assert cells[5] == f'**{doc["predictor_vs_direct_rms_ratio"]:.2f}×**'
    assert doc['predictor_vs_direct_rms_ratio'] >= 5.0
