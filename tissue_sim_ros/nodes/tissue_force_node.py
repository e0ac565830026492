"""tissue_force_node: tool pose/twist in, tissue reaction wrench out at rate_hz.

Topics: /tool/pose (PoseStamped), /tool/twist (TwistStamped, optional) ->
/tissue/wrench (WrenchStamped) and /tissue/tool_point (PointStamped: the tool position the
model used for that wrench, same stamp; what a slave robot reports with its force; published
while it has subscribers); /tissue/energy (Vector3Stamped, same stamp, while subscribed: x the
energy the tissue has returned into the channel, y the energy it has taken from it, J since
start; what a two-port passivity layer on the master spends, core.teleop.two_port);
/tissue/steps (Float64MultiArray: the per-step record of what the model consumed and
produced, one row per model step, layout in core.runtime.step_record) and
/tissue/loop_events (String, JSON: state snapshots, live parameter changes, resets, each
with the step it preceded), both while subscribed (``tissue-sim record`` does), so a
wall-clock bag replays exactly; /tissue/markers (MarkerArray: surface, indentation, force
arrow; <= marker_rate_hz while subscribed);
/diagnostics (DiagnosticArray); service ~/reset (Trigger).
All physics is in tissue_sim_ros.core (Stepper / DistributedModel behind a ForceLoop);
this module converts messages and parameters.
"""

from __future__ import annotations

import collections
from dataclasses import replace
import math
import sys
import threading
import time

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import (PointStamped, PoseStamped, TwistStamped, Vector3Stamped,
                               WrenchStamped)
import numpy as np
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, qos_profile_sensor_data, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from tissue_sim_ros.core import compile_model, default_parameters, ParameterError, preset
from tissue_sim_ros.core.io.cdr import CdrError, decode_stamped, PreparedByFrame
from tissue_sim_ros.core.io.node_config import NodeConfig
from tissue_sim_ros.core.io.paramfile import load_parameters
from tissue_sim_ros.core.mechanics.distributed import DistributedModel, LineIndenter
from tissue_sim_ros.core.mechanics.presets import model_for_set
from tissue_sim_ros.core.runtime import step_record
from tissue_sim_ros.core.runtime.engines import point_engine, tree_parameters
from tissue_sim_ros.core.runtime.force_loop import SurfacePlane
from tissue_sim_ros.core.teleop.two_port import SlaveEnergyObserver
from tissue_sim_ros.errors import ConfigurationError
from tissue_sim_ros.nodes.common.diagnostics import diagnostic_array, OK, WARN
from tissue_sim_ros.nodes.common.hot_path import HotInputs, is_raw_hot_path
from tissue_sim_ros.nodes.common.markers import TissueMarkers
from tissue_sim_ros.nodes.common.params import declare, declare_all, run_node
from tissue_sim_ros.nodes.common.realtime import LOOP_PARAMETERS, LoopRunner, runner_options
from tissue_sim_ros.nodes.common.stamps import ns_to_stamp, stamp_to_ns
from tissue_sim_ros.nodes.common.subscribers import MatchedSubscribers


NODE_NAME = 'tissue_force_node'
# catch-up steps in one diagnostics period below which 'loop late' is not reported
LATE_STEPS_FLOOR = 25
# a tick that finds the ROS clock this much (ns) further on than the monotonic clock saw
# the system clock set, not the loop stall (a stall advances both alike)
CLOCK_STEP_NS = 50_000_000
LIVE_GEOMETRY = ('surface_point_m', 'surface_normal')


def _qos(reliability: str) -> QoSProfile:
    if reliability == 'reliable':
        q = QoSProfile(depth=qos_profile_sensor_data.depth)
        q.reliability = ReliabilityPolicy.RELIABLE
        return q
    if reliability == 'best_effort':
        return qos_profile_sensor_data
    raise ConfigurationError(
        f"qos_reliability = {reliability!r}; expected 'best_effort' or 'reliable'"
    )


