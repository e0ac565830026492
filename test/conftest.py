"""Shared test settings: a ROS domain per pytest process, hypothesis profiles, timings.

And the fixtures of the user-effect tests: a registry cleaned after each test, and the
three kinds of user effect the node and recorder tests run.
"""

import os
from pathlib import Path
import time

from hypothesis import HealthCheck, settings
import pytest
from suite_env import ros_domain_id


# ROS tests talk over loopback only, on a domain of their own. An xdist worker inherits the
# controlling process's environment, ROS_DOMAIN_ID included (this file ran there first), so
# a worker always sets its own: otherwise every worker shares one domain and the nodes of
# one test answer another's.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
_worker = os.environ.get('PYTEST_XDIST_WORKER')
if _worker:
    os.environ['ROS_DOMAIN_ID'] = str(ros_domain_id(os.getpid(), os.getppid(), _worker))
else:
    os.environ.setdefault('ROS_DOMAIN_ID', str(ros_domain_id(os.getpid(), os.getppid(), None)))


ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def user_effects():
    """Unregister every effect a test registered (the registry is per process)."""
    from tissue_sim_ros.core.identification.effect_api import EFFECTS, unregister_effect

    before = set(EFFECTS)
    yield
    for eid in set(EFFECTS) - before:
        unregister_effect(eid)


@pytest.fixture(params=[
    # (effect file, effect id, a parameter of it, its value)
    (ROOT / 'test' / 'data' / 'effects' / 'dashpot.py', 'node_dashpot', 'bnode', 40.0),
    (ROOT / 'examples' / 'effects' / 'surface_viscosity.py', 'surface_viscosity', 'eta_film',
     0.05),
    (ROOT / 'examples' / 'effects' / 'trocar_friction.py', 'trocar_friction', 'friction_N',
     0.1),
], ids=['structural', 'element_law', 'wrapper'])
def user_effect_case(request):
    """Return a user effect of each kind: a dashpot, an element law, a wrapper with a step."""
    return request.param


settings.register_profile(
    'ci',
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.register_profile(
    'dev', max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile(os.environ.get('HYPOTHESIS_PROFILE', 'ci'))


# ---------------------------------------------------------------- scheduling
# The longest test files first (one demo run, the diagnosis grid, ... : ~70 % of the CPU),
# so that no xdist worker is left running one of them alone at the end; the rest keep
# their order.
LONG_FIRST = (  # node-id prefixes
    'test/core/test_cli.py::test_demo',
    'test/core/test_diagnosis_grid.py::test_small_grid_cell',
    'test/core/test_diagnosis.py::test_two_hidden_effects',
    'test/core/test_cli.py',
    'test/core/test_diagnosis_grid.py',
    'test/core/test_diagnosis.py',
    'test/test_readme.py',
    'test/ros/test_readme_ros.py',
    'test/core/test_effect_forms.py',
    'test/core/test_bags.py',
)


def pytest_collection_modifyitems(items):
    def rank(item):
        return next((i for i, prefix in enumerate(LONG_FIRST) if item.nodeid.startswith(prefix)),
                    len(LONG_FIRST))

    items.sort(key=rank)


# ---------------------------------------------------------------- timing summary
# Setup, call and teardown of every test, summed per test file (on the controlling process,
# also under xdist: reports reach it with their durations).
_FILE_S: dict = {}
_COUNT = {'tests': 0}
_T0 = time.monotonic()


def pytest_runtest_logreport(report):
    path = report.nodeid.split('::', 1)[0]
    _FILE_S[path] = _FILE_S.get(path, 0.0) + report.duration
    if report.when == 'call' or (report.when == 'setup' and report.skipped):
        _COUNT['tests'] += 1


def pytest_terminal_summary(terminalreporter):
    if not _FILE_S:
        return
    tr = terminalreporter
    wall = time.monotonic() - _T0
    out = os.environ.get('TISSUE_SIM_SUITE_SUMMARY')
    if out and not os.environ.get('PYTEST_XDIST_WORKER'):
        with open(out, 'a', encoding='utf-8') as fh:  # scripts/test.sh sums the phases
            fh.write(f'{_COUNT["tests"]} {wall:.1f}\n')
    tr.write_sep('=', f'time per test file ({_COUNT["tests"]} tests, {wall:.0f} s wall)')
    for path, seconds in sorted(_FILE_S.items(), key=lambda kv: -kv[1]):
        tr.write_line(f'{seconds:8.1f} s  {path}')
