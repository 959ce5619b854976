"""Knee-stop-aware (hybrid) trajectory sliding-mode controller of the hip.

Selected by ``trajectory.controller: hybrid`` (gains.yaml); the paper's law
(:mod:`hipwalk_control.core.trajectory_smc`) stays the default and the reference.
Both run through :func:`hipwalk_control.core.cascade.trajectory_step`, in the
nodes and in the offline simulator alike.

Why
---
The paper's controller models the leg as two links with a free knee
(reduced model M~ th1'' + C~ th1' + G~ = tau, eqs 15-18). On the rig the
knee spends much of every stride on its stop, and there the leg is one rigid
link: with Table 1 its inertia about the hip is M11(stop) = 0.124 kg m^2
against M~ = 0.037 kg m^2 in the free-knee model, and its gravity torque is
G1 instead of G1 - M12 G2/M22 (docs/MODEL.md §7: the negative peak, knee
locked, tracks worse). In the brisk walk the lower leg also slams into the
stop near the forward peak: the impact kicks the upper leg by about 2 rad/s,
which the paper's law, whose corrective torque outside its boundary layer is
only K ~ 1 N m, takes a quarter of a second to undo; the leg then lags by
0.2 rad (the brisk walk "fails").

Two facts of the physical leg model shape the hybrid law:

1. *The hip momentum is continuous across the impact.* M does not depend on
   theta1, so the hip row of Lagrange's equations is p1' = tau - G1(q) with
   p1 = M11(th2) th1' + M12(th2) th2'. The stop's torque acts in the knee
   row only, so p1 does not jump when the knee hits it: right after, the
   leg turns at th1' = nu, nu = p1 / M11(stop) (:func:`locked_rate`). And nu
   obeys the locked-knee single-link model exactly, whatever the knee does:
   M11(stop) nu' = tau - G1.
2. *Feedback on th1' excites the free knee.* When the knee is free, a
   torque on the hip accelerates the upper leg through the small M~ (and
   swings the lower leg the other way); a law tuned for the locked leg
   (gains scaled by M11) applied while the knee has lifted off is 3.4 times
   too stiff and, with the pneumatic actuator's lag, oscillates at ~17 Hz,
   which bounces the knee off its stop and feeds itself (seen in the first
   design, which used the locked model with th1'). Feedback on nu is safe
   in both states, since nu's dynamics do not depend on the knee.

The law
-------
The paper's structure is kept (lambda, Phi, K = f |tau^| + eta, the model
factors of eqs 26-28 applied to whichever model is used):

* **Where the stop is, and whether there is one** (:func:`knee_stop_evidence`),
  from the measured theta2 and its estimated rate only. The law does not
  trust robot.knee_stop_angle_rad: a rig's stop wears, is calibrated with
  error, or is missing. It measures the knee's *extension limit* L: L
  follows a knee beyond it at most ``knee_limit_rise_radps`` (an impact's
  overshoot of a few ms is not the stop) and relaxes towards a knee below
  it at ``knee_limit_decay_radps`` (a stop more flexed than calibrated is
  found within a stride or two). The stop is *confirmed* once the knee has
  been seen to arrive at L (extending faster than ``knee_arrive_radps``)
  and rest there (slower than ``knee_rest_radps`` within
  ``knee_lock_enter_rad`` of L, on either side) for ``knee_rest_s``: a
  straight knee at rest at the start, a free knee swinging through the
  calibrated angle, or one turning beyond L while L still catches up with
  it, does not confirm it. An L more than ``knee_stop_absent_rad`` beyond the
  calibrated angle means no stop (a free knee hyperextends by 0.4 rad in
  the average walk, 1.5 rad in the brisk one; a stop lets it penetrate a few
  mrad). Until the stop is confirmed, and once it is known to be absent,
  the law is the paper's, term for term: a controller whose contact model
  is wrong must not be worse than one without a contact model (why this
  evidence, and the alternatives measured: docs/MODEL.md §9).
* **Detection with hysteresis** (:func:`knee_on_stop`), once the stop is
  confirmed, against L (the ADC's 2.9 mrad per count plus 1 mrad of noise;
  the stop angle falls between two ADC levels): the knee is on its stop
  from theta2 >= L - ``knee_lock_enter_rad`` (two counts) until
  theta2 < L - ``knee_lock_exit_rad`` (seven counts), or while it flexes
  faster than ``knee_lock_rate_radps``. One flickering count cannot toggle
  the mode; the rate threshold is above the observer's transient after an
  impact (about -2 rad/s), which would otherwise release the knee falsely.
* **Locked mode** (knee on its stop): the locked-knee single-link model
  (:func:`locked_knee_model`: the leg as one rigid body about the hip,
  inertia M11 and gravity G1 with theta2 at the stop, Table 1) in momentum
  form: s = nu - th1d' + lambda_L e, and the rate feedback of th1r'' on nu
  too, tau^ = M^11 (th1d'' - lambda_L (nu - th1d')) + G^1, with its own
  slope lambda_L = ``locked_lambda_per_s``. nu is continuous at the
  impact, and the observers' transients in th1' and th2' right after it
  cancel in nu (the same linear observer on both angles). lambda_L is
  lower than lambda (15 against 20 1/s): the torque that removes nu's
  error before the brisk walk's impact is M11 lambda_L (nu - th1d'), about
  5 N m at lambda, which with K put the command at its 6 N m limit.
* **Free mode**: the paper's law (reduced model, s = th1' - th1r'), less the
  free knee's bias (integral action, below).
* **Impact-aware transition**: while the knee extends towards the stop
  (th2' > 0) and the predicted impact time (stop - th2)/th2' is below
  ``impact_horizon_s``, s and tau^ are blended from the free towards the
  momentum form with a weight w rising linearly to 1 at impact
  (:func:`impact_weight`). The hip momentum is thus steered onto the
  reference before the impact, and s, tau^ and so the torque are continuous
  through it: there is no jump left for the law to reject.
* **Switched reaching** (``reach_rate_per_s``, k; once the stop is
  confirmed): outside the boundary layer the torque gets an extra
  -k M^ (s - Phi sat(s/Phi)), a reaching law s' = -k s for the part of s
  beyond the layer (M^ the blended model inertia). What is left of an
  impact (the first ones, before the stop is confirmed, leave 0.2 rad) is
  removed at rate k on top of K. k = 5 1/s: more recovers the first
  strides faster but adds to the torque at each impact (10 1/s: 0.4 % of
  the brisk walk's samples at the limit).
* **Integral action, one bias per knee state** (``integral_gain_per_s2``,
  k_I; once the stop is confirmed): inside the layer the law is
  proportional in s (gain K/Phi), so a model error d that repeats (the
  gravity and mass factors of eqs 26-28, friction) leaves s = Phi d / K and
  an error s / lambda: 0.017 rad all through the brisk walk's locked phase.
  A torque bias b is subtracted, b' = k_I M^ s while |s| < Phi (an
  impact's transient is not a bias), in the poles of
  s'' + (K / (Phi M^)) s' + k_I s = 0: for the locked leg (M^ = 0.9 x
  0.124 kg m^2, K ~ 0.95 N m) K / (Phi M^) ~ 17 1/s, and k_I = 100 1/s^2
  gives a damping ratio of about 0.85. What the model misses differs
  between the free and the locked leg and each repeats every stride, so
  there are two biases: each is learnt only in its own state (weight 0 or
  1) and they are blended with the weight w like the models.
  ``src/hipwalk_control/test/test_hybrid_smc.py`` checks the steady error
  of a gravity error with and without it against its analytic value.

Also tried, and dropped because it made tracking worse: releasing the knee
early by the model, when the stop torque the commanded acceleration th1r''
needs (M21 th1r'' + G2 at the stop) turns positive. Off the sliding surface
the leg's acceleration is not th1r'', so this released the knee while it
still sat on its stop; in momentum form a late release costs little.

Measured: docs/MODEL.md §9 has the table of the six cells (with and without
the stop) and of the robustness study with knee-stop draws
(``offline_sim --study --knee-stops``).

The kernel :func:`hybrid_smc` keeps its mode in a small state array
(:data:`HYBRID_STATE_SIZE` floats: the on-stop flag, the weight w of the
last period, the stop evidence and the two biases), the tail of the trajectory controller's state
(:func:`hipwalk_control.core.cascade.new_trajectory_state`).

What it does not know, like the paper's law: the stop's compliance (it
penetrates a few mrad), the actuator dynamics (force loop), friction, sensor
noise. For the paper variant of the leg model (``leg_model: paper``) M11
depends on theta1 and fact 1 holds only approximately.
"""
from __future__ import annotations

