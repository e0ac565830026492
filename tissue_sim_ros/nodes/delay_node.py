"""delay_node: emulate a master-slave link on one topic (any message type).

Serialized pass-through: messages are never deserialized. The link decisions (delay,
jitter, loss, duplication, order) come from tissue_sim_ros.core.runtime.latency; this module
receives bytes, asks the core what to do and publishes the bytes at the release time.

Per-message record on ``~/events`` (std_msgs/Float64MultiArray, labels in its layout):
``[seq, arrival_s, delay_s (NaN if dropped), dropped, duplicated, overflow]``, published
only while someone subscribes (checked at 20 Hz). On the wall clock the releases run on a
:class:`~tissue_sim_ros.nodes.common.realtime.DeadlineRunner` thread that sleeps until each
release time (``loop:=timer``: an executor timer polls every 0.5 ms instead, as with sim
time). With ``hot_path:=raw`` (the default) that thread also takes the input itself, from
a subscription on ``delay_node_hot``, a node no executor spins, so no executor touches a
relayed message. It takes it whenever it wakes to release, and wakes for it by the link's
earliest possible next release (on each arrival only where the link has no such time).
"""

from __future__ import annotations

import collections
import math
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
import rclpy.executors
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from tissue_sim_ros.core.io.config_files import config_dir, load_ros_parameters
from tissue_sim_ros.core.runtime.latency import (
    JITTER_DISTRIBUTIONS,
    JITTER_MODELS,
    LatencyConfig,
    LatencyError,
    LatencyProcess,
    load_delay_trace,
    load_jitter_table,
)
from tissue_sim_ros.core.runtime.release_queue import ReleaseQueue
from tissue_sim_ros.errors import ConfigurationError
from tissue_sim_ros.nodes.common.diagnostics import diagnostic_array, OK
from tissue_sim_ros.nodes.common.graph import adapted_qos, message_class, topic_type
from tissue_sim_ros.nodes.common.hot_path import HotInputs, is_raw_hot_path
from tissue_sim_ros.nodes.common.params import declare, declare_all, run_node
from tissue_sim_ros.nodes.common.realtime import DeadlineRunner, LOOP_PARAMETERS, runner_options
from tissue_sim_ros.nodes.common.subscribers import MatchedSubscribers
from tissue_sim_ros.nodes.common.transport import use_link_transport


NODE_NAME = 'delay_node'
EVENT_FIELDS = ('seq', 'arrival_s', 'delay_s', 'dropped', 'duplicated', 'overflow')
LINK_PRESETS = ('lan', 'intercontinental', 'space')
RELEASE_POLL_S = 5e-4  # the executor timer's poll period (sim time, loop:=timer)
# hot path: the release thread takes its input at least this often. The input history holds
# at least HOT_HISTORY_DEPTH (100) messages: 10 ms of the 10 kHz burst the tests send
INPUT_TAKE_MAX_S = 0.01

