"""Run a ``tissue-sim`` command in this process, as ``subprocess.run`` would report it.

The guides' and the README's commands are run as written by the tests; a subprocess per
command cost ~1.6 s of interpreter, numba and scipy start-up each (61 of them: ~100 s of
the suite's CPU, 2026-12-25). In this process the command runs the same ``cli.main``
with the same arguments, in its own working directory, and its output is captured; what
a subprocess would isolate is restored after it (the working directory and the effects a
``--effects FILE`` registered). The console script itself is run as a subprocess by
``test/core/test_cli.py`` and the ROS commands' tests.
"""

import contextlib
import io
import os
from pathlib import Path
import subprocess
import traceback


def run_cli(args, cwd=None) -> subprocess.CompletedProcess:
    """Return ``tissue-sim ARGS`` run in ``cwd`` as a CompletedProcess (text output).

    The return code is what the console script exits with: ``main``'s, argparse's 2 on a
    bad option, 1 (with the traceback on stderr) when the command raises.
    """
    from tissue_sim_ros import cli
    from tissue_sim_ros.core.identification import effect_api
    from tissue_sim_ros.core.identification import effects  # noqa: F401 - the catalog's first

    args = [str(a) for a in args]
    before = set(effect_api.EFFECTS)
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    try:
        os.chdir(Path(cwd) if cwd is not None else here)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(args)
            except SystemExit as exc:  # argparse: --help, a bad option
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
            except Exception:  # noqa: B902 - what the interpreter prints for an uncaught error
                traceback.print_exc()
                code = 1
    finally:
        os.chdir(here)
        for effect_id in set(effect_api.EFFECTS) - before:  # a subprocess forgets them
            if effect_api.EFFECTS[effect_id].source != 'catalog':
                effect_api.unregister_effect(effect_id)
    return subprocess.CompletedProcess(['tissue-sim', *args], int(code or 0),
                                       out.getvalue(), err.getvalue())


def run(cmd, cwd=None, capture_output=True, text=True, timeout=None):
    """``subprocess.run`` of ``[sys.executable, '-m', 'tissue_sim_ros.cli', *ARGS]``, here.

    The same call as the subprocess one it replaces (its ``capture_output`` and ``text``
    as those tests pass them; no timeout applies in this process).
    """
    import sys

    prefix = [sys.executable, '-m', 'tissue_sim_ros.cli']
    if list(cmd[:3]) != prefix or not (capture_output and text):
        raise ValueError(f'not a captured tissue-sim command: {cmd[:4]}')
    return run_cli(cmd[3:], cwd)