from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.leg_dynamics import (coriolis_matrix, gravity_vector, mass_matrix,
                                          reduced_model)
from hipwalk_control.core.params import CONTROLLER_IDS
from hipwalk_control.core.trajectory_smc import sat

#: Controller ids (``TrajectoryGains.controller`` encoded by ``kernel_params``).
PAPER_CONTROLLER: int = CONTROLLER_IDS["paper"]
HYBRID_CONTROLLER: int = CONTROLLER_IDS["hybrid"]

#: Floats of the hybrid controller's state.
HYBRID_STATE_SIZE: int = 9
_AT_STOP = 0      # 1.0 while the knee is detected on its stop (the hysteresis memory)
_WEIGHT = 1       # weight w of the locked (momentum) form in the last period
_LIMIT = 2        # the knee's measured extension limit L, rad
_STARTED = 3      # 1.0 once L was set (to the calibrated stop angle)
_CONFIRMED = 4    # 1.0 once the knee was seen to arrive at L and rest there
_ARRIVING = 5     # 1.0 since the knee extended towards L (until it left L's band)
_REST_S = 6       # time the arriving knee has rested at L, s
_BIAS_FREE = 7    # torque bias learnt with the knee free (integral action), N m
_BIAS_LOCKED = 8  # torque bias learnt with the knee on its stop, N m


