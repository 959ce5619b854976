"""State estimator: sampled, quantised measurements -> what the control laws need.

The rig measures positions and pressures only (docs/MODEL.md §8): the piston
position x (which gives theta1 through the lever geometry), the knee angle
theta2 and the two chamber pressures, through a 10-bit ADC at 1 kHz. The
trajectory law needs theta1', theta2'; the force law needs x', x'' and the
rate of the desired force Fd'. This module estimates them; the very same
kernels run in the offline simulator and on the hardware node.

Design (why it looks like this):

* **Measured positions are passed through unfiltered.** A low-passed
  position lags, and the law's error term lambda (theta1 - theta1d) turns the
  lag into tracking error (docs/MODEL.md §8). One ADC count of theta1 is about
  1.2 mrad; with lambda = 20 1/s that is only 0.02 rad/s in s, well inside
  the boundary layer.
* **Derivatives come from tracking observers**, one per signal: a discrete
  alpha-beta-gamma filter (constant-acceleration model, predict + correct)
  with its three error poles together at z = exp(-2 pi f_c dt). It is a
  type-3 loop: a ramp or a parabola is followed with zero steady-state
  error, and for a sinusoid of frequency f the velocity estimate has the
  transfer function (1 + 3u)/(1 + u)^3, u = j f/f_c, i.e. an amplitude error
  of about 3 (f/f_c)^2 and a lag of only about 8 (2 pi f)^2 / (2 pi f_c)^3
  (0.4 ms for the brisk gait's 1 Hz at f_c = 15 Hz), whereas a second-order
  filtered differentiator with the same cut-off lags by about
  2 zeta / (2 pi f_c), 15 ms. The cut-off ``estimator.velocity_cutoff_hz``
  therefore sets the noise bandwidth rather than a lag.
* The piston acceleration x'' (force law, beta x'' term) comes from a
  four-state (constant-jerk) observer on x with its poles at
  ``estimator.acceleration_cutoff_hz``: its acceleration estimate is again
  lag-free to first order ((1 + 4u)/(1 + u)^4); a second derivative of a
  quantised signal needs the lower bandwidth. (The acceleration of the
  three-state observer would be a plain third-order low-pass, 3/(2 pi f_c)
  of lag.)
* Fd' is estimated by a three-state observer (velocity cut-off) from the
  successive desired forces; Fd is computed by the controller after the
  state estimate, so it has its own update call, :func:`force_rate_update`.
* Pressures are passed through: the force law uses them directly, and their
  quantisation (about 1 kPa per count) is small next to the supply.

What the sensors cost (offline closed loop, :mod:`hipwalk_sim.core.closed_loop`,
which has the table): with the default 10-bit ADC and 15 Hz the theta1'
noise is about 0.016 rad/s RMS, the tracking error equals that with ideal
sensors, and the force error (Fd - measured force) is about 1.5-2 N instead
of 0.5-0.9 N; 8 bits cost about 25 % more tracking error, 6 bits double it.

State layout: a float64 array of :data:`ESTIMATOR_STATE_SIZE`, all zeros
initially (:func:`new_estimator_state`); the first sample initialises every
observer at the measured value with zero rates.
"""
from __future__ import annotations

import math

import numpy as np

from hipwalk_control.core.geometry import theta1_from_piston
from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import ActuatorParams, EstimatorParams, kernel_params

# Slots of the state array: [initialised, then 3 floats (value, rate, rate
# of rate) per observer].
_INIT = 0
_OBS_THETA1 = 1       # theta1 from the piston, velocity cut-off
_OBS_THETA2 = 4       # knee angle, velocity cut-off
_OBS_X_FAST = 7       # piston position, velocity cut-off -> x'
_OBS_X_SLOW = 10      # piston position, 4 states, acceleration cut-off -> x''
_OBS_FORCE = 14       # desired force, velocity cut-off -> Fd'
_FORCE_INIT = 17
# Observer gains cached for the (dt, cut-offs) they were computed for: they
# cost three exp() per sample otherwise, and dt is constant on a fixed-rate loop.
_GAIN_KEY = 18        # dt, velocity cut-off, acceleration cut-off
_GAINS = 21           # alpha, beta, gamma, k1, k2, k3, k4
#: Length of the estimator's state array.
ESTIMATOR_STATE_SIZE: int = 28


def new_estimator_state() -> np.ndarray:
    """A fresh (uninitialised) estimator state, zeros of :data:`ESTIMATOR_STATE_SIZE`."""
    return np.zeros(ESTIMATOR_STATE_SIZE)


