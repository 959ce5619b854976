"""force_node: the force SMC of one leg as a ROS 2 node.

Subscribes ``hip/sensors`` and ``hip/torque``; for every sample whose torque
has arrived it converts torque to force through the lever geometry (eq 29),
runs the force SMC (:mod:`hipwalk_control.core.force_smc`, through
:func:`hipwalk_control.core.cascade.force_step`) and publishes the valve command
on ``hip/valve_command`` and the force controller's state on ``hip/force``.
Sensor sample and torque are paired by their sequence number, so the force
law always uses the very sample the torque was computed from.

Fail-safe: a sensor sample the controller cannot use (a non-finite value,
or one outside its sensor's range or the lever geometry:
:func:`hipwalk_control.core.safety.unusable_sample`), a hip torque with a
non-finite value, and a non-finite output of the force law, are answered
with the safe command (``enable`` false, spool centred) and a log line
naming the source (throttled); the estimator then starts afresh. An
unexpected exception in a callback is answered the same way and logged with
its traceback (:class:`hipwalk_control.ros.callback_guard.CallbackGuard`); the node
runs on. When no fresh sample came for
``control.sensor_timeout_s`` (wall clock; not under ``use_sim_time``, where
the sim's clock stops with its samples) the node publishes the safe command
once, says so once, and commands again when samples return (after a gap
in the stamps longer than the timeout the estimator starts afresh).
"""
from __future__ import annotations

import collections
import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from hipwalk_control.core import safety
from hipwalk_control.ros import topics
from hipwalk_control.core.cascade import SensorSample, force_params, force_step
from hipwalk_control.core.estimator import new_estimator_state
from hipwalk_control.core.kernel import specialised
from hipwalk_control.ros.callback_guard import CallbackGuard
from hipwalk_control.ros.spin import run_node
from hipwalk_control.core.stamps import samples_elapsed, stamp_ns
from hipwalk_control.core.params import Config
from hipwalk_control.ros.ros_params import ConfigParameters
from hipwalk_msgs.msg import ForceState, HipSensors, HipTorque, ValveCommand

SECTIONS = ("actuator", "force", "control", "limits", "estimator", "sensors")
SAMPLES, TORQUES = "sensor samples", "hip torques"  # the inputs, as the start report names them


