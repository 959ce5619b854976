"""A bag written by BagWriter read back with an independent reader (mcap +
mcap-ros2-support), byte for byte, and by read_bag: also after a SIGKILL or a cut."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

import cdr_samples
from hipwalk_bringup.ros import bag_reader, bag_topics, bag_writer


def _write_bag(path: Path, n: int) -> dict[str, list[bytes]]:
    specs = [bag_topics.TopicSpec("/hip/sensors", "hipwalk_msgs/msg/HipSensors", False, 1, ""),
             bag_topics.TopicSpec("/hip/torque", "hipwalk_msgs/msg/HipTorque", True, 1000, ""),
             bag_topics.TopicSpec("/clock", "rosgraph_msgs/msg/Clock", True, 1, None)]
    writer = bag_writer.BagWriter(path)
    index = {spec.name: writer.add_topic(spec) for spec in specs}
    writer.set_custom_data("hipwalk.gait", "average")
    writer.start()
    sent: dict[str, list[bytes]] = {spec.name: [] for spec in specs}

    def produce(name: str, make) -> None:  # each topic from its own thread, as the network does
        for k in range(n):
            data = make(k)
            sent[name].append(data)
            writer.put(index[name], 1_000_000_000 + k * 1_000_000, data)

    threads = [
        threading.Thread(target=produce, args=("/hip/sensors", lambda k: cdr_samples.hip_sensors(
            k * 1_000_000, k, 3e5 + k, 2e5 - k, 0.05 + 1e-6 * k, -0.001 * k))),
        threading.Thread(target=produce, args=("/hip/torque", lambda k: cdr_samples.hip_torque(
            k * 1_000_000, k, torque=0.1 * k, theta1d=-0.3, theta1=-0.29, error=0.01,
            dtheta1=0.5, theta2=-0.2, s=0.05, phi=0.5, gain=1.2, saturated=k % 2 == 0))),
        threading.Thread(target=produce, args=("/clock", lambda k: cdr_samples.clock(
            k * 1_000_000)))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    counts = writer.close()
    assert counts == [n, n, n]
    return sent


def test_bag_round_trip_through_an_independent_reader(tmp_path):
    path = tmp_path / "bag"
    n = 3000
    sent = _write_bag(path, n)
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["message_count"] == 3 * n
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert {name: t["message_count"] for name, t in topics.items()} == {name: n for name in sent}
    sensors_qos = topics["/hip/sensors"]["topic_metadata"]["offered_qos_profiles"][0]
    assert sensors_qos["reliability"] == "best_effort" and sensors_qos["depth"] == 1
    assert topics["/hip/torque"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] \
        == "reliable"
    assert topics["/hip/torque"]["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
    assert meta["custom_data"]["hipwalk.gait"] == "average"
    assert meta["ros_distro"] == "jazzy"  # as ros2 bag on Jazzy writes it

    with open(path / meta["relative_file_paths"][0], "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()  # needs the footer and summary section
        # The MCAP's own copy of the metadata (what `ros2 bag reindex` reads) agrees.
        records = {m.name: m.metadata for m in reader.iter_metadata()}
        embedded = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
        assert embedded["ros_distro"] == "jazzy" and embedded["message_count"] == 3 * n
        assert sum(summary.statistics.channel_message_counts.values()) == 3 * n
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        received: dict[str, list[bytes]] = {name: [] for name in sent}
        decoded: dict[str, list] = {name: [] for name in sent}
        for _, channel, message, value in reader.iter_decoded_messages(log_time_order=False):
            received[channel.topic].append(message.data)
            decoded[channel.topic].append(value)
    for name in sent:
        assert received[name] == sent[name], name  # the bytes that arrived, unchanged
    sensors = decoded["/hip/sensors"]
    assert [m.sequence for m in sensors] == list(range(n))
    assert sensors[7].chamber_1_pressure_pa == 3e5 + 7 and sensors[7].knee_angle_rad == -0.007
    assert sensors[7].header.stamp.nanosec == 7_000_000 and sensors[7].header.frame_id == "hip"
    torque = decoded["/hip/torque"]
    assert torque[11].hip_torque_nm == pytest.approx(1.1) and torque[11].torque_saturated is False
    assert torque[12].torque_saturated is True
    assert decoded["/clock"][5].clock.nanosec == 5_000_000


def test_an_empty_recording_is_still_a_complete_bag(tmp_path):
    writer = bag_writer.BagWriter(tmp_path / "empty")
    writer.add_topic(bag_topics.TopicSpec("/hip/force", "hipwalk_msgs/msg/ForceState", True, 1000, ""))
    writer.start()
    assert writer.close() == [0]
    bag = bag_reader.read_bag(tmp_path / "empty")
    assert bag.metadata["message_count"] == 0
    assert bag.topics["/hip/force"].messages == []


def test_unknown_types_and_killed_recordings_are_refused_or_recovered(tmp_path):
    writer = bag_writer.BagWriter(tmp_path / "bag")
    with pytest.raises(ValueError, match="unknown to the type store"):
        writer.add_topic(bag_topics.TopicSpec("/x", "nope_msgs/msg/Nope", True, 1))
    writer.start()
    # What SIGKILL leaves: the .mcap without metadata.yaml. Its metadata is refused
    # with the reason; read_bag reads what is on disk (nothing yet) and says so.
    with pytest.raises(FileNotFoundError, match="no metadata.yaml"):
        bag_reader.read_metadata(tmp_path / "bag")
    if list((tmp_path / "bag").glob("*.mcap")):
        recovered = bag_reader.read_bag(tmp_path / "bag")
        assert recovered.metadata["recovered"]["messages"] == 0
    writer.close()


def _within(predicate, timeout_s: float = 60.0) -> None:
    """Poll ``predicate`` until it holds; AssertionError after ``timeout_s`` (a generous bound)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_what_a_sigkill_leaves_definitions_at_once_messages_after_a_chunk_period(tmp_path):
    """The file as the OS holds it, read while the writer runs, is what a SIGKILL leaves.

    The writer's clock is this test's: the chunk is closed when its first
    message is ``CHUNK_PERIOD_S`` old on it, whatever the machine's load.
    """
    now = [0.0]
    path = tmp_path / "live"
    writer = bag_writer.BagWriter(path, clock=lambda: now[0])
    torque = writer.add_topic(bag_topics.TopicSpec("/hip/torque", "hipwalk_msgs/msg/HipTorque",
                                               True, 1000, ""))
    writer.add_topic(bag_topics.TopicSpec("/clock", "rosgraph_msgs/msg/Clock", True, 1))
    writer.start()
    try:
        # Before the first message: header, schemas and channels are on disk.
        bag = bag_reader.read_unfinished(path)
        assert {name: t.msgtype for name, t in bag.topics.items()} == {
            "/hip/torque": "hipwalk_msgs/msg/HipTorque", "/clock": "rosgraph_msgs/msg/Clock"}
        assert bag.metadata["recovered"]["messages"] == 0
        assert bag.metadata["recovered"]["lost_bytes"] == 0
        for k in range(100):
            writer.put(torque, k * 1_000_000, cdr_samples.hip_torque(
                k * 1_000_000, k, torque=0.0, theta1d=0, theta1=0, error=0, dtheta1=0,
                theta2=0, s=0, phi=0.5, gain=1))
        _within(lambda: writer.counts == [100, 0])
        # Written into the open chunk, far below 1 MiB, and not yet a period old.
        assert bag_reader.read_unfinished(path).metadata["recovered"]["messages"] == 0
        now[0] += bag_writer.CHUNK_PERIOD_S
        _within(lambda: bag_reader.read_unfinished(path).metadata["recovered"]["messages"] == 100)
        bag = bag_reader.read_unfinished(path)
        assert [m.sequence for m in bag.topics["/hip/torque"].messages] == list(range(100))
        assert bag.metadata["recovered"]["chunks"] == 1
        assert bag.metadata["recovered"]["lost_bytes"] == 0
    finally:
        writer.close()
    assert bag_reader.read_bag(path).metadata["message_count"] == 100  # closed as ever