@kernel
def knee_on_stop(was_on_stop: bool, theta2: float, dtheta2: float, gains,
                 stop_rad: float) -> bool:
    """Knee-stop detection with hysteresis.

    Parameters
    ----------
    was_on_stop : bool
        The previous period's answer.
    theta2 : float
        Measured knee angle (rad).
    dtheta2 : float
        Estimated knee rate (rad/s).
    gains : TrajectoryGainsK
        ``knee_lock_enter_rad``, ``knee_lock_exit_rad``, ``knee_lock_rate_radps``.
    stop_rad : float
        Where the stop is (the measured extension limit, :func:`knee_stop_evidence`), rad.

    Returns
    -------
    bool
        True while the knee is on its stop.
    """
    gap = stop_rad - theta2
    if dtheta2 < -gains.knee_lock_rate_radps:
        return False  # flexing away
    if was_on_stop:
        return gap <= gains.knee_lock_exit_rad
    return gap <= gains.knee_lock_enter_rad


@kernel
def impact_weight(theta2: float, dtheta2: float, gains, stop_rad: float) -> float:
    """Weight w in [0, 1] of the momentum form before a predicted knee impact.

    0 unless the knee extends towards the stop (at ``stop_rad``, rad); then
    1 - t_impact / horizon with t_impact = (stop - theta2)/theta2' (s),
    clipped to [0, 1]; 1 at or past the stop.
    """
    horizon = gains.impact_horizon_s
    if horizon <= 0.0 or dtheta2 <= 0.0:
        return 0.0
    gap = stop_rad - theta2
    if gap <= 0.0:
        return 1.0
    t_impact = gap / dtheta2
    if t_impact >= horizon:
        return 0.0
    return 1.0 - t_impact / horizon


