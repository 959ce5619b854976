"""Tracking metrics of a run from the controllers' messages (no ROS here).

:class:`RunRecord` keeps, per leg, the trajectory controller's state
(``hip/torque``, with the measured knee angle) and the force controller's
state (``hip/force``), aligned by sample, and computes the same metrics as
the offline simulator (:func:`hipwalk_sim.closed_loop.compute_metrics`).
bringup's listener (:mod:`hipwalk_bringup.monitor`) feeds it from the graph,
the report (:mod:`hipwalk_bringup.report`) from a bag, so both print the same
numbers. Only measured quantities exist in the graph, so the error is the
controller's measured theta1 - theta1d, and a knee contact is a measured knee
angle at or beyond the stop.

Sample index and time axis (``time_axis``):

``"sequence"``
    The sim's runs: sample k has sequence k and is at k periods, in both
    timing modes, so a lost first message cannot shift the axis.
``"stamp"``
    The Arduino's runs: its sequence starts wherever its counter was (and
    again at 0 after a reset), but the driver's stamps are exactly one
    period apart and strictly increasing (the Arduino's crystal), so sample
    k is the k-th period after the first stamp heard.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from hipwalk_control.params import Config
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
COUNT_KEYS = ("knee_impacts", "samples")
TIME_AXES = ("sequence", "stamp")

# A measured knee angle this far below the stop ends a contact. Resting on the
# stop, the 10-bit knee reading flickers by a count or two (3 mrad each);
# without hysteresis every flicker would count as an impact.
KNEE_RELEASE_RAD = 0.02


def knee_contact(theta2_rad: np.ndarray, stop_rad: float, release_rad: float) -> np.ndarray:
    """1.0 while the measured knee is on its stop: on at >= stop, off below stop - release.

    Parameters
    ----------
    theta2_rad : ndarray, shape (n,)
        Measured knee angle per sample, rad.
    stop_rad, release_rad : float
        Knee-stop angle and the release hysteresis, rad.

    Returns
    -------
    ndarray, shape (n,)
        1.0 in contact, 0.0 free.
    """
    contact = np.zeros(theta2_rad.size)
    on = False
    for i, value in enumerate(theta2_rad):
        if on and value < stop_rad - release_rad:
            on = False
        elif not on and value >= stop_rad:
            on = True
        contact[i] = on
    return contact


def _stamp_ns(message: Any) -> int:
    stamp = message.header.stamp
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class LegRecord:
    """Messages of one leg, keyed by sample index."""

    def __init__(self) -> None:
        self.torque: dict[int, tuple] = {}
        self.force: dict[int, tuple] = {}
        self.knee: dict[int, float] = {}

    def series(self, period_s: float) -> dict[str, np.ndarray]:
        """Aligned arrays of the samples seen by both controllers (t = index x period)."""
        index = sorted(set(self.torque) & set(self.force))
        torque = np.array([self.torque[k] for k in index]).reshape(-1, 4)
        force = np.array([self.force[k] for k in index]).reshape(-1, 3)
        knee = np.array([self.knee.get(k, math.nan) for k in index])
        return {"sequence": np.array(index), "t": np.array(index, dtype=float) * period_s,
                "theta1d": torque[:, 0], "error": torque[:, 1], "torque": torque[:, 2],
                "s_traj": torque[:, 3], "force_desired": force[:, 0],
                "force_measured": force[:, 1], "s_force": force[:, 2], "theta2": knee}


class RunRecord:
    """What a run's controllers published, per leg, and its metrics.

    Parameters
    ----------
    legs : sequence of str
        Leg namespaces (``['']`` for one leg).
    period_s : float
        Control period, s.
    time_axis : {"sequence", "stamp"}
        How a message's sample index is found (module docstring).
    """

    def __init__(self, legs: Sequence[str], period_s: float, time_axis: str = "sequence") -> None:
        if time_axis not in TIME_AXES:
            raise ValueError(f"time_axis must be one of {TIME_AXES}, got {time_axis!r}")
        self.legs = {leg: LegRecord() for leg in legs}
        self.period_s = period_s
        self._period_ns = round(period_s * 1e9)
        self._time_axis = time_axis
        self._origin_ns: int | None = None  # stamp axis: the first stamp heard, any leg

    def _index(self, message: Any) -> int:
        if self._time_axis == "sequence":
            return int(message.sequence)
        stamp_ns = _stamp_ns(message)
        if self._origin_ns is None:
            self._origin_ns = stamp_ns
        return round((stamp_ns - self._origin_ns) / self._period_ns)

    def on_torque(self, leg: str, msg: Any) -> None:
        """Keep a ``hipwalk_msgs/HipTorque`` of ``leg``."""
        record = self.legs[leg]
        k = self._index(msg)
        record.torque[k] = (msg.theta1_desired_rad, msg.theta1_error_rad, msg.hip_torque_nm,
                            msg.s_radps)
        record.knee[k] = msg.theta2_rad

    def on_force(self, leg: str, msg: Any) -> None:
        """Keep a ``hipwalk_msgs/ForceState`` of ``leg``."""
        self.legs[leg].force[self._index(msg)] = (msg.force_desired_n, msg.force_measured_n,
                                                  msg.s_n)

    def series(self, leg: str, config: Config) -> dict[str, np.ndarray]:
        """The leg's aligned arrays, with ``knee_contact`` (see :meth:`LegRecord.series`)."""
        series = self.legs[leg].series(self.period_s)
        series["knee_contact"] = knee_contact(series["theta2"], config.robot.knee_stop_angle_rad,
                                              KNEE_RELEASE_RAD)
        return series

    def leg_metrics(self, leg: str, config: Config, settle_s: float) -> dict[str, float]:
        """The metrics of ``compute_metrics`` plus ``samples``; empty if nothing was heard."""
        series = self.series(leg, config)
        if series["t"].size == 0:
            return {}
        metrics = compute_metrics(series, settle_s, config.trajectory.boundary_layer_radps,
                                  config.force.boundary_layer_n, config.control.period_s,
                                  config.gait.omega_radps)
        metrics["samples"] = float(series["t"].size)
        return metrics

    def progress(self, duration_s: float) -> str:
        """One line: per leg the newest sample time and the largest error in the last second."""
        parts = []
        for leg, record in self.legs.items():
            items = list(record.torque.items())  # a copy: the spinner thread adds to it
            if not items:
                parts.append(f"{leg or 'leg'}: waiting")
                continue
            newest = max(k for k, _ in items)
            per_second = round(1.0 / self.period_s)
            recent = [abs(v[1]) for k, v in items if k > newest - per_second]
            parts.append(f"{leg or 'leg'}: t = {newest * self.period_s:.1f} s"
                         f"{f' of {duration_s:g}' if duration_s else ''}, "
                         f"max |e| last 1 s = {max(recent):.4f} rad")
        return "; ".join(parts)

    def metrics_table(self, config: Config, settle_s: float) -> str:
        """The metrics of every leg as a markdown table (one column per leg)."""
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