def test_a_cut_bag_is_read_up_to_the_cut_with_or_without_its_metadata(tmp_path):
    path = tmp_path / "whole"
    _write_bag(path, 12000)  # chunks of 1 MiB: four, the cut falls after the second
    mcap = (path / "whole.mcap").read_bytes()
    for keep_metadata in (True, False):
        cut = tmp_path / f"cut_{keep_metadata}"
        cut.mkdir()
        (cut / "whole.mcap").write_bytes(mcap[:len(mcap) // 2])
        if keep_metadata:
            (cut / "metadata.yaml").write_bytes((path / "metadata.yaml").read_bytes())
        bag = bag_reader.read_bag(cut)
        recovered = bag.metadata["recovered"]
        assert 0 < recovered["messages"] < 3 * 12000 and recovered["lost_bytes"] > 0, recovered
        assert ("message_count" in bag.metadata) == keep_metadata
        sequences = [m.sequence for m in bag.topics["/hip/sensors"].messages]
        assert sequences == list(range(len(sequences)))  # everything before the cut
    tiny = tmp_path / "tiny"
    tiny.mkdir()
    for keep_metadata in (False, True):
        if keep_metadata:
            (tiny / "metadata.yaml").write_bytes((path / "metadata.yaml").read_bytes())
        for size in range(40):  # cut inside the header or a length field: no exception
            (tiny / "whole.mcap").write_bytes(mcap[:size])
            assert bag_reader.read_bag(tiny).metadata["recovered"]["messages"] == 0


def test_read_bag_decodes_roles_and_legs(tmp_path):
    path = tmp_path / "two"
    writer = bag_writer.BagWriter(path)
    left = writer.add_topic(bag_topics.TopicSpec("/left/hip/torque", "hipwalk_msgs/msg/HipTorque",
                                             True, 1000, "left"))
    joints = writer.add_topic(bag_topics.TopicSpec("/right/joint_states", "sensor_msgs/msg/JointState",
                                               False, 1, "right"))
    writer.start()
    writer.put(left, 5, cdr_samples.hip_torque(0, 0, torque=1.5, theta1d=0, theta1=0, error=0,
                                               dtheta1=0, theta2=0, s=0, phi=0.5, gain=1))
    writer.close()
    bag = bag_reader.read_bag(path)
    assert bag.topics["/left/hip/torque"].leg == "left"
    assert bag.topics["/left/hip/torque"].role == "torque"
    assert bag.topics["/right/joint_states"].leg == "right"
    assert bag.topics["/left/hip/torque"].messages[0].hip_torque_nm == 1.5
    assert bag.topics["/left/hip/torque"].times_ns == [5]
    assert joints == 1
