"""Soak: tissue_force_node at 1 kHz, both delay links and 3 subscribers, for 10 minutes.

Soak: tissue_force_node at 1 kHz with both delay links in the loop and 3 subscribers, for
10 minutes (reported, never asserted). Run with the venv active:

    .venv/bin/python bench/bench_soak.py [--duration-s 600] [--preset intercontinental] [--json
    OUT]

The bench process is the master: it publishes a repeating palpation on /master/pose at
1 kHz and listens on /master/wrench. Forward link /master/pose -> /tool/pose and return link
/tissue/wrench -> /master/wrench are delay_node processes; three more processes subscribe to
/tissue/wrench. Reported: model steps vs the clock (missed = resynchronised steps), the
node's late-tick histogram, the model lag, RSS of every process at start (after warm-up)
and end, messages at each subscriber vs published, link counters.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped, WrenchStamped  # noqa: E402
import numpy as np  # noqa: E402
from proc_stats import cpu_s, exe, rss_mb  # noqa: E402  (bench/, next to this script)
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402

from tissue_sim_ros.core.mechanics import trajectories as P  # noqa: E402
from tissue_sim_ros.demo.live_loop import link_ros_args  # noqa: E402


SUBSCRIBER = textwrap.dedent("""
    import json, sys, time, rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import qos_profile_sensor_data
    rclpy.init(); n = rclpy.create_node(sys.argv[1])
    state = {"received": 0, "max_gap_ms": 0.0, "nonfinite": 0}
    last = [None]
    def cb(m):
        now = time.monotonic()
        if last[0] is not None:
            state["max_gap_ms"] = max(state["max_gap_ms"], (now - last[0]) * 1e3)
        last[0] = now
        state["received"] += 1
        f = m.wrench.force
        if not all(v == v and abs(v) < float("inf") for v in (f.x, f.y, f.z)):
            state["nonfinite"] += 1
    n.create_subscription(WrenchStamped, "/tissue/wrench", cb, qos_profile_sensor_data)
    # one JSON line per second: the bench reads the lines nearest its first and last sample
    n.create_timer(1.0, lambda: print(json.dumps(dict(state, wall_s=time.time())), flush=True))
    print("up", flush=True)
    try:
        rclpy.spin(n)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