@kernel
def observer_gains(cutoff_hz: float, dt_s: float) -> tuple:
    """Alpha-beta-gamma gains with a triple error pole at exp(-2 pi f_c dt).

    The error dynamics of the filter (predict with the constant-acceleration
    model F, correct with K = (alpha, beta/dt, 2 gamma/dt^2)) are
    (I - K H) F. With w = z - 1 their characteristic polynomial is
    w^3 + sum_k w^(2-k) H F (F - I)^k K, linear in K; matching it to
    (w + 1 - p)^3 gives the closed forms below.

    Parameters
    ----------
    cutoff_hz : float
        Pole frequency f_c (Hz), > 0.
    dt_s : float
        Sample interval (s), > 0.

    Returns
    -------
    (alpha, beta, gamma) : tuple of float
        Dimensionless gains.
    """
    p = math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
    one_minus = 1.0 - p
    gamma = 0.5 * one_minus * one_minus * one_minus
    alpha = 1.0 - p * p * p
    beta = 2.0 - 3.0 * p + p * p * p - gamma
    return alpha, beta, gamma


@kernel
def jerk_observer_gains(cutoff_hz: float, dt_s: float) -> tuple:
    """Gains of the four-state (constant-jerk) observer, quadruple error pole at exp(-2 pi f_c dt).

    Same construction as :func:`observer_gains` with the states (value and
    its first three rates) and K = (k1, k2/dt, k3/dt^2, k4/dt^3): the
    triangular system H F (F - I)^k K = binomial(4, k+1) (1 - p)^(k+1) is
    solved from the last row up.

    Parameters
    ----------
    cutoff_hz : float
        Pole frequency f_c (Hz), > 0.
    dt_s : float
        Sample interval (s), > 0.

    Returns
    -------
    (k1, k2, k3, k4) : tuple of float
        Dimensionless gains.
    """
    q = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
    k4 = q * q * q * q
    k3 = 4.0 * q * q * q - 2.0 * k4
    k2 = 6.0 * q * q - 1.5 * k3 - (7.0 / 6.0) * k4
    k1 = 4.0 * q - k2 - 0.5 * k3 - k4 / 6.0
    return k1, k2, k3, k4


@kernel
def _observe(state, slot: int, y: float, dt_s: float, alpha: float, beta: float,
             gamma: float, first: bool) -> tuple:
    """One predict/correct step of the 3-state observer at ``state[slot:slot+3]``."""
    if first:
        state[slot] = y
        state[slot + 1] = 0.0
        state[slot + 2] = 0.0
        return y, 0.0, 0.0
    h = dt_s
    value = state[slot]
    rate = state[slot + 1]
    rate2 = state[slot + 2]
    predicted = value + h * rate + 0.5 * h * h * rate2
    predicted_rate = rate + h * rate2
    residual = y - predicted
    value = predicted + alpha * residual
    rate = predicted_rate + (beta / h) * residual
    rate2 = rate2 + (2.0 * gamma / (h * h)) * residual
    state[slot] = value
    state[slot + 1] = rate
    state[slot + 2] = rate2
    return value, rate, rate2


@kernel
def _observe4(state, slot: int, y: float, dt_s: float, k1: float, k2: float, k3: float,
              k4: float, first: bool) -> tuple:
    """One predict/correct step of the 4-state observer at ``state[slot:slot+4]``."""
    if first:
        state[slot] = y
        state[slot + 1] = 0.0
        state[slot + 2] = 0.0
        state[slot + 3] = 0.0
        return y, 0.0, 0.0, 0.0
    h = dt_s
    x0 = state[slot]
    x1 = state[slot + 1]
    x2 = state[slot + 2]
    x3 = state[slot + 3]
    p0 = x0 + h * x1 + 0.5 * h * h * x2 + h * h * h * x3 / 6.0
    p1 = x1 + h * x2 + 0.5 * h * h * x3
    p2 = x2 + h * x3
    residual = y - p0
    x0 = p0 + k1 * residual
    x1 = p1 + (k2 / h) * residual
    x2 = p2 + (k3 / (h * h)) * residual
    x3 = x3 + (k4 / (h * h * h)) * residual
    state[slot] = x0
    state[slot + 1] = x1
    state[slot + 2] = x2
    state[slot + 3] = x3
    return x0, x1, x2, x3


@kernel
def _gains(state, dt_s: float, est) -> tuple:
    # Observer gains for this dt and the cut-offs of ``est``, cached in ``state``.
    if not (state[_GAIN_KEY] == dt_s and state[_GAIN_KEY + 1] == est.velocity_cutoff_hz
            and state[_GAIN_KEY + 2] == est.acceleration_cutoff_hz):
        av, bv, gv = observer_gains(est.velocity_cutoff_hz, dt_s)
        k1, k2, k3, k4 = jerk_observer_gains(est.acceleration_cutoff_hz, dt_s)
        state[_GAINS] = av
        state[_GAINS + 1] = bv
        state[_GAINS + 2] = gv
        state[_GAINS + 3] = k1
        state[_GAINS + 4] = k2
        state[_GAINS + 5] = k3
        state[_GAINS + 6] = k4
        state[_GAIN_KEY] = dt_s
        state[_GAIN_KEY + 1] = est.velocity_cutoff_hz
        state[_GAIN_KEY + 2] = est.acceleration_cutoff_hz
    g = _GAINS
    return (state[g], state[g + 1], state[g + 2], state[g + 3], state[g + 4], state[g + 5],
            state[g + 6])


