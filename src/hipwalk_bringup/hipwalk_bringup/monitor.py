"""Monitor: bringup's listener of the controllers' messages.

It subscribes every leg's ``hip/torque`` and ``hip/force`` and hands each
message to a :class:`hipwalk_bringup.leg_metrics.RunningRecord`, which aligns
them by sample and computes the metrics (the same as the offline
simulator's and the report's) as the run goes, in bounded memory.
"""
from __future__ import annotations

from rclpy.node import Node

from hipwalk_bringup.leg_metrics import RunningRecord
from hipwalk_control import topics
from hipwalk_control.params import Config
from hipwalk_msgs.msg import ForceState, HipTorque


class Monitor(Node):
    """Subscribes every leg's controller state topics into ``self.record``."""

    def __init__(self, legs: list[str], config: Config, settle_s: float,
                 time_axis: str = "sequence") -> None:
        super().__init__("bringup_monitor")
        self.record = RunningRecord(legs, config, settle_s, time_axis)
        self._controller_subs = []
        for leg in legs:
            self._controller_subs.append(self.create_subscription(
                HipTorque, topics.leg_topic(leg, topics.TORQUE),
                lambda m, l=leg: self.record.on_torque(l, m), topics.STATE_QOS))
            self._controller_subs.append(self.create_subscription(
                ForceState, topics.leg_topic(leg, topics.FORCE),
                lambda m, l=leg: self.record.on_force(l, m), topics.STATE_QOS))

    def connected(self) -> bool:
        """Every controller topic of every leg has its publisher."""
        return all(sub.get_publisher_count() > 0 for sub in self._controller_subs)
