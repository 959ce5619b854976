"""sim_node: the plant simulator standing in for the Arduino driver.

Publishes, per leg, exactly what the driver publishes (``hip/sensors``,
``joint_states``, same types, frame ids and rate) and subscribes the valve
command, plus ``/clock``. One node serves every leg, as one Arduino does.

Timing modes (parameter ``timing_mode``):

* ``lockstep``: the plant advances one control period only when the valve
  command answering the last sample has arrived from every leg. Results are
  deterministic and independent of machine load. If no command arrives
  within ``lockstep_timeout_s`` the same sample is sent again (with a
  warning), so a lost message never changes the result. The first command
  for a sample is its answer; the commands are read keep last 1000 so that a
  later one for the same sample (the safe state a controller sends when a
  stall of this process looks like sensor loss on its wall clock) cannot
  replace it.
* ``realtime``: the plant runs on the wall clock at the control rate and
  uses the newest command of each leg, as the hardware does.

Fail-safe, as the Arduino (:class:`hipwalk_control.core.safety.ValveGate` per leg):
a NaN or infinite valve current is refused (that leg's valve goes to its
safe state, spool centred, logged); a current outside
``driver.current_min_a .. current_max_a`` (driver.yaml, the driver's
limits) is clamped, logged and counted, and the valve's diagnostics WARN
with the count; a publisher of a leg's valve command other than its force
controller is reported (WARN naming it, logged) and, with
``control.foreign_valve_commands: refuse``, every command of that leg is
refused while it publishes (:class:`hipwalk_control.ros.writer_watch.WriterWatch`;
rclpy does not say which publisher sent a message); without a valid command for more than
``driver.watchdog_ms`` (driver.yaml: the same number the driver gives the
Arduino) on the sim clock the valve goes safe, and the next command brings
it back (realtime; in lockstep the plant waits for the commands instead).
The services ``~/estop`` and ``~/reset`` (std_srvs/Trigger) latch every
valve safe and release it. ``/diagnostics`` (diagnostic_msgs/DiagnosticArray)
reports each valve (``sim: <leg> valve``) every ``driver.diagnostics_period_s``
and at once on a change; ``events_file`` writes every transition as a JSON
line (sample, sim time, time since the last valid command, monotonic stamp).
A plant that fails (a state it cannot integrate, or one outside its physical
range: :class:`hipwalk_sim.core.simulated_leg.PlantFailure`) ends the node with an
error line and exit code 3; bringup then stops the rest.

The plant itself is :class:`hipwalk_sim.core.simulated_leg.SimulatedLeg`.
"""
from __future__ import annotations

import json
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from hipwalk_control.ros import topics
from hipwalk_control.core.geometry import theta1_from_piston
from hipwalk_control.ros.spin import run_node
from hipwalk_control.ros.stamps import to_stamp
from hipwalk_control.ros.writer_watch import WriterWatch
from hipwalk_control.core import safety
from hipwalk_control.core.config import driver_section, read_schema
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.core.params import Config, ConfigError, kernel_params
from hipwalk_control.ros.node_parameters import declare_node_parameters
from hipwalk_control.ros.ros_params import ConfigParameters, descriptor
from hipwalk_msgs.msg import HipSensors, ValveCommand
from hipwalk_sim.core.simulated_leg import SimulatedLeg, warm_up
from hipwalk_sim.core.timing import LoopTiming, next_wake

SECTIONS = ("robot", "actuator", "sim", "sensors", "control")
NODE_NAME = "sim"
#: This node's own parameters (parameters.schema.yaml, section ``nodes.sim_node``).
OWN_PARAMETERS = ("legs", "timing_mode", "lockstep_timeout_s", "duration_s",
                  "min_sensor_subscribers", "joint_state_divider", "stats_file", "events_file",
                  "missed_file")
