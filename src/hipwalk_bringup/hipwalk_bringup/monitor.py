"""Monitor: bringup's listener that turns controller messages into metrics.

It records, per leg, the trajectory controller's state (``hip/torque``, with
the measured knee angle) and the force controller's state (``hip/force``),
aligned by sample sequence, and computes the same metrics as the
offline simulator (:func:`hipwalk_sim.closed_loop.compute_metrics`). Only
measured quantities exist in the graph, so the error is the controller's
measured theta1 - theta1d and a knee contact is a measured knee angle at or
beyond the stop.
"""
from __future__ import annotations

import math

import numpy as np
from rclpy.node import Node

from hipwalk_control import topics
from hipwalk_control.params import Config
from hipwalk_msgs.msg import ForceState, HipTorque
from hipwalk_sim.closed_loop import compute_metrics

TABLE_ROWS = (
    ("rms_error_rad", "RMS theta1 error after settling", "rad"),
    ("max_error_rad", "max |theta1 error| after settling", "rad"),
    ("rms_force_error_n", "RMS force error", "N"),
    ("peak_torque_nm", "peak hip torque", "N m"),
    ("t_reach_traj_s", "trajectory s enters its layer", "s"),
    ("t_reach_force_s", "force s enters its layer", "s"),
    ("error_pos_peak_rad", "|error| at positive peaks", "rad"),
    ("error_neg_peak_rad", "|error| at negative peaks", "rad"),
    ("knee_impacts", "knee-stop impacts", ""),
)


# A measured knee angle this far below the stop ends a contact. Resting on the
# stop, the 10-bit knee reading flickers by a count or two (3 mrad each);
# without hysteresis every flicker would count as an impact.
KNEE_RELEASE_RAD = 0.02


def knee_contact(theta2_rad: np.ndarray, stop_rad: float, release_rad: float) -> np.ndarray:
    """1.0 while the measured knee is on its stop: on at >= stop, off below stop - release."""
    contact = np.zeros(theta2_rad.size)
    on = False
    for i, value in enumerate(theta2_rad):
        if on and value < stop_rad - release_rad:
            on = False
        elif not on and value >= stop_rad:
            on = True
        contact[i] = on
    return contact


COUNT_KEYS = ("knee_impacts", "samples")


class LegRecord:
    """Messages of one leg, keyed by sample sequence."""

    def __init__(self) -> None:
        self.torque: dict[int, tuple] = {}
        self.force: dict[int, tuple] = {}
        self.knee: dict[int, float] = {}

    def series(self) -> dict[str, np.ndarray]:
        """Aligned arrays of the samples seen by both controllers."""
        seqs = sorted(set(self.torque) & set(self.force))
        torque = np.array([self.torque[k] for k in seqs]).reshape(-1, 5)
        force = np.array([self.force[k] for k in seqs]).reshape(-1, 3)
        knee = np.array([self.knee.get(k, math.nan) for k in seqs])
        return {"sequence": np.array(seqs), "t": torque[:, 0], "theta1d": torque[:, 1],
                "error": torque[:, 2], "torque": torque[:, 3], "s_traj": torque[:, 4],
                "force_desired": force[:, 0], "force_measured": force[:, 1],
                "s_force": force[:, 2], "theta2": knee}


class Monitor(Node):
    """Subscribes every leg's controller state and sensor topics."""

    def __init__(self, legs: list[str], period_s: float) -> None:
        super().__init__("bringup_monitor")
        self.legs = {leg: LegRecord() for leg in legs}
        self.period_s = period_s
        self._controller_subs = []
        for leg, record in self.legs.items():
            self._controller_subs.append(self.create_subscription(
                HipTorque, topics.leg_topic(leg, topics.TORQUE),
                lambda m, l=leg: self._on_torque(l, m), topics.STATE_QOS))
            self._controller_subs.append(self.create_subscription(
                ForceState, topics.leg_topic(leg, topics.FORCE),
                lambda m, r=record: self._on_force(r, m), topics.STATE_QOS))

    def connected(self) -> bool:
        """Every controller topic of every leg has its publisher."""
        return all(sub.get_publisher_count() > 0 for sub in self._controller_subs)

    def _on_torque(self, leg: str, msg: HipTorque) -> None:
        record = self.legs[leg]
        # Sample time from the sequence (sample k is at k periods in both timing
        # modes), so a lost first message cannot shift the time axis.
        record.torque[msg.sequence] = (msg.sequence * self.period_s, msg.theta1_desired_rad,
                                       msg.theta1_error_rad, msg.hip_torque_nm, msg.s_radps)
        record.knee[msg.sequence] = msg.theta2_rad

    @staticmethod
    def _on_force(record: LegRecord, msg: ForceState) -> None:
        record.force[msg.sequence] = (msg.force_desired_n, msg.force_measured_n, msg.s_n)

    def progress(self, duration_s: float) -> str:
        parts = []
        for leg, record in self.legs.items():
            if not record.torque:
                parts.append(f"{leg or 'leg'}: waiting")
                continue
            items = list(record.torque.items())  # a copy: the spinner thread adds to it
            newest = max(k for k, _ in items)
            last = record.torque[newest]
            recent = [abs(v[2]) for k, v in items if k > newest - 1000]
            parts.append(f"{leg or 'leg'}: t = {last[0]:.1f} s"
                         f"{f' of {duration_s:g}' if duration_s else ''}, "
                         f"max |e| last 1 s = {max(recent):.4f} rad")
        return "; ".join(parts)

    def leg_metrics(self, leg: str, config: Config, settle_s: float) -> dict[str, float]:
        series = self.legs[leg].series()
        if series["t"].size == 0:
            return {}
        series["knee_contact"] = knee_contact(series["theta2"], config.robot.knee_stop_angle_rad,
                                              KNEE_RELEASE_RAD)
        metrics = compute_metrics(series, settle_s, config.trajectory.boundary_layer_radps,
                                  config.force.boundary_layer_n, config.control.period_s,
                                  config.gait.omega_radps)
        metrics["samples"] = float(series["t"].size)
        return metrics

    def metrics_table(self, config: Config, settle_s: float) -> str:
        legs = list(self.legs)
        metrics = {leg: self.leg_metrics(leg, config, settle_s) for leg in legs}
        header = "| metric | " + " | ".join(leg or "leg" for leg in legs) + " |"
        lines = [f"Tracking metrics, gait {config.gait.name}, after {settle_s:g} s settling "
                 f"(measured theta1):", header, "|---|" + "---|" * len(legs)]
        for key, label, unit in TABLE_ROWS + (("samples", "samples received", ""),):
            cells = []
            for leg in legs:
                value = metrics[leg].get(key, math.nan)
                if not math.isfinite(value):
                    cells.append("n/a")
                elif key in COUNT_KEYS:
                    cells.append(str(int(value)))
                else:
                    cells.append(f"{value:.4g}")
            lines.append(f"| {label}{f' ({unit})' if unit else ''} | " + " | ".join(cells) + " |")
        return "\n".join(lines)
