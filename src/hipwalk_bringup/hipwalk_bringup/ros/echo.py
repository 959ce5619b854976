"""echo: print a topic's messages as YAML, for machines without the ros2 CLI.

    echo /hip/force                 # type found from the graph
    echo /hip/force --count 5
    echo /left/hip/torque --type hipwalk_msgs/msg/HipTorque

On a full ROS 2 install, ``ros2 topic echo /hip/force`` does the same. The
subscription is best effort, which matches reliable and best-effort
publishers alike.
"""
from __future__ import annotations

import importlib
import sys
import time

import rclpy
import yaml
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from hipwalk_control.core import cli
from hipwalk_control.ros.spin import run_node


def message_class(type_name: str) -> type:
    """``pkg/msg/Name`` (or ``pkg/Name``) -> the Python message class."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3:
        raise ValueError(f"not a message type: {type_name!r} (expected pkg/msg/Name)")
    module = importlib.import_module(f"{parts[0]}.{parts[1]}")
    return getattr(module, parts[2])


def to_plain(message: object) -> object:
    """A message as nested dicts/lists of plain values (field order kept)."""
    if hasattr(message, "get_fields_and_field_types"):
        return {name: to_plain(getattr(message, name))
                for name in message.get_fields_and_field_types()}
    if isinstance(message, (list, tuple)) or type(message).__name__ == "ndarray":
        return [to_plain(item) for item in message]
    if isinstance(message, (bytes, bytearray)):
        return list(message)
    return message


class EchoNode(Node):
    """Subscribes one topic and prints each message as a YAML document."""

    def __init__(self, topic: str, type_name: str | None, count: int, wait_s: float) -> None:
        super().__init__("hipwalk_echo")
        self.exit_code = 0
        self.done = False
        self._remaining = count
        self._topic = topic
        if type_name is None:
            type_name = self._discover(topic, wait_s)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                         reliability=ReliabilityPolicy.BEST_EFFORT)
        self.create_subscription(message_class(type_name), topic, self._print, qos)

    def _discover(self, topic: str, wait_s: float) -> str:
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            for name, types in self.get_topic_names_and_types():
                if name == topic and types:
                    return types[0]
            time.sleep(0.1)
        raise ValueError(f"topic {topic} not found within {wait_s:.0f} s; give --type")

    def _print(self, message: object) -> None:
        sys.stdout.write(yaml.safe_dump(to_plain(message), sort_keys=False,
                                        default_flow_style=False))
        sys.stdout.write("---\n")
        sys.stdout.flush()
        if self._remaining > 0:
            self._remaining -= 1
            if self._remaining == 0:
                self.done = True  # the spin loop ends the program


def main(args: list[str] | None = None) -> int:
    parser = cli.ArgumentParser(prog="echo", description=__doc__.splitlines()[0])
    parser.add_argument("topic", help="topic name, e.g. /hip/force")
    parser.add_argument("--type", dest="type_name", help="message type, e.g. hipwalk_msgs/msg/ForceState")
    parser.add_argument("--count", type=int, default=0,
                        help="exit after this many messages (0: run until Ctrl-C)")
    parser.add_argument("--wait", type=float, default=10.0, help="seconds to wait for the topic to appear")
    ros_args = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    options = parser.parse_args(ros_args)

    return run_node(lambda: EchoNode(options.topic, options.type_name, options.count, options.wait),
                    "echo", args)


if __name__ == "__main__":
    raise SystemExit(main())
