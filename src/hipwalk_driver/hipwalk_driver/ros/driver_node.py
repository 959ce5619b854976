"""driver_node: the Arduino driver, a managed (lifecycle) node.

Bridges the Arduino (serial, protocol in docs/PROTOCOL.md) to exactly the
topics the sim node uses, so the controllers run unchanged on the rig. One
node serves every leg, as one Arduino does (parameter ``legs``: ``['']``
for one un-namespaced leg, ``['left', 'right']`` for two; leg i uses the
Arduino's slot i and ``driver.calibration.leg<i>``). Per leg:

* publishes ``hip/sensors`` (hipwalk_msgs/HipSensors: stamp from the
  Arduino's clock, frame_id ``hip`` or ``<leg>_hip``, sequence = the
  frame's sequence) and ``joint_states`` (hip = theta1 from the piston
  position through the lever geometry, knee = theta2);
* subscribes ``hip/valve_command`` (ValveCommand: ``valve_current_a`` and
  ``enable``) and sends each command to the Arduino at once; a NaN or
  infinite current is never sent (the leg goes to its safe state, logged),
  an out-of-range one is clamped to ``driver.current_min_a .. current_max_a``
  (logged, counted, the valve's diagnostics WARN with the count; the rule
  is :func:`hipwalk_control.core.safety.limit_current`, the sim's too); a
  publisher of the valve command other than the leg's force controller is
  reported (WARN naming it, logged) and, with
  ``control.foreign_valve_commands: refuse``, every command of that leg is
  refused while it publishes (the leg sent to its safe state instead);

and publishes ``/diagnostics`` (diagnostic_msgs/DiagnosticArray: the serial
link and each valve, OK/WARN/ERROR, with the counters).

E-stop: the services ``~/estop`` and ``~/reset`` (std_srvs/Trigger) latch
every valve in its safe state (enable bits cleared at once; commands are
not forwarded, the Arduino's watchdog holds the valves safe should the
port be lost) and release it; the valves' diagnostics say ERROR while it is
latched.

Lifecycle (``autostart:=true``, the default, configures and activates at
start; with ``autostart:=false`` a lifecycle manager drives it through the
standard ``~/change_state`` service):

* configure: open the port (retrying with backoff in the background) and
  stream; diagnostics start; nothing is published on the sensor topics and
  no command is forwarded;
* activate: sensor topics published, valve commands forwarded;
* deactivate: every valve to its safe state at once (enable bits cleared);
  sensors no longer published;
* cleanup / shutdown: safe state, port closed.

Inside the configured states the link has its own explicit states
(:class:`hipwalk_driver.core.link_status.LinkState`: disconnected -> identifying ->
waiting -> streaming, stalled; refused when the firmware's identity is not
this host's protocol version, leg count or ``driver.firmware_build_id``),
reported in the diagnostics. Unplugging the port is
logged, reported as ERROR and retried with backoff; streaming resumes when
the port is back, without a restart. Stamps: see :mod:`hipwalk_driver.core.link_clock`.
"""
from __future__ import annotations

import copy
import dataclasses

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from hipwalk_control.core import params as P
from hipwalk_control.core import safety
from hipwalk_control.ros import topics
from hipwalk_control.core.geometry import theta1_from_piston
from hipwalk_control.ros.spin import run_node
from hipwalk_control.ros.stamps import to_stamp
from hipwalk_control.ros.writer_watch import WriterWatch
from hipwalk_control.core.params import Config, ConfigError, kernel_params
from hipwalk_control.ros.ros_params import ConfigParameters, descriptor
from hipwalk_control.ros.config_location import config_dir, config_file
from hipwalk_control.ros.node_parameters import declare_node_parameters
from hipwalk_driver.core import calibration as cal
from hipwalk_driver.core.link import SerialLink
from hipwalk_driver.core.link_diagnosis import diagnose
from hipwalk_driver.core.link_status import LinkState
from hipwalk_msgs.msg import HipSensors, ValveCommand

SECTIONS = ("actuator", "control")
NODE_NAME = "arduino_driver"
#: This node's own parameters (parameters.schema.yaml, section ``nodes.driver_node``).
OWN_PARAMETERS = ("legs", "autostart", "duration_s", "joint_state_divider")
#: Aggregated diagnostics topic of ROS (absolute name, as diagnostic_updater uses).
#: How often the diagnostics timer looks for a link state change to report at once (s).
DIAGNOSTICS_POLL_S = 0.05
#: How often the driver checks whether joint_states has a subscriber (s).
JOINT_CHECK_S = 0.1