@kernel
def knee_stop_evidence(theta2: float, dtheta2: float, dt_s: float, gains, robot,
                       state) -> tuple:
    """Update the measured extension limit L and whether a stop is there (module docstring).

    Parameters
    ----------
    theta2 : float
        Measured knee angle, rad.
    dtheta2 : float
        Estimated knee rate, rad/s.
    dt_s : float
        Time since the previous sample, s.
    gains : TrajectoryGainsK
        ``knee_limit_rise_radps``, ``knee_limit_decay_radps``,
        ``knee_stop_absent_rad``, ``knee_arrive_radps``, ``knee_rest_radps``,
        ``knee_rest_s``, ``knee_lock_enter_rad``, ``knee_lock_exit_rad``.
    robot : RobotParamsK
        ``knee_stop_angle_rad``: the calibrated stop, L's start.
    state : ndarray of float64
        The hybrid controller's state, updated in place.

    Returns
    -------
    (limit_rad, confirmed) : tuple of (float, bool)
        L, and True once the stop is confirmed and not known to be absent.
    """
    calibrated = robot.knee_stop_angle_rad
    if state[_STARTED] == 0.0:
        state[_STARTED] = 1.0
        state[_LIMIT] = calibrated
    limit = state[_LIMIT]
    limit += min(max(theta2 - limit, -gains.knee_limit_decay_radps * dt_s),
                 gains.knee_limit_rise_radps * dt_s)
    state[_LIMIT] = limit
    if limit > calibrated + gains.knee_stop_absent_rad:
        state[_CONFIRMED] = 0.0  # the knee extends far past any stop: there is none
        state[_ARRIVING] = 0.0
        return limit, False
    if state[_CONFIRMED] == 0.0:
        gap = limit - theta2
        if dtheta2 > gains.knee_arrive_radps:
            state[_ARRIVING] = 1.0
            state[_REST_S] = 0.0
        elif gap > gains.knee_lock_exit_rad:
            state[_ARRIVING] = 0.0
        if (state[_ARRIVING] != 0.0 and abs(gap) <= gains.knee_lock_enter_rad
                and abs(dtheta2) < gains.knee_rest_radps):
            state[_REST_S] += dt_s
            if state[_REST_S] >= gains.knee_rest_s:
                state[_CONFIRMED] = 1.0
    return limit, state[_CONFIRMED] != 0.0


@kernel
def locked_knee_model(theta1: float, dtheta1: float, robot, model: int) -> tuple:
    """The leg as one rigid link about the hip, knee on its stop.

    Returns
    -------
    (inertia_kgm2, coriolis_kgm2ps, gravity_nm) : tuple of float
        M11, C11 (multiplies theta1'; zero for the physical model) and G1,
        all with theta2 = ``robot.knee_stop_angle_rad`` and theta2' = 0.
    """
    stop = robot.knee_stop_angle_rad
    m11 = mass_matrix(theta1, stop, robot, model)[0]
    c11 = coriolis_matrix(theta1, stop, dtheta1, 0.0, robot, model)[0]
    g1 = gravity_vector(theta1, stop, robot, model)[0]
    return m11, c11, g1


@kernel
def locked_rate(theta2: float, dtheta1: float, dtheta2: float, robot, model: int) -> float:
    """nu = p1 / M11(stop): the hip rate the leg has once the knee locks (rad/s).

    p1 = M11(theta2) theta1' + M12(theta2) theta2' is the hip momentum
    (kg m^2/s), continuous across the knee impact. (theta1 enters M only for
    the paper variant; it is taken at 0 there, a small approximation.)
    """
    m11, m12, _ = mass_matrix(0.0, theta2, robot, model)
    m11_locked = mass_matrix(0.0, robot.knee_stop_angle_rad, robot, model)[0]
    return (m11 * dtheta1 + m12 * dtheta2) / m11_locked


