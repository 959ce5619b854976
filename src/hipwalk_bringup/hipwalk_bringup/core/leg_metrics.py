"""Tracking metrics of a run from the controllers' messages (no ROS here).

:class:`RunRecord` keeps, per leg, the trajectory controller's state
(``hip/torque``, with the measured knee angle) and the force controller's
state (``hip/force``), aligned by sample, and computes the same metrics as
the offline simulator (:func:`hipwalk_sim.core.metrics.compute_metrics`).
bringup's listener (:mod:`hipwalk_bringup.ros.monitor`) feeds it from the graph,
the report (:mod:`hipwalk_bringup.tools.report`) from a bag, so both print the same
numbers (a bag's record keeps every sample, for the figures).
:class:`RunningRecord` computes the same metrics in bounded memory, folding
each second of samples into :class:`hipwalk_sim.core.metrics.TrackingMetrics`
as the run goes: bringup's listener uses it, so that a graph left running
until Ctrl-C does not grow. Only measured quantities exist in the graph, so the error is the
controller's measured theta1 - theta1d, and a knee contact is a measured knee
angle at or beyond the stop, with hysteresis (:func:`hipwalk_sim.core.metrics.knee_contact`);
a knee impact is defined once, in :func:`hipwalk_sim.core.metrics.knee_impact`.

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
import threading
from collections import deque
from typing import Any, Sequence

import numpy as np

from hipwalk_control.core import stamps
from hipwalk_control.core.params import Config
from hipwalk_control.core.gaits import gait_kernel_args
from hipwalk_sim.core.metrics import KNEE_RELEASE_RAD, TrackingMetrics, compute_metrics, knee_contact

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



def gait_peaks(config: Config) -> tuple[float, float, np.ndarray]:
    """(amplitude_rad, omega_radps, shape) of the run's gait, for the metrics' peaks of theta1d."""
    return gait_kernel_args(config.gait)


def _torque_values(msg: Any) -> tuple[float, float, float, float]:
    """theta1d, error, torque, s_traj of a ``hipwalk_msgs/HipTorque``."""
    return (msg.theta1_desired_rad, msg.theta1_error_rad, msg.hip_torque_nm, msg.s_radps)


def _force_values(msg: Any) -> tuple[float, float, float, float]:
    """force_desired, force_measured, s_force, valve_saturated of a ``hipwalk_msgs/ForceState``."""
    return (msg.force_desired_n, msg.force_measured_n, msg.s_n, float(msg.valve_saturated))


class SampleIndex:
    """A message's sample index on the run's time axis (module docstring)."""

    def __init__(self, period_s: float, time_axis: str = "sequence") -> None:
        if time_axis not in TIME_AXES:
            raise ValueError(f"time_axis must be one of {TIME_AXES}, got {time_axis!r}")
        self._period_ns = round(period_s * 1e9)
        self._time_axis = time_axis
        self._origin_ns: int | None = None  # stamp axis: the first stamp heard, any leg

    def __call__(self, message: Any) -> int:
        if self._time_axis == "sequence":
            return int(message.sequence)
        stamp_ns = stamps.stamp_ns(message.header.stamp)
        if self._origin_ns is None:
            self._origin_ns = stamp_ns
        return round((stamp_ns - self._origin_ns) / self._period_ns)


class LegRecord:
    """Messages of one leg, keyed by sample index."""

    def __init__(self) -> None:
        self.torque: dict[int, tuple] = {}
        self.force: dict[int, tuple] = {}
        self.knee: dict[int, float] = {}

    def series(self, period_s: float, below: float = math.inf) -> dict[str, np.ndarray]:
        """Aligned arrays of the samples seen by both controllers (t = index x period).

        Only the samples with index < ``below``.
        """
        index = sorted(k for k in set(self.torque) & set(self.force) if k < below)
        torque = np.array([self.torque[k] for k in index]).reshape(-1, 4)
        force = np.array([self.force[k] for k in index]).reshape(-1, 4)
        knee = np.array([self.knee.get(k, math.nan) for k in index])
        return {"sequence": np.array(index), "t": np.array(index, dtype=float) * period_s,
                "theta1d": torque[:, 0], "error": torque[:, 1], "torque": torque[:, 2],
                "s_traj": torque[:, 3], "force_desired": force[:, 0],
                "force_measured": force[:, 1], "s_force": force[:, 2],
                "valve_saturated": force[:, 3], "theta2": knee}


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
        self._index = SampleIndex(period_s, time_axis)
        self.legs = {leg: LegRecord() for leg in legs}
        self.period_s = period_s

    def on_torque(self, leg: str, msg: Any) -> None:
        """Keep a ``hipwalk_msgs/HipTorque`` of ``leg``."""
        record = self.legs[leg]
        k = self._index(msg)
        record.torque[k] = _torque_values(msg)
        record.knee[k] = msg.theta2_rad

    def on_force(self, leg: str, msg: Any) -> None:
        """Keep a ``hipwalk_msgs/ForceState`` of ``leg``."""
        self.legs[leg].force[self._index(msg)] = _force_values(msg)

    def series(self, leg: str, config: Config) -> dict[str, np.ndarray]:
        """The leg's aligned arrays, with ``knee_contact`` (see :meth:`LegRecord.series`)."""
        series = self.legs[leg].series(self.period_s)
        series["knee_contact"] = knee_contact(series["theta2"], config.robot.knee_stop_angle_rad,
                                              KNEE_RELEASE_RAD)
        return series

    def leg_metrics(self, leg: str, config: Config, settle_s: float) -> dict[str, float]:
        """The metrics of :func:`~hipwalk_sim.core.metrics.compute_metrics` plus ``samples``.

        Empty if nothing was heard.
        """
        series = self.series(leg, config)
        if series["t"].size == 0:
            return {}
        amplitude, omega, shape = gait_peaks(config)
        metrics = compute_metrics(series, settle_s, config.trajectory.boundary_layer_radps,
                                  config.force.boundary_layer_n, config.control.period_s,
                                  omega, amplitude, shape, config.limits.hip_torque_nm)
        metrics["samples"] = float(series["t"].size)
        return metrics

    def metrics_table(self, config: Config, settle_s: float) -> str:
        """The metrics of every leg as a markdown table (one column per leg)."""
        return metrics_table({leg: self.leg_metrics(leg, config, settle_s) for leg in self.legs},
                             config.gait.name, settle_s)