_FLOAT_PARAMS = {  # name: (default, description, lo, hi)
    'delay_s': (0.0, 'constant one-way delay (s)', 0.0, 3600.0),
    'jitter_s': (0.0, 'jitter: half-width (uniform) or standard deviation (s)', 0.0, 3600.0),
    'jitter_correlation_s': (0.1, 'jitter_model time: correlation time of the jitter (s)',
                             1e-6, 3600.0),
    'jitter_max_fall': (0.25, 'jitter_model time: fastest fall of the delay (s per s): '
                        'messages leave at most 1 / (1 - this) times as densely as they '
                        'arrive', 1e-3, 1.0),
    'jitter_correlation': (0.0, 'jitter_model per_message: AR(1) correlation of successive '
                           'jitter values', 0.0, 0.999),
    'loss_probability': (0.0, 'Bernoulli loss probability', 0.0, 1.0),
    'loss_correlation': (0.0, 'lag-1 correlation of Bernoulli losses', 0.0, 0.999),
    'ge_p': (0.0, 'Gilbert-Elliott: P(good -> bad) per message (0 = off)', 0.0, 1.0),
    'ge_r': (1.0, 'Gilbert-Elliott: P(bad -> good) per message', 0.0, 1.0),
    'ge_loss_good': (0.0, 'Gilbert-Elliott: loss probability in the good state', 0.0, 1.0),
    'ge_loss_bad': (1.0, 'Gilbert-Elliott: loss probability in the bad state', 0.0, 1.0),
    'duplicate_probability': (0.0, 'probability that a message is delivered twice', 0.0, 1.0),
    'rate_bytes_per_s': (0.0, 'netem rate: link bandwidth (bytes/s; 0 = off), one message at '
                         'a time', 0.0, 1e12),
    'rate_overhead_bytes': (0.0, 'netem rate: bytes added to every message', 0.0, 1e9),
    'slot_s': (0.0, 'netem slot: messages leave only every slot_s (s; 0 = off)', 0.0, 3600.0),
    'slot_max_s': (0.0, 'netem slot MAX_DELAY: slot lengths uniform in [slot_s, slot_max_s] '
                   '(s; 0 = fixed slot_s)', 0.0, 3600.0),
    'reorder_probability': (0.0, 'netem reorder: probability that a message after '
                            'reorder_gap - 1 delayed ones is sent at once (needs '
                            'preserve_order false)', 0.0, 1.0),
    'reorder_correlation': (0.0, 'netem reorder: lag-1 correlation of the reorder decisions',
                            0.0, 0.999),
    'loss_state_p13': (0.0, 'netem loss state: P(1 received in gap -> 3 lost in burst); '
                       '0 with loss_state_p14 0 = off', 0.0, 1.0),
    'loss_state_p31': (1.0, 'netem loss state: P(3 lost in burst -> 1 received in gap)',
                       0.0, 1.0),
    'loss_state_p32': (0.0, 'netem loss state: P(3 lost in burst -> 2 received in burst)',
                       0.0, 1.0),
    'loss_state_p23': (1.0, 'netem loss state: P(2 received in burst -> 3 lost in burst)',
                       0.0, 1.0),
    'loss_state_p14': (0.0, 'netem loss state: P(1 received in gap -> 4 isolated loss)',
                       0.0, 1.0),
}


# a release is one publish: spinning its last 100 us costs ~2 % of a core and halves the
# median release error (74 -> 5 us) on this project's 2-core VM
_LOOP_PARAMETERS = dict(LOOP_PARAMETERS, loop_spin_s=(1e-4,) + LOOP_PARAMETERS['loop_spin_s'][1:])


def _jitter_model_text(values: dict) -> str:
    if values['jitter_model'] == 'time':
        return f'in time, correlation {values["jitter_correlation_s"] * 1e3:g} ms'
    return f'per message, correlation {values["jitter_correlation"]:g}'


def preset_values(name: str) -> dict:
    """Parameter values of a link preset from config/delay_<name>.yaml."""
    if name not in LINK_PRESETS:
        raise ConfigurationError(
            f'link preset {name!r}; expected one of {", ".join(LINK_PRESETS)}'
        )
    return load_ros_parameters(config_dir() / f'delay_{name}.yaml')


