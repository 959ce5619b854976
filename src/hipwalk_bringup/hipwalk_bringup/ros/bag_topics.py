"""The topics of a hipwalk graph a recorder can record: legs, roles, what to subscribe. No ROS in here."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence


#: The role of a topic in a leg's graph, from its message type (names may be remapped).
ROLE_OF_TYPE = {
    "hipwalk_msgs/msg/HipSensors": "sensors",
    "sensor_msgs/msg/JointState": "joint_states",
    "hipwalk_msgs/msg/HipTorque": "torque",
    "hipwalk_msgs/msg/ForceState": "force",
    "hipwalk_msgs/msg/ValveCommand": "valve_command",
    "rosgraph_msgs/msg/Clock": "clock",
}


def leg_names(n_legs: int) -> list[str]:
    """Leg namespaces: ``['']`` for one leg (un-namespaced), ``['left', 'right']`` for two."""
    if n_legs == 1:
        return [""]
    if n_legs == 2:
        return ["left", "right"]
    raise ValueError(f"number of legs must be 1 or 2, got {n_legs!r}")


@dataclass(frozen=True)
class TopicSpec:
    """One topic to record, with the QoS its publisher offers.

    Attributes
    ----------
    name : str
        Absolute topic name (``/left/hip/torque``).
    msgtype : str
        ``pkg/msg/Name``.
    reliable : bool
        The publisher is reliable (else best effort); the recorder matches it.
    depth : int
        The publisher's history depth (recorded as the offered QoS).
    leg : str or None
        The leg namespace ('' for the single leg), None for graph-wide topics (``/clock``).
    """

    name: str
    msgtype: str
    reliable: bool
    depth: int
    leg: str | None = None

    @property
    def role(self) -> str | None:
        return ROLE_OF_TYPE.get(self.msgtype)


def graph_topics(legs: Sequence[str], per_leg: Iterable[tuple[str, str, bool, int]],
                 shared: Iterable[tuple[str, str, bool, int]] = ()) -> list[TopicSpec]:
    """Every topic of the graph: each per-leg topic under each leg namespace, then the shared ones.

    Parameters
    ----------
    legs
        Leg namespaces (:func:`leg_names`).
    per_leg
        ``(relative name, msgtype, reliable, depth)`` of each leg topic (``hip/sensors``).
    shared
        ``(absolute name, msgtype, reliable, depth)`` of graph-wide topics (``/clock``).
    """
    per_leg = list(per_leg)
    specs = [TopicSpec(f"/{leg}/{name}" if leg else f"/{name}", msgtype, reliable, depth, leg)
             for leg in legs for name, msgtype, reliable, depth in per_leg]
    specs += [TopicSpec(name, msgtype, reliable, depth, None)
              for name, msgtype, reliable, depth in shared]
    return specs


def select_topics(available: Sequence[TopicSpec], requested: Sequence[str] | None
                  ) -> tuple[list[TopicSpec], list[str]]:
    """The requested topics (all when ``requested`` is empty or None).

    Returns the known specs in the order requested and the requested names
    that are not among ``available`` (the recorder looks those up on the
    graph). A name without a leading slash is taken as absolute.
    """
    if not requested:
        return list(available), []
    by_name = {spec.name: spec for spec in available}
    chosen: list[TopicSpec] = []
    unknown: list[str] = []
    for name in requested:
        name = name if name.startswith("/") else "/" + name
        if name in by_name:
            if by_name[name] not in chosen:
                chosen.append(by_name[name])
        elif name not in unknown:
            unknown.append(name)
    return chosen, unknown