class ForceNode(Node):
    """Valve command from the desired hip torque and the sensor samples of one leg.

    Parameters
    ----------
    direct_inputs : bool
        False: subscribe ``hip/sensors`` and ``hip/torque``. True: subscribe
        neither; the trajectory controller of the same process hands every
        sample and torque to :meth:`on_sensors` and :meth:`on_torque`
        (``controllers_node``).
    **node_options
        Passed to :class:`rclpy.node.Node` (``controllers_node --legs``: the
        leg's ``namespace``).
    """

    def __init__(self, direct_inputs: bool = False, **node_options) -> None:
        super().__init__(topics.VALVE_COMMAND_WRITER, **node_options)
        self._params = ConfigParameters(self, SECTIONS, apply=self._configure)
        self._configure(self._params.config)
        self._estimator = new_estimator_state()
        self._samples: collections.OrderedDict[int, HipSensors] = collections.OrderedDict()
        # Sequence -> hip torque (N m): the value, not the message (controllers_node's
        # trajectory node reuses its message object).
        self._torques: collections.OrderedDict[int, float] = collections.OrderedDict()
        # One object each, filled and published per sample: building a message costs
        # more than publishing it (rosidl's constructors import and default every field).
        self._command = ValveCommand(enable=True)
        self._force_state = ForceState()
        self._last_ns: int | None = None
        self._last_command: ValveCommand | None = None
        self._valve = self.create_publisher(ValveCommand, topics.VALVE_COMMAND,
                                             topics.COMMAND_PUBLISHER_QOS)
        self._state = self.create_publisher(ForceState, topics.FORCE, topics.STATE_QOS)
        # Every input passes the guard, also when handed over by a call (controllers_node).
        self._guard = CallbackGuard(self)
        self.on_sensors = self._guard.wrap(self.on_sensors, self._answer_failed)
        self.on_torque = self._guard.wrap(self.on_torque, self._answer_failed)
        if not direct_inputs:
            self.create_subscription(HipSensors, topics.SENSORS, self.on_sensors,
                                     topics.SENSOR_QOS)
            self.create_subscription(HipTorque, topics.TORQUE, self.on_torque,
                                     topics.TORQUE_READER_QOS)
        self._watch = safety.SensorWatch(self._config.control.sensor_timeout_s)
        # Until the first step: what has arrived, said within a second and every second.
        self._start_watch = safety.StartWatch((SAMPLES, TORQUES), time.monotonic())
        self._start_timer = self.create_timer(0.25, self._guard.wrap(self._report_start),
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._last_sample: HipSensors | None = None
        if not self.get_parameter("use_sim_time").value:
            self.create_timer(self._config.control.sensor_timeout_s / 4.0,
                              self._guard.wrap(self._check_sensors),
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"waiting for sensor samples on {self.resolve_topic_name(topics.SENSORS)} and hip "
            f"torque on {self.resolve_topic_name(topics.TORQUE)}"
            + (" (both handed over by the trajectory controller in this process)"
               if direct_inputs else ""))
        self._started = False

    def _configure(self, config: Config) -> None:
        self._config = config
        if hasattr(self, "_watch"):
            self._watch.timeout_s = config.control.sensor_timeout_s
        self._period_ns = round(1e9 / config.control.rate_hz)
        self._limits = safety.sample_limits(config)
        self._kernel_args = force_params(config)
        # The law's code for these tuples (the example's types only: it is not run),
        # compiled or loaded from numba's cache now, before a sample arrives, and called
        # without numba's per-call typing.
        self._force_step = specialised(
            force_step, new_estimator_state(), 0.0,
            SensorSample(0.0, 0.0, 0.0, 0.0),
            config.control.period_s, self._kernel_args)

    @staticmethod
    def _remember(store: collections.OrderedDict, key: int, value: object) -> None:
        store[key] = value
        while len(store) > topics.PAIRING_WINDOW:
            store.popitem(last=False)

    def _safe(self, header, sequence: int, answer: bool = True) -> None:
        """Answer sample ``sequence`` with the valve's safe state (enable false, spool centred)."""
        command = ValveCommand()
        command.header = header
        command.sequence = sequence
        command.spool_position_m = 0.0
        command.valve_current_a = self._config.actuator.valve_current_center_a
        command.enable = False
        if answer:  # the answer to this sample (sent again if the sample is)
            self._last_command = command
        self._valve.publish(command)

    def _answer_failed(self, msg: HipSensors | HipTorque) -> None:
        """What an input whose callback raised gets (CallbackGuard): its sample answered
        with the safe state, the estimator restarted."""
        self._estimator[:] = 0.0
        self._samples.pop(msg.sequence, None)
        self._torques.pop(msg.sequence, None)
        self._safe(msg.header, msg.sequence)

    def _check_sensors(self) -> None:
        if self._watch.check(time.monotonic()):
            self.get_logger().warning(
                f"no fresh sensor sample with its hip torque (on "
                f"{self.resolve_topic_name(topics.SENSORS)}, {self.resolve_topic_name(topics.TORQUE)}) "
                f"for > {self._watch.timeout_s:g} s: sensor loss, valve commanded to its safe "
                f"state until samples return")
            if self._last_sample is not None:
                self._safe(self._last_sample.header, self._last_sample.sequence, answer=False)

    def _report_start(self) -> None:
        line = self._start_watch.report(time.monotonic())
        if line is not None:
            self.get_logger().warning(
                f"{line} (on {self.resolve_topic_name(topics.SENSORS)} and "
                f"{self.resolve_topic_name(topics.TORQUE)})")
        elif self._start_watch.started:
            self._start_timer.cancel()

    def on_sensors(self, msg: HipSensors) -> None:
        """Take a sensor sample (the ``hip/sensors`` callback)."""
        if not self._started:
            self._start_watch.received(SAMPLES, msg.sequence)
        bad = safety.unusable_sample(msg, self._limits)
        if bad is not None:
            self.get_logger().error(
                f"unusable sensor sample {msg.sequence} on "
                f"{self.resolve_topic_name(topics.SENSORS)}: {bad}: valve commanded to its "
                f"safe state, estimator restarted", throttle_duration_sec=1.0)
            self._estimator[:] = 0.0
            self._torques.pop(msg.sequence, None)
            self._safe(msg.header, msg.sequence)
            return
        self._remember(self._samples, msg.sequence, msg)
        self._pair(msg.sequence)

    def on_torque(self, msg: HipTorque) -> None:
        """Take a hip torque (the ``hip/torque`` callback)."""
        if not self._started:
            self._start_watch.received(TORQUES, msg.sequence)
        if not math.isfinite(msg.hip_torque_nm):
            self.get_logger().error(
                f"non-finite hip torque {msg.hip_torque_nm!r} for sample {msg.sequence} on "
                f"{self.resolve_topic_name(topics.TORQUE)}: valve commanded to its safe state",
                throttle_duration_sec=1.0)
            sample = self._samples.pop(msg.sequence, None)
            self._safe(sample.header if sample is not None else msg.header, msg.sequence)
            return
        self._remember(self._torques, msg.sequence, msg.hip_torque_nm)
        self._pair(msg.sequence)

    def _pair(self, sequence: int) -> None:
        if sequence in self._samples and sequence in self._torques:
            self._step(self._samples.pop(sequence), self._torques.pop(sequence))

    def _step(self, sample: HipSensors, hip_torque_nm: float) -> None:
        now_ns = stamp_ns(sample.header.stamp)
        gap_ns = self._period_ns if self._last_ns is None else now_ns - self._last_ns
        if gap_ns <= 0:
            # A sample sent again (lockstep resend) gets the same command again.
            if self._last_command is not None and sample.sequence == self._last_command.sequence:
                self._valve.publish(self._last_command)
            return
        if not self._started:
            self._started = self._start_watch.started = True
            self.get_logger().info("first sample and torque paired: commanding the valve")
        self._last_ns = now_ns
        self._last_sample = sample
        if gap_ns > self._config.control.sensor_timeout_s * 1e9:
            self._estimator[:] = 0.0  # samples were lost for longer than a gap to bridge: start afresh
        if self._watch.fresh(time.monotonic()):
            self.get_logger().info("sensor samples back: commanding the valve")
        dt_s = samples_elapsed(gap_ns, self._period_ns) * self._config.control.period_s
        (spool, current, s, force_measured, force_desired, p1, p2, saturated,
         valve_saturated) = self._force_step(
            self._estimator, hip_torque_nm,
            SensorSample(sample.piston_position_m, sample.knee_angle_rad,
                         sample.chamber_1_pressure_pa, sample.chamber_2_pressure_pa),
            dt_s, self._kernel_args)
        if not (math.isfinite(spool) and math.isfinite(current)):
            self.get_logger().error(
                f"non-finite valve command from the force law for sample {sample.sequence} "
                f"(spool {spool!r} m, current {current!r} A): valve commanded to its safe "
                f"state, estimator restarted", throttle_duration_sec=1.0)
            self._estimator[:] = 0.0
            self._safe(sample.header, sample.sequence)
            return
        command = self._command
        command.header = sample.header
        command.sequence = sample.sequence
        command.spool_position_m = spool
        command.valve_current_a = current
        self._last_command = command
        self._valve.publish(command)
        state = self._force_state
        state.header = sample.header
        state.sequence = sample.sequence
        state.force_desired_n = force_desired
        state.force_measured_n = force_measured
        state.force_error_n = force_measured - force_desired
        state.s_n = s
        phi = self._config.force.boundary_layer_n
        state.boundary_layer_n = phi
        state.in_boundary_layer = abs(s) <= phi
        state.force_saturated = bool(saturated)
        state.valve_saturated = bool(valve_saturated)
        state.chamber_1_pressure_pa = p1
        state.chamber_2_pressure_pa = p2
        self._state.publish(state)


def main(args: list[str] | None = None) -> int:
    return run_node(ForceNode, "force_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