class DelayNode(Node):
    """One direction of a link: input_topic -> output_topic with emulated latency."""

    # what carries the link in the middleware, as main() chose it (transport.py); a node
    # made in a process of another's keeps that process's transports
    transport = 'as the process was started'

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._in = declare(self, 'input_topic', '/master/pose', 'topic to delay', read_only=True)
        self._out = declare(
            self, 'output_topic', '/tool/pose', 'topic to republish on', read_only=True
        )
        self._type_name = declare(
            self,
            'message_type',
            '',
            "e.g. geometry_msgs/msg/PoseStamped; '' = from graph",
            read_only=True,
        )
        link_preset = declare(
            self,
            'preset',
            '',
            f'link preset ({", ".join(LINK_PRESETS)}) for unset values',
            read_only=True,
        )
        defaults = preset_values(link_preset) if link_preset else {}
        values = {}
        for name, (default, desc, lo, hi) in _FLOAT_PARAMS.items():
            values[name] = float(
                declare(self, name, float(defaults.get(name, default)), desc, lo=lo, hi=hi)
            )
        values['jitter_distribution'] = declare(
            self,
            'jitter_distribution',
            str(defaults.get('jitter_distribution', 'uniform')),
            f'one of {", ".join(JITTER_DISTRIBUTIONS)}, table (jitter_table_file)',
        )
        values['jitter_model'] = declare(
            self,
            'jitter_model',
            str(defaults.get('jitter_model', 'time')),
            f'one of {", ".join(JITTER_MODELS)}: a process of the arrival time (delivered '
            'figures independent of the message rate) or a draw per message (netem)',
        )
        values['preserve_order'] = bool(
            declare(
                self,
                'preserve_order',
                bool(defaults.get('preserve_order', True)),
                'no message overtakes an earlier one',
            )
        )
        values['seed'] = int(
            declare(self, 'seed', 0, 'random seed (same seed, same sequence)', lo=0, hi=2**31 - 1)
        )
        values['slot_max_messages'] = int(
            declare(self, 'slot_max_messages', int(defaults.get('slot_max_messages', 0)),
                    'netem slot: most messages leaving in one slot (0 = no limit)', lo=0,
                    hi=10**6)
        )
        trace = declare(
            self,
            'delay_trace_csv',
            '',
            'CSV time_s,delay_s of a measured link, added to delay_s',
            read_only=True,
        )
        if trace:
            values['trace_times_s'], values['trace_delays_s'] = load_delay_trace(trace)
        values['slot_max_bytes'] = int(
            declare(self, 'slot_max_bytes', int(defaults.get('slot_max_bytes', 0)),
                    'netem slot bytes: most serialized bytes leaving in one slot (0 = no limit)',
                    lo=0, hi=2**31 - 1)
        )
        values['reorder_gap'] = int(
            declare(self, 'reorder_gap', int(defaults.get('reorder_gap', 1)),
                    'netem reorder gap: delayed messages between two sent at once, plus 1',
                    lo=1, hi=10**6)
        )
        table = declare(
            self,
            'jitter_table_file',
            '',
            'netem .dist table (integers, 8192 = 1 sd) for jitter_distribution table',
            read_only=True,
        )
        if table:
            values['jitter_table'] = load_jitter_table(table)
        self._use_wall = bool(
            declare(
                self,
                'use_wall_clock',
                False,
                'release on the wall clock even when use_sim_time is set',
                read_only=True,
            )
        )
        self._queue_limit = int(
            declare(
                self,
                'queue_limit',
                100000,
                'most messages in flight; beyond it new ones are dropped (tail drop)',
                read_only=True,
                lo=1,
                hi=10_000_000,
            )
        )
        self._qos_mode = declare(
            self,
            'qos_reliability',
            'auto',
            'auto (copy the input publisher) | reliable | best_effort',
            read_only=True,
        )
        self._runner_options = runner_options(declare_all(self, _LOOP_PARAMETERS),
                                              self.get_logger().warning)
        self._runner = None
        self._loop = declare(self, 'loop', 'thread', 'thread (release thread at the release '
                             f'times) | timer (executor timer every {RELEASE_POLL_S * 1e3:g} ms)',
                             read_only=True)
        if self._loop not in ('thread', 'timer'):
            raise ConfigurationError(f"loop = {self._loop!r}; expected 'thread' or 'timer'")
        self._hot_path = declare(self, 'hot_path', 'raw', 'raw (with loop thread on the wall '
                                 'clock the release thread takes the input from <name>_hot, '
                                 'a node no executor spins) | objects (the executor takes it; '
                                 'bytes either way)', read_only=True)
        self._hot_raw = is_raw_hot_path(self._hot_path)
        self._hot: HotInputs | None = None
        self._values = values
        self._process = LatencyProcess(LatencyConfig.from_mapping(values))
        self._lock = threading.Lock()
        # each message with its arrival time (s): what the link delivered is measured on it
        self._queue: ReleaseQueue[tuple[float, bytes]] = ReleaseQueue()
        self._last_arrival_s = -math.inf
        # the last 20 000 releases: how late each left (s) and how long it was held (s)
        self._lateness_s: collections.deque = collections.deque(maxlen=20000)
        self._held_s: collections.deque = collections.deque(maxlen=20000)
        self.overflow = 0
        self.published = 0
        self.largest_burst = 0  # most messages one release tick published
        self._pub = None
        self._closing = False
        # the per-message record is a second publish per message: only while someone
        # subscribes (the publisher's matched events say when)
        self._events_watch = MatchedSubscribers()
        self._events = self.create_publisher(Float64MultiArray, '~/events', 1000,
                                             event_callbacks=self._events_watch.callbacks())
        self._diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._event_msg = Float64MultiArray()
        self._event_msg.layout.dim = [
            MultiArrayDimension(
                label=','.join(EVENT_FIELDS), size=len(EVENT_FIELDS), stride=len(EVENT_FIELDS)
            )
        ]
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.create_timer(1.0, self._publish_diagnostics)
        self._sim_clock = (not self._use_wall) and self.get_parameter('use_sim_time').value
        if self._type_name:
            self._connect(self._type_name)
        else:
            self._discover_timer = self.create_timer(0.05, self._discover)
        self.get_logger().info(
            f'{self._in} -> {self._out}: delay {values["delay_s"] * 1e3:g} ms, jitter'
            f' {values["jitter_s"] * 1e3:g} ms ({values["jitter_distribution"]}, '
            f'{_jitter_model_text(values)}), loss'
            f' {values["loss_probability"]:g}, seed {values["seed"]}'
        )

    # ----------------------------------------------------------- plumbing
    def _now_s(self) -> float:
        if not self._sim_clock:  # use_wall_clock, or no sim time
            # without sim time the node's ROS clock reads the system clock (CLOCK_REALTIME,
            # as time.time does), and an rclpy Time per message and per release was ~12 %
            # of this node's CPU at 1 kHz (py-spy); the release path is chosen at start,
            # so a use_sim_time set later takes effect only at a restart either way
            return time.time()
        return self.get_clock().now().nanoseconds * 1e-9

    def _discover(self) -> None:
        type_name = topic_type(self, self._in)
        if type_name:
            self._discover_timer.cancel()
            self._connect(type_name)

    def _connect(self, type_name: str) -> None:
        msg_type = message_class(type_name)
        self._type_name = type_name
        sub_qos, pub_qos = self._qos_pair()
        self._pub = self.create_publisher(msg_type, self._out, pub_qos)
        if self._sim_clock or self._loop == 'timer':
            # sim time follows /clock through the executor; 'timer' is the executor path
            self.create_subscription(msg_type, self._in, self._on_message, sub_qos, raw=True)
            self.create_timer(RELEASE_POLL_S, self._release_due)
            self._connected(type_name)
            return
        if self._hot_raw:
            # the release thread takes the input itself: no executor, and no GIL hand-over
            # to one, on the message path
            self._hot = HotInputs(self)
            self._hot.add(msg_type, self._in, self._on_message, sub_qos, with_info=True)
        else:
            self.create_subscription(msg_type, self._in, self._on_message, sub_qos, raw=True)
        self._runner = DeadlineRunner(
            self._next_release_ns, self._release_due, 'delay-release', inputs=self._hot,
            take_by_ns=self._take_by_ns, take_max_s=INPUT_TAKE_MAX_S,
            on_error=self._on_release_error, **self._runner_options)
        self._runner.start()
        self._connected(type_name)

    def _connected(self, type_name: str) -> None:
        self.get_logger().info(f'relaying {type_name} {self._in} -> {self._out}')

    def _qos_pair(self) -> tuple[QoSProfile, QoSProfile]:
        """(subscription, publication) QoS.

        ``auto``: the reliability and durability every input publisher on the graph can
        serve (like topic_tools), for both sides; with none yet, subscribe best-effort
        (matches any publisher) and publish reliable (matches any subscriber).
        """
        depth = max(10, min(self._queue_limit, 1000))
        sub, pub = QoSProfile(depth=depth), QoSProfile(depth=depth)
        mode = self._qos_mode
        adapted, infos = adapted_qos(self, self._in, depth) if mode == 'auto' else (None, [])
        if infos:
            for q in (sub, pub):
                q.reliability, q.durability = adapted.reliability, adapted.durability
        elif mode in ('auto', 'best_effort'):
            sub.reliability = ReliabilityPolicy.BEST_EFFORT
            pub.reliability = (
                ReliabilityPolicy.BEST_EFFORT
                if mode == 'best_effort'
                else ReliabilityPolicy.RELIABLE
            )
        elif mode != 'reliable':
            raise ConfigurationError(
                f'qos_reliability = {mode!r}; expected auto, reliable or best_effort'
            )
        return sub, pub

    # ----------------------------------------------------------- messages
    def _on_message(self, data: bytes, received_ns: int = 0) -> None:
        """One input message; ``received_ns``: when the middleware received it (hot path).

        Taken by the release thread, a message may wait in the subscription's history
        until the next take: its arrival is then the middleware's reception time, not the
        take's (never later than now, never before the previous arrival).
        """
        now = self._now_s()
        arrival = min(received_ns * 1e-9, now) if received_ns else now
        arrival = self._last_arrival_s = max(arrival, self._last_arrival_s)
        earlier = False
        with self._lock:
            d = self._process.on_message(arrival, len(data))
            overflow = False
            if not d.dropped:
                if len(self._queue) + len(d.release_s) > self._queue_limit:
                    overflow = True
                    self.overflow += 1
                else:
                    head = self._queue.next_release_s()
                    for r in d.release_s:
                        self._queue.push(r, (arrival, data))
                    earlier = head is None or min(d.release_s) < head
        if earlier and self._runner is not None and self._hot is None:
            # the release thread sleeps towards a later release (with hot inputs it took
            # this message itself and asks for the next release next)
            self._runner.wake()
        if not self._events_watch.subscribed:
            return
        ev = self._event_msg
        ev.data = [
            float(d.seq),
            arrival,
            d.delay_s if not overflow else math.nan,
            float(d.dropped or overflow),
            float(d.duplicated),
            float(overflow),
        ]
        self._events.publish(ev)

    def _pop_due(self, now: float) -> list:
        """Messages whose release time has come.

        Records how late each is released and how long the link held it (arrival to
        release: the delay the link itself delivered).
        """
        out = []
        for release, (arrival, data) in self._queue.pop_due(now):
            self._lateness_s.append(now - release)
            self._held_s.append(now - arrival)
            out.append(data)
        return out

    def _release_due(self) -> None:
        with self._lock:
            due = self._pop_due(self._now_s())
            # a burst longer than a subscriber's history depth is lost downstream, where
            # the link's counters cannot see it: the largest one is in the diagnostics
            self.largest_burst = max(self.largest_burst, len(due))
        for data in due:
            self._pub.publish(data)
            self.published += 1

    def _take_by_ns(self) -> int | None:
        """Monotonic time (ns) by which the release thread must take the input again.

        No message arriving after the last one is released before the link's
        :meth:`~tissue_sim_ros.core.runtime.latency.LatencyProcess.earliest_release_s`;
        None where the link gives no such time (the thread then wakes on each arrival).
        """
        with self._lock:
            floor = self._process.earliest_release_s()
        if not math.isfinite(floor):
            return None
        return time.monotonic_ns() + round((floor - self._now_s()) * 1e9)

    def _next_release_ns(self) -> int | None:
        """Monotonic time (ns) of the next release, for the release thread."""
        with self._lock:
            head = self._queue.next_release_s()
        if head is None:
            return None
        return time.monotonic_ns() + round((head - self._now_s()) * 1e9)

    def _on_release_error(self, exc: BaseException) -> None:
        if not rclpy.ok(context=self.context) or self._closing:
            return  # the context shut down under a publish: not a failure
        self.callback_errors = getattr(self, 'callback_errors', 0) + 1
        self.get_logger().error(f'release failed ({type(exc).__name__}: {exc}); the link runs '
                                'on', throttle_duration_sec=1.0)

    def in_flight(self) -> int:
        with self._lock:
            return len(self._queue)

    # --------------------------------------------------------- parameters
    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {}
        for p in params:
            if p.name in _FLOAT_PARAMS:
                changes[p.name] = float(p.value)
            elif p.name in ('jitter_distribution', 'jitter_model'):
                changes[p.name] = str(p.value)
            elif p.name == 'preserve_order':
                changes[p.name] = bool(p.value)
            elif p.name in ('seed', 'slot_max_messages', 'slot_max_bytes', 'reorder_gap'):
                changes[p.name] = int(p.value)
        if not changes:
            return SetParametersResult(successful=True)
        try:
            cfg = LatencyConfig.from_mapping(dict(self._values, **changes))
        except LatencyError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._values.update(changes)
            self._process = self._process.reconfigured(cfg)
        if self._runner is not None:
            self._runner.wake()  # the new link may release sooner, and has no bound yet
        return SetParametersResult(successful=True)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            p = self._process
            values = {
                'type': self._type_name or '(waiting for publisher)',
                'received': p.received,
                'dropped': p.dropped,
                'held_back': p.held_back,
                'duplicated': p.duplicated,
                'overflow': self.overflow,
                'in_flight': len(self._queue),
                'published': self.published,
                'largest_burst': self.largest_burst,
                'callback_errors': getattr(self, 'callback_errors', 0),
                'transport': self.transport,
            }
            late = np.array(self._lateness_s) * 1e6
            held = np.array(self._held_s) * 1e3
        if late.size:
            values['release_lateness_p50_us'] = f'{np.percentile(late, 50):.1f}'
            values['release_lateness_p99_us'] = f'{np.percentile(late, 99):.1f}'
            values['release_lateness_max_us'] = f'{late.max():.1f}'
            # the delay the link itself delivered, from its reception of each message to
            # its release (a receiver measures this plus the two transport hops)
            values['held_mean_ms'] = f'{held.mean():.3f}'
            values['held_p50_ms'] = f'{np.percentile(held, 50):.3f}'
            values['held_sd_ms'] = f'{held.std():.3f}'
        self._diag.publish(
            diagnostic_array(
                self,
                f'{self.get_name()}: {self._in} -> {self._out}',
                OK,
                'relaying' if self._pub else 'waiting',
                values,
            )
        )

    def destroy_node(self) -> None:
        self._closing = True
        runner = getattr(self, '_runner', None)
        if runner is not None:
            runner.stop()
        hot = getattr(self, '_hot', None)  # (absent when the constructor failed early)
        if hot is not None:
            hot.destroy()
        super().destroy_node()


def main(args=None) -> int:
    # before rclpy.init: Fast DDS reads its transports when the participant is made
    transport = use_link_transport()

    def make() -> DelayNode:
        node = DelayNode()
        node.transport = transport
        node.get_logger().info(f'transport: {transport}')
        return node

    return run_node(make, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
