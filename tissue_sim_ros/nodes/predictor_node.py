"""predictor_node (master side): the force the operator feels, now, not a round trip later.

Topics: /master/pose (PoseStamped, the master's tool pose), the delayed slave data
/master/wrench (WrenchStamped) and /master/slave_point (PointStamped, the tool position the
slave's force belongs to, same stamp; from tissue_force_node's /tissue/tool_point through a
return delay_node), with ``passivity_layer`` two_port also /master/slave_energy
(Vector3Stamped: x the energy the slave's tissue returned into the channel, J; from
tissue_force_node's /tissue/energy through a return delay_node) -> /master/feedback_wrench
(WrenchStamped, rate_hz);
~/passivity (Float64MultiArray: observed energy J, damping N*s/m, dissipated J);
/diagnostics. ``mode``: ``predictor`` (model-mediated, falls back to direct feedback with a
warning when the model does not explain the slave data) or ``direct``; ``passivity``: the
time-domain passivity controller on the output. All physics is in tissue_sim_ros.core
(ModelMediatedPredictor, PassivityController); refits run in a worker process.
"""

from __future__ import annotations

import collections
import math
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseStamped, Vector3Stamped, WrenchStamped
import rclpy
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from tissue_sim_ros.core.io.cdr import CdrError, decode_stamped, PreparedByFrame
from tissue_sim_ros.core.runtime.force_loop import SurfacePlane
from tissue_sim_ros.core.teleop.interface import PredictorConfig
from tissue_sim_ros.core.teleop.passivity import PassivityController
from tissue_sim_ros.core.teleop.predictor import ModelMediatedPredictor, run_refit_job
from tissue_sim_ros.core.teleop.two_port import TwoPortPassivity
from tissue_sim_ros.errors import ConfigurationError
from tissue_sim_ros.nodes.common.diagnostics import diagnostic_array, OK, WARN
from tissue_sim_ros.nodes.common.hot_path import HotInputs, is_raw_hot_path
from tissue_sim_ros.nodes.common.params import declare, declare_all, run_node
from tissue_sim_ros.nodes.common.realtime import LOOP_PARAMETERS, LoopRunner, runner_options
from tissue_sim_ros.nodes.common.stamps import ns_to_stamp, stamp_to_ns
from tissue_sim_ros.nodes.common.worker import JobWorker


NODE_NAME = 'predictor_node'
MODES = ('predictor', 'direct')


