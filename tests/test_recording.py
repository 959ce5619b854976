"""Graph tests of recording: bringup --record, read back with an independent reader.

The bags are read with ``mcap`` + ``mcap-ros2-support`` (not rosbags, which
wrote them). What was *sent* is known without the recorder: in lockstep the
sim publishes exactly one message per sample on each of its topics and
numbers the samples 0, 1, 2, ..., and each controller answers every sample
once; so a run of N samples has sent N messages on every topic of every leg.
"""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from hipwalk_bringup.ros import bag_reader
from hipwalk_sim.core.metrics import KNEE_MIN_FREE_S, KNEE_RELEASE_RAD
from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_msgs.msg import ForceState, HipTorque

from graph import Processes, Recorder, python_program, wait_until
from hipwalk_control.ros.install_paths import executable
from hipwalk_control.core.stamps import stamp_ns

DURATION_S = 1.5
N = int(DURATION_S * 1000)
SETTLE_S = 0.5
LEG_TOPICS = ("hip/sensors", "joint_states", "hip/torque", "hip/force", "hip/valve_command")


def read_bag(path: Path) -> tuple[dict, dict[str, list], dict[str, int]]:
    """metadata.yaml, decoded messages per topic (in file order) and the MCAP summary counts."""
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    messages: dict[str, list] = {}
    with open(path / meta["relative_file_paths"][0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()  # only a closed MCAP has one
        channels = summary.channels
        counts = {channels[cid].topic: n
                  for cid, n in summary.statistics.channel_message_counts.items()}
        for _, channel, _, value in reader.iter_decoded_messages(log_time_order=False):
            messages.setdefault(channel.topic, []).append(value)
    return meta, messages, counts


def stamp_ms(message) -> int:
    return round(stamp_ns(message.clock if hasattr(message, "clock") else message.header.stamp) / 1e6)


def knee_impacts(theta2: np.ndarray, stop: float, release: float, period_s: float) -> int:
    """Contact onsets (on at theta2 >= stop, off below stop - release) after the knee was
    free for KNEE_MIN_FREE_S; the first sample is no onset (metrics.knee_impact)."""
    on, onsets, free_samples = False, 0, math.inf
    for i, value in enumerate(theta2):
        if on and value < stop - release:
            on, free_samples = False, 0
        elif not on and value >= stop:
            on = True
            if i > 0 and free_samples * period_s >= KNEE_MIN_FREE_S:
                onsets += 1
        if not on:
            free_samples += 1
    return onsets


def _missing(values: list[int]) -> list[int]:
    """The numbers between min(values) and max(values) that are not in values."""
    return sorted(set(range(min(values), max(values) + 1)) - set(values))


def _resent(output: str) -> Counter:
    """Samples the sim sent again, and how often (lockstep: no valve command within
    lockstep_timeout_s, each time)."""
    return Counter(int(k) for k in re.findall(r"no valve command for sample (\d+) ", output))


def _complete(values: list[int], resent: Counter) -> bool:
    """None missing between the first and the last; a number twice only if it was sent twice.

    A sample the sim sends again reaches the recorder again, and the
    controllers answer it again: the bag holds what was sent.
    """
    repeated = {v for v, n in Counter(values).items() if n > 1}
    return not _missing(values) and repeated <= set(resent)


def _one_per_sample(messages: list) -> list:
    """One message per sequence number, in sequence order."""
    return [m for _, m in sorted({m.sequence: m for m in messages}.items())]


@pytest.fixture(scope="module")
def two_leg_run(ros_node, tmp_path_factory):
    """bringup --legs 2 --record for 1.5 s of lockstep; the test node listens as well."""
    folder = tmp_path_factory.mktemp("bags")
    group = Processes(folder)
    try:
        left = Recorder(ros_node, HipTorque, "/left/hip/torque")
        right = Recorder(ros_node, ForceState, "/right/hip/force")
        bringup = group.start("hipwalk_bringup", "bringup", "--legs", "2", "--duration",
                              str(DURATION_S), "--settle", str(SETTLE_S), "--quiet",
                              "--record", str(folder), "--bag-name", "two")
        wait_until(lambda: len(left.messages) > 10, 120.0, ros_node.spin_once, "the graph running")
        # Discovery of publishers this probe does not subscribe to is asynchronous:
        # collect each topic's announced hashes as they appear, while the graph runs.
        hashes = {f"/{leg}/{name}": set() for leg in ("left", "right") for name in LEG_TOPICS}

        def collect() -> bool:
            for topic, seen in hashes.items():
                if not seen:
                    seen.update(str(info.topic_type_hash)
                                for info in ros_node.get_publishers_info_by_topic(topic))
            return all(hashes.values())

        wait_until(collect, 60.0, ros_node.spin_once, "every publisher's type hash")
        wait_until(lambda: bringup.poll() is not None, 240.0, ros_node.spin_once,
                   "bringup to finish")
        log = group.output("bringup")
        assert bringup.returncode == 0, log
        ros_node.destroy_subscription(left.subscription)
        ros_node.destroy_subscription(right.subscription)
        yield folder / "two", left, right, hashes, log
    finally:
        group.stop_all()


def test_every_message_sent_is_recorded_once(two_leg_run):
    """Every sample on every topic, each publication once (a resent sample once per send)."""
    bag, _, _, _, log = two_leg_run
    resent = _resent(log)  # a loaded machine can stall the loop past lockstep_timeout_s
    meta, messages, counts = read_bag(bag)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    expected = [f"/{leg}/{name}" for leg in ("left", "right") for name in LEG_TOPICS] + ["/clock"]
    assert sorted(counts) == sorted(expected)
    listed = {t["topic_metadata"]["name"]: t["message_count"]
              for t in meta["topics_with_message_count"]}
    reception = json.loads(meta["custom_data"]["hipwalk.reception"])
    for topic in expected:
        values = messages[topic]
        if hasattr(values[0], "sequence"):
            keys = [m.sequence for m in values]
        else:  # joint_states, /clock: one per sample, stamped k ms, never resent
            keys = [stamp_ms(m) for m in values]
            assert len(keys) == N, topic
        assert sorted(set(keys)) == list(range(N)), topic          # every sample
        assert _complete(keys, resent), (topic, resent)             # twice only if sent twice
        if topic.endswith("/sensors"):  # what the sim sends: once, and once per resend
            assert all(keys.count(k) == 1 + n for k, n in resent.items()), (topic, resent)
        assert counts[topic] == listed[topic] == len(values), topic  # summary, metadata agree
        r = reception[topic]  # DDS numbers the publications: each one received, once
        assert (r["received"], r["first_publication"], r["last_publication"],
                r["lost_between"]) == (len(values), 1, len(values), 0), (topic, r)


def test_recorded_values_are_what_was_published(two_leg_run):
    bag, left, right, hashes, _ = two_leg_run
    meta, messages, _ = read_bag(bag)
    recorded = {m.sequence: m for m in messages["/left/hip/torque"]}
    # The probe (one callback per spin) can fall behind its history on a loaded machine
    # (1199 of 1500 heard once); the recorder's completeness is judged above. Here: every
    # message the probe heard is in the bag with the same values.
    assert len(left.messages) > N // 10, len(left.messages)
    for k, sent in left.messages.items():
        got = recorded[k]
        assert (got.hip_torque_nm, got.theta1_error_rad, got.s_radps, got.theta2_rad) == \
            (sent.hip_torque_nm, sent.theta1_error_rad, sent.s_radps, sent.theta2_rad)
    forces = {m.sequence: m for m in messages["/right/hip/force"]}
    for k, sent in right.messages.items():
        assert (forces[k].force_desired_n, forces[k].s_n, forces[k].in_boundary_layer) == \
            (sent.force_desired_n, sent.s_n, sent.in_boundary_layer)
    assert messages["/right/hip/sensors"][0].header.frame_id == "right_hip"
    # The type hashes in metadata.yaml are those the publishers announce on the graph.
    listed = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in meta["topics_with_message_count"]}
    for topic, announced in hashes.items():
        assert announced == {listed[topic]}, topic


def test_report_metrics_agree_with_the_raw_arrays(two_leg_run, tmp_path):
    bag, _, _, _, log = two_leg_run
    out = tmp_path / "report"
    result = subprocess.run([str(executable("hipwalk_bringup", "report")), str(bag), "--out",
                             str(out), "--settle", str(SETTLE_S)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    data = json.loads((out / "metrics.json").read_text())["runs"][0]
    assert data["legs"] == ["left", "right"]
    for name in ("tracking.png", "torque.png", "s.png", "force.png"):
        assert (out / name).is_file()
    config = load_config(CONFIG_DIR)
    _, messages, _ = read_bag(bag)
    for leg in ("left", "right"):
        # One message per sample (a resent sample may be answered again, alike).
        torque = _one_per_sample(messages[f"/{leg}/hip/torque"])
        force = _one_per_sample(messages[f"/{leg}/hip/force"])
        t = np.array([m.sequence for m in torque]) * 1e-3
        settled = t >= SETTLE_S
        error = np.array([m.theta1_error_rad for m in torque])[settled]
        force_error = np.array([m.force_measured_n - m.force_desired_n for m in force])[settled]
        tau = np.array([m.hip_torque_nm for m in torque])[settled]
        theta2 = np.array([m.theta2_rad for m in torque])
        metrics = data["metrics"][leg]
        assert metrics["rms_error_rad"] == pytest.approx(math.sqrt(np.mean(error ** 2)), rel=1e-9)
        assert metrics["max_error_rad"] == pytest.approx(np.max(np.abs(error)), rel=1e-9)
        assert metrics["rms_force_error_n"] == pytest.approx(
            math.sqrt(np.mean(force_error ** 2)), rel=1e-9)
        assert metrics["peak_torque_nm"] == pytest.approx(np.max(np.abs(tau)), rel=1e-9)
        assert metrics["knee_impacts"] == knee_impacts(
            theta2, config.robot.knee_stop_angle_rad, KNEE_RELEASE_RAD, 1e-3)
        assert metrics["samples"] == N and metrics["lost_by_recorder"] == 0
        assert metrics["sensor_rate_hz"] == pytest.approx(1000.0, rel=1e-9)
    # bringup's own table (its listener) says the same for the left leg.
    row = next(line for line in log.splitlines() if line.startswith("| RMS theta1 error"))
    printed = float(row.split("|")[2])
    assert printed == pytest.approx(data["metrics"]["left"]["rms_error_rad"], rel=1e-3)


def test_sigint_and_sigterm_mid_run_leave_complete_bags(processes, ros_node, tmp_path):
    """Two recorders stopped mid-run, with a controller stall between: nothing missing.

    The stall (SIGSTOP of the controllers for longer than the sim's
    lockstep_timeout_s) makes the sim send its sample again, as a loaded
    machine does now and then: the bag holds that sample once more for each
    time it was sent again, and nothing is missing.
    """
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--quiet", "--record", str(tmp_path),
                              "--bag-name", "sigint")  # runs until interrupted
    wait_until(lambda: len(torque.messages) > 100, 120.0, ros_node.spin_once, "the graph running")
    # A second recorder, stopped by SIGTERM while the graph runs on.
    other = processes.start("hipwalk_bringup", "record", str(tmp_path), "--name", "sigterm",
                            label="record")
    wait_until(lambda: "record: messages arrive on all" in processes.output("record"), 60.0,
               ros_node.spin_once, "the second recorder hearing every topic")
    seen = len(torque.messages)
    wait_until(lambda: len(torque.messages) > seen + 100, 60.0, ros_node.spin_once, "messages")
    os.killpg(other.pid, signal.SIGTERM)
    assert other.wait(timeout=60) == 0, processes.output("record")

    controllers = processes.tree(bringup, named="controllers_node")
    assert controllers, "no controllers_node among bringup's processes"
    for pid in controllers:
        os.kill(pid, signal.SIGSTOP)
    try:
        wait_until(lambda: _resent(processes.output("bringup")), 30.0, ros_node.spin_once,
                   "the sim sending a sample again")
    finally:
        for pid in controllers:
            os.kill(pid, signal.SIGCONT)
    seen = len(torque.messages)
    wait_until(lambda: len(torque.messages) > seen + 200, 60.0, ros_node.spin_once, "messages")
    os.killpg(bringup.pid, signal.SIGINT)
    assert bringup.wait(timeout=90) == 0, processes.output("bringup")
    ros_node.spin_once(0.5)
    ros_node.destroy_subscription(torque.subscription)
    resent = _resent(processes.output("bringup"))

    meta, messages, counts = read_bag(tmp_path / "sigint")
    assert meta["message_count"] == sum(counts.values()) > 0
    sensors = [m.sequence for m in messages["/hip/sensors"]]
    # From the first sample, none missing; the stalled sample once more per resend.
    assert min(sensors) == 0 and _complete(sensors, resent), (
        _missing(sensors), meta["custom_data"]["hipwalk.reception"], processes.output("bringup"))
    assert all(sensors.count(k) == 1 + n for k, n in resent.items()), (
        resent, json.loads(meta["custom_data"]["hipwalk.reception"])["/hip/sensors"])
    # Everything the test node heard before the interrupt is in the bag.
    assert set(torque.messages) <= {m.sequence for m in messages["/hip/torque"]}

    meta, messages, counts = read_bag(tmp_path / "sigterm")
    assert meta["message_count"] == sum(counts.values()) > 0
    assert json.loads(meta["custom_data"]["hipwalk.recorder"])["stopped_by"] == "SIGTERM"
    for topic in ("/hip/sensors", "/hip/torque", "/hip/force"):
        assert _complete([m.sequence for m in messages[topic]], resent), topic
    assert re.search(r"record: wrote .*sigterm: \d+ messages", processes.output("record"))


def test_an_existing_or_unwritable_bag_folder_is_refused_before_the_run(tmp_path):
    (tmp_path / "taken").mkdir()
    for args, reason in ((["--record", str(tmp_path), "--bag-name", "taken"], "exists already"),
                         (["--record", "/proc/hipwalk-bags"], "cannot create")):
        result = subprocess.run([str(executable("hipwalk_bringup", "bringup")), "--duration",
                                 "1", *args], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2, result.stderr
        assert reason in result.stderr and "Tracking" not in result.stdout
        result = subprocess.run([str(executable("hipwalk_bringup", "record")),
                                 *(args[1:2] if "--bag-name" not in args else
                                   [str(tmp_path), "--name", "taken"])],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and reason in result.stderr, result.stderr


#: The topics of one leg's recording (bag_topics.graph_topics of recorder.topic_table).
ONE_LEG_TOPICS = {f"/{name}" for name in LEG_TOPICS} | {"/clock"}


def _record_pid(processes, bringup) -> int:
    (pid,) = [pid for pid in processes.tree(bringup) if python_program(pid) == "record"]
    return pid


def test_a_recorder_killed_with_sigkill_leaves_its_definitions_and_all_but_its_open_chunk(
        processes, ros_node, tmp_path):
    """kill -9 of a recorder: at its start, mid-run, and after a pause of the graph.

    What is on disk is read back with bag_reader.read_bag (the record-by-record
    reader of an unfinished bag). Loss is judged in messages, from the bags
    and what this test heard, never on the wall clock: a recorder killed
    mid-run loses its open chunk (at most bag_writer.CHUNK_PERIOD_S of messages)
    and its queue; one killed after a pause of the graph longer than that
    has everything on disk.
    """
    # 1. At its start: header, schemas and channels are on disk before any message.
    early = processes.start("hipwalk_bringup", "record", str(tmp_path), "--name", "early",
                            label="early")
    wait_until(lambda: "record: recording" in processes.output("early"), 60.0,
               what="the recorder recording")
    os.kill(early.pid, signal.SIGKILL)
    early.wait(timeout=60)
    bag = bag_reader.read_bag(tmp_path / "early")
    assert set(bag.topics) == ONE_LEG_TOPICS, bag.topics
    assert bag.topics["/hip/torque"].msgtype == "hipwalk_msgs/msg/HipTorque"
    assert bag.metadata["recovered"]["lost_bytes"] == 0, bag.metadata

    # 2. Mid-run: a second recorder beside bringup's, killed while messages flow.
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--quiet", "--record", str(tmp_path),
                              "--bag-name", "paused")  # lockstep, until stopped
    wait_until(lambda: len(torque.messages) > 200, 120.0, ros_node.spin_once, "the graph running")
    flowing = processes.start("hipwalk_bringup", "record", str(tmp_path), "--name", "flowing",
                              label="flowing")
    wait_until(lambda: "record: messages arrive on all" in processes.output("flowing"), 60.0,
               ros_node.spin_once, "the second recorder hearing every topic")
    seen = max(torque.messages)
    wait_until(lambda: max(torque.messages) > seen + 3000, 120.0, ros_node.spin_once,
               "3000 samples more")
    os.kill(flowing.pid, signal.SIGKILL)
    heard_at_kill = max(torque.messages)  # the newest this test had heard (it may lag)
    flowing.wait(timeout=60)
    bag = bag_reader.read_bag(tmp_path / "flowing")
    recovered = bag.metadata["recovered"]
    kept = bag.topics["/hip/torque"]
    sequences = [m.sequence for m in kept.messages]
    assert recovered["chunks"] >= 2 and sequences == sorted(set(sequences)), recovered
    per_chunk = len(sequences) / recovered["chunks"]
    lost = heard_at_kill - sequences[-1]
    # The open chunk and the queue: a chunk's worth, rarely two (measured in samples
    # per chunk from this very bag, so a slower machine's smaller chunks count as such).
    assert lost <= 3 * per_chunk, (lost, per_chunk, recovered)
    rate = (sequences[-1] - sequences[0]) / ((kept.times_ns[-1] - kept.times_ns[0]) * 1e-9)
    print(f"\nrecorder killed mid-run: {recovered['messages']} messages in {recovered['chunks']} "
          f"chunks ({per_chunk:.0f} samples per chunk); lost the last {lost} samples this "
          f"test had heard, {lost / rate:.2f} s at the run's {rate:.0f} samples/s")

    # 3. After a pause: the sim stopped, nothing new comes; within a chunk period
    # everything bringup's recorder received is on disk, and a SIGKILL loses nothing.
    sims = processes.tree(bringup, named="sim_node")
    assert len(sims) == 1
    os.kill(sims[0], signal.SIGSTOP)
    try:
        def on_disk() -> bool:
            ros_node.spin_once(timeout_sec=0.05)
            messages = bag_reader.read_bag(tmp_path / "paused", ["/hip/torque"]).topics["/hip/torque"]
            return set(torque.messages) <= {m.sequence for m in messages.messages}
        wait_until(on_disk, 60.0, what="what the paused graph sent on disk")
        heard = set(torque.messages)
        os.kill(_record_pid(processes, bringup), signal.SIGKILL)
    finally:
        os.kill(sims[0], signal.SIGCONT)
    bringup.wait(timeout=60)  # the recorder died: bringup stops the run
    ros_node.destroy_subscription(torque.subscription)
    bag = bag_reader.read_bag(tmp_path / "paused")
    assert bag.metadata["recovered"]["lost_bytes"] == 0, bag.metadata
    assert heard <= {m.sequence for m in bag.topics["/hip/torque"].messages}
