"""record: write hipwalk's topics to a rosbag2 bag (MCAP, version 9), losslessly.

    record                                   # one leg's topics, bag ./<date>_<gait>_1leg
    record bags --legs 2 --gait brisk        # two legs' topics, bag bags/<date>_brisk_2leg
    record bags --name run7 --topic /hip/force --topic /hip/torque
    bringup --duration 10 --record bags      # what bringup runs for you

Every message is stored as the CDR bytes that arrived (subscriptions are
raw: nothing is deserialised or re-serialised), stamped with its reception
time, in a bag that ``ros2 bag info``, Foxglove, PlotJuggler, ``rosbags``
and the ``mcap`` tools open (:mod:`hipwalk_bringup.ros.bag_writer`).

Not losing messages:

* Each subscription matches its publisher's reliability (topics.py): all of
  hipwalk's are reliable (the sensor streams too: published reliable, read
  best effort by the controllers), so what a loaded moment loses on the way
  is sent again; a topic of someone else's published best effort is read
  best effort (a reliable reader cannot match a best-effort writer). Each
  has a deep history (``--depth``, default 10000 messages = 10 s at 1 kHz)
  so that a slow moment of this process never overwrites a message DDS
  already received.
* Messages are taken in a tight loop straight from the subscriptions (the
  rclpy executor costs ~0.5 ms per message, far too slow for 11 topics at
  1 kHz) and queued to a writer thread; the loop never waits for the disk.
* DDS numbers each publisher's messages; the recorder counts the gaps and
  stores them per topic in metadata.yaml (``custom_data``:
  ``hipwalk.reception``), so every bag says what, if anything, it missed.
* The subscriptions to hip/sensors are created last: the sim starts when
  it sees them (``min_sensor_subscribers``), by then every other
  subscription of the recorder is known to it.
* On one host Fast DDS talks over loopback UDP with deep socket buffers
  (``config/fastdds_localhost.xml``, as every hipwalk process:
  :func:`hipwalk_control.ros.dds.choose_dds_transport`). With
  ``--network`` it is pointed at ``config/fastdds_recording.xml`` instead
  (unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is set): deeper shared-memory
  queues, and no data sharing for the recorder's readers, so that the last
  messages of a publisher that exits (the sim at the end of a run) are not
  lost with its memory. ``bringup --record`` gives the profile to every node.

SIGINT or SIGTERM, at any moment: the recorder takes what is still queued in
DDS, writes it and closes the bag (MCAP summary and footer, metadata.yaml);
started by bringup, it gets SIGTERM also when bringup is killed. What SIGKILL
leaves (everything written but the last 0.5 s at most) is described in
:mod:`hipwalk_bringup.ros.bag_writer`. An existing or unwritable bag folder is
refused before anything starts.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from hipwalk_bringup.ros import bag_names, bag_topics, bag_writer, reception, typestore
from hipwalk_control.core import cli
from hipwalk_control.core.config import load_config
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.core.params import GAIT_NAMES, ConfigError, flatten
from hipwalk_control.core.rcl_values import parameter_overrides

if TYPE_CHECKING:
    from hipwalk_control.ros.spin import StopSignals

#: Seconds to wait for the graph to show the type of a requested topic that is not hipwalk's.
TYPE_WAIT_S = 10.0


def topic_table() -> tuple[list[tuple[str, str, bool, int]], list[tuple[str, str, bool, int]]]:
    """(per-leg, shared) topics of the hipwalk graph with their publishers' QoS (from topics.py)."""
    from rclpy.qos import ReliabilityPolicy

    from hipwalk_control.ros import topics

    def row(name, msgtype, qos):
        return (name, msgtype, qos.reliability == ReliabilityPolicy.RELIABLE, qos.depth)

    per_leg = [row(topics.JOINT_STATES, "sensor_msgs/msg/JointState", topics.SENSOR_PUBLISHER_QOS),
               row(topics.TORQUE, "hipwalk_msgs/msg/HipTorque", topics.STATE_QOS),
               row(topics.FORCE, "hipwalk_msgs/msg/ForceState", topics.STATE_QOS),
               row(topics.VALVE_COMMAND, "hipwalk_msgs/msg/ValveCommand",
                   topics.COMMAND_PUBLISHER_QOS),
               row(topics.SENSORS, "hipwalk_msgs/msg/HipSensors", topics.SENSOR_PUBLISHER_QOS)]
    shared = [row(topics.CLOCK, "rosgraph_msgs/msg/Clock", topics.CLOCK_QOS)]
    return per_leg, shared


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    from hipwalk_control.ros import topics

    parser = cli.ArgumentParser(prog="record", description=__doc__.splitlines()[0])
    parser.add_argument("folder", nargs="?", default=".",
                        help="folder the bag is created in (default: the current one)")
    parser.add_argument("--name", help="bag folder name (default <date>_<gait>_<legs>leg)")
    parser.add_argument("--legs", type=int, choices=(1, 2), default=1,
                        help="record the topics of this many legs (default 1)")
    parser.add_argument("--topic", action="append", default=[], metavar="TOPIC",
                        help="record only this topic (repeatable; default: every hipwalk topic)")
    parser.add_argument("--gait", choices=GAIT_NAMES,
                        help="gait of the run, for the bag's name and metadata "
                             "(default: gaits.yaml's gait.name)")
    parser.add_argument("--timing", default="", help="sim timing mode of the run (metadata only)")
    parser.add_argument("--params-file", action="append", default=[],
                        help="parameter file of the run (its values go into the metadata)")
    parser.add_argument("-p", "--param", action="append", default=[], metavar="NAME:=VALUE",
                        help="parameter of the run (configuration keys go into the metadata)")
    parser.add_argument("--depth", type=int, default=topics.LISTENER_DEPTH,
                        help="history depth of each subscription, messages "
                             f"(default {topics.LISTENER_DEPTH})")
    parser.add_argument("--drain-timeout", type=float, default=10.0,
                        help="on stop, take what DDS still holds for at most this long, s")
    parser.add_argument("--network", action="store_true",
                        help="let DDS discover peers on the network (default: this machine only)")
    options = parser.parse_args(argv)
    if options.depth < 1:
        parser.error("--depth must be >= 1")
    return options