@kernel
def hybrid_smc(theta1d: float, dtheta1d: float, ddtheta1d: float, theta1: float, dtheta1: float,
               theta2: float, dtheta2: float, dt_s: float, gains, robot, state) -> tuple:
    """Hip torque of the hybrid trajectory SMC for one sample.

    Parameters
    ----------
    theta1d, dtheta1d, ddtheta1d : float
        Reference (rad, rad/s, rad/s^2).
    theta1, dtheta1 : float
        Measured hip angle (rad) and estimated rate (rad/s).
    theta2, dtheta2 : float
        Measured knee angle (rad) and estimated rate (rad/s).
    dt_s : float
        Time since the previous sample (s).
    gains : TrajectoryGainsK
    robot : RobotParamsK
    state : ndarray of float64, shape (>= HYBRID_STATE_SIZE,)
        The controller's mode memory, updated in place (zeros initially).

    Returns
    -------
    (hip_torque_nm, s_radps, error_rad, switching_gain_nm) : tuple of float
        As :func:`hipwalk_control.core.trajectory_smc.trajectory_smc_law`; s is
        the sliding variable actually used (momentum form when locked).
    """
    if state.shape[0] < HYBRID_STATE_SIZE:
        raise ValueError("hybrid_smc: state array too short (use cascade.new_trajectory_state)")
    model = gains.leg_model_id
    lam = gains.lambda_per_s
    phi = gains.boundary_layer_radps
    error = theta1 - theta1d
    dtheta1r = dtheta1d - lam * error
    ddtheta1r = ddtheta1d - lam * (dtheta1 - dtheta1d)

    limit, confirmed = knee_stop_evidence(theta2, dtheta2, dt_s, gains, robot, state)
    if confirmed:
        locked = knee_on_stop(state[_AT_STOP] != 0.0, theta2, dtheta2, gains, limit)
        weight = 1.0 if locked else impact_weight(theta2, dtheta2, gains, limit)
    else:
        locked, weight = False, 0.0  # no stop known: the paper's law, term for term

    # Free knee: the paper's reduced model (eqs 15-18).
    m_red, c_red, g_red = reduced_model(theta1, theta2, dtheta1, dtheta2, robot, model)
    tau_free = (gains.mass_factor * m_red * ddtheta1r + gains.coriolis_factor * c_red * dtheta1r
                + gains.gravity_factor * g_red)
    s_free = dtheta1 - dtheta1r
    m_hat = gains.mass_factor * m_red
    if weight > 0.0:
        # Locked knee / hip momentum: M11(stop) nu' = tau - G1 (+ C11 for the paper variant).
        m_lock, c_lock, _ = locked_knee_model(theta1, dtheta1, robot, model)
        g1 = gravity_vector(theta1, theta2, robot, model)[0]
        nu = locked_rate(theta2, dtheta1, dtheta2, robot, model)
        # The rate feedback in th1r'' acts on nu, the slow momentum, not on th1',
        # which carries the fast free-knee mode whenever the knee lifts off.
        lam_locked = gains.locked_lambda_per_s
        ddtheta1r_lock = ddtheta1d - lam_locked * (nu - dtheta1d)
        tau_lock = (gains.mass_factor * m_lock * ddtheta1r_lock
                    + gains.coriolis_factor * c_lock * dtheta1r + gains.gravity_factor * g1)
        s_lock = nu - dtheta1d + lam_locked * error
        tau_hat = tau_free + weight * (tau_lock - tau_free)
        s = s_free + weight * (s_lock - s_free)
        m_hat = m_hat + weight * gains.mass_factor * (m_lock - m_red)
    else:
        tau_hat = tau_free
        s = s_free
    switching_gain = gains.model_error_fraction * abs(tau_hat) + gains.eta_nm
    saturated = sat(s / phi)
    # Minus: the switching term opposes s (as in the paper's law, sign corrected).
    torque = tau_hat - switching_gain * saturated
    # Reaching beyond the layer: s' = -k s for the part of s outside it (it removes
    # what is left of an impact: none without a stop).
    if confirmed:
        torque -= gains.reach_rate_per_s * m_hat * (s - phi * saturated)
        # Integral action, one bias per knee state (blended like the model): what
        # the model misses differs between the free and the locked leg, and each
        # repeats every stride, so each is learnt only in its own state.
        torque -= state[_BIAS_FREE] + weight * (state[_BIAS_LOCKED] - state[_BIAS_FREE])
        if abs(s) < phi:  # inside the layer only: an impact's transient is not a bias
            step = gains.integral_gain_per_s2 * m_hat * s * dt_s
            if weight >= 1.0:
                state[_BIAS_LOCKED] += step
            elif weight <= 0.0:
                state[_BIAS_FREE] += step
    state[_AT_STOP] = 1.0 if locked else 0.0
    state[_WEIGHT] = weight
    return torque, s, error, switching_gain
