"""The real executables as subprocesses.

The real executables as subprocesses: 1 kHz for 5 s across processes, the delay node from
a config preset, and a colcon build into a temp workspace.
"""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, WrenchStamped
import numpy as np
import pytest
from rclpy.qos import qos_profile_sensor_data, QoSProfile, ReliabilityPolicy


ROOT = Path(__file__).resolve().parents[2]


def exe(name, module):
    path = shutil.which(name)
    return [path] if path else [sys.executable, '-m', module]


def start(cmd):
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(proc, timeout=10):
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f'process did not stop on SIGINT:\n{out}')
    return proc.returncode, out


def clock_jump_splits(mono_s, wall_s, stamps_s, tol_s=0.05):
    """Return the indices i where the stamps jump with the system clock (after message i).

    The receiver's two clocks advance alike unless the system clock is set (NTP, a resumed
    VM); the node's stamps (the ROS clock, i.e. the system clock) then jump as much, within
    a message or two.
    """
    wall_steps = np.diff(wall_s) - np.diff(mono_s)
    sizes = wall_steps[np.abs(wall_steps) > tol_s]
    stamp_steps = np.diff(stamps_s)
    return np.array([i for i, d in enumerate(stamp_steps)
                     if abs(d) > tol_s and np.any(np.abs(d - sizes) < 2 * tol_s)], dtype=int)


def test_clock_jump_splits_find_where_the_system_clock_stepped():
    mono = np.arange(10) * 1e-3
    wall = 1e9 + mono
    stamps = wall - 2e-3
    assert clock_jump_splits(mono, wall, stamps).size == 0
    wall[6:] += 30.0
    stamps[7:] += 30.0  # the node follows one message later
    assert list(clock_jump_splits(mono, wall, stamps)) == [6]
    stamps[3:] += 0.5  # a stamp gap the clock does not explain: not a split
    assert list(clock_jump_splits(mono, wall, stamps)) == [6]


@pytest.mark.serial  # times the node at 1 kHz: alone, after the parallel phase
@pytest.mark.ros_executor('single')  # the probe takes the middleware's reception time
@pytest.mark.parametrize('executor', ['auto', 'single'])
def test_force_node_1khz_for_5s_cross_process(ros, capsys, executor):
    proc = start(exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node')
                 + ['--ros-args', '-p', f'executor:={executor}'])
    try:
        probe = ros.node('rate_probe')
        got = []
        # best effort as the node publishes, 200 deep: with the 5 of qos_profile_sensor_data
        # this Python probe, when descheduled for more than 5 ms, lost 5-9 % of the steps on a
        # 2-core host whose Stepper.step reference is 2.5 us. A deep reader may hold a
        # backlog, so the stamps' lag is taken at the middleware's reception, not the take.
        probe_qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT)
        probe.create_subscription(
            WrenchStamped,
            '/tissue/wrench',
            lambda m, info: got.append(
                (
                    time.perf_counter(),
                    time.time(),
                    m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                    m.wrench.force.z,
                    info['received_timestamp'] * 1e-9,
                )
            ),
            probe_qos,
        )
        pose_pub = probe.create_publisher(PoseStamped, '/tool/pose', qos_profile_sensor_data)
        assert ros.spin_until(lambda: len(got) > 50, 30.0), 'no wrench from the node process'
        pose = PoseStamped()
        pose.pose.position.z = -3e-3
        got.clear()
        t_end = time.perf_counter() + 5.0
        last_pose = 0.0
        while time.perf_counter() < t_end:
            if time.perf_counter() - last_pose > 0.01:
                pose_pub.publish(pose)
                last_pose = time.perf_counter()
            ros.executor.spin_once(timeout_sec=0.0005)
    finally:
        rc, out = stop(proc)
    assert rc == 0, out
    recv = np.array([g[0] for g in got])  # monotonic (s)
    recv_wall = np.array([g[1] for g in got])  # the system clock the node stamps with (s)
    stamps = np.array([g[2] for g in got])
    force = np.array([g[3] for g in got])
    reception_wall = np.array([g[4] for g in got])  # the middleware's, system clock (s)
    rate = (len(got) - 1) / (recv[-1] - recv[0])
    gaps = np.diff(recv) * 1e3
    splits = clock_jump_splits(recv, recv_wall, stamps)
    with capsys.disabled():
        print(
            f'\n[tissue_force_node cross-process, 5 s, executor {executor}] received {len(got)}'
            ' wrenches, rate'
            f' {rate:.1f} Hz, arrival gap p50 {np.percentile(gaps, 50):.3f} ms p99'
            f' {np.percentile(gaps, 99):.3f} ms max {gaps.max():.3f} ms'
            + (f'; the system clock jumped {splits.size} time(s)' if splits.size else '')
        )
    # stamps are model time and track the system clock they are stamped with (no drift):
    # checked against the receiver's system clock, not its monotonic one. A CI machine's
    # clock once stepped 30 s forward mid-test and the node rightly followed it (model time
    # resynchronises to the ROS clock), so the step checks run between such jumps.
    latency_ms = (reception_wall - stamps) * 1e3
    fifth = len(got) // 5
    early, late = np.median(latency_ms[:fifth]), np.median(latency_ms[-fifth:])
    assert -5.0 < np.median(latency_ms) < 50.0, f'stamps {np.median(latency_ms):.1f} ms behind'
    assert abs(late - early) < 20.0, f'stamps drift: {early:.1f} ms behind, then {late:.1f} ms'
    for part in np.split(np.arange(len(got)), splits + 1):
        # 1 ms multiples, increasing; every model step reaches the wire (>= 95 % received)
        dstamp = np.diff(stamps[part])
        assert np.all(dstamp > 0)
        np.testing.assert_allclose(np.round(dstamp / 1e-3), dstamp / 1e-3, atol=1e-3)
        steps = np.unique(np.round((stamps[part] - stamps[part[0]]) / 1e-3).astype(int))
        assert steps.size >= 0.95 * (steps[-1] + 1), f'{steps.size} of {steps[-1] + 1} received'
    assert force[-1] > 0.1  # pressing 3 mm for 5 s gives a real (relaxing) force