""")


def start_processes(preset: str) -> dict[str, subprocess.Popen]:
    link = exe('delay_node', 'tissue_sim_ros.nodes.delay_node')
    procs = {
        'tissue_force_node': subprocess.Popen(
            exe('tissue_force_node', 'tissue_sim_ros.nodes.tissue_force_node'),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        ),
        'forward_link': subprocess.Popen(
            link + link_ros_args('forward', preset),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        ),
        'return_link': subprocess.Popen(
            link + link_ros_args('return', preset),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        ),
    }
    for i in range(3):
        procs[f'subscriber_{i}'] = subprocess.Popen(
            [sys.executable, '-c', SUBSCRIBER, f'soak_subscriber_{i}'],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
    return procs


def stop_processes(procs: dict[str, subprocess.Popen]) -> dict[str, str]:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    out = {}
    for name, p in procs.items():
        try:
            out[name] = p.communicate(timeout=15)[0] or ''
        except subprocess.TimeoutExpired:
            p.kill()
            out[name] = p.communicate()[0] or ''
    return out


def soak(duration_s: float, preset: str, warmup_s: float = 10.0, sample_s: float = 10.0) -> dict:
    procs = start_processes(preset)
    node = rclpy.create_node('soak_master')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    diags: dict[str, dict] = {}

    def on_diag(m):
        for st in m.status:
            diags[st.name.split(':')[0]] = {
                'level': (
                    int.from_bytes(st.level, 'little')
                    if isinstance(st.level, bytes)
                    else int(st.level)
                ),
                'message': st.message,
                **{kv.key: kv.value for kv in st.values},
            }

    master_wrenches = [0]
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 50)
    node.create_subscription(
        WrenchStamped,
        '/master/wrench',
        lambda m: master_wrenches.__setitem__(0, master_wrenches[0] + 1),
        QoSProfile(depth=100),
    )
    pub = node.create_publisher(PoseStamped, '/master/pose', QoSProfile(depth=100))
    samples = []
    try:
        for name in ('subscriber_0', 'subscriber_1', 'subscriber_2'):
            if procs[name].stdout.readline().strip() != 'up':
                raise RuntimeError(f'{name} did not start: {procs[name].stderr.read()}')
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not (
            {'tissue_force_node', 'forward_link', 'return_link'} <= set(diags)
            and pub.get_subscription_count() > 0
        ):
            ex.spin_once(timeout_sec=0.01)
            dead = [n for n, p in procs.items() if p.poll() is not None]
            if dead:
                raise RuntimeError(f'{dead} exited: {procs[dead[0]].stderr.read()}')
        if time.monotonic() >= end:
            raise RuntimeError(
                f'nodes did not come up within 60 s (diagnostics from {sorted(diags)})'
            )
        proto = P.palpation()
        pose = PoseStamped()
        pose.header.frame_id = 'tissue'
        pose.pose.orientation.w = 1.0
        t0 = time.monotonic()
        k, sent, t_sample = 0, 0, t0 + warmup_s
        first = None
        total = duration_s + warmup_s
        print(
            f'  soak: {duration_s:g} s after {warmup_s:g} s warm-up, palpation cycles of '
            f'{proto.duration_s:.1f} s through the {preset} links ...',
            flush=True,
        )
        while True:
            now = time.monotonic()
            el = now - t0
            if el > total:
                break
            if el >= k * 1e-3:
                pose.pose.position.z = -float(proto.depth(el % proto.duration_s))
                pose.header.stamp.sec, pose.header.stamp.nanosec = divmod(
                    time.time_ns(), 1_000_000_000
                )
                pub.publish(pose)
                sent += 1
                k = int(el * 1e3) + 1
            if now >= t_sample:
                s = {
                    't_s': el,
                    'wall_s': time.time(),
                    'rss_mb': {n: rss_mb(p.pid) for n, p in procs.items()},
                    'cpu_s': {n: cpu_s(p.pid) for n, p in procs.items()},
                    'node': dict(diags.get('tissue_force_node', {})),
                    'sent': sent,
                    'master_wrenches': master_wrenches[0],
                }
                samples.append(s)
                if first is None:
                    first = s
                else:
                    d = s['node']
                    print(
                        f'  {el - warmup_s:5.0f} s: node steps {d.get("steps")}, resynced'
                        f' {d.get("resynced_steps")}, lag'
                        f' {float(d.get("model_lag_ms", "nan")):.2f} ms, node RSS'
                        f' {s["rss_mb"]["tissue_force_node"]:.1f} MB',
                        flush=True,
                    )
                t_sample += sample_s
            ex.spin_once(timeout_sec=0.0002)
        # let the links drain and the last diagnostics arrive
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.01)
        last = {
            't_s': time.monotonic() - t0,
            'wall_s': time.time(),
            'rss_mb': {n: rss_mb(p.pid) for n, p in procs.items()},
            'cpu_s': {n: cpu_s(p.pid) for n, p in procs.items()},
            'node': dict(diags.get('tissue_force_node', {})),
            'links': {n: dict(diags.get(n, {})) for n in ('forward_link', 'return_link')},
            'sent': sent,
            'master_wrenches': master_wrenches[0],
        }
    finally:
        outputs = stop_processes(procs)
        node.destroy_node()
    subs = {
        n: _subscriber_window(outputs[n], first['wall_s'], last['wall_s'])
        for n in outputs
        if n.startswith('subscriber_')
    }
    return summarise(first, last, samples, subs, duration_s, preset)


def _subscriber_window(output: str, wall0: float, wall1: float) -> dict:
    """Messages a subscriber received between two wall times, from its once-a-second lines."""
    lines = [json.loads(x) for x in output.splitlines() if x.startswith('{')]
    if not lines:
        return {'received': 0, 'max_gap_ms': float('nan'), 'nonfinite': 0}
    a = min(lines, key=lambda x: abs(x['wall_s'] - wall0))
    b = min(lines, key=lambda x: abs(x['wall_s'] - wall1))
    return {
        'received': b['received'] - a['received'],
        'max_gap_ms': b['max_gap_ms'],
        'nonfinite': b['nonfinite'],
        'window_s': b['wall_s'] - a['wall_s'],
    }


def summarise(
    first: dict, last: dict, samples: list, subs: dict, duration_s: float, preset: str
) -> dict:
    n0, n1 = first['node'], last['node']
    hist = {
        k[len('ticks running '):-len(' steps')]: int(n1[k]) - int(n0.get(k, 0))
        for k in n1
        if k.startswith('ticks running ')
    }
    steps = int(n1['steps']) - int(n0['steps'])
    # every due step of a tick is published up to publish_catchup_steps; the rest counted
    published = steps - (int(n1.get('unpublished_steps', 0)) - int(n0.get('unpublished_steps', 0)))
    wall = last['t_s'] - first['t_s']
    lags = [float(s['node'].get('model_lag_ms', 'nan')) for s in samples[1:]] + [
        float(n1.get('model_lag_ms', 'nan'))
    ]
    cpu = {n: 100.0 * (last['cpu_s'][n] - first['cpu_s'][n]) / wall for n in last['cpu_s']}
    return {
        'duration_s': duration_s,
        'preset': preset,
        'measured_wall_s': wall,
        'model_steps': steps,
        'expected_steps': round(wall * 1000.0),
        'missed_steps': int(n1['resynced_steps']) - int(n0['resynced_steps']),
        'caught_up_steps': int(n1['caught_up_steps']) - int(n0['caught_up_steps']),
        'late_tick_histogram': hist,
        'wrenches_published': published,
        'model_lag_ms_max_at_samples': float(np.nanmax(lags)),
        'rejected_inputs': int(n1.get('rejected_inputs', 0)) - int(n0.get('rejected_inputs', 0)),
        'rss_mb_start': first['rss_mb'],
        'rss_mb_end': last['rss_mb'],
        'cpu_percent': cpu,
        # a subscriber's window is its own once-a-second lines nearest the first and last sample
        'subscribers': {
            n: dict(
                s,
                rate_hz=s['received'] / s['window_s'] if s.get('window_s') else float('nan'),
                published_rate_hz=published / wall,
            )
            for n, s in subs.items()
        },
        'poses_sent': last['sent'],
        'master_wrenches': last['master_wrenches'],
        'links': {
            n: {
                k: last['links'][n].get(k)
                for k in (
                    'received',
                    'dropped',
                    'duplicated',
                    'overflow',
                    'published',
                    'in_flight',
                    'release_lateness_p99_us',
                )
            }
            for n in last['links']
        },
        'note': (
            'counters are differences between the first sample (after warm-up) and the end; the'
            ' late-tick histogram counts ticks by the model steps they ran (1 = on time)'
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration-s', type=float, default=600.0)
    ap.add_argument(
        '--preset', default='intercontinental', help='delay_node link preset for both links'
    )
    ap.add_argument('--json')
    args = ap.parse_args()
    rclpy.init()
    try:
        r = soak(args.duration_s, args.preset)
    finally:
        rclpy.try_shutdown()
    print(
        f'model steps {r["model_steps"]} for {r["measured_wall_s"]:.1f} s of clock (expected'
        f' {r["expected_steps"]}); missed (resynchronised) {r["missed_steps"]}; caught up'
        f' {r["caught_up_steps"]}'
    )
    print(
        'late-tick histogram (steps run per tick: ticks): '
        + ', '.join(f'{k}: {v}' for k, v in r['late_tick_histogram'].items())
    )
    print(
        'RSS MB start -> end: '
        + ', '.join(
            f'{n} {r["rss_mb_start"][n]:.1f} -> {r["rss_mb_end"][n]:.1f}'
            for n in r['rss_mb_start']
        )
    )
    print('CPU %: ' + ', '.join(f'{n} {v:.0f}' for n, v in r['cpu_percent'].items()))
    for n, s in r['subscribers'].items():
        print(
            f'{n}: {s["rate_hz"]:.1f} msg/s received (node published'
            f' {s["published_rate_hz"]:.1f}/s), max gap {s["max_gap_ms"]:.1f} ms, non-finite'
            f' {s["nonfinite"]}'
        )
    print(
        f'links: {json.dumps(r["links"])}; poses sent {r["poses_sent"]}, master wrenches'
        f' {r["master_wrenches"]}'
    )
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(r, fh, indent=2)
        print(f'wrote {args.json}')


if __name__ == '__main__':
    main()