# name: (default, description, read_only, lo, hi); the loop's settings, see NodeConfig
_PARAMETERS = {
    'rate_hz': (1000.0, 'loop and model step rate (Hz)', True, 1.0, 20000.0),
    'model': ('', "model preset; '' = the one the parameter set is for (ecoflex-*: its "
              'finite-strain law), else wiechert-nonlinear; or PRESET+EFFECT+... with'
              ' structural effects, element laws and wrappers with a per-step update (the'
              " catalog's or effects_modules')", True, None, None),
    'effects_modules': ('', 'user effect files (.py) or modules, comma-separated: their'
                        ' effects can be named in model', True, None, None),
    'params': (
        'takacs-nonlinear',
        "parameter set name or YAML file; '' = the preset's defaults",
        True,
        None,
        None,
    ),
    'contact': ('point', 'point | distributed (line indenter, Eq. 10.19-10.20)', True, None, None),
    'distributed_params': (
        'takacs-specific',
        'per-m^2 parameter set or YAML file for contact = distributed',
        True,
        None,
        None,
    ),
    'indenter_radius_m': (0.01, 'reach rho of the surface deformation (m)', True, 1e-5, 1.0),
    'indenter_width_m': (0.025, 'contact length along the indenter (m)', True, 1e-5, 1.0),
    'indenter_cell_m': (1e-4, 'surface cell edge (m)', True, 1e-6, 1e-2),
    'surface_point_m': (
        [0.0, 0.0, 0.0],
        'a point of the undeformed surface (m, pose frame)',
        False,
        None,
        None,
    ),
    'surface_normal': (
        [0.0, 0.0, 1.0],
        'outward surface normal, towards the tool',
        False,
        None,
        None,
    ),
    'frame_id': ('', "frame of the wrench; '' = the pose's frame", False, None, None),
    'max_force_n': (50.0, 'output force saturation (N)', False, 1e-6, 1e5),
    'extrapolate_max_s': (
        0.02,
        'longest depth extrapolation past the last pose (s)',
        False,
        0.0,
        1.0,
    ),
    'twist_fresh_s': (0.05, 'a twist older than this is not used (s)', False, 0.0, 10.0),
    'max_catchup_steps': (1000, 'most model steps one late tick may run', True, 1, 1_000_000),
    'input_timeout_s': (
        0.1,
        'no valid pose for this long: fade the force out (s)',
        True,
        1e-3,
        60.0,
    ),
    'fade_s': (0.5, 'fade-out / fade-in time of the force (s)', True, 1e-3, 60.0),
    'max_force_rate_n_per_s': (
        1000.0,
        'largest change of the output force (N/s)',
        True,
        1e-3,
        1e9,
    ),
    'max_jump_m': (
        0.01,
        'a pose farther than this from the previous one is rejected (m)',
        True,
        1e-6,
        10.0,
    ),
    'expected_frame_id': ('', "reject poses in another frame ('' = accept any)", True, None, None),
    'diagnostics_rate_hz': (1.0, 'diagnostics publish rate (Hz)', True, 0.01, 100.0),
    'qos_reliability': ('best_effort', 'best_effort (sensor data) | reliable', True, None, None),
    'loop': ('thread', 'thread (own thread, absolute deadlines) | timer (executor timer)', True,
             None, None),
    'hot_path': ('raw', 'raw (poses, twists and wrenches as CDR bytes through the core codec; '
                 'with loop thread on the wall clock the loop thread takes them from <name>_hot, '
                 'a node no executor spins) | objects (rclpy message objects)', True, None,
                 None),
    **LOOP_PARAMETERS,
    'publish_catchup_steps': (10, 'a late tick publishes every due step up to this many', True, 1,
                              1000),
    'record_steps': (True, 'publish /tissue/steps and /tissue/loop_events while subscribed',
                     True, None, None),
    'snapshot_period_s': (1.0, 'loop state snapshot period on /tissue/loop_events while '
                          'recording (s)', True, 0.01, 3600.0),
    'markers': (True, 'publish /tissue/markers (MarkerArray) while subscribed', True, None,
                None),
    'marker_rate_hz': (30.0, 'marker publish rate (Hz)', True, 0.1, 100.0),
    'marker_scale_m_per_n': (0.01, 'force arrow length per newton (m/N)', False, 1e-6, 10.0),
}


POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
TWIST_TYPE = 'geometry_msgs/msg/TwistStamped'
WRENCH_TYPE = 'geometry_msgs/msg/WrenchStamped'


def default_model(values: dict) -> str:
    """Return the model the parameter set asks for (``ecoflex-*``), else wiechert-nonlinear."""
    spec = values['distributed_params'] if values['contact'] == 'distributed' else values['params']
    return model_for_set(spec, 'wiechert-nonlinear')


