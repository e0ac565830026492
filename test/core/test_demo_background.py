"""The demo's background steps: run elsewhere, shown in their turn with all they made."""

import os

import pytest

from tissue_sim_ros.demo.background import BackgroundStep
from tissue_sim_ros.demo.story import BACKGROUND, DemoRun, step_live_loop, STEPS


def _run(tmp_path):
    run = DemoRun(str(tmp_path), quiet=False)
    shown = []
    run.say = shown.append
    return run, shown


def _a_step(run):
    run.say('    first line')
    progress = run.progress()
    progress('fitting ...')
    run.html.append('<p>made in the background</p>')
    run.results['background'] = {'pid': os.getpid()}
    run.ok &= False  # its verdict must reach the demo's


def _a_failing_step(run):
    run.say('    before the failure')
    raise ValueError('no phantom data')


def test_a_background_step_runs_in_another_process_and_hands_back_everything(tmp_path):
    run, shown = _run(tmp_path)
    run.html.append('<p>before</p>')
    run.results['before'] = 1
    step = BackgroundStep(_a_step, run)
    assert shown == []  # nothing is printed until its turn
    step.show(run)
    assert shown == ['    first line', '    fitting ...']
    assert run.html == ['<p>before</p>', '<p>made in the background</p>']
    assert run.results['before'] == 1 and run.results['background']['pid'] != os.getpid()
    assert run.ok is False


def test_a_failing_background_step_raises_in_its_turn_with_its_traceback(tmp_path):
    run, shown = _run(tmp_path)
    step = BackgroundStep(_a_failing_step, run)
    with pytest.raises(RuntimeError, match=r'(?s)_a_failing_step failed.*no phantom data'):
        step.show(run)
    assert shown == ['    before the failure']
    assert run.ok is True


def test_only_steps_after_the_live_loop_run_in_the_background():
    # the live loop's 1 kHz nodes need the cores: nothing may run beside it or before it
    order = [step for _, step in STEPS]
    assert BACKGROUND and all(order.index(s) > order.index(step_live_loop) for s in BACKGROUND)


def _a_hanging_step(run):
    import time

    time.sleep(30)


def test_a_hung_background_step_ends_the_demo_with_its_name(tmp_path, monkeypatch):
    import tissue_sim_ros.demo.background as background

    monkeypatch.setattr(background, 'RESULT_TIMEOUT_S', 0.5)
    run, _ = _run(tmp_path)
    step = BackgroundStep(_a_hanging_step, run)
    with pytest.raises(RuntimeError, match='_a_hanging_step gave no result within 0.5 s'):
        step.show(run)
    step._proc.join(5.0)
    assert not step._proc.is_alive()  # killed, not left behind
