"""Who else publishes a leg's valve command, as its subscriber sees the graph."""
from __future__ import annotations

from rclpy.node import Node

from hipwalk_control.core import safety


#: What the graph says of a publisher whose node it does not know yet.
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def _node_of(info) -> str:
    """The fully qualified node name of a publisher's ``TopicEndpointInfo``."""
    if info.node_name == _UNKNOWN_NODE:
        # Its node's name comes later in discovery than the publisher itself.
        return "(a node not yet named)"
    return f"{info.node_namespace.rstrip('/')}/{info.node_name}"


class WriterWatch:
    """The unexpected publishers of a leg's valve command, as its subscriber sees them.

    The rule is :func:`hipwalk_control.core.safety.unexpected_writers`. Asking the
    graph (``get_publishers_info_by_topic``) costs about 50 us, so
    :meth:`unexpected`, called per command, asks only when the subscription's
    count of matched publishers has changed (a publisher can reach it only
    once matched); :meth:`refresh`, on a timer, asks anyway (a node's name
    can arrive after its publisher in discovery: until then it is
    unexpected, even the leg's own controller, restarted).

    Parameters
    ----------
    node : Node
        The subscribing node.
    subscription : Subscription
        The valve command subscription of one leg.
    expected : str
        The leg's force controller, fully qualified
        (:func:`hipwalk_control.ros.topics.valve_command_writer`).
    """

    def __init__(self, node: Node, subscription, expected: str) -> None:
        self._node = node
        self._subscription = subscription
        self._expected = expected
        self._matched = -1
        self.foreign: list[str] = []

    def unexpected(self) -> list[str]:
        """The unexpected publishers now (fully qualified node names; empty: none)."""
        if self._subscription.get_publisher_count() != self._matched:
            self.refresh()
        return self.foreign

    def refresh(self) -> list[str]:
        """Ask the graph again; the unexpected publishers."""
        matched = self._subscription.get_publisher_count()
        infos = self._node.get_publishers_info_by_topic(self._subscription.topic_name)
        self.foreign = safety.unexpected_writers(map(_node_of, infos), self._expected)
        # The graph may hear of a publisher after it matched: until it has, ask again.
        self._matched = matched if len(infos) >= matched else -1
        return self.foreign