def _engine(model, values: dict, step_s: float, given: dict | None = None):
    """Return the engine the parameters ask for: point Stepper or distributed line indenter.

    ``given``: ``tissue.<name>`` overrides of a spec's effect parameters its set lacks.
    """
    contact = values['contact']
    if contact == 'point':
        spec = values['params']
        if '+' in model.name:  # a spec with effects: the base's set, the effects' starts
            from tissue_sim_ros.core.identification.effects import loop_parameters

            base = preset(model.name.split('+')[0])
            params = loop_parameters(model, load_parameters(spec, base) if spec
                                     else default_parameters(base), given)
        else:
            params = load_parameters(spec, model) if spec else default_parameters(model)
        return point_engine(model, params, step_s), params
    if contact == 'distributed':
        params = load_parameters(values['distributed_params'], model)
        indenter = LineIndenter(
            values['indenter_radius_m'], values['indenter_width_m'], values['indenter_cell_m']
        )
        return DistributedModel(model, params, indenter, step_s=step_s), params
    raise ConfigurationError(f"parameter contact = {contact!r}; expected 'point' or 'distributed'")


class TissueForceNode(Node):
    """The 1 kHz tissue: see module docstring and README for topics and parameters."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        values = declare_all(self, {k: v for k, v in _PARAMETERS.items() if k != 'model'})
        # the model's default follows the parameter set, so `params:=ecoflex-00-30` alone runs
        # the real material; declared with the resolved name, which is what a bag records
        default, desc, read_only, lo, hi = _PARAMETERS['model']
        values['model'] = declare(self, 'model', default_model(values), desc,
                                  read_only=read_only, lo=lo, hi=hi) or default_model(values)
        self._frame_id = values['frame_id']
        self._expected_frame = values['expected_frame_id']
        if values['effects_modules'] or '+' in values['model']:
            # user effects before the model, which may name them; the effect layer makes
            # preset() know PRESET+EFFECT specs (imported only then: start-up time)
            from tissue_sim_ros.core.identification import effects  # noqa: F401
            from tissue_sim_ros.core.identification.effect_api import load_effects_modules

            load_effects_modules(values['effects_modules'])
        self._model = preset(values['model'])
        step_s = 1.0 / values['rate_hz']
        engine, params = _engine(self._model, values, step_s, self._effect_overrides())
        live = {
            p.name: float(
                declare(
                    self,
                    f'tissue.{p.name}',
                    float(p.value),
                    f'{p.description} [{p.unit}] (live)',
                    lo=p.lower,
                    hi=p.upper,
                )
            )
            for p in params
        }
        if live != params.values():  # start-up overrides of tissue.<name>
            params = params.with_values(live)
            engine.set_parameters(params)
        self.config = NodeConfig.from_ros_parameters(values, params)
        self._loop = self.config.build_loop(engine)
        self._lock = threading.Lock()
        self._pending: dict = {}
        self._start_ns: int | None = None
        self._last_now_ns: int | None = None
        self._last_mono_ns: int | None = None  # monotonic time of the last tick (ns)
        self.clock_jumps = 0  # forward steps of the wall clock the loop followed
        self.clock_jump_steps = 0  # model steps those skipped
        self._pose_frame = ''
        self._rejected_inputs = 0
        self._tick_wall_ns: collections.deque = collections.deque(maxlen=2000)
        self._wrench = WrenchStamped()
        self._point = PointStamped()
        self._energy = Vector3Stamped()
        self._slave_energy = SlaveEnergyObserver()  # every step, subscribed or not
        # /tissue/tool_point is a second publish per tick, needed only by a predictor: only
        # while someone subscribes (each optional publisher's matched events say when)
        self._point_watch = MatchedSubscribers()
        self._energy_watch = MatchedSubscribers()
        self._steps_watch = MatchedSubscribers()
        self._markers_watch = MatchedSubscribers()
        # steps, caught-up steps, resynced steps, clock-jump steps at the last diagnostics
        self._diag_prev = (0, 0, 0, 0)

        qos = _qos(values['qos_reliability'])
        self._pub = self.create_publisher(WrenchStamped, '/tissue/wrench', qos)
        self._point_pub = self.create_publisher(PointStamped, '/tissue/tool_point', qos,
                                                event_callbacks=self._point_watch.callbacks())
        self._energy_pub = self.create_publisher(Vector3Stamped, '/tissue/energy', qos,
                                                 event_callbacks=self._energy_watch.callbacks())
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._setup_record(values)
        self._setup_markers(values)
        self._raw = is_raw_hot_path(values['hot_path'])
        self._prepared_wrench = PreparedByFrame(WRENCH_TYPE)  # raw: the bytes, per frame id
        wall_thread = values['loop'] == 'thread' and not self.get_parameter('use_sim_time').value
        self._hot: HotInputs | None = None  # raw on the loop thread: no executor takes it
        if self._raw and wall_thread:
            # the loop thread takes every pending pose and twist itself at each tick: no
            # executor (and no GIL hand-over to one) on the hot path
            self._hot = HotInputs(self)
            self._hot.add(PoseStamped, '/tool/pose', self._on_pose_raw, qos)
            self._hot.add(TwistStamped, '/tool/twist', self._on_twist_raw, qos)
        elif self._raw:
            # bytes in and out: the executor hands over the CDR it took, no message objects
            self.create_subscription(PoseStamped, '/tool/pose', self._on_pose_raw, qos, raw=True)
            self.create_subscription(TwistStamped, '/tool/twist', self._on_twist_raw, qos,
                                     raw=True)
        else:
            self.create_subscription(PoseStamped, '/tool/pose', self._on_pose, qos)
            self.create_subscription(TwistStamped, '/tool/twist', self._on_twist, qos)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publish_steps = int(values['publish_catchup_steps'])
        self._unpublished_steps = 0
        self._runner = None
        if values['loop'] not in ('thread', 'timer'):
            raise ConfigurationError(f"loop = {values['loop']!r}; expected 'thread' or 'timer'")
        if values['loop'] == 'thread' and not self.get_parameter('use_sim_time').value:
            # wall clock: the loop runs on its own thread at absolute deadlines
            self._runner = LoopRunner(
                step_s, self._on_tick, 'tissue-loop', on_error=self._on_loop_error,
                **runner_options(values, self.get_logger().warning))
        else:  # sim time follows /clock through the executor, as the golden bags need
            self._timer = self.create_timer(step_s, self._on_tick)
        self.create_timer(1.0 / values['diagnostics_rate_hz'], self._publish_diagnostics)
        self.get_logger().info(
            f"{self._model.name} with '{params.name}' ({values['contact']} contact) at"
            f' {values["rate_hz"]:g} Hz; '
            f'/tool/pose -> /tissue/wrench, max {values["max_force_n"]:g} N'
        )
        if self._runner is not None:
            self._runner.start()

    def _setup_record(self, values: dict) -> None:
        """Create the publishers of the step record and loop events (core.runtime.step_record)."""
        self._record_enabled = bool(values['record_steps'])
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self._steps_pub = self.create_publisher(Float64MultiArray, '/tissue/steps', reliable,
                                                event_callbacks=self._steps_watch.callbacks())
        # transient local: a recorder that subscribes after a snapshot still gets it
        latched = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._events_pub = self.create_publisher(String, '/tissue/loop_events', latched)
        self._steps_msg = Float64MultiArray()
        self._steps_msg.layout.dim = [
            MultiArrayDimension(label='steps', size=0, stride=0),
            MultiArrayDimension(label=step_record.layout_label(), size=step_record.N_FIELDS,
                                stride=step_record.N_FIELDS),
        ]
        self._snapshot_every = max(1, round(values['snapshot_period_s'] * values['rate_hz']))
        self._last_snapshot_step: int | None = None
        self._has_state = hasattr(self._loop.engine, 'state')

    def _setup_markers(self, values: dict) -> None:
        self._markers = TissueMarkers(values['marker_scale_m_per_n'])
        self._markers_enabled = bool(values['markers'])
        self._marker_pub = self.create_publisher(MarkerArray, '/tissue/markers', 10,
                                                 event_callbacks=self._markers_watch.callbacks())
        self._marker_every_ns = round(1e9 / values['marker_rate_hz'])
        self._next_marker_ns = 0
        self._last_position: tuple | None = None  # last accepted pose position (m)

    def _on_loop_error(self, exc: BaseException) -> None:
        if not rclpy.ok(context=self.context):
            return  # shutting down (Ctrl-C shuts the context before the loop stops): not a failure
        self.callback_errors = getattr(self, 'callback_errors', 0) + 1
        self.get_logger().error(f'loop tick failed ({type(exc).__name__}: {exc}); the loop runs '
                                'on', throttle_duration_sec=1.0)

    def destroy_node(self) -> None:
        if self._runner is not None:
            self._runner.stop()
        hot = getattr(self, '_hot', None)  # (absent when the constructor failed early)
        if hot is not None:
            hot.destroy()
        super().destroy_node()

    # ----------------------------------------------------------------- time
    def _rel_s(self, ns: int) -> float:
        return (ns - (self._start_ns or 0)) * 1e-9

    def _stamp_s(self, header) -> float:
        return self._stamp_ns_s(stamp_to_ns(header.stamp))

    def _stamp_ns_s(self, ns: int) -> float:
        """Model time (s) of a message stamp in ns; 0 (unstamped): the arrival time."""
        if ns == 0:
            ns = self.get_clock().now().nanoseconds
        return self._rel_s(ns)

    # --------------------------------------------------------------- inputs
    def _finite(self, *values) -> bool:
        if all(math.isfinite(v) for v in values):
            return True
        self._rejected_inputs += 1
        self.get_logger().warning(
            'rejected tool input with a non-finite value', throttle_duration_sec=1.0
        )
        return False

    def _on_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self._take_pose(stamp_to_ns(msg.header.stamp), msg.header.frame_id, (p.x, p.y, p.z))

    def _on_pose_raw(self, data: bytes) -> None:
        try:
            sec, nanosec, frame_id, values = decode_stamped(data, POSE_TYPE)
        except CdrError as exc:
            self._reject(str(exc))
            return
        self._take_pose(sec * 1_000_000_000 + nanosec, frame_id, values[:3])

    def _take_pose(self, stamp_ns: int, frame_id: str, position: tuple) -> None:
        """Hand one tool pose (stamp in ns, 0: unstamped; position in m) to the loop."""
        if self._expected_frame and frame_id != self._expected_frame:
            self._reject(f"wrong frame_id '{frame_id}' (expected '{self._expected_frame}')")
            return
        with self._lock:
            if self._start_ns is None:
                return  # loop not started yet: the first tick anchors time
            now_s = self._rel_s(self.get_clock().now().nanoseconds)
            before = sum(self._loop.rejected.values())
            if self._loop.on_pose(self._stamp_ns_s(stamp_ns), position, now_s) is None:
                reason = next((r for r, n in self._loop.rejected.items() if n), 'invalid pose')
                if sum(self._loop.rejected.values()) > before:
                    self._reject(reason)
                return
            self._pose_frame = frame_id
            self._last_position = tuple(position)

    def _reject(self, reason: str) -> None:
        self._rejected_inputs += 1
        self.get_logger().warning(
            f'rejected tool pose: {reason}; keeping the last valid state',
            throttle_duration_sec=1.0,
        )

    def _on_twist(self, msg: TwistStamped) -> None:
        v = msg.twist.linear
        self._take_twist(stamp_to_ns(msg.header.stamp), (v.x, v.y, v.z))

    def _on_twist_raw(self, data: bytes) -> None:
        try:
            sec, nanosec, _, values = decode_stamped(data, TWIST_TYPE)
        except CdrError as exc:
            self._rejected_inputs += 1
            self.get_logger().warning(f'rejected tool twist: {exc}', throttle_duration_sec=1.0)
            return
        self._take_twist(sec * 1_000_000_000 + nanosec, values[:3])

    def _take_twist(self, stamp_ns: int, linear: tuple) -> None:
        """Hand one tool twist (stamp in ns; linear velocity in m/s) to the loop."""
        if not self._finite(*linear):
            return
        with self._lock:
            if self._start_ns is not None:
                self._loop.on_twist(self._stamp_ns_s(stamp_ns), tuple(linear))

    # ----------------------------------------------------------------- loop
    def _apply_pending(self) -> dict:
        """Apply staged live changes between two steps; return what changed (loop events)."""
        pending, self._pending = self._pending, {}
        applied: dict = {}
        if 'params' in pending:
            self._loop.engine.set_parameters(pending['params'])
            self.config = replace(self.config, params=pending['params'])
            applied['params'] = pending['params'].values()
        if 'surface' in pending:
            self._loop.surface = pending['surface']
            self.config = replace(
                self.config,
                surface_point_m=pending['surface'].point_m,
                surface_normal=pending['surface'].normal,
            )
        for name in ('max_force_n', 'extrapolate_max_s', 'twist_fresh_s'):
            if name in pending:
                setattr(self._loop, name, float(pending[name]))
                self.config = replace(self.config, **{name: float(pending[name])})
                applied[name] = float(pending[name])
        if 'frame_id' in pending:
            self._frame_id = pending['frame_id']
        if pending.get('reset'):
            self._loop.reset()
            applied['reset'] = True
        return applied

    def _loop_events(self) -> list[str]:
        """Start/stop the step record; a snapshot when it starts and every snapshot period."""
        recording = self._record_enabled and self._steps_watch.subscribed and self._has_state
        loop = self._loop
        if not recording:
            loop.record = None
            self._last_snapshot_step = None
            return []
        if loop.record is None:
            loop.record = []
        last = self._last_snapshot_step
        if last is not None and loop.steps - last < self._snapshot_every:
            return []
        self._last_snapshot_step = loop.steps
        return [step_record.state_event(loop, self.config.params.values(), self._start_ns)]

    def _on_tick(self) -> None:
        if self._hot is not None:
            self._hot.take()
        now_ns = self.get_clock().now().nanoseconds
        with self._lock:
            if self._start_ns is None or (
                self._last_now_ns is not None and now_ns < self._last_now_ns
            ):
                if self._start_ns is not None:
                    self.get_logger().warning('clock jumped backwards: re-anchoring model time')
                # on the loop thread, anchor model time on the deadline, not on this tick's
                # wake-up: later ticks, late by 0..1 step, then each find exactly one step due
                self._start_ns = now_ns - (self._runner.lateness_ns if self._runner else 0)
                self._loop.start(0.0)
                self._last_snapshot_step = None  # a new step count: snapshot again
            # how far the ROS clock stepped beyond the monotonic clock since the last tick
            # (NTP, a resumed VM): model time follows it, and a skip is not a stall
            mono_ns = time.monotonic_ns()
            clock_step_ns = 0
            if self._runner is not None and self._last_now_ns is not None:
                clock_step_ns = (now_ns - self._last_now_ns) - (mono_ns - self._last_mono_ns)
            self._last_now_ns, self._last_mono_ns = now_ns, mono_ns
            # the snapshot first: it is the state before this tick's changes and steps
            events = self._loop_events()
            if self._pending:
                applied = self._apply_pending()
                if applied and self._loop.record is not None:
                    events.append(step_record.apply_event(self._loop, applied))
            r = self._loop.tick(self._rel_s(now_ns), self._publish_steps)
            if r.resynced_steps and clock_step_ns > CLOCK_STEP_NS:
                self.clock_jumps += 1
                self.clock_jump_steps += r.resynced_steps
                self.get_logger().warning(
                    f'the system clock jumped {clock_step_ns * 1e-9:.3f} s forward: model time'
                    f' follows the ROS clock (skipped {r.resynced_steps} model steps; the tissue'
                    ' state is held over the gap)',
                    throttle_duration_sec=1.0,
                )
            elif r.resynced_steps:
                self.get_logger().warning(
                    'loop stalled for'
                    f' {(r.resynced_steps + r.steps) * self._loop.step_s * 1e3:.0f} ms (more than'
                    f' max_catchup_steps): skipped {r.resynced_steps} model steps to stay on the'
                    ' clock',
                    throttle_duration_sec=1.0,
                )
            rows = self._loop.record
            if rows:
                self._loop.record = []
            if r.steps == 0 and not events:
                return  # an early tick: no new model time, nothing new to publish
            self._unpublished_steps += r.unpublished_steps
            n = self._loop.surface.normal
            frame = self._frame_id or self._pose_frame
            outputs = r.outputs
            start_ns = self._start_ns
            step_s = self._loop.step_s
            for model_time_s, force_N in outputs:
                self._slave_energy.step(force_N, self._loop.depth_at(model_time_s), step_s)
            energy_wanted = self._energy_watch.subscribed and r.steps > 0
            if energy_wanted:
                q_e = self._energy
                ns_to_stamp(start_ns + round(r.model_time_s * 1e9), q_e.header.stamp)
                q_e.header.frame_id = frame
                q_e.vector.x = self._slave_energy.energy_in_J
                q_e.vector.y = self._slave_energy.energy_out_J
            point_wanted = self._point_watch.subscribed and r.steps > 0
            markers_wanted = (self._markers_enabled and self._markers_watch.subscribed
                              and r.steps > 0
                              and now_ns >= self._next_marker_ns)
            if point_wanted or markers_wanted:
                tip, depth = self._tool_tip(r.model_time_s)
            if point_wanted:
                q = self._point
                ns_to_stamp(start_ns + round(r.model_time_s * 1e9), q.header.stamp)
                q.header.frame_id = frame
                q.point.x, q.point.y, q.point.z = tip
            if markers_wanted:
                self._next_marker_ns = now_ns + self._marker_every_ns
                stamp = Time()
                ns_to_stamp(start_ns + round(r.model_time_s * 1e9), stamp)
                markers = self._markers.update(stamp, frame, self._loop.surface.point_m, n, tip,
                                               depth, r.force_N)
        # publish outside the lock: callbacks may store inputs meanwhile
        for text in events:
            self._events_pub.publish(String(data=text))
        if rows:
            m = self._steps_msg
            m.layout.dim[0].size = len(rows)
            m.layout.dim[0].stride = len(rows) * step_record.N_FIELDS
            m.data = step_record.pack_rows(rows)
            self._steps_pub.publish(m)
        if self._raw:
            prepared = self._prepared_wrench
            for model_time_s, force_N in outputs:
                self._pub.publish(prepared.write(
                    frame, start_ns + round(model_time_s * 1e9),
                    (force_N * n[0], force_N * n[1], force_N * n[2], 0.0, 0.0, 0.0)))
        else:
            w = self._wrench
            w.header.frame_id = frame
            for model_time_s, force_N in outputs:
                ns_to_stamp(start_ns + round(model_time_s * 1e9), w.header.stamp)
                w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = (
                    force_N * n[0], force_N * n[1], force_N * n[2])
                self._pub.publish(w)
        if point_wanted:
            self._point_pub.publish(q)
        if energy_wanted:
            self._energy_pub.publish(q_e)
        if markers_wanted:
            self._marker_pub.publish(markers)
        if r.steps:
            self._tick_wall_ns.append(time.perf_counter_ns())

    def _tool_tip(self, model_time_s: float) -> tuple[tuple, float]:
        """Return the tool tip the last step used (m) and its depth (m).

        The last pose's position moved along the normal to the depth the model ran with
        (extrapolation); before any pose, the surface point.
        """
        depth = self._loop.depth_at(model_time_s)
        surface = self._loop.surface
        n = surface.normal
        if self._last_position is None:
            sp = surface.point_m
            return (sp[0] - depth * n[0], sp[1] - depth * n[1], sp[2] - depth * n[2]), depth
        p = self._last_position
        shift = depth - surface.depth_m(p)
        return (p[0] - shift * n[0], p[1] - shift * n[1], p[2] - shift * n[2]), depth

    # ------------------------------------------------------------ services
    def _on_reset(self, request, response):
        with self._lock:
            self._pending['reset'] = True
        response.success = True
        response.message = 'tissue returned to rest'
        return response

    def _effect_overrides(self) -> dict:
        """Return the ``tissue.<name>`` overrides given for a spec's effect parameters.

        Read before the parameter set is built (a set lacks an effect's parameter whose start
        depends on data): declared by type, read, undeclared, and declared again with the
        others once their bounds are known.
        """
        if '+' not in self._model.name:
            return {}
        from tissue_sim_ros.core.identification.effects import loop_parameter_names

        given = {}
        base = set(preset(self._model.name.split('+')[0]).parameter_names)
        for n in (n for n in loop_parameter_names(self._model) if n not in base):
            name = f'tissue.{n}'
            try:
                p = self.declare_parameter(name, Parameter.Type.DOUBLE)
            except InvalidParameterTypeException as exc:
                raise ConfigurationError(f'{name}: {exc}; give a floating-point value'
                                         f' ({name}:=1.0)') from None
            if p.type_ != Parameter.Type.NOT_SET:
                given[n] = float(p.value)
            self.undeclare_parameter(name)
        return given

    def _on_set_parameters(self, params) -> SetParametersResult:
        tissue = {
            p.name[len('tissue.'):]: p.value for p in params if p.name.startswith('tissue.')
        }
        staged: dict = {}
        try:
            if tissue:
                candidate = self.config.params.with_values(
                    {k: float(v) for k, v in tissue.items()}
                )
                # validates values and the model/parameter match; the swap happens between steps
                compile_model(self._model, tree_parameters(self._model, candidate),
                              allow_per_area=candidate.per_area)
                staged['params'] = candidate
            geometry = {p.name: list(p.value) for p in params if p.name in LIVE_GEOMETRY}
            if geometry:
                surface = self._loop.surface
                point = geometry.get('surface_point_m', list(surface.point_m))
                normal = geometry.get('surface_normal', list(surface.normal))
                staged['surface'] = SurfacePlane(tuple(point), tuple(normal))
            for p in params:
                if p.name in ('max_force_n', 'extrapolate_max_s', 'twist_fresh_s', 'frame_id'):
                    staged[p.name] = p.value
                if p.name == 'marker_scale_m_per_n':
                    self._markers.scale_m_per_n = float(p.value)
        except (ParameterError, ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        with self._lock:
            self._pending.update(staged)
        return SetParametersResult(successful=True)

    # --------------------------------------------------------- diagnostics
    def loop_stats(self) -> dict:
        """Return the measured tick rate (Hz), period error (us) and the loop counters."""
        ticks = np.array(self._tick_wall_ns, dtype=np.int64)
        out = {
            'ticks': self._loop.ticks,
            'steps': self._loop.steps,
            'late_ticks': self._loop.late_ticks,
            'caught_up_steps': self._loop.caught_up_steps,
            'resynced_steps': self._loop.resynced_steps,
            'clock_jump_steps': self.clock_jump_steps,  # of resynced_steps: the clock was set
            'rejected_inputs': self._rejected_inputs,
            'callback_errors': getattr(self, 'callback_errors', 0),
            'unpublished_steps': self._unpublished_steps,
            'output_gain': self._loop.gain,
        }
        for reason, n in self._loop.rejected.items():
            out[f'rejected: {reason}'] = n
        for label, n in self._loop.late_tick_histogram().items():
            out[f'ticks running {label} steps'] = n
        if ticks.size > 2:
            periods = np.diff(ticks) * 1e-9
            out['rate_hz'] = float(1.0 / periods.mean())
            err = np.abs(periods - self._loop.step_s) * 1e6
            out['period_error_p50_us'] = float(np.percentile(err, 50))
            out['period_error_p99_us'] = float(np.percentile(err, 99))
        return out

    def _health(self, stats: dict, input_age_s: float) -> tuple[bytes, str]:
        """Diagnostic level and message.

        Stale input, or the loop falling behind its clock since last time.
        """
        steps, caught, resynced = stats['steps'], stats['caught_up_steps'], stats['resynced_steps']
        jumped = self.clock_jump_steps
        d_steps, d_caught, d_resynced, d_jumped = (
            a - b for a, b in zip((steps, caught, resynced, jumped), self._diag_prev)
        )
        self._diag_prev = (steps, caught, resynced, jumped)
        problems = []
        if d_jumped > 0:
            problems.append(f'system clock jumped forward: skipped {d_jumped} model steps')
        if d_resynced - d_jumped > 0:
            problems.append(f'loop stalled: skipped {d_resynced - d_jumped} model steps')
        # normal scheduling jitter stays well below 10 % of the steps; a few late ticks in a
        # short diagnostics period (20 Hz: 50 steps) are jitter too, not starvation
        if d_steps > 0 and d_caught > max(0.1 * d_steps, LATE_STEPS_FLOOR):
            problems.append(
                f'loop late: {d_caught} of {d_steps} steps ran as catch-up (CPU starved?)'
            )
        if not math.isfinite(input_age_s) or input_age_s > 0.5:
            problems.append('no recent tool pose')
        if problems:
            return WARN, '; '.join(problems)
        return OK, 'running'

    def _publish_diagnostics(self) -> None:
        with self._lock:
            stats = self.loop_stats()
            now_s = self._rel_s(self.get_clock().now().nanoseconds)
            age = self._loop.input_age_s(now_s)
            contact = bool(getattr(self._loop.engine, 'in_contact', self._loop.force_N > 0.0))
            force = self._loop.force_N
            lag_ms = self._loop.lag_s(now_s) * 1e3 if self._start_ns is not None else 0.0
        level, message = self._health(stats, age)
        values = dict(
            stats,
            input_age_s=age,
            in_contact=contact,
            force_N=force,
            model=self._model.name,
            params=self.config.params.name,
            model_lag_ms=lag_ms,
        )
        self._diag_pub.publish(
            diagnostic_array(self, f'{self.get_name()}: loop', level, message, values)
        )


def main(args=None) -> int:
    return run_node(TissueForceNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