class DriverParameters:
    """The ``driver.*`` parameters of driver.yaml, declared and kept valid (cf. ros_params).

    Defaults from the installed driver.yaml, descriptors (description, unit,
    constraints, range) from parameters.schema.yaml, as
    :func:`hipwalk_control.ros.ros_params.descriptor` makes them.
    """

    def __init__(self, node: LifecycleNode, check, apply) -> None:
        self._node = node
        self._check = check
        self._apply = apply
        self._schema = cal.driver_schema(config_dir())
        self._section = cal.load_driver_sections(config_file(cal.DRIVER_FILE))
        self._names = list(cal.flatten(self._section))
        for dotted, default in cal.flatten(self._section).items():
            section, _, name = cal.calibration_section(dotted).rpartition(".")
            node.declare_parameter(dotted, default,
                                   descriptor(self._schema[section][name], ranged=True))
        for dotted in self._names:
            P.apply_override(self._section, dotted.split(".", 1)[1],
                             node.get_parameter(dotted).value)
        self.config = cal.driver_config_from_section(self._section, self._schema)  # ConfigError
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._applied)

    def _candidate(self, changes) -> tuple[dict, cal.DriverConfig]:
        section = copy.deepcopy(self._section)
        for change in changes:
            if change.name.startswith(cal.SECTION + "."):
                P.apply_override(section, change.name.split(".", 1)[1], change.value)
        return section, cal.driver_config_from_section(section, self._schema)

    def _validate(self, changes) -> SetParametersResult:
        if not any(c.name.startswith(cal.SECTION + ".") for c in changes):
            return SetParametersResult(successful=True)
        try:
            self._check(self._candidate(changes)[1], None)
        except (ConfigError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _applied(self, changes) -> None:
        if not any(c.name.startswith(cal.SECTION + ".") for c in changes):
            return
        self._section, self.config = self._candidate(changes)
        self._node.get_logger().info(
            "parameters changed: " + ", ".join(f"{c.name}={c.value}" for c in changes))
        self._apply(self.config)


class LegPort:
    """The topics of one leg."""

    def __init__(self, leg: str) -> None:
        self.leg = leg
        self.frame_id = f"{leg}_hip" if leg else "hip"
        self.joint_names = [f"{leg}_hip" if leg else "hip", f"{leg}_knee" if leg else "knee"]
        self.sensors = None
        self.joints = None
        self.commands = None
        self.writers: WriterWatch | None = None  # the unexpected publishers of its commands
        self.reported_foreign: list[str] = []  # as last logged
        self.clamped = 0  # commands clamped
        self.reported_clamped = 0  # clamped at the last diagnostics


class DriverNode(LifecycleNode):
    """The Arduino of one or two legs on the ROS graph."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        # The Jazzy rclpy pinned here (ros-jazzy-rclpy 7.1.6) lets a transition that
        # is not available in the current state raise out of the executor and end the
        # process (fixed in later rclpy releases): `ros2 lifecycle set
        # /arduino_driver configure` while active would kill the driver. Refused here
        # instead, as rclcpp does.
        self._service_change_state.callback = self._refusing_unavailable_transitions(
            self._service_change_state.callback)
        self.exit_code = 0
        self.done = False
        own = declare_node_parameters(self, "driver_node", OWN_PARAMETERS, read_only=True)
        legs = own["legs"]
        self._autostart = own["autostart"]
        self._duration_s = own["duration_s"]
        self._joint_divider = own["joint_state_divider"]
        if len(set(legs)) != len(legs) or not legs or ("" in legs and len(legs) > 1):
            raise ConfigError(f"legs must be [''] or distinct names, got {legs!r}")
        self._legs = legs
        self._params = ConfigParameters(self, SECTIONS, apply=self._on_config)
        self._driver = DriverParameters(self, self._check, self._on_driver_config)
        self._check(self._driver.config, self._params.config)
        self._configure_numbers(self._params.config)
        theta1_from_piston(0.05, self._act)  # compile (or load from numba's cache) now
        self._link: SerialLink | None = None
        self._ports = [LegPort(leg) for leg in legs]
        self._active = False
        self._first_t_us: int | None = None
        self._joints_wanted = True
        self._joint_check_ns = 0
        self._diagnostics = None
        self._timer = None
        self._last_report = None
        self._last_report_at = 0.0
        self._last_state = None
        self._estopped = False
        self.create_service(Trigger, "~/estop", self._on_estop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.get_logger().info(
            f"{len(legs)} leg(s) on {self._driver.config.port} at {self._driver.config.baud} "
            f"baud, watchdog {self._driver.config.watchdog_ms} ms"
            f"{'' if self._autostart else '; waiting for a lifecycle manager to configure'}")
        if self._autostart:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise ConfigError("configure transition failed (see the log)")
            self.trigger_activate()

    def _refusing_unavailable_transitions(self, change_state):
        """``change_state`` (the service callback) answering ``success=False`` to a
        transition id the current state does not offer."""
        def guarded(request, response):
            transition = request.transition
            available = {t[0] for t in self._state_machine.available_transitions}
            if not transition.label and transition.id not in available:
                self.get_logger().error(
                    f"lifecycle transition {transition.id} is not available in state "
                    f"{self._state_machine.current_state[1]}: refused")
                response.success = False
                return response
            return change_state(request, response)  # a label: rclpy checks it itself
        return guarded

    # --- configuration ----------------------------------------------------------------
    def _check(self, driver: cal.DriverConfig, config: Config | None) -> None:
        """ConfigError unless ``driver`` (with ``config``) can run ``self._legs``."""
        config = config or self._params.config
        cal.check_link_setup(driver, len(self._legs), config.control.rate_hz,
                             config.actuator.valve_current_center_a)

    def _configure_numbers(self, config: Config) -> None:
        self._act = kernel_params(config.actuator)
        self._period_us = round(1e6 / config.control.rate_hz)
        self._safe_currents = [config.actuator.valve_current_center_a] * len(self._legs)

    def _on_config(self, config: Config) -> None:
        self._check(self._driver.config, config)
        self._configure_numbers(config)
        if self._link is not None:
            self._link.period_us = self._period_us
            self._link.reconfigure(self._driver.config, self._safe_currents)

    def _on_driver_config(self, driver: cal.DriverConfig) -> None:
        if self._link is not None:
            self._link.reconfigure(driver, self._safe_currents)

    # --- lifecycle --------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            for index, port in enumerate(self._ports):
                port.sensors = self.create_publisher(
                    HipSensors, topics.leg_topic(port.leg, topics.SENSORS),
                    topics.SENSOR_PUBLISHER_QOS)
                port.joints = self.create_publisher(
                    JointState, topics.leg_topic(port.leg, topics.JOINT_STATES),
                    topics.SENSOR_PUBLISHER_QOS)
                port.commands = self.create_subscription(
                    ValveCommand, topics.leg_topic(port.leg, topics.VALVE_COMMAND),
                    lambda msg, i=index: self._on_command(i, msg), topics.COMMAND_QOS)
                port.writers = WriterWatch(self, port.commands,
                                           topics.valve_command_writer(port.leg))
            self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                      topics.STATE_QOS)
            self._link = SerialLink(self._driver.config, len(self._legs), self._period_us,
                                    self._safe_currents, self._on_sample,
                                    now_ns=lambda: self.get_clock().now().nanoseconds,
                                    log=self._log)
            self._link.start()
            self._timer = self.create_timer(DIAGNOSTICS_POLL_S, self._publish_diagnostics)
        except Exception as exc:  # rclpy swallows exceptions of transition callbacks
            self.get_logger().error(f"configure failed: {exc}")
            self._teardown()
            return TransitionCallbackReturn.FAILURE
        self.get_logger().info("configured: port opening and streaming (not publishing yet)")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = True
        self._first_t_us = None
        names = ", ".join(self.resolve_topic_name(topics.leg_topic(p.leg, topics.SENSORS))
                          for p in self._ports)
        self.get_logger().info(f"active: publishing {names}, forwarding valve commands")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        sent = self._link.disable() if self._link is not None else False
        self.get_logger().info("inactive: valves sent to their safe state"
                               + ("" if sent else " (no port open: the Arduino's watchdog does it)"))
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._teardown()
        self.get_logger().info("cleaned up: port closed")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def _teardown(self) -> None:
        self._active = False
        if self._link is not None:
            self._link.stop()  # safe state first, then close (no ROS needed for that)
            self._link = None
        try:
            self._destroy_entities()
        except Exception as exc:  # the context may already be shut down (Ctrl-C)
            self.get_logger().debug(f"destroying entities: {exc}")

    def _destroy_entities(self) -> None:
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        for port in self._ports:
            for attr, destroy in (("sensors", self.destroy_publisher),
                                  ("joints", self.destroy_publisher),
                                  ("commands", self.destroy_subscription)):
                entity = getattr(port, attr)
                if entity is not None:
                    destroy(entity)
                    setattr(port, attr, None)
            port.writers = None
        if self._diagnostics is not None:
            self.destroy_publisher(self._diagnostics)
            self._diagnostics = None

    def destroy_node(self) -> None:
        # Ctrl-C or shutdown: the valves go safe before the port closes.
        if self._link is not None:
            self._teardown()
            self.get_logger().info("stopped: valves sent to their safe state, port closed")
        super().destroy_node()

    # --- data -------------------------------------------------------------------------
    def _log(self, level: str, message: str) -> None:
        # One call site per severity: rclpy refuses a call site whose severity changes.
        logger = self.get_logger()
        if level == "error":
            logger.error(message)
        elif level == "warn":
            logger.warning(message)
        else:
            logger.info(message)

    def _on_sample(self, sample) -> None:
        """A sensor frame (reader thread): publish every leg's sensors and joints."""
        if not self._active or self.done:
            return
        try:
            self._publish_sample(sample)
        except Exception:
            if self.context.ok():
                raise
            # Ctrl-C shut the context down under this thread; the teardown follows.

    def _publish_sample(self, sample) -> None:
        stamp = to_stamp(sample.stamp_ns)
        if sample.rx_ns >= self._joint_check_ns:
            # Building joint states costs as much as publishing the samples: skip them while
            # nobody listens (re-checked every JOINT_CHECK_S, so a new subscriber gets them).
            self._joints_wanted = any(p.joints.get_subscription_count() > 0 for p in self._ports)
            self._joint_check_ns = sample.rx_ns + int(JOINT_CHECK_S * 1e9)
        joints_now = self._joints_wanted and sample.sequence % self._joint_divider == 0
        for port, (p1_pa, p2_pa, piston_m, knee_rad) in zip(self._ports, sample.legs):
            msg = HipSensors()
            msg.header.stamp = stamp
            msg.header.frame_id = port.frame_id
            msg.sequence = sample.sequence
            msg.chamber_1_pressure_pa = p1_pa
            msg.chamber_2_pressure_pa = p2_pa
            msg.piston_position_m = piston_m
            msg.knee_angle_rad = knee_rad
            port.sensors.publish(msg)
            if joints_now:
                joints = JointState()
                joints.header = msg.header
                joints.name = port.joint_names
                joints.position = [theta1_from_piston(piston_m, self._act), knee_rad]
                port.joints.publish(joints)
        if self._duration_s > 0.0:
            # On the Arduino's own clock (t_us, modulo its 2^32 wrap), not the ROS stamps:
            # their mapping from t_us adapts to the reception times, and a burst of frames
            # (the first ones, held while the identity is checked) compresses it.
            if self._first_t_us is None:
                self._first_t_us = sample.frame.t_us
            elif ((sample.frame.t_us - self._first_t_us) & 0xFFFFFFFF
                  >= self._duration_s * 1e6):
                self.get_logger().info(f"duration {self._duration_s:g} s reached")
                self.done = True

    def _on_estop(self, request, response):
        self._estopped = True
        sent = self._link.disable() if self._link is not None else False
        self._last_state = None  # report at once
        self.get_logger().warning("e-stop: every valve held in its safe state until reset"
                                  + ("" if sent else " (no port open: the Arduino's watchdog "
                                                     "holds them safe)"))
        response.success = True
        response.message = "e-stop latched: valves safe until reset"
        return response

    def _on_reset(self, request, response):
        latched, self._estopped = self._estopped, False
        self._last_state = None
        if latched:
            self.get_logger().info("e-stop reset: valve commands are forwarded again")
        response.success = latched
        response.message = "reset: valve commands forwarded again" if latched else "not latched"
        return response

    def _on_command(self, leg: int, msg: ValveCommand) -> None:
        if not self._active or self._link is None or self._estopped:
            return
        port = self._ports[leg]
        name = port.leg or "hip"
        foreign = port.writers.unexpected() if port.writers is not None else []
        if foreign and self._params.config.control.foreign_valve_commands == "refuse":
            # Not forwarded: the leg to its safe state (rclpy does not say which publisher
            # sent this one, so none of them is trusted while they all publish).
            self._link.command(leg, self._safe_currents[leg], False, msg.sequence)
            self.get_logger().warning(
                f"{name}: valve command (sample {msg.sequence}) refused: {', '.join(foreign)} "
                f"publish(es) this leg's valve command too (control.foreign_valve_commands: "
                f"refuse); the valve is held safe", throttle_duration_sec=1.0)
            return
        problem = self._link.command(leg, msg.valve_current_a, bool(msg.enable), msg.sequence)
        if problem == safety.CLAMPED:
            port.clamped += 1
        if problem == "non-finite":
            self.get_logger().error(
                f"{name}: valve current {msg.valve_current_a!r} A is not finite: not sent, the "
                f"valve goes to its safe state", throttle_duration_sec=1.0)
        elif problem == "clamped":
            config = self._driver.config
            self.get_logger().warning(
                f"{name}: valve current {msg.valve_current_a:.6g} A outside "
                f"{config.current_min_a:g} .. {config.current_max_a:g} A: clamped",
                throttle_duration_sec=1.0)

    # --- diagnostics --------------------------------------------------------------------
    def _check_writers(self) -> bool:
        """Ask the graph for each leg's unexpected publishers; True if that changed (logged)."""
        changed = False
        for port in self._ports:
            if port.writers is None:
                continue
            foreign = port.writers.refresh()  # also when they send nothing (yet)
            if foreign != port.reported_foreign:
                changed = True
                if foreign:
                    self.get_logger().warning(
                        f"{port.leg or 'hip'}: unexpected publisher(s) of "
                        f"{port.commands.topic_name}: {', '.join(foreign)} (expected only "
                        f"{topics.valve_command_writer(port.leg)}; control.foreign_valve_"
                        f"commands: {self._params.config.control.foreign_valve_commands})")
            port.reported_foreign = foreign
        return changed

    def _with_command_warnings(self, reports: list) -> list:
        """The valve reports with the commands clamped since the last report and the
        unexpected publishers added (WARN if any: :func:`hipwalk_control.core.safety.command_warnings`)."""
        config = self._driver.config
        refusing = self._params.config.control.foreign_valve_commands == "refuse"
        by_name = {f"{NODE_NAME}: {port.leg or 'hip'} valve": port for port in self._ports}
        out = []
        for report in reports:
            port = by_name.get(report.name)
            if port is not None:
                clamped, port.reported_clamped = (port.clamped - port.reported_clamped,
                                                  port.clamped)
                warnings = safety.command_warnings(clamped, config.current_min_a,
                                                   config.current_max_a, port.reported_foreign,
                                                   refusing)
                report = dataclasses.replace(
                    report, level=max(report.level, 1) if warnings else report.level,
                    message="; ".join([report.message, *warnings]),
                    values=(*report.values, ("commands_clamped", str(port.clamped)),
                            ("clamped_since_last_report", str(clamped)),
                            ("unexpected_publishers", ", ".join(port.reported_foreign) or "none")))
            out.append(report)
        return out

    def _publish_diagnostics(self) -> None:
        if self._link is None or self._diagnostics is None:
            return
        snapshot = self._link.snapshot()
        due = snapshot.monotonic_s - self._last_report_at >= self._driver.config.diagnostics_period_s
        if not self._check_writers() and not due and snapshot.state == self._last_state:
            return
        self._last_state = snapshot.state
        reports = diagnose(snapshot, self._last_report, self._driver.config, self._legs,
                           self._active, NODE_NAME, estopped=self._estopped)
        reports = self._with_command_warnings(reports)
        self._last_report, self._last_report_at = snapshot, snapshot.monotonic_s
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        for report in reports:
            array.status.append(DiagnosticStatus(
                level=bytes([report.level]), name=report.name, message=report.message,
                hardware_id=snapshot.port,
                values=[KeyValue(key=k, value=v) for k, v in report.values]))
        self._diagnostics.publish(array)

    @property
    def link_state(self) -> LinkState | None:
        return None if self._link is None else self._link.state


def main(args: list[str] | None = None) -> int:
    return run_node(DriverNode, "driver_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
