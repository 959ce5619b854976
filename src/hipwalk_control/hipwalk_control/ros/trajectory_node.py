"""trajectory_node: the trajectory SMC of one leg as a ROS 2 node.

Subscribes ``hip/sensors`` (hipwalk_msgs/HipSensors), publishes the desired
hip torque and the controller state on ``hip/torque`` (hipwalk_msgs/HipTorque)
for every sample. The law itself is :mod:`hipwalk_control.core.trajectory_smc`,
run through :func:`hipwalk_control.core.cascade.trajectory_step`; this node only
converts messages and keeps the gait clock.

Time: the gait time is the sensor stamp minus the stamp of the first sample
(sim time from the simulator, the Arduino's clock on the rig), so the node
works the same with and without ``use_sim_time``.

The law is ``trajectory.controller`` (``paper`` or ``hybrid``), the gait
``gait.name`` (a sine, or the ``passive`` gait's Fourier shape); both can be
changed at run time. The first switch to ``passive`` in a process computes
its limit cycle (about a second, then cached on disk) inside the parameter
change.

Fail-safe: a sample the controller cannot use (a non-finite value, or one
outside its sensor's range or the lever geometry:
:func:`hipwalk_control.core.safety.unusable_sample`) is not used (logged,
naming the field and value, throttled; the force node answers it with the
valve's safe state) and the estimator starts afresh. An unexpected
exception in a callback is logged with its traceback
(:class:`hipwalk_control.ros.callback_guard.CallbackGuard`) and that sample answered
with a NaN torque (the valve goes safe); the node runs on. A non-finite
torque from the law (logged) is published as NaN, so the force node answers
that sample with the safe state too, and the estimator starts afresh. When
no fresh sample came for ``control.sensor_timeout_s`` (wall clock; not under
``use_sim_time``, where the sim's clock stops with its samples) the node
says so once, and says so again when samples return. After a gap in the stamps longer than that
the estimator starts afresh.
"""
from __future__ import annotations

import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from hipwalk_control.core import safety
from hipwalk_control.ros import topics
from hipwalk_control.core.cascade import (SensorSample, gait_args, new_trajectory_state,
                                          trajectory_params, trajectory_step)
from hipwalk_control.core.gaits import NO_RAMP, amplitude_ramp, gait_kernel_args, gait_range, matching_phase
from hipwalk_control.core.geometry import check_working_range
from hipwalk_control.core.kernel import specialised
from hipwalk_control.ros.callback_guard import CallbackGuard
from hipwalk_control.ros.spin import run_node
from hipwalk_control.core.stamps import samples_elapsed, stamp_ns
from hipwalk_control.core.params import Config
from hipwalk_control.ros.node_parameters import declare_node_parameters
from hipwalk_control.ros.ros_params import ConfigParameters
from hipwalk_msgs.msg import HipSensors, HipTorque
from std_srvs.srv import Trigger

SECTIONS = ("robot", "actuator", "trajectory", "control", "limits", "gait", "gaits", "estimator",
            "sensors")


