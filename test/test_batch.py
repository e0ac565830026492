"""tissue-sim batch: many inputs on a dask LocalCluster, each exactly the single command."""

import copy
import json
from pathlib import Path
import shutil
import subprocess
import sys

from guides import block, commands
import pytest

pytest.importorskip('dask.distributed', reason='the batch extra (dask[distributed]) is missing')

from tissue_sim_ros import cli  # noqa: E402
from tissue_sim_ros.batch.inputs import expand_inputs  # noqa: E402
from tissue_sim_ros.batch.runner import run_batch  # noqa: E402
from tissue_sim_ros.errors import ConfigurationError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / 'test' / 'data' / 'golden'
TIMINGS = {'elapsed_s', 'seconds'}


def _without_timings(doc):
    if isinstance(doc, dict):
        return {k: _without_timings(v) for k, v in doc.items() if k not in TIMINGS}
    if isinstance(doc, list):
        return [_without_timings(v) for v in doc]
    return doc


@pytest.fixture(scope='module')
def inputs(tmp_path_factory):
    """Five small measurement CSVs (an SLS tissue, different noise draws) and a malformed one."""
    d = tmp_path_factory.mktemp('inputs')
    for seed in range(5):
        assert cli.main(['synth', '--model', 'sls', '--noise', '0.004', '--seed', str(seed),
                         '--out', str(d / f'tissue{seed}.csv'), '--quiet']) == 0
    (d / 'broken.csv').write_text('specimen,experiment,time_s,depth_m,force_N\n'
                                  'S1,a,0.0,0.0,0.0\nS1,a,0.016,not-a-depth,0.1\n')
    return d