class _RunningLeg:
    """One leg of a :class:`RunningRecord`: the samples not folded yet, and the sums."""

    def __init__(self, metrics: TrackingMetrics, block: int) -> None:
        self.pending = LegRecord()
        self.metrics = metrics
        self.folded_below = 0          # every sample index below this is folded (or lost)
        self.newest = -1
        self.newest_torque = -1        # the newest sample index heard on each topic
        self.newest_force = -1
        self.newest_moving = -1        # the newest sample index whose theta1d is not 0
        self.samples = 0
        self.late = 0                  # messages that came after their sample was folded
        self.knee_on = False
        self.recent_errors: deque[tuple[int, float]] = deque(maxlen=block)


class RunningRecord:
    """The metrics of :class:`RunRecord`, in memory that does not grow with the run.

    Samples are kept by index for one block (``block_s``) after a newer
    block has begun, so that a leg's two topics and reordered messages meet;
    then the block is folded, in index order, into the leg's
    :class:`~hipwalk_sim.core.metrics.TrackingMetrics` and dropped. Block
    boundaries are fixed sample indices, so a run gives the same numbers
    whatever the timing of its messages. A message of an already folded
    sample (over one block late) is counted in ``late`` and ignored.

    Parameters
    ----------
    legs : sequence of str
        Leg namespaces (``['']`` for one leg).
    config : Config
        The run's configuration (period, gait, boundary layers, knee stop).
    settle_s : float
        Settling time of the metrics, s.
    time_axis : {"sequence", "stamp"}
        How a message's sample index is found (module docstring).
    block_s : float
        Length of a block, s (also the window of :meth:`progress`).
    """

    def __init__(self, legs: Sequence[str], config: Config, settle_s: float,
                 time_axis: str = "sequence", block_s: float = 1.0) -> None:
        self.period_s = config.control.period_s
        self._index = SampleIndex(self.period_s, time_axis)
        self._config, self._settle_s = config, settle_s
        self._block = max(1, round(block_s / self.period_s))
        self._lock = threading.Lock()  # messages arrive on the spinner, progress on the watcher
        self.legs = {leg: _RunningLeg(self._new_metrics(), self._block) for leg in legs}

    def _new_metrics(self) -> TrackingMetrics:
        config = self._config
        amplitude, omega, shape = gait_peaks(config)
        return TrackingMetrics(self._settle_s, config.trajectory.boundary_layer_radps,
                               config.force.boundary_layer_n, self.period_s, omega, amplitude,
                               shape, config.limits.hip_torque_nm)

    def pending_samples(self, leg: str) -> int:
        """Sample indices held for ``leg`` (at most about two blocks)."""
        pending = self.legs[leg].pending
        return len(set(pending.torque) | set(pending.force))

    def late(self, leg: str) -> int:
        """Messages of ``leg`` that arrived after their sample was folded."""
        return self.legs[leg].late

    def _accept(self, state: _RunningLeg, k: int) -> bool:
        if k < state.folded_below:
            state.late += 1
            return False
        if k > state.newest:
            state.newest = k
            # Fold every block older than the one before the newest sample's.
            below = (k // self._block - 1) * self._block
            if below > state.folded_below:
                self._fold(state, below)
        return True

    def _fold(self, state: _RunningLeg, below: float) -> None:
        series = state.pending.series(self.period_s, below)
        if series["t"].size:
            series["knee_contact"] = knee_contact(series["theta2"],
                                                  self._config.robot.knee_stop_angle_rad,
                                                  KNEE_RELEASE_RAD, state.knee_on)
            state.knee_on = bool(series["knee_contact"][-1])
            state.metrics.add(series)
            state.samples += int(series["t"].size)
        for table in (state.pending.torque, state.pending.force, state.pending.knee):
            for k in [k for k in table if k < below]:
                del table[k]  # unpaired samples too: they never enter the metrics
        if math.isfinite(below):
            state.folded_below = int(below)

    def on_torque(self, leg: str, msg: Any) -> None:
        """Take a ``hipwalk_msgs/HipTorque`` of ``leg``."""
        with self._lock:
            state = self.legs[leg]
            k = self._index(msg)
            state.newest_torque = max(state.newest_torque, k)
            if msg.theta1_desired_rad != 0.0:
                state.newest_moving = max(state.newest_moving, k)
            if self._accept(state, k):
                state.pending.torque[k] = _torque_values(msg)
                state.pending.knee[k] = msg.theta2_rad
                state.recent_errors.append((k, msg.theta1_error_rad))

    def on_force(self, leg: str, msg: Any) -> None:
        """Take a ``hipwalk_msgs/ForceState`` of ``leg``."""
        with self._lock:
            state = self.legs[leg]
            k = self._index(msg)
            state.newest_force = max(state.newest_force, k)
            if self._accept(state, k):
                state.pending.force[k] = _force_values(msg)

    def newest_heard(self) -> int:
        """The newest sample index whose torque and force have come for every leg (-1: none)."""
        with self._lock:
            return min(min(state.newest_torque, state.newest_force)
                       for state in self.legs.values())

    def heard_through(self, index: int) -> bool:
        """Every leg's torque and force of sample ``index`` (or a later one) have come."""
        with self._lock:
            return all(min(state.newest_torque, state.newest_force) >= index
                       for state in self.legs.values())

    def gait_at_rest(self, samples: int) -> bool:
        """Every leg's torque of ``samples`` samples after its last nonzero theta1d has come
        (a ramped-down gait asks for exactly 0 rad): a state of the legs, read from the
        samples themselves, whatever this listener's lag behind the controllers."""
        with self._lock:
            return all(state.newest_torque - state.newest_moving >= samples
                       for state in self.legs.values())

    def last_index(self, duration_s: float) -> int:
        """The index of the last sample of a run of ``duration_s`` (the sim's count)."""
        period_ns = round(self.period_s * 1e9)
        return -(-round(duration_s * 1e9) // period_ns) - 1

    def leg_metrics(self, leg: str) -> dict[str, float]:
        """The leg's metrics so far plus ``samples`` (all held samples folded); empty if none.

        Folding what is held ends the run for that leg: call it once, at the end.
        """
        with self._lock:
            state = self.legs[leg]
            self._fold(state, math.inf)
            state.folded_below = state.newest + 1
            if not state.samples:
                return {}
            metrics = state.metrics.result()
            metrics["samples"] = float(state.samples)
            return metrics

    def progress(self, duration_s: float) -> str:
        """One line: per leg the newest sample time and the largest error in the last second."""
        with self._lock:
            latest = {leg: list(state.recent_errors) for leg, state in self.legs.items()}
        return progress_line(latest, self.period_s, duration_s)

    def metrics_table(self) -> str:
        """The metrics of every leg as a markdown table (one column per leg); ends the run."""
        return metrics_table({leg: self.leg_metrics(leg) for leg in self.legs},
                             self._config.gait.name, self._settle_s)


def progress_line(latest: dict[str, list[tuple[int, float]]], period_s: float,
                  duration_s: float) -> str:
    """Per leg the newest sample time and the largest |error| in the second before it.

    Parameters
    ----------
    latest : dict of str -> list of (int, float)
        Per leg, (sample index, theta1 error in rad) of the recent samples.
    period_s, duration_s : float
        Control period and the run's duration (0: until Ctrl-C), s.
    """
    parts = []
    per_second = round(1.0 / period_s)
    for leg, items in latest.items():
        if not items:
            parts.append(f"{leg or 'leg'}: waiting")
            continue
        newest = max(k for k, _ in items)
        recent = [abs(e) for k, e in items if k > newest - per_second]
        parts.append(f"{leg or 'leg'}: t = {newest * period_s:.1f} s"
                     f"{f' of {duration_s:g}' if duration_s else ''}, "
                     f"max |e| last 1 s = {max(recent):.4f} rad")
    return "; ".join(parts)


def metrics_table(metrics: dict[str, dict[str, float]], gait_name: str, settle_s: float) -> str:
    """Per-leg metrics (``{leg: metrics}``) as a markdown table, one column per leg."""
    legs = list(metrics)
    header = "| metric | " + " | ".join(leg or "leg" for leg in legs) + " |"
    lines = [f"Tracking metrics, gait {gait_name}, after {settle_s:g} s settling "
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