def test_delay_node_from_config_preset(ros, tmp_path):
    cfg = ROOT / 'config' / 'delay_lan.yaml'
    proc = start(
        exe('delay_node', 'tissue_sim_ros.nodes.delay_node')
        + [
            '--ros-args',
            '-p',
            'input_topic:=/m/pose',
            '-p',
            'output_topic:=/s/pose',
            '--params-file',
            str(cfg),
        ]
    )
    try:
        probe = ros.node('delay_probe')
        q = QoSProfile(depth=100)
        pub = probe.create_publisher(PoseStamped, '/m/pose', q)
        out = []
        probe.create_subscription(PoseStamped, '/s/pose', out.append, q)
        deadline = time.monotonic() + 30.0
        while not out and time.monotonic() < deadline:
            pub.publish(PoseStamped())
            ros.spin_for(0.05)
        assert out, 'delay_node relayed nothing'
    finally:
        rc, log = stop(proc)
    assert rc == 0, log
    assert (
        'delay 1 ms' in log and 'relaying geometry_msgs/msg/PoseStamped /m/pose -> /s/pose' in log
    )


def test_bad_parameter_exits_with_clear_error():
    r = subprocess.run(
        exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node')
        + ['--ros-args', '-p', 'model:=wiechert'],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "unknown model preset 'wiechert'" in r.stderr


@pytest.mark.xdist_group('colcon')  # one worker: one colcon build per run
def test_colcon_build_installs_executables_and_ament_index(colcon_install, tmp_path):
    prefix = colcon_install
    for name in ('tissue_force_node', 'delay_node', 'predictor_node'):
        assert (prefix / 'lib' / 'tissue_sim_ros' / name).is_file()
    assert (
        prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'tissue_sim_ros'
    ).is_file()
    assert (
        prefix / 'share' / 'tissue_sim_ros' / 'config' / 'delay_intercontinental.yaml'
    ).is_file()
    # what `ros2 run tissue_sim_ros tissue_force_node` executes, with the workspace environment
    site = next((prefix / 'lib').glob('python3*/site-packages'))
    env = dict(
        os.environ,
        PYTHONPATH=f'{site}{os.pathsep}{os.environ.get("PYTHONPATH", "")}',
        AMENT_PREFIX_PATH=str(prefix),
    )
    script = prefix / 'lib' / 'tissue_sim_ros' / 'tissue_force_node'
    r = subprocess.run(
        [sys.executable, str(script), '--ros-args', '-p', 'model:=nope'],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=tmp_path,
    )
    assert r.returncode == 2 and "unknown model preset 'nope'" in r.stderr
    probe = subprocess.run(
        [sys.executable, '-c', 'import tissue_sim_ros, sys; print(tissue_sim_ros.__file__)'],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=tmp_path,
    )
    assert str(site) in probe.stdout
    cfg = subprocess.run(
        [
            sys.executable,
            '-c',
            'from tissue_sim_ros.core.io.config_files import config_dir; print(config_dir())',
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        cwd=tmp_path,
    )
    assert str(prefix / 'share' / 'tissue_sim_ros' / 'config') in cfg.stdout, cfg.stderr


def publish_while_spinning(pub, msg, rate_hz, duration_s, ros):
    """Publish ``msg`` stamped with the wall clock at ``rate_hz``, spinning between; the count."""
    sent, t0 = 0, time.monotonic()
    next_s = t0
    while time.monotonic() - t0 < duration_s:
        if time.monotonic() >= next_s:
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns(), 10**9)
            pub.publish(msg)
            sent += 1
            next_s += 1.0 / rate_hz
        ros.executor.spin_once(timeout_sec=max(0.0, next_s - time.monotonic()))
    return sent


# Fast DDS announces a participant every 3 s; at a subscriber's first periodic announcement
# it once loses the samples of a 14-136 ms window, and the reliable reader holds the rest
# until the next heartbeat (a depth-10 receiver lost 230-305 of 10 000 in 5 of 14 runs of a
# 150 ms link at 1 kHz that streamed across it, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# as here; 0 of 6 streaming from 4 s after the receiver started). The links are measured
# after it: the start-up transient is the middleware's, not the link's
RECEIVER_SETTLE_S = 3.5


def measure_real_link(ros, tmp_path, link_args, rate_hz, duration_s, settle_s=1.5):
    """Run a real delay_node /m/pose -> /s/pose and measure it at a receiver of its own.

    The stream starts ``RECEIVER_SETTLE_S`` after the receiver is ready. The receiver
    (``link_receiver.py``: a depth-10 subscriber in a process of its own) takes each
    delay from the publisher's stamp; the node's own counters come from
    ``/diagnostics``. Returns ``(sent, delays_ms, counters)``.
    """
    proc = start(exe('delay_node', 'tissue_sim_ros.nodes.delay_node') + [
        '--ros-args', '-p', 'input_topic:=/m/pose', '-p', 'output_topic:=/s/pose',
        '-p', 'message_type:=geometry_msgs/msg/PoseStamped', *link_args])
    receiver = start([sys.executable, str(Path(__file__).with_name('link_receiver.py')),
                      '/s/pose', str(tmp_path / 'delays.npy')])
    counters = {}
    try:
        assert receiver.stdout.readline().strip() == 'ready'
        ready_s = time.monotonic()
        probe = ros.node('link_probe')
        pub = probe.create_publisher(PoseStamped, '/m/pose', QoSProfile(depth=10))
        probe.create_subscription(
            DiagnosticArray, '/diagnostics',
            lambda m: counters.update({kv.key: kv.value for st in m.status for kv in st.values}),
            10)
        assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 30.0)
        # the link is measured from after the receiver's first periodic announcement
        # (nodes/common/transport.py: Fast DDS loses a window of samples there once)
        ros.spin_for(max(0.5, ready_s + RECEIVER_SETTLE_S - time.monotonic()))
        sent = publish_while_spinning(pub, PoseStamped(), rate_hz, duration_s, ros)
        ros.spin_for(settle_s)
    finally:
        rc, log = stop(proc)
        rc_receiver, log_receiver = stop(receiver)
    assert rc == 0, log
    assert rc_receiver == 0, log_receiver
    counters.update(receiver_holds(tmp_path / 'delays.middleware.npy'))
    return sent, np.load(tmp_path / 'delays.npy') / 1e6, counters


