"""Sliding-mode force controller of the pneumatic cylinder (paper eqs 30-38).

Sliding variable (eq 30), with F = P1 A1 - P2 A2 - Pa Ar positive extending
(the sign convention of :mod:`hipwalk_control.core.geometry`):

    s = P1 A1 - P2 A2 - Pa Ar - beta x' - F_d

so s = 0 means the net rod force (pneumatic force less viscous friction)
equals F_d. Its derivative (eq 31 as it should read) is

    s' = A1 P1' - A2 P2' - beta x'' - F_d'.

Reduced-order model (the paper's, and :func:`pneumatics.reduced_chamber_rates`):
the spool is where it is commanded, the tubes attenuate (phi, eq 33, taken at
the pressure of the chamber each tube feeds) but do not delay. One valve area
Av >= 0 on one of the two valve paths. Substituting the chamber equations
(docs/MODEL.md §6) gives

    s' = +Av D_a - W x' - beta x'' - F_d'     path a open (spool > 0)
    s' = -Av D_b - W x' - beta x'' - F_d'     path b open (spool < 0)

with W = alpha_work (A1^2 P1 / V1 + A2^2 P2 / V2) and, writing m(Pu, Pd) for
the signed mass flow per unit area (:func:`pneumatics.mass_flow` with A = 1)
and a(.) for alpha_in on inflow into a chamber, alpha_out on outflow,

    D_a = R T (A1 phi1 a m(Ps, P1) / V1 + A2 phi2 a m(P2, Pa) / V2)   fill 1, vent 2
    D_b = R T (A1 phi1 a m(P1, Pa) / V1 + A2 phi2 a m(Ps, P2) / V2)   vent 1, fill 2

Both are > 0 whenever Pa < P1, P2 < Ps. Imposing s' = -Kv sat(s/Phi) asks
the valve for the rate

    N = beta x'' + F_d' + W x' - Kv sat(s / Phi)

Branch selection and sign of the area
-------------------------------------
* N > 0 (the force must rise faster than the piston motion alone makes it):
  path a, Av = N / D_a (eq 35), spool > 0, path b closed (eq 36).
* N < 0: path b, Av = -N / D_b (eq 38), spool < 0, path a closed (eq 37).
* N = 0: valve centred.

So the signed area (positive = path a) has the sign of N, i.e. of the s' that
the valve must add to the open-valve-free s' = -W x' - beta x'' - F_d'; it is
not the sign of s. Only one path is ever open. |Av| is saturated at
``valve_max_area_m2``. Each path's flows are taken along the path's
intended direction and floored at zero (a chamber measured above the
believed supply, e.g. with a higher true supply, adds nothing rather than a
reversed flow), so D of a path is positive while either of its sides can act;
only if neither can (D = 0) is the valve centred. Where Av is not saturated, s' = -Kv sat(s/Phi) exactly on
the reduced model.

Comparison with the printed equations
-------------------------------------
Eqs 35 and 38 are these formulas multiplied through by V1 V2, with the
upstream pressure factored out of the flow function (their m_r(Pu, Pd) is ours
divided by Pu, their K_f holds R T): they agree with the above once corrected
for

* eq 31 writes P, F_d for P', F_d' (and drops the pressure-rate terms);
* eq 32 lacks the minus sign before alpha (A1^2 P1/V1 + A2^2 P2/V2) x';
* eq 38 writes P3 for Ps;
* the paper selects eq 35 for s < 0 and eq 38 for s > 0; with F_d' or the
  piston motion in N that can ask for a negative area (e.g. s < 0 while F_d
  falls fast), so the branch here follows the sign of N, which always gives a
  non-negative area on the path it opens and the same choice as the paper's
  whenever the Kv sat(s/Phi) term dominates N.

Eq 32's s' contains beta x'' (the friction term of s), so x'' and F_d' are
inputs.

Gains: inside the boundary layer the reduced model gives s' = -(Kv/Phi) s, a
first-order loop of rate Kv/Phi. The neglected spool (100 Hz, about 2 ms of
lag), tube delay (about 0.9 ms) and the 1 kHz hold (0.5 ms) bound that rate:
with them the loop limit-cycles from about Kv/Phi = 400 1/s on, so gains.yaml
uses Kv = 3000 N/s, Phi = 15 N (200 1/s, test_force_smc.py). Kv sets the
reaching rate outside the layer and should stay below what the valve can
deliver (full area at mid-stroke: about 5000-6400 N/s for chamber pressures
of 1.5-4 bar).

The signed area maps to a spool command with the overlap compensated
(:func:`pneumatics.spool_from_area`) and to a current through the static valve
map (:func:`pneumatics.current_from_spool`).
"""
from __future__ import annotations

from typing import NamedTuple

from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import ActuatorParams, ForceGains, kernel_params
from hipwalk_control.core.pneumatics import (actuator_force, chamber_volumes, current_from_spool,
                                        mass_flow, spool_from_area, tube_attenuation)


@kernel
def _sat(y: float) -> float:
    return min(1.0, max(-1.0, y))


