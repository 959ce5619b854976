"""Tracking metrics of a run, and the one definition of a knee impact.

One implementation, sample by sample (:func:`accumulate`, a compiled
kernel), for every place that judges a run: the offline closed loop feeds it
each control period (:mod:`hipwalk_sim.core.closed_loop`), and recorded
series are fed through :func:`accumulate_series` (:class:`TrackingMetrics`,
:func:`compute_metrics`): bringup's monitor and the report
(:mod:`hipwalk_bringup.core.leg_metrics`). So the same samples give the same
numbers, bit for bit, whichever way they come.

Metric definitions (after the settling time unless said otherwise; the
offline simulator's error is the *true* tracking error theta1 - theta1d,
a recorded graph run's the measured one):

``rms_error_rad``, ``max_error_rad``
    RMS and max |theta1 - theta1d|.
``rms_force_error_n``
    RMS of F_d - F_measured (F_measured = P1 A1 - P2 A2 - Pa Ar from the
    sampled pressures, the force the controller sees).
``peak_torque_nm``
    max |commanded hip torque|.
``t_reach_traj_s``, ``t_reach_force_s``
    Over the whole run: the time of the sample after the last one with |s|
    outside its boundary layer (Phi of gains.yaml); 0 if always inside, NaN
    if outside at the last sample.
``error_pos_peak_rad``, ``error_neg_peak_rad``
    Mean |error| at the positive / negative peaks of theta1d: at each sign
    change of the peak indicator (:func:`peak_indicator`, theta1d's rate
    up to a factor) the one of the two samples where it is smaller. The
    negative peak is the leg swung back, knee locked on its stop
    (docs/MODEL.md §7).
``torque_saturated_share``
    Share of the samples whose commanded |hip torque| is at the torque limit
    (``limits.hip_torque_nm``; 0 where no limit is given).
``valve_saturated_share``
    Share of the samples whose valve command is at its stroke limit
    (``ForceState.valve_saturated``: the force law asks for more flow than the
    valve gives; 0 where the series has no such column).
``knee_impacts``, ``knee_impacts_after_settle``
    Impacts of the knee on its stop (:func:`knee_impact`), over the whole run
    and from the settling time on.
``failed``, ``t_end_s``
    1 if the run stopped early (the offline plant left its physical range)
    and the time reached.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hipwalk_control.core.gaits import shaped_reference
from hipwalk_control.core.kernel import kernel

#: Metrics, in the order of a metrics array.
METRIC_NAMES = (
    "rms_error_rad", "max_error_rad", "rms_force_error_n", "peak_torque_nm",
    "t_reach_traj_s", "t_reach_force_s", "error_pos_peak_rad", "error_neg_peak_rad",
    "knee_impacts", "knee_impacts_after_settle", "failed", "t_end_s", "torque_saturated_share",
    "valve_saturated_share",
)
N_METRICS = len(METRIC_NAMES)

#: A knee off its stop for less than this (s) and back on is still the same impact
#: (see :func:`knee_impact`).
KNEE_MIN_FREE_S = 0.3

#: A measured knee angle this far below the stop ends a contact (rad, see
#: :func:`knee_contact`).
KNEE_RELEASE_RAD = 0.02


class MetricParams(NamedTuple):
    """What the metrics need besides the samples."""

    settle_s: float         # settling time, s
    traj_phi: float         # trajectory SMC boundary layer, rad/s
    force_phi: float        # force SMC boundary layer, N
    knee_min_free_s: float  # KNEE_MIN_FREE_S, s
    torque_limit_nm: float  # |tau| at which the command saturates, N m (inf: none)


def metric_params(settle_s: float, traj_phi: float, force_phi: float,
                  knee_min_free_s: float = KNEE_MIN_FREE_S,
                  torque_limit_nm: float = math.inf) -> MetricParams:
    """:class:`MetricParams` with every field a float (one compiled type)."""
    return MetricParams(float(settle_s), float(traj_phi), float(force_phi),
                        float(knee_min_free_s), float(torque_limit_nm))


# The accumulator: one float64 array, these slots.
(_SAMPLES, _N_SETTLED, _SUM_E2, _MAX_E, _SUM_F2, _PEAK_TAU, _REACH_TRAJ, _OUT_TRAJ,
 _REACH_FORCE, _OUT_FORCE, _POS_SUM, _POS_N, _NEG_SUM, _NEG_N, _IMPACTS, _IMPACTS_SETTLED,
 _PREV_T, _PREV_PEAK, _PREV_ERR, _PREV_TH1D, _PREV_CONTACT, _FREE_SINCE,
 _SATURATED, _VALVE_SATURATED) = range(24)
ACCUMULATOR_SIZE = 24


@kernel
def new_accumulator() -> np.ndarray:
    """A fresh accumulator of :func:`accumulate` (nothing seen yet)."""
    acc = np.zeros(ACCUMULATOR_SIZE)
    acc[_PREV_CONTACT] = -1.0  # no sample yet
    return acc


@kernel
def knee_impact(acc, t_s: float, contact: bool, min_free_s: float) -> bool:
    """Whether the sample at ``t_s`` is a knee impact: THE definition of one.

    A knee impact is a contact onset of the knee with its stop (a sample in
    contact whose previous sample was free) after the knee had been free for
    at least ``min_free_s`` (:data:`KNEE_MIN_FREE_S`, 0.3 s), counted from
    its first free sample to the onset. The first sample of a run is no
    onset: the leg starts at rest (on its stop or free), it has struck
    nothing. A knee free since before the first sample has been free long
    enough.

    Why a minimum free time: the stop is stiff and damped, and a knee that
    strikes it bounces and chatters on it, and leaves it chattering, for up
    to a second: offline runs (paper and hybrid controller, stroll, average,
    brisk, passive, and plant draws of +-20 %) show free intervals of
    1-60 ms within such a cluster at the nominal plant and up to 0.21 s in
    the draws, each a per-sample "contact onset"; the free swing between two
    strikes lasts 0.45-2.2 s (0.6-0.8 s for brisk, 0.54 s for passive).
    Counting every per-sample onset counted each bounce as an impact
    (stroll 31, average 44 after settling in 10 s, for 2 and 4 strikes).
    With 0.3 s, between the two, each strike counts once; the report's
    measured knee angle with hysteresis (:func:`knee_contact`) finds the
    same strikes.

    Parameters
    ----------
    acc : ndarray of float64, shape (ACCUMULATOR_SIZE,)
        The accumulator (:func:`new_accumulator`); its contact memory is updated.
    t_s : float
        Sample time, s (increasing from sample to sample).
    contact : bool
        The knee on its stop at (or in the period after) this sample.
    min_free_s : float
        Minimum free time before an onset, s.

    Returns
    -------
    bool
        True if this sample is an impact.
    """
    previous = acc[_PREV_CONTACT]
    impact = False
    if contact:
        impact = previous == 0.0 and t_s - acc[_FREE_SINCE] >= min_free_s
        acc[_PREV_CONTACT] = 1.0
    else:
        if previous == 1.0:
            acc[_FREE_SINCE] = t_s
        elif previous < 0.0:
            acc[_FREE_SINCE] = -math.inf
        acc[_PREV_CONTACT] = 0.0
    return impact


@kernel
def peak_indicator(t_s: float, amplitude_rad: float, omega_radps: float, shape) -> float:
    """A signal whose sign changes are the peaks of theta1d.

    cos(omega t) for the sine (theta1d = -A sin(omega t)), theta1d' for a
    shaped gait (:func:`hipwalk_control.core.gaits.shaped_reference`; ``shape``
    empty for the sine).
    """
    if shape.shape[0] == 0:
        return math.cos(omega_radps * t_s)
    return shaped_reference(t_s, amplitude_rad, omega_radps, shape)[1]


@kernel
def accumulate(acc, t_s: float, theta1d_rad: float, peak: float, error_rad: float,
               torque_nm: float, s_traj: float, s_force: float, force_desired_n: float,
               force_measured_n: float, valve_saturated: bool, contact: bool,
               params: MetricParams) -> None:
    """Fold one sample into the metrics (module docstring).

    Parameters
    ----------
    acc : ndarray of float64, shape (ACCUMULATOR_SIZE,)
        The accumulator, updated in place.
    t_s : float
        Sample time, s; samples come in time order.
    theta1d_rad, peak, error_rad : float
        Desired hip angle (rad), :func:`peak_indicator` at ``t_s``, tracking error (rad).
    torque_nm, s_traj, s_force : float
        Commanded hip torque (N m), sliding variables (rad/s, N).
    force_desired_n, force_measured_n : float
        Desired and measured cylinder force, N.
    valve_saturated : bool
        The valve command is at its stroke limit.
    contact : bool
        Knee on its stop (:func:`knee_impact`).
    params : MetricParams
    """
    settled = t_s >= params.settle_s
    if acc[_OUT_TRAJ] != 0.0:
        acc[_REACH_TRAJ] = t_s
    acc[_OUT_TRAJ] = 1.0 if abs(s_traj) > params.traj_phi else 0.0
    if acc[_OUT_FORCE] != 0.0:
        acc[_REACH_FORCE] = t_s
    acc[_OUT_FORCE] = 1.0 if abs(s_force) > params.force_phi else 0.0
    if settled:
        acc[_N_SETTLED] += 1.0
        acc[_SUM_E2] += error_rad * error_rad
        if abs(error_rad) > acc[_MAX_E]:
            acc[_MAX_E] = abs(error_rad)
        df = force_desired_n - force_measured_n
        acc[_SUM_F2] += df * df
        if abs(torque_nm) > acc[_PEAK_TAU]:
            acc[_PEAK_TAU] = abs(torque_nm)
        # The controller clips to the limit exactly; the margin absorbs rounding.
        if abs(torque_nm) >= params.torque_limit_nm * (1.0 - 1e-9):
            acc[_SATURATED] += 1.0
        if valve_saturated:
            acc[_VALVE_SATURATED] += 1.0
    if knee_impact(acc, t_s, contact, params.knee_min_free_s):
        acc[_IMPACTS] += 1.0
        if settled:
            acc[_IMPACTS_SETTLED] += 1.0
    previous = acc[_PREV_PEAK]
    if acc[_SAMPLES] > 0.0 and (peak > 0.0) != (previous > 0.0):
        # A peak of theta1d lies between the two samples: take the nearer.
        if abs(peak) <= abs(previous):
            pk_t, pk_err, pk_th1d = t_s, error_rad, theta1d_rad
        else:
            pk_t, pk_err, pk_th1d = acc[_PREV_T], acc[_PREV_ERR], acc[_PREV_TH1D]
        if pk_t >= params.settle_s:
            if pk_th1d > 0.0:
                acc[_POS_SUM] += abs(pk_err)
                acc[_POS_N] += 1.0
            else:
                acc[_NEG_SUM] += abs(pk_err)
                acc[_NEG_N] += 1.0
    acc[_PREV_T] = t_s
    acc[_PREV_PEAK] = peak
    acc[_PREV_ERR] = error_rad
    acc[_PREV_TH1D] = theta1d_rad
    acc[_SAMPLES] += 1.0


@kernel
def metrics_result(acc, failed: float, t_end_s: float, out) -> None:
    """The metrics of :data:`METRIC_NAMES` from an accumulator, into ``out``.

    Parameters
    ----------
    acc : ndarray of float64
        The accumulator.
    failed : float
        1.0 if the run stopped early: the errors then are NaN (meaningless).
    t_end_s : float
        The time reached, s.
    out : ndarray of float64, shape (N_METRICS,)
        Written.
    """
    nan = math.nan
    n = acc[_N_SETTLED]
    out[0] = math.sqrt(acc[_SUM_E2] / n) if n > 0.0 else nan
    out[1] = acc[_MAX_E] if n > 0.0 else nan
    out[2] = math.sqrt(acc[_SUM_F2] / n) if n > 0.0 else nan
    out[3] = acc[_PEAK_TAU] if n > 0.0 else nan
    out[4] = nan if acc[_OUT_TRAJ] != 0.0 else acc[_REACH_TRAJ]
    out[5] = nan if acc[_OUT_FORCE] != 0.0 else acc[_REACH_FORCE]
    out[6] = acc[_POS_SUM] / acc[_POS_N] if acc[_POS_N] > 0.0 else nan
    out[7] = acc[_NEG_SUM] / acc[_NEG_N] if acc[_NEG_N] > 0.0 else nan
    out[8] = acc[_IMPACTS]
    out[9] = acc[_IMPACTS_SETTLED]
    out[10] = failed
    out[11] = t_end_s
    out[12] = acc[_SATURATED] / n if n > 0.0 else nan
    out[13] = acc[_VALVE_SATURATED] / n if n > 0.0 else nan
    if failed != 0.0:
        for i in range(8):
            out[i] = nan
        out[12] = nan
        out[13] = nan


@kernel
def accumulate_series(acc, t, theta1d, error, torque, s_traj, s_force, force_desired,
                      force_measured, valve_saturated, contact, params: MetricParams,
                      amplitude_rad: float,
                      omega_radps: float, shape) -> None:
    """:func:`accumulate` over arrays of consecutive samples (time order), in order.

    ``valve_saturated`` and ``contact`` are non-zero when true; the peak indicator comes
    from the gait
    (:func:`peak_indicator`).
    """
    for i in range(t.shape[0]):
        accumulate(acc, t[i], theta1d[i], peak_indicator(t[i], amplitude_rad, omega_radps, shape),
                   error[i], torque[i], s_traj[i], s_force[i], force_desired[i],
                   force_measured[i], valve_saturated[i] != 0.0, contact[i] != 0.0, params)


def knee_contact(theta2_rad: np.ndarray, stop_rad: float, release_rad: float = KNEE_RELEASE_RAD,
                 on: bool = False) -> np.ndarray:
    """Contact from a *measured* knee angle: on at >= stop, off below stop - release.

    Resting on the stop, the 10-bit knee reading flickers by a count or two
    (3 mrad each) and may sit just below the stop: the hysteresis keeps a
    knee at rest on its stop in contact. (The offline plant knows its true
    contact and needs none.)

    Parameters
    ----------
    theta2_rad : ndarray, shape (n,)
        Measured knee angle per sample, rad.
    stop_rad, release_rad : float
        Knee-stop angle and the release hysteresis, rad.
    on : bool
        In contact before the first sample (the last value of the previous chunk).

    Returns
    -------
    ndarray, shape (n,)
        1.0 in contact, 0.0 free.
    """
    contact = np.zeros(theta2_rad.size)
    for i, value in enumerate(theta2_rad):
        if on and value < stop_rad - release_rad:
            on = False
        elif not on and value >= stop_rad:
            on = True
        contact[i] = on
    return contact


_EMPTY_SHAPE = np.zeros(0)


class TrackingMetrics:
    """The metrics of :data:`METRIC_NAMES` over a series fed in chunks.

    Memory does not grow with the run: each :meth:`add` folds a chunk of
    consecutive samples (in time order) into the accumulator of
    :func:`accumulate`, so any chunking gives the same numbers as one chunk.

    Parameters
    ----------
    settle_s : float
        Settling time, s.
    traj_phi, force_phi : float
        Boundary layers of the trajectory (rad/s) and force (N) SMC.
    period_s : float
        Control period, s.
    omega_radps : float
        Gait frequency, rad/s (the peaks of theta1d).
    amplitude_rad : float
        Gait amplitude, rad (only read with ``shape``).
    shape : ndarray, optional
        The gait's shape (``gaits.gait_kernel_args``); None or empty for the sine.
    torque_limit_nm : float
        The hip torque limit, N m (``limits.hip_torque_nm``; inf: none).
    """

    def __init__(self, settle_s: float, traj_phi: float, force_phi: float, period_s: float,
                 omega_radps: float, amplitude_rad: float = 1.0,
                 shape: np.ndarray | None = None, torque_limit_nm: float = math.inf) -> None:
        self._params = metric_params(settle_s, traj_phi, force_phi,
                                     torque_limit_nm=torque_limit_nm)
        self._period_s = float(period_s)
        self._gait = (float(amplitude_rad), float(omega_radps),
                      _EMPTY_SHAPE if shape is None else np.ascontiguousarray(shape, dtype=float))
        self._acc = new_accumulator()
        self._t_end = 0.0

    def add(self, series: dict) -> "TrackingMetrics":
        """Fold the next chunk of samples in.

        Parameters
        ----------
        series : dict of str -> ndarray, shape (n,)
            t (s), theta1d (rad), error (rad), torque (N m), s_traj (rad/s),
            s_force (N), force_desired (N), force_measured (N), knee_contact
            (non-zero in contact), optionally valve_saturated (non-zero at the valve's
            stroke limit; none if absent), for samples after every sample of earlier chunks.

        Returns
        -------
        TrackingMetrics
            ``self``.
        """
        t = np.ascontiguousarray(series["t"], dtype=float)
        if t.size == 0:
            return self
        valve = series.get("valve_saturated")
        columns = [np.ascontiguousarray(series[name], dtype=float)
                   for name in ("theta1d", "error", "torque", "s_traj", "s_force",
                                "force_desired", "force_measured")]
        columns.append(np.zeros(t.size) if valve is None
                       else np.ascontiguousarray(valve, dtype=float))
        columns.append(np.ascontiguousarray(series["knee_contact"], dtype=float))
        accumulate_series(self._acc, t, *columns, self._params, *self._gait)
        self._t_end = float(t[-1] + self._period_s)
        return self

    def result(self) -> dict[str, float]:
        """The metrics so far (``failed`` 0, ``t_end_s`` one period after the last sample)."""
        out = np.empty(N_METRICS)
        metrics_result(self._acc, 0.0, self._t_end, out)
        return dict(zip(METRIC_NAMES, map(float, out)))


def compute_metrics(series: dict, settle_s: float, traj_phi: float, force_phi: float,
                    period_s: float, omega_radps: float, amplitude_rad: float = 1.0,
                    shape: np.ndarray | None = None, torque_limit_nm: float = math.inf
                    ) -> dict[str, float]:
    """The metrics of :data:`METRIC_NAMES` from a recorded time series.

    Parameters
    ----------
    series : dict of str -> ndarray
        ``SimResult.series`` or a recorded run (at least t, theta1d, error,
        torque, s_traj, s_force, force_desired, force_measured, knee_contact).
    settle_s : float
        Settling time (s).
    traj_phi, force_phi : float
        Boundary layers of the trajectory (rad/s) and force (N) SMC.
    period_s : float
        Control period (s).
    omega_radps, amplitude_rad, shape
        The gait (rad/s, rad, shape array or None for the sine), for the
        peaks of theta1d (:func:`peak_indicator`).
    torque_limit_nm : float
        The hip torque limit, N m (inf: none, the saturated share is 0).

    Returns
    -------
    dict of str -> float
        As the module docstring; ``failed`` and ``t_end_s`` describe the
        series only (0 and one period after its last sample). Times come
        from the sample times, not the index, so a series with missing
        samples (a recorded graph run) gets the right times.
    """
    return TrackingMetrics(settle_s, traj_phi, force_phi, period_s, omega_radps,
                           amplitude_rad, shape, torque_limit_nm).add(series).result()