def receiver_holds(path):
    """Return the longest the middleware held a sample, and the receiver one it had (ms).

    From the receiver's per-message source and reception timestamps and its take time: a
    middleware hold is reception - source, a receiver stall take - reception. Each as text,
    beside the node's counters, so a failing count says where the messages went.
    """
    t = np.load(path).astype(float) / 1e6
    if not t.size:
        return {'middleware_hold_max_ms': 'n/a', 'receiver_stall_max_ms': 'n/a'}
    return {'middleware_hold_max_ms': f'{np.max(t[:, 1] - t[:, 0]):.1f}',
            'receiver_stall_max_ms': f'{np.max(t[:, 2] - t[:, 1]):.1f}'}


@pytest.mark.serial  # 1 kHz through a real process: alone, after the parallel phase
@pytest.mark.parametrize('rate_hz,duration_s', [(1000.0, 5.0), (100.0, 4.0)],
                         ids=['1kHz', '100Hz'])
def test_a_real_delay_node_delivers_its_configured_delay_and_every_message(
        ros, tmp_path, rate_hz, duration_s):
    """150 ms with 5 ms normal jitter in time (10 ms correlation), order kept, depth 10.

    The delay the link held each message (its /diagnostics) is the configured one within
    2 %; the receiver, from the publisher's stamps, sees that plus the transport. The node
    relays every message (its counters) and (no loss configured) the subscriber gets at
    least 99 % of them. The short correlation time gives 5 s of run ~250 independent
    delays (the mean's standard error ~0.3 ms, a tenth of the 2 % checked). The path's falls are
    capped at a quarter of time's speed, so no message is held back and none leaves in a burst;
    with the per-message model the same link delivers a running maximum, in bursts a
    depth-10 subscriber loses.
    """
    sent, delay_ms, counters = measure_real_link(
        ros, tmp_path, ['-p', 'delay_s:=0.15', '-p', 'jitter_s:=0.005',
                        '-p', 'jitter_distribution:=normal', '-p', 'jitter_correlation_s:=0.01',
                        '-p', 'seed:=5'], rate_hz, duration_s)
    held_ms, held_p50_ms = float(counters['held_mean_ms']), float(counters['held_p50_ms'])
    print(f'\n[delay_node {rate_hz:g} Hz, 150 ms + 5 ms normal in time] received'
          f' {len(delay_ms)} of {sent}, delay {np.mean(delay_ms):.1f} +-'
          f' {np.std(delay_ms):.1f} ms (median {np.median(delay_ms):.1f}), of which the link'
          f' held {held_ms:.1f} +- {counters["held_sd_ms"]} ms (median {held_p50_ms:.1f});'
          f' the node: {counters}')
    # the link itself relays every message (its counters), and the subscriber gets them
    assert (counters['received'], counters['published']) == (str(sent), str(sent)), counters
    assert counters['held_back'] == '0'
    # the goal: 99 % at the receiver. (Before the stream started after the
    # receiver's start-up, Fast DDS sometimes held a sample ~250 ms with every later one
    # behind it: 9 737 and 9 741 of 10 000 were seen; RECEIVER_SETTLE_S)
    assert sent > 0.9 * rate_hz * duration_s and len(delay_ms) >= 0.99 * sent
    # the delay the link itself delivered, from its reception of each message to its release
    # (its own figure): the configured one within 2 %. As a median: the mean also carries the
    # host's stalls of the node process (release lateness p99 6-33 ms and a held mean of
    # 150.8-153.0 ms at 1 kHz on a 2-core host whose Stepper.step reference is 2.5-2.8 us;
    # the median of this normal jitter is its mean)
    assert held_p50_ms == pytest.approx(150.0, rel=0.02), counters
    # the receiver, from the publisher's stamps, sees that plus two transport hops and its
    # own wake-up: 1.0-1.7 ms more (medians) on that host, at 100 Hz and 1 kHz. Never less,
    # and never by as much as a message held back behind another would add
    assert 0.0 < np.median(delay_ms) - held_p50_ms < 10.0, (np.median(delay_ms), held_p50_ms)
    # the goal: the mean at the receiver within 2 % of the configured one. Over UDP
    # and from after the receiver's start-up (see measure_real_link): 150.9-151.2 ms quiet,
    # 151.5-152.5 ms under two CPU hogs (5 runs each rate; Stepper.step 1.24 us). (Over
    # shared memory, on a host with a 2.5-2.8 us reference, 152.5-155.8 ms was seen)
    assert np.mean(delay_ms) == pytest.approx(150.0, rel=0.02), np.mean(delay_ms)
    # it jitters, by about what it was told: the spread as a robust sigma (1.4826 x the
    # median absolute deviation), since a stall of this Python receiver makes the messages
    # it takes late look delayed (a CI run: 584 of 600 received, sd 9.3 ms, while the node
    # relayed all 600 with release lateness p99 0.8 ms and no burst)
    mad = np.median(np.abs(delay_ms - np.median(delay_ms)))
    assert 3.0 < 1.4826 * mad < 8.0, (1.4826 * mad, np.std(delay_ms))


