"""Demo steps that run beside the others, in a forked process, and are shown in their turn.

After the live loop (which needs the cores for its 1 kHz nodes), the phantom's diagnosis
and the teleoperation bench depend on nothing the next steps make. Each runs in a forked
copy of the demo from then on: its printed lines, report parts, results and verdict are
kept and handed back when the demo reaches it, so the output reads as before, in order.
The work is the same (the diagnoses and the bench are deterministic); only the cores are
shared instead of idle while one diagnosis fits serially.

Where ``fork`` is not available (Windows, macOS defaults) a step runs in its turn instead.
"""

from __future__ import annotations

import gc
import multiprocessing
import pickle
import traceback
from typing import Callable


__all__ = ['BackgroundStep']

#: how long :meth:`BackgroundStep.show` waits for a step (s): 20x the slowest step measured
#: (the phantom's diagnosis, 60 s beside the others at a 1.2 us reference), so that a host
#: 2-3x slower and shared with a test suite still finishes, and a hung child ends the demo
#: with its name instead of never
RESULT_TIMEOUT_S = 1200.0


def _child(send, step: Callable, run) -> None:
    lines: list[str] = []
    run.say = lines.append
    run.progress = lambda: None if run.quiet else (lambda m: lines.append('    ' + m))
    html_before, keys_before = len(run.html), set(run.results)
    run.ok = True  # the step's own verdict, whatever the steps before it found
    try:
        step(run)
        payload = ('ok', lines, run.html[html_before:],
                   {k: v for k, v in run.results.items() if k not in keys_before}, run.ok)
    except BaseException:  # noqa: B902 - handed to the parent, which raises it in its turn
        payload = ('error', lines, traceback.format_exc())
    send.send_bytes(pickle.dumps(payload))
    send.close()


class BackgroundStep:
    """A demo step started now in a forked process; :meth:`show` gives it its turn.

    Parameters
    ----------
    step : callable
        The step, ``step(run)``, as :data:`~tissue_sim_ros.demo.story.STEPS` holds it.
    run : DemoRun
        The demo so far; the step sees a copy of it as it is now.
    """

    def __init__(self, step: Callable, run) -> None:
        self.step = step
        self._proc = None
        if 'fork' not in multiprocessing.get_all_start_methods():
            return
        # what the steps before left for the collector is finalised here, where its threads
        # are: collected in the child, an rclpy node joined a thread the fork did not copy
        gc.collect()
        ctx = multiprocessing.get_context('fork')
        self._recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child, args=(send, step, run), daemon=False)
        self._proc.start()
        send.close()

    def show(self, run) -> None:
        """Wait for the step, then print its lines and merge its parts into ``run``.

        Raises
        ------
        RuntimeError
            The step failed; the message holds its traceback and the lines it printed.
        """
        if self._proc is None:  # no fork: the step runs now, in its turn
            self.step(run)
            return
        try:
            if not self._recv.poll(RESULT_TIMEOUT_S):
                self._proc.kill()
                raise RuntimeError(f'demo step {self.step.__name__} gave no result within'
                                   f' {RESULT_TIMEOUT_S:g} s (a hung child; killed)')
            payload = pickle.loads(self._recv.recv_bytes())  # before join: a full pipe blocks
        except EOFError:
            payload = ('error', [], "the step's process ended without a result (exit code"
                       f' {self._proc.exitcode})')
        self._proc.join()
        for line in payload[1]:
            run.say(line)
        if payload[0] == 'error':
            raise RuntimeError(f'demo step {self.step.__name__} failed:\n{payload[2]}')
        _, _, html, results, ok = payload
        run.html += html
        run.results.update(results)
        run.ok &= ok