class PredictorNode(Node):
    """Master-side feedback: see module docstring and README for topics and parameters."""

    def __init__(self, **kwargs) -> None:
        super().__init__(NODE_NAME, **kwargs)
        rate = declare(
            self, 'rate_hz', 1000.0, 'output rate (Hz)', read_only=True, lo=1.0, hi=20000.0
        )
        self._mode = declare(
            self, 'mode', 'predictor', 'predictor (model-mediated) | direct', read_only=True
        )
        loop_values = declare_all(self, LOOP_PARAMETERS)
        hot_path = declare(
            self, 'hot_path', 'raw', 'raw (master pose, slave wrench and point as CDR bytes '
            'through the core codec; on the wall clock the loop thread takes them from '
            '<name>_hot, a node no executor spins) | objects (rclpy message objects)',
            read_only=True)
        self._raw = is_raw_hot_path(hot_path)
        if self._mode not in MODES:
            raise ConfigurationError(
                f'parameter mode = {self._mode!r}; expected one of {", ".join(MODES)}'
            )
        passivity = declare(
            self,
            'passivity',
            True,
            'time-domain passivity controller on the output',
            read_only=True,
        )
        layer = declare(
            self, 'passivity_layer', 'one_port', "one_port (the master port's own energy) |"
            " two_port (spends the energy the slave's tissue returned, /master/slave_energy,"
            " plus, in predictor mode, the operator's work on the local model)",
            read_only=True)
        if layer not in ('one_port', 'two_port'):
            raise ConfigurationError(
                f'parameter passivity_layer = {layer!r}; expected one_port or two_port')
        max_damping = declare(
            self,
            'max_damping_ns_per_m',
            200.0,
            'passivity damping bound (N*s/m)',
            read_only=True,
            lo=1e-6,
            hi=1e6,
        )
        model = declare(
            self, 'model', 'wiechert-nonlinear', 'core preset the predictor runs', read_only=True
        )
        point = declare(
            self,
            'surface_point_m',
            [0.0, 0.0, 0.0],
            'believed surface point (m, master frame)',
            read_only=True,
        )
        normal = declare(
            self, 'surface_normal', [0.0, 0.0, 1.0], 'outward surface normal', read_only=True
        )
        prior_set = declare(
            self, 'prior_set', '', "a named parameter set of the model's (e.g. "
            'takacs-nonlinear, Table 10.1) it runs from the first step, before any slave data;'
            " '': the delayed force until the first fit", read_only=True)
        prior_scale_range = declare(
            self, 'prior_scale_range', [0.5, 1.5], 'how much softer / stiffer than the prior '
            "the tissue may be (its force as a multiple of the prior's); the prior is shown at "
            'the harmonic mean of the two', read_only=True)
        cfg = PredictorConfig(
            model=model,
            step_s=1.0 / rate,
            prior_set=prior_set,
            start_with_prior=bool(prior_set),
            prior_scale_range=tuple(prior_scale_range),
            refit_period_s=declare(
                self,
                'refit_period_s',
                1.0,
                'time between refits (s)',
                read_only=True,
                lo=0.05,
                hi=600.0,
            ),
            fallback_nrmse=declare(
                self,
                'fallback_nrmse',
                0.2,
                'above this NRMSE: direct feedback',
                read_only=True,
                lo=1e-3,
                hi=10.0,
            ),
            max_update_rate_n_per_s=declare(
                self,
                'max_update_rate_n_per_s',
                5.0,
                'largest output rate of a parameter update / mode switch (N/s)',
                read_only=True,
                lo=1e-3,
                hi=1e6,
            ),
            max_force_n=declare(
                self, 'max_force_n', 50.0, 'output saturation (N)', read_only=True, lo=1e-6, hi=1e5
            ),
        )
        self._surface = SurfacePlane(tuple(point), tuple(normal))
        self._predictor = ModelMediatedPredictor(cfg, auto_refit=False)
        self._pc = (TwoPortPassivity(enabled=bool(passivity),
                                     max_rise_n_per_s=cfg.max_update_rate_n_per_s,
                                     # the predictor's force is its local model's
                                     budget='net' if self._mode == 'predictor' else 'split')
                    if layer == 'two_port'
                    else PassivityController(max_damping, enabled=bool(passivity)))
        self._step_s = 1.0 / rate
        self._lock = threading.Lock()
        self._master_pos: float | None = None
        self._prev_pos: float | None = None
        self._direct_N = 0.0
        self._pending: dict[int, list] = collections.OrderedDict()  # stamp ns -> [position, force]
        self._worker = JobWorker()  # refits: a process, ended with the node even mid-fit
        self._fit_job = None  # the job the worker is running
        self._new_estimate = None
        self._frame = ''
        self._out = WrenchStamped()
        self._prepared = PreparedByFrame('geometry_msgs/msg/WrenchStamped')  # raw: the output
        self._pub = self.create_publisher(
            WrenchStamped, '/master/feedback_wrench', qos_profile_sensor_data
        )
        self._energy_pub = self.create_publisher(Float64MultiArray, '~/passivity', 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._hot: HotInputs | None = None
        inputs = (
            (PoseStamped, '/master/pose', self._on_master_pose, self._on_master_pose_raw),
            (WrenchStamped, '/master/wrench', self._on_slave_wrench, self._on_slave_wrench_raw),
            (PointStamped, '/master/slave_point', self._on_slave_point,
             self._on_slave_point_raw),
        )
        if self._raw and not self.get_parameter('use_sim_time').value:
            self._hot = HotInputs(self)  # taken by the loop thread at each tick
            for msg_type, topic, _, raw in inputs:
                self._hot.add(msg_type, topic, raw, qos_profile_sensor_data)
        else:
            for msg_type, topic, objects, raw in inputs:
                self.create_subscription(msg_type, topic, raw if self._raw else objects,
                                         qos_profile_sensor_data, raw=self._raw)
        if layer == 'two_port':  # a running total: the latest report is all that counts
            self.create_subscription(Vector3Stamped, '/master/slave_energy',
                                     self._on_slave_energy, qos_profile_sensor_data)
        self._runner = None
        if self.get_parameter('use_sim_time').value:
            self.create_timer(self._step_s, self._on_tick)  # sim time follows /clock
        else:  # wall clock: feedback steps on a thread of their own at absolute deadlines
            self._runner = LoopRunner(
                self._step_s, self._on_tick, 'predictor-loop', on_error=self._on_loop_error,
                **runner_options(loop_values, self.get_logger().warning))
        self.create_timer(1.0, self._publish_diagnostics)
        self._energy = Float64MultiArray()
        self._energy.layout.dim = [
            MultiArrayDimension(label='energy_J, damping_ns_per_m, dissipated_J', size=3, stride=3)
        ]
        self.get_logger().info(
            f'mode {self._mode}, passivity {"on" if passivity else "off"} ({layer});'
            ' /master/pose + '
            '/master/wrench + /master/slave_point -> /master/feedback_wrench'
        )
        if self._runner is not None:
            self._runner.start()

    def _on_loop_error(self, exc: BaseException) -> None:
        if not rclpy.ok(context=self.context):
            return  # shutting down: the context went before the loop stopped
        self.callback_errors = getattr(self, 'callback_errors', 0) + 1
        self.get_logger().error(f'feedback step failed ({type(exc).__name__}: {exc}); the loop '
                                'runs on', throttle_duration_sec=1.0)

    # --------------------------------------------------------------- inputs
    def _along_normal(self, x: float, y: float, z: float) -> float:
        """Position along the outward normal relative to the believed surface point (m)."""
        return -self._surface.depth_m((x, y, z))

    def _decoded(self, data: bytes, type_name: str):
        """Return ``(stamp_ns, frame_id, values)`` of raw bytes, or None (logged)."""
        try:
            sec, nanosec, frame_id, values = decode_stamped(data, type_name)
        except CdrError as exc:
            self.rejected_inputs = getattr(self, 'rejected_inputs', 0) + 1
            self.get_logger().warning(f'rejected input: {exc}', throttle_duration_sec=1.0)
            return None
        return sec * 1_000_000_000 + nanosec, frame_id, values

    def _on_master_pose_raw(self, data: bytes) -> None:
        d = self._decoded(data, 'geometry_msgs/msg/PoseStamped')
        if d is not None:
            self._take_master_pose(d[1], d[2][:3])

    def _on_slave_wrench_raw(self, data: bytes) -> None:
        d = self._decoded(data, 'geometry_msgs/msg/WrenchStamped')
        if d is not None:
            self._take_slave_wrench(d[0], d[2][:3])

    def _on_slave_point_raw(self, data: bytes) -> None:
        d = self._decoded(data, 'geometry_msgs/msg/PointStamped')
        if d is not None:
            self._take_slave_point(d[0], d[2])

    def _on_master_pose(self, msg: PoseStamped) -> None:
        p = msg.pose.position
        self._take_master_pose(msg.header.frame_id, (p.x, p.y, p.z))

    def _take_master_pose(self, frame_id: str, position) -> None:
        """Store the master's pose (m): its position along the normal is the loop's input."""
        if not all(math.isfinite(v) for v in position):
            self.get_logger().warning(
                'rejected master pose with a non-finite value', throttle_duration_sec=1.0
            )
            return
        with self._lock:
            self._master_pos = self._along_normal(*position)
            self._frame = frame_id

    def _on_slave_wrench(self, msg: WrenchStamped) -> None:
        f = msg.wrench.force
        self._take_slave_wrench(stamp_to_ns(msg.header.stamp), (f.x, f.y, f.z))

    def _take_slave_wrench(self, stamp_ns: int, force_xyz) -> None:
        """Store the slave's force (N) along the normal: direct feedback, half a sample."""
        n = self._surface.normal
        force = force_xyz[0] * n[0] + force_xyz[1] * n[1] + force_xyz[2] * n[2]
        if not math.isfinite(force):
            return
        with self._lock:
            self._direct_N = max(force, 0.0)
            self._pair(stamp_ns, force=force)

    def _on_slave_energy(self, msg: Vector3Stamped) -> None:
        with self._lock:
            self._pc.on_slave_energy(msg.vector.x)

    def _on_slave_point(self, msg: PointStamped) -> None:
        p = msg.point
        self._take_slave_point(stamp_to_ns(msg.header.stamp), (p.x, p.y, p.z))

    def _take_slave_point(self, stamp_ns: int, point) -> None:
        """Store the slave's tool position (m) of one step: the other half of a sample."""
        with self._lock:
            self._pair(stamp_ns, position=self._along_normal(*point))

    def _pair(
        self, stamp_ns: int, force: float | None = None, position: float | None = None
    ) -> None:
        """Join wrench and point of one slave step by stamp.

        Feed complete pairs to the estimator.
        """
        slot = self._pending.setdefault(stamp_ns, [None, None])
        if position is not None:
            slot[0] = position
        if force is not None:
            slot[1] = force
        if slot[0] is not None and slot[1] is not None:
            del self._pending[stamp_ns]
            self._predictor.on_slave_sample(stamp_ns * 1e-9, slot[0], slot[1])
        while len(self._pending) > 2000:  # a partner lost on its link: forget the oldest
            self._pending.popitem(last=False)

    # ----------------------------------------------------------------- loop
    def _on_tick(self) -> None:
        if self._hot is not None:
            self._hot.take()
        with self._lock:
            if self._new_estimate is not None:
                was = self._predictor.using_model
                self._predictor.apply(self._new_estimate)
                self._new_estimate = None
                if was and not self._predictor.using_model:
                    self.get_logger().warning(self._predictor.warnings[-1])
            pos = self._master_pos
            if pos is None:
                return
            now_ns = self.get_clock().now().nanoseconds
            if self._mode == 'predictor':
                self._predictor.on_direct_force(self._direct_N)
                # the clock of the slave samples' stamps: the correction's lag is their age
                wanted = self._predictor.step(pos, now_ns * 1e-9)
                self._maybe_refit()
            else:
                wanted = self._direct_N
            rate = (
                0.0 if self._prev_pos is None else -(pos - self._prev_pos) / self._step_s
            )  # depth rate
            self._prev_pos = pos
            if isinstance(self._pc, TwoPortPassivity):
                # the predictor's delayed force came through the channel: received energy only
                r = self._pc.step(wanted, rate, self._step_s, from_model=(
                    self._mode == 'predictor' and self._predictor.using_model))
            else:
                r = self._pc.step(wanted, rate, self._step_s)
            n = self._surface.normal
            force = (r.force_N * n[0], r.force_N * n[1], r.force_N * n[2])
            if self._raw:
                w = self._prepared.write(self._frame, now_ns, force + (0.0, 0.0, 0.0))
            else:
                w = self._out
                ns_to_stamp(now_ns, w.header.stamp)
                w.header.frame_id = self._frame
                w.wrench.force.x, w.wrench.force.y, w.wrench.force.z = force
            self._energy.data = [r.energy_J, r.damping_ns_per_m, self._pc.dissipated_J]
        self._pub.publish(w)
        self._energy_pub.publish(self._energy)

    def _maybe_refit(self) -> None:
        """Start the next fit in the worker process when due; take a finished one."""
        if self._worker.busy:
            if not self._worker.done():
                return
            job, self._fit_job = self._fit_job, None
            try:
                self._new_estimate = self._predictor.estimator.accept(job, self._worker.result())
            except Exception as exc:  # a failed fit must not stop the loop; the model stays
                self.get_logger().error(f'refit failed: {exc}; keeping the current estimate')
            return
        if not self._predictor.estimator.due():
            return
        self._fit_job = self._predictor.estimator.prepare()
        self._worker.submit(run_refit_job, self._fit_job)

    def destroy_node(self) -> None:
        if self._runner is not None:
            self._runner.stop()
        hot = getattr(self, '_hot', None)
        if hot is not None:
            hot.destroy()
        self._worker.close()
        super().destroy_node()

    # --------------------------------------------------------- diagnostics
    def status(self) -> dict:
        with self._lock:
            st = self._predictor.status()
            st.update(
                energy_J=self._pc.energy_J,
                passivity_active_steps=self._pc.active_steps,
                passivity_limited_steps=self._pc.limited_steps,
                slave_samples=len(self._predictor.estimator._t),
            )
            if self._mode == 'direct':
                st['mode'] = 'direct'
        return st

    def _publish_diagnostics(self) -> None:
        st = self.status()
        fallback = self._mode == 'predictor' and st['mode'] == 'direct' and st['fits'] > 0
        message = (
            'model does not explain the slave data: direct feedback'
            if fallback
            else f'{st["mode"]} feedback'
        )
        values = {k: v for k, v in st.items() if k != 'params'}
        values['callback_errors'] = getattr(self, 'callback_errors', 0)
        values.update({f'param.{k}': v for k, v in st['params'].items()})
        self._diag_pub.publish(
            diagnostic_array(
                self, f'{self.get_name()}: feedback', WARN if fallback else OK, message, values
            )
        )


def main(args=None) -> int:
    return run_node(PredictorNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
