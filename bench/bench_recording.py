"""Bench: does the recorder keep every message? Sent vs recorded, per topic.

    python bench/bench_recording.py                          # 2 legs, realtime, 10 s, 1 trial
    python bench/bench_recording.py --timing lockstep --trials 3
    python bench/bench_recording.py --stall 0.5 --stalls 3   # SIGSTOP the recorder 3 x 0.5 s
    python bench/bench_recording.py --synthetic              # every topic of 2 legs at 1 kHz, wall clock

Runs ``bringup --record`` and reads the bag back with the ``mcap`` reader
(not the library that wrote it). What was *sent* is known independently of
the recorder for the sim's topics (the sim numbers its samples 0, 1, 2, ...
and logs how many it simulated: ``hip/sensors``, ``joint_states`` and
``/clock`` carry one message per sample); for the controllers' topics it is
the publisher's own DDS publication number of its last message. Prints one
table per trial and the totals; nothing is asserted (tests/test_recording.py
holds the checks). Run with the workspace sourced (``source scripts/env.sh``).

``--synthetic`` replaces the graph by one publisher process that sends every
hipwalk topic of the legs (same types and QoS as the nodes) at exactly the
control rate of the wall clock, sequence-numbered, and counts what it sent:
the recorder's load of a two-leg run at 1 kHz, whether or not the
controllers of this machine keep up in real time.
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

ROOT = Path(__file__).resolve().parents[1]
BRINGUP = ROOT / "install" / "hipwalk_bringup" / "lib" / "hipwalk_bringup" / "bringup"
SIM_TOPICS = ("hip/sensors", "joint_states", "/clock")


def _recorder_pid(tag: str) -> int | None:
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if any(part.endswith(b"/record") for part in cmd) and tag.encode() in b" ".join(cmd):
                return int(entry.name)
    return None


def synthetic_publisher(legs: int, duration_s: float) -> int:
    """Publish every topic of ``legs`` legs at 1 kHz (wall clock) for ``duration_s``; print counts."""
    import rclpy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from hipwalk_bringup.ros.bag_topics import leg_names
    from hipwalk_control.ros import topics
    from hipwalk_control.ros.stamps import to_stamp
    from hipwalk_msgs.msg import ForceState, HipSensors, HipTorque, ValveCommand

    rclpy.init()
    node = rclpy.create_node("synthetic_graph")
    per_leg = ((HipSensors, topics.SENSORS, topics.SENSOR_PUBLISHER_QOS),
               (JointState, topics.JOINT_STATES, topics.SENSOR_PUBLISHER_QOS),
               (HipTorque, topics.TORQUE, topics.STATE_QOS),
               (ForceState, topics.FORCE, topics.STATE_QOS),
               (ValveCommand, topics.VALVE_COMMAND, topics.COMMAND_PUBLISHER_QOS))
    pubs = [(cls, node.create_publisher(cls, topics.leg_topic(leg, name), qos), leg)
            for leg in leg_names(legs) for cls, name, qos in per_leg]
    clock = node.create_publisher(Clock, topics.CLOCK, topics.CLOCK_QOS)
    while any(p.get_subscription_count() == 0 for _, p, _ in pubs):  # the recorder listens
        time.sleep(0.05)
    time.sleep(0.5)
    sent = collections.Counter()
    n = int(round(duration_s * 1000))
    start = time.monotonic()
    late = 0
    for k in range(n):
        stamp = to_stamp(k * 1_000_000)
        clock.publish(Clock(clock=stamp))
        sent[topics.CLOCK] += 1
        for cls, pub, leg in pubs:
            msg = cls()
            msg.header.stamp = stamp
            if cls is JointState:
                msg.name = [f"{leg}_hip", f"{leg}_knee"]
                msg.position = [0.1 * k, -0.2]
            else:
                msg.sequence = k
            pub.publish(msg)
            sent[pub.topic_name] += 1
        delay = start + (k + 1) * 1e-3 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        elif delay < -0.01:
            late += 1
    print(json.dumps({"sent": sent, "seconds": time.monotonic() - start, "late": late}),
          flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def synthetic_trial(options: argparse.Namespace, folder: Path, index: int) -> dict:
    name = f"synthetic{index}"
    record = ROOT / "install" / "hipwalk_bringup" / "lib" / "hipwalk_bringup" / "record"
    from hipwalk_control.ros.dds import choose_dds_transport, use_recording_profile

    # The publishers of a recorded bringup run get its DDS profile; so does this one.
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    choose_dds_transport(env)
    use_recording_profile(env, recorder=False)
    recorder = subprocess.Popen([str(record), str(folder), "--name", name, "--legs",
                                 str(options.legs)], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, env=env)
    publisher = subprocess.Popen([sys.executable, __file__, "--publish", str(options.legs),
                                  str(options.duration)], stdout=subprocess.PIPE, text=True,
                                 env=env)
    if options.stalls:
        time.sleep(3.0)
        for _ in range(options.stalls):
            os.kill(recorder.pid, signal.SIGSTOP)
            time.sleep(options.stall)
            os.kill(recorder.pid, signal.SIGCONT)
            time.sleep(0.5)
    report = json.loads(publisher.communicate()[0].strip().splitlines()[-1])
    time.sleep(0.5)
    recorder.send_signal(signal.SIGINT)
    recorder.communicate(timeout=120)
    bag = folder / name
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts: collections.Counter = collections.Counter()
    with open(bag / meta["relative_file_paths"][0], "rb") as stream:
        for _, channel, _ in make_reader(stream).iter_messages():
            counts[channel.topic] += 1
    rows = [(topic, sent, counts[topic], "publisher count") for topic, sent
            in sorted(report["sent"].items())]
    return {"rows": rows, "resends": 0, "exit": recorder.returncode,
            "max_queued": json.loads(meta["custom_data"]["hipwalk.recorder"])["max_queued"],
            "note": f"published {options.duration:g} s in {report['seconds']:.2f} s wall, "
                    f"{report['late']} periods > 10 ms late"}


def trial(options: argparse.Namespace, folder: Path, index: int) -> dict:
    name = f"trial{index}"
    command = [str(BRINGUP), "--legs", str(options.legs), "--timing", options.timing,
               "--duration", str(options.duration), "--quiet", "--record", str(folder),
               "--bag-name", name]
    env = dict(os.environ)
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, env=env)
    lines = []
    stalled = False
    for line in process.stdout:
        lines.append(line)
        if options.stalls and not stalled and "first sample and torque paired" in line:
            stalled = True
            pid = _recorder_pid(name)
            time.sleep(0.5)
            for _ in range(options.stalls):
                os.kill(pid, signal.SIGSTOP)
                time.sleep(options.stall)
                os.kill(pid, signal.SIGCONT)
                time.sleep(0.5)
    process.wait()
    log = "".join(lines)
    samples = re.findall(r"reached after (\d+) samples", log)
    resends = log.count("sending the sample again")
    bag = folder / name
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    reception = json.loads(meta["custom_data"]["hipwalk.reception"])
    counts: collections.Counter = collections.Counter()
    with open(bag / meta["relative_file_paths"][0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] += 1
    rows = []
    for topic in sorted(reception):
        if samples and any(topic.endswith(t) for t in SIM_TOPICS):
            sent, how = int(samples[0]), "sim samples"
        else:
            sent, how = reception[topic]["last_publication"] or 0, "publication no."
        rows.append((topic, sent, counts[topic], how))
    return {"rows": rows, "resends": resends, "exit": process.returncode,
            "max_queued": json.loads(meta["custom_data"]["hipwalk.recorder"])["max_queued"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--legs", type=int, choices=(1, 2), default=2)
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default="realtime")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--trials", type=int, default=1)
    parser.add_argument("--stall", type=float, default=0.5, help="seconds per SIGSTOP of the recorder")
    parser.add_argument("--stalls", type=int, default=0, help="number of SIGSTOPs per trial")
    parser.add_argument("--synthetic", action="store_true",
                        help="one synthetic publisher of every topic at 1 kHz instead of the graph")
    parser.add_argument("--publish", nargs=2, help=argparse.SUPPRESS)  # the synthetic publisher
    options = parser.parse_args()
    if options.publish:
        return synthetic_publisher(int(options.publish[0]), float(options.publish[1]))
    totals: collections.Counter = collections.Counter()
    with tempfile.TemporaryDirectory(prefix="hipwalk-bench-") as tmp:
        for index in range(options.trials):
            result = (synthetic_trial if options.synthetic else trial)(options, Path(tmp), index)
            mode = "synthetic 1 kHz publisher" if options.synthetic else options.timing
            print(f"trial {index + 1}: {options.legs} leg(s), {mode}, "
                  f"{options.duration:g} s, {options.stalls} x {options.stall:g} s recorder "
                  f"stalls; exit status {result['exit']}, lockstep resends {result['resends']}, "
                  f"writer queue max {result['max_queued']}"
                  + (f"; {result['note']}" if "note" in result else ""))
            print(f"  {'topic':28s} {'sent':>7s} {'recorded':>9s} {'lost':>6s}  sent from")
            for topic, sent, recorded, how in result["rows"]:
                print(f"  {topic:28s} {sent:7d} {recorded:9d} {sent - recorded:6d}  {how}")
                totals["sent"] += sent
                totals["recorded"] += recorded
    print(f"total: sent {totals['sent']}, recorded {totals['recorded']}, "
          f"lost {totals['sent'] - totals['recorded']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
