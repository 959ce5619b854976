"""A recorded run read back from its bag: configuration, arrays, metrics, topic statistics.

The metrics are bringup's (:mod:`hipwalk_bringup.core.leg_metrics`: the same
record of the messages and :func:`hipwalk_sim.core.metrics.compute_metrics`),
from the configuration the run used (stored in the bag by the recorder);
:mod:`hipwalk_bringup.tools.report` makes the tables and figures of them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hipwalk_bringup.ros import bag_reader
from hipwalk_bringup.core.leg_metrics import RunRecord
from hipwalk_control.core import params as P
from hipwalk_control.core.config import config_from_sections, read_schema
from hipwalk_control.core.stamps import stamp_ns
from hipwalk_control.ros.config_location import config_dir


def config_from_bag(bag: bag_reader.Bag, gait: str | None = None) -> tuple[P.Config, list[str]]:
    """The configuration of the run (recorded by the recorder) and the keys that no longer exist.

    Bags without it (recorded by another tool) get the current YAML; ``gait``
    overrides the gait in either case.
    """
    directory = config_dir()
    sections = P.load_sections([directory / name for name in P.CONFIG_FILES])
    ignored = []
    for key, value in (bag.custom_json("hipwalk.config") or {}).items():
        try:
            P.apply_override(sections, key, value)
        except P.ConfigError:
            ignored.append(key)
    if gait is None and not bag.custom_json("hipwalk.config"):
        gait = bag.custom_data.get("hipwalk.gait")
    if gait:
        P.apply_override(sections, "gait.name", gait)
    return config_from_sections(sections, read_schema(directory)), ignored


def _stamp_s(message: Any) -> float | None:
    stamp = getattr(getattr(message, "header", None), "stamp", None)
    if stamp is None:
        stamp = getattr(message, "clock", None)  # rosgraph_msgs/Clock
    if stamp is None:
        return None
    return stamp_ns(stamp) * 1e-9


def topic_statistics(topic: bag_reader.TopicData, reception: dict | None = None) -> dict[str, Any]:
    """Messages, rates and gaps of one recorded topic.

    Keys: ``messages``; ``rate_hz`` and ``max_gap_ms`` over the reception
    times (the recorder's wall clock); ``stamp_rate_hz`` and
    ``max_stamp_gap_ms`` over the message stamps (sample time: simulated
    time in lockstep); ``missing`` (sequence numbers absent between the
    first and the last, or for unsequenced stamped topics whole periods
    absent from the stamps) and ``duplicates``; ``lost_by_recorder``
    (publication numbers the recorder never received, None if unknown).
    """
    n = len(topic.times_ns)
    out: dict[str, Any] = {"type": topic.msgtype, "messages": n}
    t = np.asarray(topic.times_ns, dtype=np.int64)
    if n > 1 and t[-1] > t[0]:
        out["rate_hz"] = (n - 1) / ((t[-1] - t[0]) * 1e-9)
        out["max_gap_ms"] = float(np.max(np.diff(np.sort(t)))) * 1e-6
    else:
        out["rate_hz"] = out["max_gap_ms"] = math.nan
    out["stamp_rate_hz"] = out["max_stamp_gap_ms"] = math.nan
    out["missing"] = out["duplicates"] = None
    if n and hasattr(topic.messages[0], "sequence"):
        seqs = np.array([m.sequence for m in topic.messages], dtype=np.int64)
        unique = np.unique(seqs)
        out["missing"] = int(unique[-1] - unique[0] + 1 - unique.size)
        out["duplicates"] = int(n - unique.size)
        out["first_sequence"], out["last_sequence"] = int(unique[0]), int(unique[-1])
    stamps = [_stamp_s(m) for m in topic.messages]
    if n and stamps[0] is not None:
        s = np.unique(np.array(stamps))
        if s.size > 1:
            steps = np.diff(s)
            out["stamp_rate_hz"] = (s.size - 1) / (s[-1] - s[0])
            out["max_stamp_gap_ms"] = float(np.max(steps)) * 1e3
            if out["missing"] is None:
                period = float(np.median(steps))
                out["missing"] = int(np.sum(np.maximum(np.round(steps / period) - 1.0, 0.0)))
                out["duplicates"] = int(n - s.size)
    out["lost_by_recorder"] = None
    if reception and reception.get("ordered"):
        out["lost_by_recorder"] = int(reception["lost_between"]) + int(
            reception["missed_before_first"])
    return out


@dataclass
class Run:
    """One bag, read and evaluated."""

    path: Path
    label: str
    gait: str
    legs: list[str]
    config: P.Config
    settle_s: float
    series: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    topics: dict[str, dict[str, Any]] = field(default_factory=dict)
    topic_legs: dict[str, str | None] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: What reading left out of a bag that was not closed (one sentence; '' for a closed one)
    #: and whether bytes of its file were cut (a damaged file: ``report`` exits 2).
    damage: str = ""
    cut: bool = False

    def column(self, leg: str, many: bool) -> str:
        """Column title of a leg: the run's label, with the leg for two legs."""
        name = self.label if many else ""
        if leg:
            name = f"{name} {leg}".strip()
        return name or "leg"


def time_axis_of(bag: bag_reader.Bag) -> str:
    """``"stamp"`` for a run on the Arduino (its sequence is its counter), else ``"sequence"``."""
    return "stamp" if bag.custom_data.get("hipwalk.timing") == "hardware" else "sequence"


def bag_damage(bag: bag_reader.Bag) -> tuple[str, bool]:
    """What reading ``bag`` left out, in one sentence, and whether its file was cut.

    ('', False) for a closed bag. A bag read record by record
    (:func:`hipwalk_bringup.ros.bag_reader.read_unfinished`) is either one whose
    recording was killed (no metadata.yaml, the file ends after a complete
    chunk: nothing on disk is cut, what the recorder held in memory is not in
    it) or a cut file (a record cut short, or a metadata.yaml whose MCAP lost
    its summary).
    """
    recovered = bag.metadata.get("recovered")
    if recovered is None:
        return "", False
    expected = bag.metadata.get("message_count")  # metadata.yaml's, when there is one
    chunks = recovered.get("chunks", 0)
    read = (f"read {recovered['messages']}" + (f" of {expected}" if expected is not None else "")
            + f" messages ({chunks} complete chunk{'' if chunks == 1 else 's'}, "
            f"{recovered['decoded_bytes']} of {recovered['file_bytes']} bytes)")
    if not bag.topics:
        return (f"{bag.path}: nothing readable in its .mcap: no channel in its "
                f"{recovered['file_bytes']} bytes ({recovered['stopped']})"), True
    if recovered["lost_bytes"] or recovered["stopped"] != "end of file":
        return (f"{bag.path}: the .mcap is cut short: {read}; its last {recovered['lost_bytes']} "
                f"bytes are a record cut short ({recovered['stopped']})"), True
    if expected is not None:
        return (f"{bag.path}: the .mcap is cut short: {read}; its summary and footer are "
                f"missing"), True
    return (f"{bag.path}: its recording was killed (no metadata.yaml, no MCAP summary): {read}; "
            f"what the recorder had not yet written is not in it"), False


def load_run(path: str | Path, label: str | None = None, settle_s: float = 2.0,
             gait: str | None = None) -> Run:
    """Read a bag and compute its series, metrics and topic statistics."""
    bag = bag_reader.read_bag(path)
    config, ignored = config_from_bag(bag, gait)
    by_leg: dict[str, dict[str, bag_reader.TopicData]] = {}
    for topic in bag.topics.values():
        if topic.leg is not None:
            by_leg.setdefault(topic.leg, {})[topic.role] = topic
    legs = bag.custom_json("hipwalk.legs") or sorted(by_leg)
    run = Run(Path(path), label or bag.custom_data.get("hipwalk.gait") or bag.name,
              config.gait.name, list(legs), config, float(settle_s))
    if ignored:
        run.notes.append(f"configuration keys of the bag unknown today (ignored): "
                         f"{', '.join(ignored)}")
    run.damage, run.cut = bag_damage(bag)
    if run.damage:
        run.notes.append(run.damage)
    record = RunRecord(legs, config.control.period_s, time_axis_of(bag))
    for leg in legs:
        topics = by_leg.get(leg, {})
        for message in getattr(topics.get("torque"), "messages", []):
            record.on_torque(leg, message)
        for message in getattr(topics.get("force"), "messages", []):
            record.on_force(leg, message)
        series = record.series(leg, config)
        if series["t"].size:
            series["theta1"] = series["theta1d"] + series["error"]
            run.series[leg] = series
            run.metrics[leg] = record.leg_metrics(leg, config, settle_s)
        else:
            run.metrics[leg] = {}
            run.notes.append(f"leg {leg or '(single)'}: no hip/torque and hip/force messages")
    reception = bag.custom_json("hipwalk.reception") or {}
    for name, topic in sorted(bag.topics.items()):
        run.topics[name] = topic_statistics(topic, reception.get(name))
        run.topic_legs[name] = topic.leg
    for leg in legs:
        _message_metrics(run, leg, by_leg.get(leg, {}))
    return run


def _message_metrics(run: Run, leg: str, topics: dict[str, bag_reader.TopicData]) -> None:
    metrics = run.metrics.setdefault(leg, {})
    names = [t.name for t in topics.values()]
    sensors = topics.get("sensors")
    metrics["sensor_rate_hz"] = run.topics[sensors.name]["stamp_rate_hz"] if sensors else math.nan
    torque = topics.get("torque")
    if sensors and torque and sensors.messages:
        # Recorded samples without an answer (a sample missing from the bag is the sensors'
        # "missing", not the controllers').
        answered = {m.sequence for m in torque.messages}
        metrics["samples_missed"] = float(len({m.sequence for m in sensors.messages} - answered))
    else:
        metrics["samples_missed"] = math.nan
    lost = [run.topics[n]["lost_by_recorder"] for n in names
            if run.topics[n]["lost_by_recorder"] is not None]
    metrics["lost_by_recorder"] = float(sum(lost)) if lost else math.nan
    gaps = [run.topics[n]["max_gap_ms"] for n in names if math.isfinite(run.topics[n]["max_gap_ms"])]
    metrics["max_reception_gap_ms"] = max(gaps) if gaps else math.nan