def run_config(options: argparse.Namespace):
    """The run's configuration: YAML, parameter files, -p values of configuration keys, gait."""
    overrides = parameter_overrides(options.param)  # valued as the nodes get them
    if options.gait:
        overrides["gait.name"] = options.gait
    return load_config(config_dir(), extra_files=options.params_file, overrides=overrides)


def _resolve_unknown(node, names: list[str], stop: StopSignals) -> list[bag_topics.TopicSpec]:
    """Types and QoS of requested topics that are not hipwalk's, from the graph."""
    from rclpy.qos import ReliabilityPolicy

    specs = []
    deadline = time.monotonic() + TYPE_WAIT_S
    for name in names:
        while True:
            types = dict(node.get_topic_names_and_types()).get(name)
            publishers = node.get_publishers_info_by_topic(name)
            if types and publishers:
                reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE
                               for p in publishers)
                specs.append(bag_topics.TopicSpec(name, types[0], reliable,
                                              max(p.qos_profile.depth for p in publishers)))
                break
            if time.monotonic() > deadline or stop.event.is_set():
                raise ValueError(f"topic {name} is not a hipwalk topic and has no publisher "
                                 f"within {TYPE_WAIT_S:.0f} s: its type is unknown")
            time.sleep(0.1)
    return specs


