"""Trajectory sliding-mode controller of the hip (paper eqs 19-28, Slotine & Li).

What it does
------------
Only the hip is actuated; the knee swings freely. Eliminating the knee row
of the leg dynamics (knee torque zero) leaves one equation for the hip,
eqs (15)-(18) (:func:`hipwalk_control.core.leg_dynamics.reduced_model`):

    M~(q) th1'' + C~(q, q') th1' + G~(q, q') = tau

with M~ = M11 - M12^2/M22, C~ = C11 - M12 C21/M22 and G~ holding gravity and
the theta2' velocity term.

The law, for a desired trajectory th1d(t) (:mod:`hipwalk_control.core.gaits`):

    e      = th1 - th1d                        tracking error (rad)
    th1r'  = th1d' - lambda e                  reference velocity (eq 20)
    th1r'' = th1d'' - lambda (th1' - th1d')
    s      = th1' - th1r' = e' + lambda e      sliding variable (eq 19, rad/s)
    tau^   = M^ th1r'' + C^ th1r' + G^         model-based torque
    K      = f |tau^| + eta                    switching gain (eq 23)
    tau    = tau^ - K sat(s / Phi)             (eqs 22, 24, 25)

with sat(x) = x for |x| < 1 and sign(x) otherwise (eq 25).

* The sign of the switching term: the paper prints ``tau^ + K sgn(s)``; with
  s defined as above the switching term must oppose s (Slotine & Li), so it
  is ``- K sat(s/Phi)``. With ``+`` the loop is unstable.
* The controller's model (eqs 26-28) is the reduced model of the leg model
  selected by ``TrajectoryGains.leg_model`` scaled by the gains' factors:
  M^ = mass_factor M~, C^ = coriolis_factor C~, G^ = gravity_factor G~
  (the paper's robustness case is 0.9, 0.8, 0.9). ``f`` is
  ``model_error_fraction``: the relative size of the model error the gain
  must dominate; eta (N m) is the margin.
* Why it works: on the true leg, with tau_r = M~ th1r'' + C~ th1r' + G~,

      M~ s' + C~ s = (tau^ - tau_r) - K sat(s/Phi).

  Outside the boundary layer (|s| >= Phi), if |tau^ - tau_r| <= f |tau^|,
  then s (M~ s' + C~ s) <= -eta |s|: s is driven towards the layer.
  Caveat: this is not quite the textbook d/dt(M~ s^2/2) <= -eta |s|. For a
  full robot the Slotine-Li form relies on M' - 2C being skew-symmetric; the
  reduced model has no such property: for the physical leg
  M~'/2 - C~ = (M12/M22) m2 l1 lc2 sin(th2) (th1' + th2'), and C~ changes
  sign with the free knee's velocity. So the plain sliding condition holds
  near the layer (|C~ s| < K - eta), not for every |s|; in closed loop the
  layer is reached and kept (see the tests). Inside the layer the law is a
  high-gain linear feedback on s; s stays within |s| <= Phi and, since
  s = e' + lambda e is a first-order filter of e, |e| <= Phi/lambda once the
  initial transient (time constant 1/lambda) has died out.
* Choosing the gains: lambda <= (control rate)/5 (sampling, unmodelled
  actuator lag); Phi sets the accuracy Phi/lambda; Slotine & Li's balance is
  lambda Phi ~ K/M~, i.e. the layer's own bandwidth K/(M~ Phi) should not
  exceed what the actuator and the sample rate can follow.
* What the controller does not know: the knee-stop torque (it enters the knee
  row of the plant, not the model), actuator dynamics (the pneumatic force
  loop of force_smc.py), friction, sensor noise.

The kernel :func:`trajectory_smc` (the law itself: :func:`trajectory_smc_law`,
for any reference) is what runs at 1 kHz, selected by
``trajectory.controller: paper`` (the default, the reference; ``hybrid`` is
:mod:`hipwalk_control.core.hybrid_smc`) in :func:`hipwalk_control.core.cascade.trajectory_step`;
:class:`TrajectoryController` wraps it for the nodes, converting the
parameter dataclasses to kernel tuples once.
"""
from __future__ import annotations

from typing import NamedTuple

from hipwalk_control.core.gaits import gait_reference
from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.leg_dynamics import reduced_model
from hipwalk_control.core.params import Gait, RobotParams, TrajectoryGains, kernel_params


@kernel
def sat(x: float) -> float:
    """Saturation (eq 25): x for |x| < 1, sign(x) otherwise (dimensionless)."""
    if x >= 1.0:
        return 1.0
    if x <= -1.0:
        return -1.0
    return x