#: The driver's parameters the simulated Arduino keeps to (driver.yaml, schema section ``driver``).
DRIVER_PARAMETERS = ("watchdog_ms", "diagnostics_period_s", "current_min_a", "current_max_a")
#: How often the diagnostics timer looks for a valve change to report at once (s).
DIAGNOSTICS_POLL_S = 0.05
#: Exit code of a plant failure.
PLANT_FAILURE_EXIT = 3
#: How long stopping waits for the realtime loop's last period, s (one period is 1 ms).
LOOP_JOIN_TIMEOUT_S = 1.0
#: missed_file: publish times kept by sequence, to find the sample after a late one
#: (an answer later than this many periods has no next publish time in the record).
MISSED_RING = 256
#: missed_file: at most this many missed deadlines per leg are recorded.
MISSED_LOG_MAX = 200_000


class LegPort:
    """The topics of one simulated leg and its newest command."""

    def __init__(self, node: Node, leg: str, plant: SimulatedLeg, on_command,
                 gate: safety.ValveGate, command_qos: QoSProfile) -> None:
        self.leg = leg
        self.plant = plant
        self.gate = gate
        self.frame_id = f"{leg}_hip" if leg else "hip"
        self.joint_names = [f"{leg}_hip" if leg else "hip", f"{leg}_knee" if leg else "knee"]
        self.sensors = node.create_publisher(HipSensors, topics.leg_topic(leg, topics.SENSORS),
                                             topics.SENSOR_PUBLISHER_QOS)
        self.joints = node.create_publisher(JointState, topics.leg_topic(leg, topics.JOINT_STATES),
                                            topics.SENSOR_PUBLISHER_QOS)
        self.commands = node.create_subscription(
            ValveCommand, topics.leg_topic(leg, topics.VALVE_COMMAND),
            lambda msg: on_command(self, msg), command_qos)
        self.writers = WriterWatch(node, self.commands, topics.valve_command_writer(leg))
        self.reported_foreign: list[str] = []  # the unexpected publishers last logged
        self.reported_clamped = 0  # gate.counts["clamped"] at the last diagnostics
        self.latest: ValveCommand | None = None
        self.last_sample: HipSensors | None = None
        # One object each, filled per sample (building a message costs more than
        # publishing it); last_sample is then this one, holding the newest sample.
        self.sample_msg = HipSensors()
        self.sample_msg.header.frame_id = self.frame_id
        self.joint_msg = JointState(name=self.joint_names)
        self.timing = LoopTiming()
        # With missed_file only: (sequence, publish time) of the newest samples by
        # sequence % MISSED_RING, and the missed deadlines (sequence, published_s,
        # next_published_s, answered_s; monotonic s).
        self.sent_ring: list[tuple[int, float]] | None = None
        self.missed_log: list[tuple[int, float, float | None, float]] | None = None