@pytest.mark.serial
@pytest.mark.parametrize('preset', ['lan', 'intercontinental', 'space'])
def test_every_preset_through_a_real_delay_node_at_1khz_loses_only_what_it_drops(
        ros, tmp_path, preset):
    """Each preset at 1 kHz: the depth-10 receiver gets every message the link released.

    The node's counters say what the link decided (its loss is the core's, tested there);
    downstream, at most 1 % of the sent count more may be missing.
    """
    from tissue_sim_ros.nodes.delay_node import preset_values

    delay_s = preset_values(preset)['delay_s']
    sent, delay_ms, counters = measure_real_link(
        ros, tmp_path, ['-p', f'preset:={preset}'], 1000.0, 3.0, settle_s=delay_s + 1.5)
    published = int(counters['published'])
    print(f'\n[delay_node preset {preset}, 1 kHz] sent {sent}, link dropped'
          f' {counters["dropped"]}, released {published}, received {len(delay_ms)};'
          f' delay {np.mean(delay_ms):.1f} +- {np.std(delay_ms):.1f} ms'
          f' (p99 {np.percentile(delay_ms, 99):.1f}); release lateness p50'
          f' {counters.get("release_lateness_p50_us")} us, p99'
          f' {counters.get("release_lateness_p99_us")} us, max'
          f' {counters.get("release_lateness_max_us")} us, largest burst'
          f' {counters.get("largest_burst")}; longest middleware hold'
          f' {counters["middleware_hold_max_ms"]} ms, receiver stall'
          f' {counters["receiver_stall_max_ms"]} ms')
    assert int(counters['received']) == sent
    assert published == sent - int(counters['dropped'])
    assert counters['held_back'] == '0'
    # the process runs Fast DDS over UDPv4 (nodes/common/transport.py): with the default
    # discovery range that alone kept a subscriber's start-up from costing ~0.25 s of the
    # stream (this preset under two CPU hogs: 151-256 lost in 5 of 30 runs over shared
    # memory, 0 of 30 over UDP); here the stream starts after it (RECEIVER_SETTLE_S)
    assert counters['transport'].startswith('Fast DDS over UDPv4'), counters
    # the goal: the receiver misses at most 1 % of the sent count beyond the link's drops
    assert len(delay_ms) >= published - 0.01 * sent, counters


@pytest.mark.serial
def test_a_fixed_50ms_link_releases_within_300us_of_its_release_times(ros, tmp_path):
    """A plain 50 ms link at 200 Hz: the node's release error (its own clock) and the receiver.

    The real-time goal: the median release within 0.3 ms of the release time. The receiver's
    figure adds the transport and its own wake-up, printed for the record.
    """
    sent, delay_ms, counters = measure_real_link(
        ros, tmp_path, ['-p', 'delay_s:=0.05'], 200.0, 3.0)
    late_p50 = float(counters['release_lateness_p50_us'])
    print(f'\n[delay_node fixed 50 ms, 200 Hz] release lateness p50 {late_p50} us, p99'
          f' {counters["release_lateness_p99_us"]} us; at the receiver'
          f' {np.median(delay_ms) - 50:+.2f} ms median, p99'
          f' {np.percentile(delay_ms, 99) - 50:+.2f} ms; received {len(delay_ms)} of {sent}')
    assert abs(late_p50) < 300.0
    # every message arrives, within the preset tests' 1 % (946 of 1 000 were once seen at
    # 200 Hz, before the stream started after the receiver's start-up: RECEIVER_SETTLE_S)
    assert len(delay_ms) >= 0.99 * sent