@kernel
def _path_gains(p1: float, p2: float, x_m: float, act) -> tuple:
    # D_a, D_b (N/s per m^2 of valve area) and W (N s/m), module docstring.
    v1, v2 = chamber_volumes(x_m, act)
    a1 = act.piston_area_m2
    a2 = act.annulus_area_m2
    ps = act.supply_pressure_pa
    pa = act.ambient_pressure_pa
    rt = act.gas_constant_jpkgk * act.temperature_k
    phi1 = tube_attenuation(p1, act)
    phi2 = tube_attenuation(p2, act)
    # Per-unit-area flows along each path's intended direction (into 1, out of 2,
    # out of 1, into 2), floored at zero: a chamber measured beyond the
    # supply pressure the controller believes in (a higher true supply, a
    # pressure spike) contributes nothing rather than a reversed flow, so the
    # other side of the path still acts. Without the floor, D of the needed
    # path could turn negative and the valve would stay centred for good.
    m_s1 = max(mass_flow(ps, p1, 1.0, act), 0.0)
    m_2e = max(mass_flow(p2, pa, 1.0, act), 0.0)
    m_1e = max(mass_flow(p1, pa, 1.0, act), 0.0)
    m_s2 = max(mass_flow(ps, p2, 1.0, act), 0.0)
    al_s1 = act.alpha_in
    al_2e = act.alpha_out
    al_1e = act.alpha_out
    al_s2 = act.alpha_in
    d_a = rt * (a1 * phi1 * al_s1 * m_s1 / v1 + a2 * phi2 * al_2e * m_2e / v2)
    d_b = rt * (a1 * phi1 * al_1e * m_1e / v1 + a2 * phi2 * al_s2 * m_s2 / v2)
    w = act.alpha_work * (a1 * a1 * p1 / v1 + a2 * a2 * p2 / v2)
    return d_a, d_b, w


@kernel
def force_smc_area(p1: float, p2: float, x_m: float, dx_mps: float, ddx_mps2: float,
                   force_desired_n: float, dforce_desired_nps: float, gains, act) -> tuple:
    """Signed valve area of the force SMC (eqs 30-38, corrected; module docstring).

    Parameters
    ----------
    p1, p2 : float
        Chamber pressures (Pa, absolute).
    x_m, dx_mps, ddx_mps2 : float
        Piston position (m), velocity (m/s) and acceleration (m/s^2).
    force_desired_n, dforce_desired_nps : float
        Desired net rod force F_d (N, extension positive) and its rate (N/s).
    gains : ForceGainsK
        ``kernel_params(ForceGains)`` (kv_npers, boundary_layer_n).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (signed_area_m2, s_n, measured_force_n, required_rate_nps) : tuple of float
        Area (m^2, + = path a: fill 1 / vent 2, - = path b), saturated at
        +-valve_max_area_m2; s (N, eq 30); P1 A1 - P2 A2 - Pa Ar (N); N, the
        s' the valve is asked to add (N/s).
    """
    measured = actuator_force(p1, p2, act)
    s = measured - act.viscous_friction_nspm * dx_mps - force_desired_n
    d_a, d_b, w = _path_gains(p1, p2, x_m, act)
    required = (act.viscous_friction_nspm * ddx_mps2 + dforce_desired_nps + w * dx_mps
                - gains.kv_npers * _sat(s / gains.boundary_layer_n))
    a_max = act.valve_max_area_m2
    area = 0.0
    if required > 0.0:
        if d_a > 0.0:
            area = a_max if required >= a_max * d_a else required / d_a
    elif required < 0.0:
        if d_b > 0.0:
            area = -a_max if -required >= a_max * d_b else required / d_b
    return area, s, measured, required


@kernel
def force_smc(p1: float, p2: float, x_m: float, dx_mps: float, ddx_mps2: float,
              force_desired_n: float, dforce_desired_nps: float, gains, act) -> tuple:
    """Force SMC: valve command that drives s = P1A1 - P2A2 - PaAr - beta x' - F_d to zero.

    Parameters
    ----------
    p1, p2 : float
        Chamber pressures (Pa, absolute).
    x_m, dx_mps, ddx_mps2 : float
        Piston position (m), velocity (m/s) and acceleration (m/s^2).
    force_desired_n, dforce_desired_nps : float
        Desired net rod force F_d (N, extension positive) and its rate (N/s).
    gains : ForceGainsK
        ``kernel_params(ForceGains)``.
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (spool_command_m, valve_current_a, s_n, measured_force_n) : tuple of float
        Spool position command (m, > 0 fills chamber 1 and vents chamber 2),
        the valve current for it (A), s (N) and the pneumatic force
        P1 A1 - P2 A2 - Pa Ar (N).
    """
    area, s, measured, _ = force_smc_area(p1, p2, x_m, dx_mps, ddx_mps2, force_desired_n,
                                          dforce_desired_nps, gains, act)
    spool = spool_from_area(area, act)
    return spool, current_from_spool(spool, act), s, measured


class ForceCommand(NamedTuple):
    """Output of :class:`ForceController` (SI units)."""

    spool_command_m: float
    valve_current_a: float
    s_n: float
    measured_force_n: float


class ForceController:
    """The force SMC with its parameters bound (for the nodes).

    Parameters
    ----------
    gains : ForceGains
        Kv (N/s) and boundary layer Phi (N).
    actuator : ActuatorParams
        Cylinder, valve and air parameters.
    """

    def __init__(self, gains: ForceGains, actuator: ActuatorParams) -> None:
        self.gains = gains
        self.actuator = actuator
        # Converted once: the kernels take flat tuples.
        self._gains_k = kernel_params(gains)
        self._act_k = kernel_params(actuator)

    def __call__(self, p1_pa: float, p2_pa: float, x_m: float, dx_mps: float, ddx_mps2: float,
                 force_desired_n: float, dforce_desired_nps: float) -> ForceCommand:
        """One control step; see :func:`force_smc` for the arguments."""
        return ForceCommand(*force_smc(float(p1_pa), float(p2_pa), float(x_m), float(dx_mps),
                                       float(ddx_mps2), float(force_desired_n),
                                       float(dforce_desired_nps), self._gains_k, self._act_k))