class SimNode(Node):
    """Plant simulator for one or two legs."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.exit_code = 0
        self.done = False
        schema = read_schema(config_dir())
        own = declare_node_parameters(self, "sim_node", OWN_PARAMETERS, read_only=False,
                                      schema=schema)
        legs = own["legs"]
        self._mode = own["timing_mode"]
        self._timeout_s = own["lockstep_timeout_s"]
        self._duration_s = own["duration_s"]
        self._min_subscribers = own["min_sensor_subscribers"]
        self._stats_file = own["stats_file"]
        self._joint_divider = own["joint_state_divider"]
        self._events_file = own["events_file"]
        self._missed_file = own["missed_file"]
        driver = self._declare_driver(schema)
        self._watchdog_ms = driver["watchdog_ms"]
        self._diagnostics_period_s = driver["diagnostics_period_s"]
        self._current_range_a = (driver["current_min_a"], driver["current_max_a"])
        if not self._current_range_a[0] < self._current_range_a[1]:
            raise ConfigError("driver.current_max_a must exceed driver.current_min_a")
        if len(set(legs)) != len(legs) or not legs or ("" in legs and len(legs) > 1):
            raise ConfigError(f"legs must be [''] or distinct names, got {list(legs)!r}")
        self._params = ConfigParameters(self, SECTIONS)
        config: Config = self._params.config
        self._period_ns = round(1e9 / config.control.rate_hz)
        self._act = kernel_params(config.actuator)
        # Leg i gets seed sim.seed + i: independent noise, the first leg as offline.
        command_qos = (topics.LOCKSTEP_COMMAND_QOS if self._mode == "lockstep"
                       else topics.COMMAND_QOS)
        self._legs = [LegPort(self, leg, SimulatedLeg(config, config.sim.seed + i), self._on_command,
                              safety.ValveGate(leg or "hip", self._watchdog_ms * 1e-3,
                                               config.control.period_s, *self._current_range_a),
                              command_qos)
                      for i, leg in enumerate(legs)]
        if self._missed_file:
            for port in self._legs:
                port.sent_ring = [(-1, 0.0)] * MISSED_RING
                port.missed_log = []
        self._loop_tid = 0  # the realtime loop's thread id (for a kernel trace)
        self._answer_tid = 0  # the thread that receives the commands
        warm_up(config)  # compiled before the clock starts, not in the first period
        self._events = open(self._events_file, "a", encoding="utf-8") if self._events_file else None
        self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                  topics.STATE_QOS)
        self._reported_reasons: tuple = ()  # (reason, unexpected publishers) per leg
        self._reported_at = 0.0
        self.create_service(Trigger, "~/estop", self._on_estop)
        self.create_service(Trigger, "~/reset", self._on_reset)
        self.create_timer(DIAGNOSTICS_POLL_S, self._publish_diagnostics)
        self._clock_pub = self.create_publisher(Clock, topics.CLOCK, topics.CLOCK_QOS)
        self._clock_msg = Clock()
        self._k = 0
        self._lock = threading.Lock()
        self._started = False
        self._loop_thread: threading.Thread | None = None
        self._started_at = 0.0
        self._sent_at = 0.0
        self.create_timer(0.1, self._supervise)
        names = ", ".join(self.resolve_topic_name(topics.leg_topic(p.leg, topics.VALVE_COMMAND))
                          for p in self._legs)
        self.get_logger().info(f"{self._mode} mode, {len(self._legs)} leg(s); waiting for a "
                               f"valve command publisher on {names} (start force_node and "
                               f"trajectory_node)")

    # --- common ---------------------------------------------------------------
    def _declare_driver(self, schema) -> dict[str, float]:
        """The ``driver.*`` parameters of :data:`DRIVER_PARAMETERS`: driver.yaml's values,
        the schema's descriptors and checks (dynamic typing: 50 is as good as 50.0)."""
        shipped = driver_section(config_dir())
        values = {}
        for key in DRIVER_PARAMETERS:
            spec = schema["driver"][key]
            value = self.declare_parameter(f"driver.{key}", shipped[key],
                                           descriptor(spec, ranged=False)).value
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ConfigError(f"driver.{key} must be a number, got {value!r}")
            spec.check("driver", value)
            values[key] = float(value)
        return values

    def _stamp_ns(self) -> int:
        if self._mode == "lockstep":
            return self._k * self._period_ns
        return self.get_clock().now().nanoseconds

    def _publish_samples(self, resend: bool = False) -> None:
        # The samples first, every leg's: the controllers' deadline runs from
        # them; joint_states and /clock (nobody waits for them) after.
        stamp_ns = self._stamp_ns()
        if resend:
            for port in self._legs:
                if port.last_sample is not None:
                    port.sensors.publish(port.last_sample)
            self._sent_at = time.monotonic()
            return
        for port in self._legs:
            piston_m, theta2_rad, p1_pa, p2_pa = port.plant.sample()
            msg = port.sample_msg
            msg.header.stamp = to_stamp(stamp_ns)
            msg.sequence = self._k
            msg.chamber_1_pressure_pa = p1_pa
            msg.chamber_2_pressure_pa = p2_pa
            msg.piston_position_m = piston_m
            msg.knee_angle_rad = theta2_rad
            port.last_sample = msg
            port.sensors.publish(msg)
            now_s = time.monotonic()
            port.timing.published(self._k, now_s)
            if port.sent_ring is not None:
                port.sent_ring[self._k % MISSED_RING] = (self._k, now_s)
        if self._k % self._joint_divider == 0:
            for port in self._legs:
                sample = port.last_sample
                joints = port.joint_msg
                joints.header = sample.header
                joints.position = [theta1_from_piston(sample.piston_position_m, self._act),
                                   sample.knee_angle_rad]
                port.joints.publish(joints)
        self._clock_msg.clock = to_stamp(self._k * self._period_ns)
        self._clock_pub.publish(self._clock_msg)
        self._sent_at = time.monotonic()

    def _advance(self) -> None:
        for port in self._legs:
            with self._lock:
                current = port.gate.output(self._k)
                self._flush_events(port)
            try:
                port.plant.advance(current)
            except (ValueError, ArithmeticError) as exc:
                self._fail(f"plant failure on leg {port.leg or 'hip'} at sim time "
                           f"{self._k * self._period_ns * 1e-9:.3f} s: {exc}")
                return
        self._k += 1
        if self._duration_s > 0.0 and self._k * self._period_ns >= self._duration_s * 1e9:
            self.get_logger().info(f"duration {self._duration_s} s reached after {self._k} samples")
            self._report_timing()
            self.done = True
            return
        self._publish_samples()

    def _ready(self) -> bool:
        return all(p.commands.get_publisher_count() > 0
                   and p.sensors.get_subscription_count() >= self._min_subscribers
                   for p in self._legs)

    def _report_timing(self) -> None:
        stats = {p.leg or "leg": p.timing.summary(self._period_ns * 1e-9) for p in self._legs}
        for leg, values in stats.items():
            self.get_logger().info(
                f"{leg}: sample -> command latency p50 {values['latency_ms_p50']:.3f} ms, p99 "
                f"{values['latency_ms_p99']:.3f} ms, max {values['latency_ms_max']:.3f} ms; "
                f"missed deadlines {values['missed_pct']:.2f} %")
        if self._stats_file:
            import json

            wall_s = time.monotonic() - self._started_at
            simulated_s = self._k * self._period_ns * 1e-9
            with open(self._stats_file, "w", encoding="utf-8") as stream:
                json.dump({"timing_mode": self._mode, "legs": stats, "wall_s": wall_s,
                           "simulated_s": simulated_s,
                           "sim_s_per_wall_s": simulated_s / wall_s if wall_s > 0 else None},
                          stream, indent=2)
        if self._missed_file:
            import json

            with open(self._missed_file, "w", encoding="utf-8") as stream:
                json.dump({"loop_tid": self._loop_tid, "answer_tid": self._answer_tid,
                           "period_s": self._period_ns * 1e-9,
                           "legs": {p.leg or "leg": p.missed_log for p in self._legs}}, stream)

    def _fail(self, message: str) -> None:
        """End the node: an error line, exit code PLANT_FAILURE_EXIT."""
        self.get_logger().error(f"{message}; stopping the simulation")
        self.exit_code = PLANT_FAILURE_EXIT
        self.done = True

    # --- fail-safe --------------------------------------------------------------
    def _gate_command(self, port: LegPort, msg: ValveCommand) -> None:
        foreign = port.writers.unexpected()
        refuse = bool(foreign) and self._params.config.control.foreign_valve_commands == "refuse"
        with self._lock:
            if refuse:
                port.gate.refuse()
                valid = False
            else:
                valid = port.gate.command(self._k, msg.valve_current_a, bool(msg.enable))
        if refuse:
            self.get_logger().warning(
                f"{port.leg or 'hip'}: valve command (sample {msg.sequence}) refused: "
                f"{', '.join(foreign)} publish(es) this leg's valve command too "
                f"(control.foreign_valve_commands: refuse); the valve is held safe",
                throttle_duration_sec=1.0)
        elif not valid:
            self.get_logger().error(
                f"{port.leg or 'hip'}: valve current {msg.valve_current_a!r} A (sample "
                f"{msg.sequence}) is not finite: refused, the valve goes to its safe state",
                throttle_duration_sec=1.0)
        elif port.gate.clamped:
            low, high = self._current_range_a
            self.get_logger().warning(
                f"{port.leg or 'hip'}: valve current {msg.valve_current_a:.6g} A (sample "
                f"{msg.sequence}) outside {low:g} .. {high:g} A: clamped "
                f"({port.gate.counts['clamped']} so far)", throttle_duration_sec=1.0)

    def _flush_events(self, port: LegPort) -> None:
        while port.gate.events:
            event = port.gate.events.pop(0)
            if event["reason"] == safety.WATCHDOG:
                self.get_logger().warning(
                    f"{event['leg']}: no valid valve command for {event['elapsed_ms']:.0f} ms "
                    f"(> {self._watchdog_ms:g} ms): valve safe (watchdog)")
            elif event["event"] == "active" and port.gate.counts["watchdog_trips"]:
                self.get_logger().info(f"{event['leg']}: valve commands back: valve commanded")
            if self._events is not None:
                self._events.write(json.dumps(event) + "\n")
                self._events.flush()

    def _on_estop(self, request, response):
        with self._lock:
            for port in self._legs:
                port.gate.estop(self._k)
                self._flush_events(port)
        self.get_logger().warning("e-stop: every valve held in its safe state until reset")
        response.success, response.message = True, "e-stop latched: valves safe until reset"
        return response

    def _on_reset(self, request, response):
        with self._lock:
            latched = any(p.gate.estopped for p in self._legs)
            for port in self._legs:
                port.gate.reset(self._k)
                self._flush_events(port)
        if latched:
            self.get_logger().info("e-stop reset: valves follow their commands again")
        response.success = latched
        response.message = "reset: valves follow the next commands" if latched else "not latched"
        return response

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        policy = self._params.config.control.foreign_valve_commands
        for port in self._legs:
            foreign = port.writers.refresh()  # also when they send nothing (yet)
            if foreign and foreign != port.reported_foreign:
                self.get_logger().warning(
                    f"{port.leg or 'hip'}: unexpected publisher(s) of "
                    f"{port.commands.topic_name}: {', '.join(foreign)} (expected only "
                    f"{topics.valve_command_writer(port.leg)}; control.foreign_valve_commands: "
                    f"{policy})")
            port.reported_foreign = foreign
        # At once on a change of state or of the unexpected publishers; clamped commands
        # are counted over the period (a WARN that lasts a period, not a flash).
        reasons = tuple((p.gate.reason, tuple(p.writers.foreign)) for p in self._legs)
        if reasons == self._reported_reasons and now - self._reported_at < self._diagnostics_period_s:
            return
        self._reported_reasons, self._reported_at = reasons, now
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        low, high = self._current_range_a
        for port in self._legs:
            gate = port.gate
            level = {safety.COMMANDED: 0, safety.IDLE: 0, safety.DISABLED: 0,
                     safety.WATCHDOG: 1, safety.NON_FINITE: 1, safety.FOREIGN: 1,
                     safety.ESTOP: 2}[gate.reason]
            clamped = gate.counts["clamped"] - port.reported_clamped
            port.reported_clamped = gate.counts["clamped"]
            warnings = safety.command_warnings(clamped, low, high, port.writers.foreign,
                                               policy == "refuse")
            if warnings:
                level = max(level, 1)
            age = gate.age_ms(self._k)
            values = [("state", gate.reason), ("enabled", str(gate.reason == safety.COMMANDED)),
                      ("command_current_a", "none" if gate.current_a is None
                       else f"{gate.current_a:.6f}"),
                      ("ms_since_last_command", "none" if age is None else f"{age:.1f}"),
                      ("estop", str(gate.estopped)), ("timing_mode", self._mode),
                      ("sample", str(self._k))]
            values += [(key, str(count)) for key, count in gate.counts.items()]
            values += [("clamped_since_last_report", str(clamped)),
                       ("current_range_a", f"{low:g} .. {high:g}"),
                       ("unexpected_publishers", ", ".join(port.writers.foreign) or "none"),
                       ("foreign_valve_commands", policy)]
            array.status.append(DiagnosticStatus(
                level=bytes([level]), name=f"{NODE_NAME}: {gate.leg} valve",
                message="; ".join([safety.valve_message(gate.reason, self._watchdog_ms),
                                   *warnings]),
                hardware_id="hipwalk_sim", values=[KeyValue(key=k, value=v) for k, v in values]))
        self._diagnostics.publish(array)

    # --- lockstep -------------------------------------------------------------
    def _on_command(self, port: LegPort, msg: ValveCommand) -> None:
        now_s = time.monotonic()
        if port.missed_log is None:
            port.timing.answered(msg.sequence, now_s)
        else:
            self._log_missed(port, msg.sequence, now_s)
        if self._mode == "realtime":
            port.latest = msg
            self._gate_command(port, msg)
            return
        if self.done or msg.sequence != self._k:
            return  # an answer to an older sample
        if port.latest is not None and port.latest.sequence == self._k:
            # The first command for a sample is its answer. A second one (the same
            # answer to a resent sample, or the safe state the force node sends when a
            # stall of this process looks like sensor loss to it) changes nothing.
            return
        port.latest = msg
        self._gate_command(port, msg)
        if all(p.latest is not None and p.latest.sequence == self._k for p in self._legs):
            self._advance()

    def _log_missed(self, port: LegPort, sequence: int, now_s: float) -> None:
        """``timing.answered``, and the deadline in ``missed_log`` if this answer missed it."""
        self._answer_tid = threading.get_native_id()
        missed = port.timing.missed
        port.timing.answered(sequence, now_s)
        if port.timing.missed == missed or len(port.missed_log) >= MISSED_LOG_MAX:
            return
        published_s = now_s - port.timing.latencies_s[-1]
        following, next_s = port.sent_ring[(sequence + 1) % MISSED_RING]
        port.missed_log.append((sequence, published_s,
                                next_s if following == sequence + 1 else None, now_s))

    def _supervise(self) -> None:
        if self.done:
            return
        if not self._started:
            if not self._ready():
                return
            self._started = True
            self._started_at = time.monotonic()
            self.get_logger().info("controllers found: simulating")
            if self._mode == "lockstep":
                self._publish_samples()
            else:
                self._loop_thread = threading.Thread(target=self._realtime_loop, daemon=True)
                self._loop_thread.start()
            return
        if self._mode == "lockstep" and time.monotonic() - self._sent_at > self._timeout_s:
            missing = [p.leg or "/" for p in self._legs
                       if p.latest is None or p.latest.sequence != self._k]
            self.get_logger().warning(
                f"no valve command for sample {self._k} from leg(s) {', '.join(missing)} within "
                f"{self._timeout_s} s: sending the sample again")
            self._publish_samples(resend=True)

    # --- realtime -------------------------------------------------------------
    def _realtime_loop(self) -> None:
        try:
            self._run_realtime()
        except Exception as exc:  # noqa: BLE001 - the node must end, not hang without its loop
            self._fail(f"realtime loop failed: {type(exc).__name__}: {exc}")

    def _run_realtime(self) -> None:
        self._loop_tid = threading.get_native_id()
        period_s = self._period_ns * 1e-9
        next_time = time.monotonic()
        self._publish_samples()
        while not self.done:
            # Late steps run back to back; far behind, it sleeps anyway (timing.next_wake).
            sleep_s, next_time = next_wake(next_time + period_s, time.monotonic(), period_s)
            if sleep_s > 0.0:
                time.sleep(sleep_s)
                if self.done:
                    break  # stopped while asleep
            self._advance()

    def stop_publishing(self) -> None:
        """End the realtime loop and wait for it (bounded): nothing is published after this."""
        self.done = True
        thread = self._loop_thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=LOOP_JOIN_TIMEOUT_S)

    def destroy_node(self) -> None:
        self.stop_publishing()
        if self._events is not None:
            with self._lock:
                self._events.close()
                self._events = None
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    return run_node(SimNode, "sim_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