class TrajectoryNode(Node):
    """Hip torque from the sensor samples of one leg.

    Parameters
    ----------
    downstream : object with ``on_sensors(msg)`` and ``on_torque(msg)``, optional
        The force controller of the same process (``controllers_node``): it
        gets every sample as it arrives and every torque as it is published,
        by a call instead of a second trip through DDS.
    **node_options
        Passed to :class:`rclpy.node.Node` (``controllers_node --legs``: the
        leg's ``namespace`` and its ``mirror_gait`` in ``parameter_overrides``).
    """

    def __init__(self, downstream=None, **node_options) -> None:
        super().__init__("trajectory_controller", **node_options)
        self._downstream = downstream
        self._mirror = declare_node_parameters(self, "trajectory_node", ("mirror_gait",),
                                               read_only=True)["mirror_gait"]
        self._params = ConfigParameters(self, SECTIONS, apply=self._configure)
        self._t0_ns: int | None = None
        self._first_ns: int | None = None   # the first sample's stamp: the ramps' clock
        self._last_ns: int | None = None
        # The gait's amplitude scale now (and its rates), and the ramp it follows:
        # (start_s, duration_s, from_scale, to_scale) on the ramps' clock, or None.
        self._ramp = NO_RAMP.copy()
        self._ramp_plan: tuple[float, float, float, float] | None = None
        self._estimator = new_trajectory_state()
        self._last_answer: HipTorque | None = None
        # One object, filled and published per sample (building a message costs more
        # than publishing it); so the last answer is always the newest.
        self._answer = HipTorque()
        self._configure(self._params.config)
        self._publisher = self.create_publisher(HipTorque, topics.TORQUE, topics.STATE_QOS)
        self._guard = CallbackGuard(self)
        self.create_subscription(HipSensors, topics.SENSORS,
                                 self._guard.wrap(self._on_sensors, self._answer_failed),
                                 topics.SENSOR_QOS)
        self.create_service(Trigger, "~/ramp_down", self._ramp_down)
        self._watch = safety.SensorWatch(self._config.control.sensor_timeout_s)
        # Until the first sample: what has arrived, said within a second and every second.
        self._start_watch = safety.StartWatch(("sensor samples",), time.monotonic())
        self._start_timer = self.create_timer(0.25, self._guard.wrap(self._report_start),
                                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        if not self.get_parameter("use_sim_time").value:
            self.create_timer(self._config.control.sensor_timeout_s / 4.0,
                              self._guard.wrap(self._check_sensors),
                              clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f"{self._config.trajectory.controller} controller, gait {self._gait.name} "
            f"(amplitude {self._gait.amplitude_rad:.4g} rad, omega "
            f"{self._gait.omega_radps:.4g} rad/s{', mirrored' if self._mirror else ''}); "
            f"waiting for sensor samples on {self.resolve_topic_name(topics.SENSORS)}")

    def _configure(self, config: Config) -> None:
        """(Re)bind the kernel parameters; a gait change keeps theta1d continuous.

        Every gait is a function of the phase omega t. Between sine gaits of
        one amplitude the phase at the last sample is kept; to or from a
        shaped gait (``passive``) the new phase is the one where the new
        curve continues the old one (:func:`hipwalk_control.core.gaits.matching_phase`).
        The gait clock is re-based so that the new gait has that phase now.
        """
        new_gait = config.gait
        check_working_range(config.actuator, *gait_range(new_gait, self._mirror))
        old_gait = getattr(self, "_gait", None)
        if old_gait is not None and self._t0_ns is not None and self._last_ns is not None \
                and new_gait != old_gait:
            phase = old_gait.omega_radps * (self._last_ns - self._t0_ns) * 1e-9
            new_phase = matching_phase(old_gait, phase, new_gait, self._mirror)
            self._t0_ns = self._last_ns - round(new_phase / new_gait.omega_radps * 1e9)
        self._gait = new_gait
        self._config = config
        self._limits = safety.sample_limits(config)
        if hasattr(self, "_watch"):
            self._watch.timeout_s = config.control.sensor_timeout_s
        self._period_ns = round(1e9 / config.control.rate_hz)
        self._gait_args = gait_args(*gait_kernel_args(new_gait, self._mirror))
        self._law = trajectory_params(config)
        # The law's code for these tuples (the example's types only: it is not run),
        # compiled or loaded from numba's cache now, before a sample arrives, and called
        # without numba's per-call typing.
        self._trajectory_step = specialised(
            trajectory_step, self._estimator, 0.0,
            SensorSample(0.0, 0.0, 0.0, 0.0),
            config.control.period_s, self._gait_args, self._ramp, self._law)

    def _ramp_down(self, _request: Trigger.Request, response: Trigger.Response
                   ) -> Trigger.Response:
        """The ``~/ramp_down`` service: the gait's amplitude to zero over ``gait.ramp_s``.

        From the scale it has now (a stop during the start-up ramp goes down from
        there), on the samples' clock; then theta1d stays 0, the leg hanging.
        bringup calls it on a stop of a run on the rig, before its e-stop.
        """
        duration_s = self._config.gaits.ramp_s
        if duration_s <= 0.0:
            response.success = False
            response.message = "no ramp: gait.ramp_s is 0"
            return response
        now_s = 0.0 if self._last_ns is None else (self._last_ns - self._first_ns) * 1e-9
        self._ramp_plan = (now_s, duration_s, float(self._ramp[0]), 0.0)
        response.success = True
        response.message = f"ramping the gait down over {duration_s:g} s"
        self.get_logger().info(response.message)
        return response

    def _check_sensors(self) -> None:
        if self._watch.check(time.monotonic()):
            self.get_logger().warning(
                f"no fresh sensor sample on {self.resolve_topic_name(topics.SENSORS)} for > "
                f"{self._watch.timeout_s:g} s: sensor loss, not commanding until samples return")

    def _publish(self, answer: HipTorque) -> None:
        if self._downstream is not None:
            self._downstream.on_torque(answer)  # first: the valve command is the deadline
        self._publisher.publish(answer)

    def _report_start(self) -> None:
        line = self._start_watch.report(time.monotonic())
        if line is not None:
            self.get_logger().warning(f"{line} (on {self.resolve_topic_name(topics.SENSORS)})")
        elif self._start_watch.started:
            self._start_timer.cancel()

    def _answer_failed(self, msg: HipSensors) -> None:
        """What a sample whose callback raised gets (CallbackGuard): a NaN torque, so that
        the force controller answers it with the safe state; the estimator restarted."""
        self._estimator[:] = 0.0
        out = self._answer
        out.header = msg.header
        out.sequence = msg.sequence
        out.theta2_rad = msg.knee_angle_rad
        for name in ("hip_torque_nm", "theta1_desired_rad", "theta1_rad", "theta1_error_rad",
                     "dtheta1_radps", "s_radps", "switching_gain_nm"):
            setattr(out, name, math.nan)  # nothing is known of this sample
        self._last_answer = out
        self._publish(out)

    def _on_sensors(self, msg: HipSensors) -> None:
        if self._t0_ns is None:
            self._start_watch.received("sensor samples", msg.sequence)
        if self._downstream is not None:
            self._downstream.on_sensors(msg)  # first: its answer needs the sample
        bad = safety.unusable_sample(msg, self._limits)
        if bad is not None:
            self.get_logger().error(
                f"unusable sensor sample {msg.sequence} on "
                f"{self.resolve_topic_name(topics.SENSORS)}: {bad}: not used (the force "
                f"controller holds the valve safe), estimator restarted",
                throttle_duration_sec=1.0)
            self._estimator[:] = 0.0
            return
        now_ns = stamp_ns(msg.header.stamp)
        if self._t0_ns is None:
            self._t0_ns = self._first_ns = now_ns
            if self._config.gaits.ramp_s > 0.0:
                self._ramp_plan = (0.0, self._config.gaits.ramp_s, 0.0, 1.0)
            self._start_watch.started = True
            self.get_logger().info("first sensor sample received: tracking")
        gap_ns = self._period_ns if self._last_ns is None else now_ns - self._last_ns
        if gap_ns <= 0:
            # A sample sent again (lockstep resend) gets the same answer again,
            # without running the law twice; an older one is ignored.
            if self._last_answer is not None and msg.sequence == self._last_answer.sequence:
                self._publish(self._last_answer)
            return
        self._last_ns = now_ns
        if gap_ns > self._config.control.sensor_timeout_s * 1e9:
            self._estimator[:] = 0.0  # samples were lost for longer than a gap to bridge: start afresh
        if self._watch.fresh(time.monotonic()):
            self.get_logger().info("sensor samples back: tracking")
        dt_s = samples_elapsed(gap_ns, self._period_ns) * self._config.control.period_s
        if self._ramp_plan is not None:
            self._ramp[:] = amplitude_ramp((now_ns - self._first_ns) * 1e-9, *self._ramp_plan)
        (torque, s, theta1d, error, switching_gain, theta1, dtheta1,
         saturated) = self._trajectory_step(
            self._estimator, (now_ns - self._t0_ns) * 1e-9,
            SensorSample(msg.piston_position_m, msg.knee_angle_rad, msg.chamber_1_pressure_pa,
                         msg.chamber_2_pressure_pa), dt_s, self._gait_args, self._ramp, self._law)
        out = self._answer
        out.header = msg.header
        out.sequence = msg.sequence
        out.hip_torque_nm = torque
        out.theta1_desired_rad = theta1d
        out.theta1_rad = theta1
        out.theta1_error_rad = error
        out.dtheta1_radps = dtheta1
        out.theta2_rad = msg.knee_angle_rad
        out.s_radps = s
        out.boundary_layer_radps = self._config.trajectory.boundary_layer_radps
        out.switching_gain_nm = switching_gain
        out.torque_saturated = bool(saturated)
        if not math.isfinite(torque):
            # Published as NaN: the force controller answers this sample with the safe state.
            self.get_logger().error(
                f"non-finite hip torque from the trajectory law for sample {msg.sequence}: sent "
                f"as NaN (the valve goes safe), estimator restarted", throttle_duration_sec=1.0)
            out.hip_torque_nm = math.nan
            self._estimator[:] = 0.0
        self._last_answer = out
        self._publish(out)


def main(args: list[str] | None = None) -> int:
    return run_node(TrajectoryNode, "trajectory_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