def _subscribe(node, specs: list[bag_topics.TopicSpec], depth: int) -> list:
    """Raw subscriptions, sensors last (see the module docstring); returns (index, sub) pairs."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from hipwalk_bringup.ros.echo import message_class

    order = sorted(range(len(specs)), key=lambda i: specs[i].role == "sensors")
    subs = []
    for index in order:
        spec = specs[index]
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                         reliability=ReliabilityPolicy.RELIABLE if spec.reliable
                         else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
        # The callback is never called: the loop below takes the messages itself.
        sub = node.create_subscription(message_class(spec.msgtype), spec.name, lambda _: None,
                                       qos, raw=True)
        subs.append((index, sub))
    return subs


def _take_all(subs, writer: bag_writer.BagWriter, stats: list[reception.ReceptionStats]) -> int:
    """Take every message waiting in every subscription; returns how many."""
    taken = 0
    put = writer.put
    for index, sub in subs:
        handle = sub.handle
        msg_type = sub.msg_type
        update = stats[index].update
        while True:
            with handle:
                item = handle.take_message(msg_type, True)
            if item is None:
                break
            data, info = item
            put(index, info.get("received_timestamp") or time.time_ns(), data)
            update(info.get("publication_sequence_number"))
            taken += 1
    return taken


def record(options: argparse.Namespace) -> int:
    """Run the recorder until SIGINT/SIGTERM; returns the exit status."""
    try:
        config = run_config(options)
    except (ConfigError, FileNotFoundError) as exc:
        print(f"record: {exc}", file=sys.stderr, flush=True)
        return 2
    legs = bag_topics.leg_names(options.legs)
    name = options.name or bag_names.bag_name(config.gait.name, options.legs)
    path = Path(options.folder) / name
    per_leg, shared = topic_table()
    specs, unknown = bag_topics.select_topics(bag_topics.graph_topics(legs, per_leg, shared), options.topic)
    try:
        bag_names.check_target(path)
        store = typestore.hipwalk_typestore()
    except (bag_names.TargetError, FileNotFoundError) as exc:
        print(f"record: {exc}", file=sys.stderr, flush=True)
        return 2

    from hipwalk_control.ros.dds import choose_dds_transport, use_recording_profile
    from hipwalk_control.ros.spin import StopSignals

    stop = StopSignals().install()  # a flag only: the bag is never cut mid-write
    if not options.network:
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    choose_dds_transport()  # on this host: loopback UDP; else the recording profile below
    use_recording_profile(os.environ, recorder=True)  # before the DDS participant exists
    import rclpy

    rclpy.init(args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("recorder", start_parameter_services=False)
    writer = None
    stats = [reception.ReceptionStats() for _ in specs]
    code = 0
    try:
        try:
            specs += _resolve_unknown(node, unknown, stop)
            for spec in specs:
                if spec.msgtype not in store.fielddefs:
                    raise ValueError(f"{spec.name}: type {spec.msgtype} cannot be recorded "
                                     "(not a ROS 2 Jazzy standard type nor hipwalk_msgs)")
        except ValueError as exc:
            print(f"record: {exc}", file=sys.stderr, flush=True)
            return 2
        if stop.event.is_set():
            print("record: interrupted before recording started: no bag written", flush=True)
            return 0
        stats = [reception.ReceptionStats() for _ in specs]
        writer = bag_writer.BagWriter(path, store)
        for spec in specs:
            writer.add_topic(spec)
        writer.set_custom_data("hipwalk.gait", config.gait.name)
        writer.set_custom_data("hipwalk.legs", json.dumps(legs))
        writer.set_custom_data("hipwalk.timing", options.timing)
        writer.set_custom_data("hipwalk.config", json.dumps(flatten(config)))
        writer.start()
        subs = _subscribe(node, specs, options.depth)
        print(f"record: recording {len(specs)} topic(s) to {path}", flush=True)
        silent = True
        while not stop.event.is_set():
            if _take_all(subs, writer, stats) == 0:
                time.sleep(0.001)
                if writer.error is not None:
                    raise OSError(f"writing {path} failed: {writer.error}")
            elif silent and all(s.received for s in stats):
                silent = False
                print(f"record: messages arrive on all {len(specs)} topic(s)", flush=True)
        # Stopped: what DDS already holds was received too; take it (bounded).
        deadline = time.monotonic() + options.drain_timeout
        while _take_all(subs, writer, stats) and time.monotonic() < deadline:
            pass
    except OSError as exc:
        print(f"record: {exc}", file=sys.stderr, flush=True)
        code = 1
    finally:
        stop.ignore()
        if writer is not None:
            code = _close(writer, specs, stats, stop, options) or code
        node.destroy_node()
        rclpy.try_shutdown()
    return code


def _close(writer: bag_writer.BagWriter, specs, stats, stop: StopSignals, options) -> int:
    reception = {spec.name: s.as_dict() for spec, s in zip(specs, stats)}
    writer.set_custom_data("hipwalk.reception", json.dumps(reception))
    writer.set_custom_data("hipwalk.recorder", json.dumps({
        "depth": options.depth, "stopped_by": stop.reason or "error",
        "max_queued": writer.max_queued}))
    try:
        counts = writer.close()
    except OSError as exc:
        print(f"record: {exc}", file=sys.stderr, flush=True)
        return 1
    lost = {name: r for name, r in reception.items()
            if r["ordered"] and (r["lost_between"] or r["missed_before_first"])}
    print(f"record: wrote {writer.path}: {sum(counts)} messages on {len(counts)} topic(s)"
          f"{'' if lost else ', none lost in transport'}", flush=True)
    for name, r in lost.items():
        print(f"record: {name}: {r['lost_between']} message(s) lost in transport, "
              f"{r['missed_before_first']} sent before the recorder heard the publisher",
              flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    options = parse_args(sys.argv[1:] if argv is None else argv)
    return record(options)


if __name__ == "__main__":
    raise SystemExit(main())
