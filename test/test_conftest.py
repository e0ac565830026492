"""The suite's own settings: every pytest-xdist worker on a ROS domain of its own."""

import os

import pytest
from suite_env import ros_domain_id


@pytest.mark.parametrize('parent_pid', [1, 4242, 65535, 2**22 - 1])
def test_each_xdist_worker_of_a_run_gets_its_own_valid_domain(parent_pid):
    domains = [ros_domain_id(1000 + i, parent_pid, f'gw{i}') for i in range(5)]
    assert len(set(domains)) == 5
    assert all(20 <= d <= 101 for d in domains)  # Fast DDS' default port range on one host


def test_a_run_without_xdist_takes_a_domain_from_its_pid():
    assert {ros_domain_id(pid, 1, None) for pid in range(100, 180)} == set(range(20, 100))


def test_this_process_runs_on_its_workers_domain():
    """The domain really in this process's environment is its own worker's (not inherited)."""
    worker = os.environ.get('PYTEST_XDIST_WORKER')
    if not worker:
        pytest.skip('not under pytest-xdist')
    assert os.environ['ROS_DOMAIN_ID'] == str(ros_domain_id(os.getpid(), os.getppid(), worker))


def test_a_command_run_in_this_process_reports_as_a_subprocess_and_forgets_its_effects(
        tmp_path):
    """test/cli_run.py: the exit codes and output a subprocess gives, user effects dropped."""
    from cli_run import run_cli
    from guides import ROOT

    from tissue_sim_ros.core.identification.effect_api import EFFECTS

    here = os.getcwd()
    r = run_cli(['effects', '--effects', ROOT / 'test' / 'data' / 'effects' / 'dashpot.py'],
                tmp_path)
    assert r.returncode == 0 and 'node_dashpot' in r.stdout, r.stderr
    assert 'node_dashpot' not in EFFECTS and os.getcwd() == here
    bad = run_cli(['simulate', '--no-such-option'], tmp_path)
    assert bad.returncode == 2 and 'the following arguments are required' in bad.stderr
    missing = run_cli(['simulate', '--input', 'none.csv', '--out', 'o.csv'], tmp_path)
    assert missing.returncode == 2 and 'none.csv' in missing.stderr, missing.stderr
    assert not (tmp_path / 'o.csv').exists()