@kernel
def estimator_update(state, piston_m: float, theta2_rad: float, p1_pa: float, p2_pa: float,
                     dt_s: float, est, act) -> tuple:
    """Update the estimate with one sample of the sensors.

    Parameters
    ----------
    state : ndarray of float64, shape (ESTIMATOR_STATE_SIZE,)
        Estimator state, updated in place.
    piston_m : float
        Measured piston position x (m).
    theta2_rad : float
        Measured knee angle (rad).
    p1_pa, p2_pa : float
        Measured chamber pressures (Pa, absolute).
    dt_s : float
        Time since the previous sample (s), > 0.
    est : EstimatorParamsK
        ``kernel_params(EstimatorParams)`` (cut-off frequencies, Hz).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)`` (geometry for theta1 from x).

    Returns
    -------
    (theta1, dtheta1, theta2, dtheta2, x, dx, ddx, p1, p2) : tuple of float
        rad, rad/s, rad, rad/s, m, m/s, m/s^2, Pa, Pa. The positions and
        pressures are the measured ones (not filtered).
    """
    if not dt_s > 0.0:
        raise ValueError("estimator_update: dt_s must be > 0")
    first = state[_INIT] == 0.0
    state[_INIT] = 1.0
    theta1_rad = theta1_from_piston(piston_m, act)
    av, bv, gv, k1, k2, k3, k4 = _gains(state, dt_s, est)
    dtheta1 = _observe(state, _OBS_THETA1, theta1_rad, dt_s, av, bv, gv, first)[1]
    dtheta2 = _observe(state, _OBS_THETA2, theta2_rad, dt_s, av, bv, gv, first)[1]
    dx = _observe(state, _OBS_X_FAST, piston_m, dt_s, av, bv, gv, first)[1]
    ddx = _observe4(state, _OBS_X_SLOW, piston_m, dt_s, k1, k2, k3, k4, first)[2]
    return theta1_rad, dtheta1, theta2_rad, dtheta2, piston_m, dx, ddx, p1_pa, p2_pa


@kernel
def force_rate_update(state, force_desired_n: float, dt_s: float, est) -> float:
    """Update the desired-force observer with this period's Fd; return Fd' (N/s).

    Parameters
    ----------
    state : ndarray of float64
        Estimator state (the same array as for :func:`estimator_update`).
    force_desired_n : float
        Desired cylinder force of this control period (N).
    dt_s : float
        Time since the previous desired force (s), > 0.
    est : EstimatorParamsK
        ``kernel_params(EstimatorParams)``.

    Returns
    -------
    float
        Estimated rate of the desired force (N/s); 0 on the first call.
    """
    if not dt_s > 0.0:
        raise ValueError("force_rate_update: dt_s must be > 0")
    first = state[_FORCE_INIT] == 0.0
    state[_FORCE_INIT] = 1.0
    av, bv, gv, _, _, _, _ = _gains(state, dt_s, est)
    return _observe(state, _OBS_FORCE, force_desired_n, dt_s, av, bv, gv, first)[1]


class StateEstimator:
    """Friendly wrapper holding the state and the kernel parameters (e.g. for a ROS node).

    Parameters
    ----------
    estimator : EstimatorParams
        Cut-off frequencies.
    actuator : ActuatorParams
        Lever geometry (theta1 from the piston position).
    """

    def __init__(self, estimator: EstimatorParams, actuator: ActuatorParams) -> None:
        if not isinstance(estimator, EstimatorParams) or not isinstance(actuator, ActuatorParams):
            raise ValueError("StateEstimator needs EstimatorParams and ActuatorParams")
        self._est = kernel_params(estimator)
        self._act = kernel_params(actuator)
        self.state = new_estimator_state()

    def reset(self) -> None:
        """Forget the history; the next sample re-initialises every observer."""
        self.state[:] = 0.0

    def update(self, piston_m: float, theta2_rad: float, p1_pa: float, p2_pa: float,
               dt_s: float) -> tuple:
        """:func:`estimator_update` on the held state (same arguments and return)."""
        return estimator_update(self.state, float(piston_m), float(theta2_rad), float(p1_pa),
                                float(p2_pa), float(dt_s), self._est, self._act)

    def force_rate(self, force_desired_n: float, dt_s: float) -> float:
        """:func:`force_rate_update` on the held state (N/s)."""
        return force_rate_update(self.state, float(force_desired_n), float(dt_s), self._est)