@kernel
def trajectory_smc(t_s: float, theta1: float, dtheta1: float, theta2: float, dtheta2: float,
                   amplitude_rad: float, omega_radps: float, gains, robot) -> tuple:
    """Hip torque of the trajectory SMC (eqs 19-28) for theta1d = -amplitude sin(omega t).

    Parameters
    ----------
    t_s : float
        Time since the gait started (s).
    theta1, dtheta1 : float
        Measured (estimated) hip angle (rad) and velocity (rad/s).
    theta2, dtheta2 : float
        Knee angle (rad) and velocity (rad/s); the reduced model needs them.
    amplitude_rad, omega_radps : float
        Gait (rad, rad/s); a negative amplitude gives the mirrored leg.
    gains : TrajectoryGainsK
        ``kernel_params(TrajectoryGains)``.
    robot : RobotParamsK
        ``kernel_params(RobotParams)``.

    Returns
    -------
    (hip_torque_nm, s_radps, theta1d_rad, error_rad, switching_gain_nm) : tuple of float
        Commanded torque (N m), sliding variable s (rad/s), desired angle
        (rad), tracking error theta1 - theta1d (rad), K (N m).
    """
    theta1d, dtheta1d, ddtheta1d = gait_reference(t_s, amplitude_rad, omega_radps)
    torque, s, error, switching_gain = trajectory_smc_law(
        theta1d, dtheta1d, ddtheta1d, theta1, dtheta1, theta2, dtheta2, gains, robot)
    return torque, s, theta1d, error, switching_gain


@kernel
def trajectory_smc_law(theta1d: float, dtheta1d: float, ddtheta1d: float, theta1: float,
                       dtheta1: float, theta2: float, dtheta2: float, gains, robot) -> tuple:
    """The law of :func:`trajectory_smc` for a given reference (any gait shape).

    Parameters
    ----------
    theta1d, dtheta1d, ddtheta1d : float
        Desired hip angle (rad), rate (rad/s), acceleration (rad/s^2).
    theta1, dtheta1, theta2, dtheta2, gains, robot
        As :func:`trajectory_smc`.

    Returns
    -------
    (hip_torque_nm, s_radps, error_rad, switching_gain_nm) : tuple of float
    """
    lam = gains.lambda_per_s
    error = theta1 - theta1d
    dtheta1r = dtheta1d - lam * error
    ddtheta1r = ddtheta1d - lam * (dtheta1 - dtheta1d)
    s = dtheta1 - dtheta1r
    m_red, c_red, g_red = reduced_model(theta1, theta2, dtheta1, dtheta2, robot,
                                        gains.leg_model_id)
    tau_hat = (gains.mass_factor * m_red * ddtheta1r + gains.coriolis_factor * c_red * dtheta1r
               + gains.gravity_factor * g_red)
    switching_gain = gains.model_error_fraction * abs(tau_hat) + gains.eta_nm
    # Minus: the switching term must oppose s (the paper's printed + is a sign slip).
    torque = tau_hat - switching_gain * sat(s / gains.boundary_layer_radps)
    return torque, s, error, switching_gain


class TrajectoryCommand(NamedTuple):
    """Output of :class:`TrajectoryController` (SI units)."""

    hip_torque_nm: float
    s_radps: float
    theta1d_rad: float
    error_rad: float
    switching_gain_nm: float


class TrajectoryController:
    """Trajectory SMC for one leg, built from the parameter dataclasses.

    Parameters
    ----------
    gains : TrajectoryGains
        lambda (1/s), Phi (rad/s), eta (N m), model error and leg model.
    robot : RobotParams
        Leg parameters (Table 1).
    gait : Gait
        Desired trajectory theta1d = -amplitude sin(omega t).
    mirrored : bool
        True for the other leg, which tracks -theta1d.
    """

    def __init__(self, gains: TrajectoryGains, robot: RobotParams, gait: Gait,
                 mirrored: bool = False) -> None:
        for value, cls, name in ((gains, TrajectoryGains, "gains"), (robot, RobotParams, "robot"),
                                 (gait, Gait, "gait")):
            if not isinstance(value, cls):
                raise ValueError(f"{name} must be a params.{cls.__name__}, got {type(value).__name__}")
        self.gains = gains
        self.robot = robot
        self.gait = gait
        self.mirrored = bool(mirrored)
        # Converted once: the kernel call is the hot path.
        self._gains_k = kernel_params(gains)
        self._robot_k = kernel_params(robot)
        self._amplitude_rad = -gait.amplitude_rad if mirrored else gait.amplitude_rad
        self._omega_radps = gait.omega_radps

    def __call__(self, t_s: float, theta1: float, dtheta1: float, theta2: float,
                 dtheta2: float) -> TrajectoryCommand:
        """Hip torque command at time ``t_s`` (s) for the given leg state (rad, rad/s)."""
        return TrajectoryCommand(*trajectory_smc(
            float(t_s), float(theta1), float(dtheta1), float(theta2), float(dtheta2),
            self._amplitude_rad, self._omega_radps, self._gains_k, self._robot_k))