def test_a_batch_gives_the_single_commands_json_reports_the_malformed_and_reruns_nothing(
        inputs, tmp_path):
    out = tmp_path / 'batch'
    argv = ['batch', 'fit', str(inputs), '--out', str(out), '--workers', '2', '--',
            '--model', 'sls', '--starts', '2']
    r = subprocess.run([sys.executable, '-m', 'tissue_sim_ros.cli', *argv],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 1, r.stdout + r.stderr  # one input failed
    assert 'embedded LocalCluster, 2 worker process(es)' in r.stdout
    assert 'the per-task fork pool is off inside the workers' in r.stdout
    assert "broken.csv:3: column 'depth_m' = 'not-a-depth' is not a number" in r.stdout
    batch = json.loads((out / 'batch.json').read_text())
    status = {Path(rec['input']).name: rec['status'] for rec in batch['records']}
    assert status == {'broken.csv': 'failed', **{f'tissue{i}.csv': 'done' for i in range(5)}}
    # each result is the single command's JSON (its timings aside)
    for rec in batch['records'][1:]:
        single = tmp_path / f'{Path(rec["input"]).stem}.json'
        assert cli.main(['fit', rec['input'], '--model', 'sls', '--starts', '2', '--json',
                         str(single), '--quiet']) == 0
        assert _without_timings(json.loads(Path(rec['json']).read_text())) == \
            _without_timings(json.loads(single.read_text())), rec['input']
    # one table and one page for the batch
    header = (out / 'summary.csv').read_text().splitlines()[0].split(',')
    assert header[:6] == ['input', 'command', 'status', 'error', 'seconds', 'peak_rss_MB']
    assert {'rmse_N', 'param:k0', 'param:b1'} <= set(header)
    assert (out / 'summary.parquet').stat().st_size > 0
    page = (out / 'index.html').read_text()
    assert 'parameters.png' in page and 'Failed inputs (1)' in page
    # a re-run skips every input whose input and code are unchanged (the failed one reruns)
    again = run_batch('fit', [str(inputs)], out, ['--model', 'sls', '--starts', '2'], workers=2)
    assert again.skipped == 5 and [r['status'] for r in again.failed] == ['failed']
    # a changed input runs again
    changed = inputs / 'tissue0.csv'
    text = changed.read_text()
    try:
        changed.write_text(text.replace('0.0', '0.00', 1))
        third = run_batch('fit', [str(inputs / 'tissue*.csv')], out,
                          ['--model', 'sls', '--starts', '2'], workers=1)
        assert third.skipped == 4 and not third.failed
    finally:
        changed.write_text(text)


def _diverging_bag(dest: Path) -> Path:
    """Return a copy of the live golden bag whose step record says one depth 1 % off."""
    sys.path.insert(0, str(ROOT / 'test' / 'core'))
    try:
        import test_step_record as tsr
    finally:
        sys.path.pop(0)
    cfg, ticks, events, wrenches = tsr._drive()
    ticks = copy.deepcopy(ticks)
    for rows in ticks:
        deep = [i for i, row in enumerate(rows) if row[2] > 2e-3]
        if deep:
            row = list(rows[deep[0]])
            row[2] *= 1.01
            rows[deep[0]] = type(rows[deep[0]])(row) if not isinstance(rows[deep[0]], list) \
                else row
            break
    return tsr._write_bag(dest, cfg, ticks, events, wrenches)


def test_a_replay_batch_is_a_regression_gate_that_fails_on_one_diverged_bag(tmp_path):
    bags = tmp_path / 'bags'
    bags.mkdir()
    for name in ('ramp', 'sine'):
        shutil.copytree(GOLDEN / name, bags / name)
    _diverging_bag(bags / 'edited')
    out = tmp_path / 'out'
    code = cli.main(['batch', 'replay', str(bags), '--out', str(out), '--workers', '2',
                     '--quiet', '--', '--tolerance-n', '1e-9'])
    assert code == 1
    rows = (out / 'summary.csv').read_text().splitlines()
    header = rows[0].split(',')
    by_bag = {Path(r.split(',')[0]).name: dict(zip(header, r.split(','))) for r in rows[1:]}
    assert {k: v['status'] for k, v in by_bag.items()} == {
        'edited': 'diverged', 'ramp': 'done', 'sine': 'done'}
    assert float(by_bag['edited']['first_divergence_s']) > 0
    assert float(by_bag['edited']['tolerance_N']) == 1e-9
    page = (out / 'index.html').read_text()
    assert 'Regression bags: 1 diverged of 3' in page
    # a bag's own tolerance (its folder's tolerance_N.txt) decides its verdict
    (bags / 'edited' / 'tolerance_N.txt').write_text('0.05\n')
    assert cli.main(['batch', 'replay', str(bags), '--out', str(out), '--workers', '2',
                     '--quiet', '--', '--tolerance-n', '1e-9']) == 0
    rows = (out / 'summary.csv').read_text().splitlines()
    edited = dict(zip(rows[0].split(','), next(r for r in rows if 'edited' in r).split(',')))
    assert (edited['status'], float(edited['tolerance_N'])) == ('done', 0.05)
    (bags / 'edited' / 'tolerance_N.txt').write_text('loose\n')
    assert cli.main(['batch', 'replay', str(bags / 'edited'), '--out', str(tmp_path / 'bad'),
                     '--workers', '1', '--quiet']) == 1
    record = json.loads((tmp_path / 'bad' / 'batch.json').read_text())['records'][0]
    assert "argument --tolerance-n: invalid float value: 'loose'" in record['error']
    shutil.rmtree(bags / 'edited')
    assert cli.main(['batch', 'replay', str(bags), '--out', str(tmp_path / 'ok'),
                     '--workers', '1', '--quiet', '--', '--tolerance-n', '1e-9']) == 0


def test_an_input_that_names_nothing_is_a_clear_error(tmp_path):
    missing = str(tmp_path / 'nowhere' / '*.csv')
    with pytest.raises(ConfigurationError, match='nowhere/\\*.csv. names no input'):
        expand_inputs('fit', [missing])
    with pytest.raises(ConfigurationError, match='a recorded bag'):
        expand_inputs('replay', [str(tmp_path)])


def test_the_core_and_the_command_line_import_without_dask():
    code = ('import sys\n'
            'for m in ("dask", "distributed", "dask.distributed"):\n'
            '    sys.modules[m] = None\n'
            'import tissue_sim_ros.core, tissue_sim_ros.cli as cli\n'
            'sys.exit(cli.main(["batch", "fit", "tissue_sim_ros/data/phantom/EF30_0T", '
            '"--out", "/tmp/never"]))\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "pip install 'tissue_sim_ros[batch]'" in r.stderr


def test_the_batch_guide_runs_as_written(tmp_path):
    import shlex

    cmds = commands(block('docs/batch.md', '# Batch runs: many recordings, one command'))
    assert [c.split()[1] for c in cmds] == ['synth', 'synth', 'batch']
    for cmd in cmds:
        r = subprocess.run([sys.executable, '-m', 'tissue_sim_ros.cli', *shlex.split(cmd)[1:]],
                           cwd=tmp_path, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f'{cmd}\n{r.stdout}\n{r.stderr}'
    rows = (tmp_path / 'runs' / 'summary.csv').read_text().splitlines()
    header = rows[0].split(',')
    found = {Path(dict(zip(header, r.split(',')))['input']).name:
             dict(zip(header, r.split(',')))['recommended'] for r in rows[1:]}
    assert found == {'biased.csv': 'force_bias', 'clean.csv': ''}
    assert 'errors.png' in (tmp_path / 'runs' / 'index.html').read_text()


def test_a_running_scheduler_takes_the_tasks_and_an_unreachable_one_is_a_clear_error(
        inputs, tmp_path, monkeypatch):
    import dask.distributed as dd

    from tissue_sim_ros.batch import runner

    with dd.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster:
        res = run_batch('fit', [str(inputs / 'tissue1.csv')], tmp_path / 'remote',
                        ['--model', 'sls', '--starts', '2'], scheduler=cluster.scheduler_address)
    assert res.cluster == f'scheduler {cluster.scheduler_address}' and res.workers == 1
    assert [r['status'] for r in res.records] == ['done']
    monkeypatch.setattr(runner, 'CONNECT_TIMEOUT_S', 2.0)
    with pytest.raises(ConfigurationError, match='cannot reach a dask scheduler there'):
        run_batch('fit', [str(inputs / 'tissue2.csv')], tmp_path / 'nowhere', [],
                  scheduler='tcp://127.0.0.1:9')
