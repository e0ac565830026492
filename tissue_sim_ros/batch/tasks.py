"""One input of a batch: the single-input command, run in the worker's own process.

:func:`run_task` calls ``tissue_sim_ros.cli.main`` with the command line a user would type
for that input plus ``--json`` into the batch's ``results/`` folder, so a batch result is
the single command's result, byte for byte apart from its timings. Its output goes to
``logs/``; its outcome (done, diverged for a replay beyond its tolerance, failed with the
command's own error line) to ``tasks/``. Inside a cluster worker the identification's
fork pool is off (one task per worker process: no pools in pools).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path
import re
import resource
import time
import traceback

from threadpoolctl import threadpool_limits

import tissue_sim_ros


__all__ = ['task_for', 'run_task', 'code_version', 'input_digest', 'is_current']

#: exit status of a replay whose bag diverged beyond its tolerance (cli: 1)
DIVERGED_EXIT = 1
#: the single command's options the batch places itself: --json in results/, a --report
#: (wherever the user pointed it) in reports/KEY/
OWN_OPTIONS = ('--json', '--report')


def code_version() -> str:
    """Return the package version and a digest of its Python sources (what a result used)."""
    root = Path(tissue_sim_ros.__file__).parent
    h = hashlib.sha256()
    for p in sorted(root.rglob('*.py')):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return f'{getattr(tissue_sim_ros, "__version__", "0")}+{h.hexdigest()[:16]}'


def input_digest(path: Path) -> str:
    """Return a SHA-256 of an input: a file's bytes, or a folder's files (names and bytes)."""
    h = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob('*') if p.is_file())
    for p in files:
        h.update(p.relative_to(path if path.is_dir() else path.parent).as_posix().encode())
        with open(p, 'rb') as f:
            for chunk in iter(lambda: f.read(1 << 20), b''):
                h.update(chunk)
    return h.hexdigest()


def _key(command: str, path: Path, extra: list[str]) -> str:
    stem = re.sub(r'[^A-Za-z0-9_.-]+', '_', path.name)[:60] or 'input'
    digest = hashlib.sha256(
        json.dumps([command, str(path.resolve()), extra]).encode()).hexdigest()[:10]
    return f'{stem}-{digest}'


#: a bag folder's own replay tolerance (N, one number), over the batch's ``--tolerance-n``
BAG_TOLERANCE_FILE = 'tolerance_N.txt'


def task_for(command: str, path: Path, extra: list[str], out: Path) -> dict:
    """Return the task (a plain dict: it crosses to the workers) of one input.

    A bag folder holding BAG_TOLERANCE_FILE replays at that tolerance (the command's own
    ``--tolerance-n`` checks the value).
    """
    own = path / BAG_TOLERANCE_FILE if path.is_dir() else None
    if command == 'replay' and own is not None and own.is_file():
        extra = [*extra, '--tolerance-n', own.read_text(encoding='utf-8').strip()]
    key = _key(command, path, extra)
    return {
        'key': key, 'command': command, 'input': str(path), 'extra': list(extra),
        'json': str(out / 'results' / f'{key}.json'), 'log': str(out / 'logs' / f'{key}.log'),
        'record': str(out / 'tasks' / f'{key}.json'),
    }


def _argv(task: dict) -> list[str]:
    extra, cleaned, skip, report = task['extra'], [], False, False
    for a in extra:  # the batch writes each result where it keeps them
        if skip:
            skip = False
            continue
        if a in OWN_OPTIONS:
            skip, report = True, report or a == '--report'
            continue
        if a.split('=', 1)[0] in OWN_OPTIONS:
            report = report or a.startswith('--report=')
            continue
        cleaned.append(a)
    # a report asked for: one per input, in the batch's reports/ folder
    own = ['--report', str(Path(task['json']).parents[1] / 'reports' / task['key'])] \
        if report else []
    return [task['command'], task['input'], *cleaned, *own, '--json', task['json']]


def is_current(task: dict, digest: str, version: str) -> bool:
    """Return true when the task's record says it ran on this input with this code."""
    try:
        rec = json.loads(Path(task['record']).read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return False
    return (rec.get('status') in ('done', 'diverged') and rec.get('input_sha256') == digest
            and rec.get('code_version') == version and rec.get('extra') == task['extra']
            and Path(task['json']).is_file())


def run_task(task: dict, digest: str, version: str) -> dict:
    """Run one input's command here; write and return its record.

    Never raises for a bad input: the command's own error line (``tissue-sim fit: error:
    ...``), an argparse error or a traceback's last line becomes the record's ``error``.
    """
    from tissue_sim_ros import cli
    from tissue_sim_ros.core.identification import parallel

    parallel._IN_WORKER = True  # one task per worker process: no fork pool inside it
    for key in ('json', 'log', 'record'):
        Path(task[key]).parent.mkdir(parents=True, exist_ok=True)
    Path(task['json']).unlink(missing_ok=True)
    buf = io.StringIO()
    t0 = time.perf_counter()
    code, error = 0, None
    # one core per task: numpy's BLAS threads in every worker would share the cores the
    # other workers run on
    with threadpool_limits(limits=1), contextlib.redirect_stdout(buf), \
            contextlib.redirect_stderr(buf):
        try:
            code = cli.main(_argv(task))
        except SystemExit as exc:  # argparse: a bad option for this command
            code = exc.code if isinstance(exc.code, int) else 2
        except Exception:  # a bug, not a bad input: keep its traceback in the log
            traceback.print_exc(file=buf)
            code = 3
    seconds = time.perf_counter() - t0
    text = buf.getvalue()
    Path(task['log']).write_text(text, encoding='utf-8')
    if code == 0:
        status = 'done'
    elif code == DIVERGED_EXIT and task['command'] == 'replay' and Path(task['json']).is_file():
        status = 'diverged'
    else:
        status = 'failed'
        lines = [ln for ln in text.splitlines() if ln.strip()]
        error = next((ln for ln in reversed(lines) if 'error' in ln.lower()),
                     lines[-1] if lines else f'exit status {code}')
    record = {
        **task, 'status': status, 'exit_code': code, 'error': error, 'seconds': seconds,
        'input_sha256': digest, 'code_version': version,
        'peak_rss_MB': resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        'finished_unix_s': time.time(),
    }
    Path(task['record']).write_text(json.dumps(record, indent=1), encoding='utf-8')
    return record
