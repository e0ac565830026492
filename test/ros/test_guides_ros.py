"""The guides' tissue_force_node lines start the node as written, with what they ask for.

The lines of the README's node section, of docs/materials.md's presets and of docs/nodes.md
without a ROS install: ``ros2 run tissue_sim_ros tissue_force_node ...`` runs the
executable ``ros2 run`` would (the colcon-built workspace's lib/tissue_sim_ros), a bare
``tissue_force_node ...`` the one ``source .venv/bin/activate`` puts on PATH. Each must log
its start-up line with the parameter set and contact it was given, and exit 0 on Ctrl-C.
"""

import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

from guides import block, commands
import pytest


BLOCKS = [
    ('README.md', '## The nodes'),
    ('docs/materials.md', '## Real-material presets for the node'),
    ('docs/nodes.md', '## Without a ROS install'),
]


def _lines():
    out = []
    for guide, heading in BLOCKS:
        for c in commands(block(guide, heading)):
            if c.startswith('source '):
                continue  # test_packaging checks what activating the venv gives
            out.append((guide, c))
    return out


@pytest.mark.xdist_group('colcon')  # one worker: one colcon build per run
def test_tissue_force_node_lines_start_the_node_as_written(colcon_install, tmp_path):
    lines = _lines()
    assert len(lines) == 4
    prefix = colcon_install
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    ws_env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix),
                  PYTHONPATH=f'{site}{os.pathsep}{os.environ.get("PYTHONPATH", "")}')
    procs = []
    try:
        for guide, line in lines:
            args = shlex.split(line)
            if args[:2] == ['ros2', 'run']:
                assert args[2:4] == ['tissue_sim_ros', 'tissue_force_node'], line
                script = prefix / 'lib' / 'tissue_sim_ros' / args[3]
                argv, env = [sys.executable, str(script), *args[4:]], ws_env
            else:
                assert args[0] == 'tissue_force_node', line
                exe = shutil.which('tissue_force_node')
                argv = ([exe] if exe else
                        [sys.executable, '-m', 'tissue_sim_ros.nodes.tissue_force_node'])
                argv, env = argv + args[1:], dict(os.environ)
            log = open(tmp_path / f'node{len(procs)}.log', 'w+')
            procs.append((guide, line, log, subprocess.Popen(
                argv, env=env, cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT)))
        end = time.monotonic() + 60.0
        while time.monotonic() < end:
            logs = [(tmp_path / f'node{i}.log').read_text() for i in range(len(procs))]
            if all('[INFO]' in t and ' at 1000 Hz' in t for t in logs):
                break
            if any(p.poll() is not None for *_, p in procs):
                break
            time.sleep(0.2)
    finally:
        for *_, p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for *_, p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    for i, (guide, line, log, p) in enumerate(procs):
        log.close()
        text = (tmp_path / f'node{i}.log').read_text()
        assert p.returncode == 0, f'{guide}: {line}\nexit {p.returncode}\n{text}'
        args = dict(a.split(':=', 1) for a in shlex.split(line) if ':=' in a)
        contact = args.get('contact', 'point')
        # a distributed contact runs the per-m^2 set of distributed_params, not params
        want = args['distributed_params'] if contact == 'distributed' else args['params']
        assert f"with '{want}' ({contact} contact) at 1000 Hz" in text, (guide, text)
        if 'max_force_n' in args:
            assert f"max {float(args['max_force_n']):g} N" in text, text
