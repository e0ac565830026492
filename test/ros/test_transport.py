"""A link process's middleware transport: UDPv4 for Fast DDS unless the user chose."""

from pathlib import Path

import pytest

from tissue_sim_ros.nodes.common.transport import link_transport, use_link_transport


@pytest.mark.parametrize('rmw', [None, '', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp'])
def test_fast_dds_with_nothing_configured_gets_udp_only(tmp_path, rmw):
    environ = {} if rmw is None else {'RMW_IMPLEMENTATION': rmw}
    updates, summary = link_transport(environ, tmp_path)
    assert updates == {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    assert summary.startswith('Fast DDS over UDPv4 only')


@pytest.mark.parametrize('name,value', [
    ('FASTDDS_BUILTIN_TRANSPORTS', 'DEFAULT'),
    ('FASTDDS_BUILTIN_TRANSPORTS', 'SHM'),
    ('FASTDDS_DEFAULT_PROFILES_FILE', '/etc/mine.xml'),
    ('FASTRTPS_DEFAULT_PROFILES_FILE', '/etc/mine.xml'),
])
def test_a_users_own_fast_dds_transports_are_kept_and_named(tmp_path, name, value):
    updates, summary = link_transport({name: value}, tmp_path)
    assert updates == {}
    assert summary == f'Fast DDS: as {name}={value} sets'


@pytest.mark.parametrize('name', ['DEFAULT_FASTDDS_PROFILES.xml', 'DEFAULT_FASTRTPS_PROFILES.xml'])
def test_a_profiles_file_in_the_working_directory_is_the_users_choice(tmp_path, name):
    (tmp_path / name).write_text('<profiles/>')
    assert link_transport({}, tmp_path) == ({}, f'Fast DDS: as ./{name} sets')


def test_another_middleware_is_left_alone(tmp_path):
    assert link_transport({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, tmp_path) == (
        {}, 'rmw_cyclonedds_cpp: its own transports')


def test_use_link_transport_sets_the_variable_in_the_environment_it_is_given(tmp_path):
    environ = {'PATH': '/bin'}
    summary = use_link_transport(environ, cwd=tmp_path)
    assert environ == {'PATH': '/bin', 'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    assert 'UDPv4' in summary
    kept = {'FASTDDS_BUILTIN_TRANSPORTS': 'DEFAULT'}
    use_link_transport(kept, cwd=Path(tmp_path))
    assert kept == {'FASTDDS_BUILTIN_TRANSPORTS': 'DEFAULT'}
