"""Pneumatics of the hip actuator: orifice flow, tubes, chambers, valve, force.

The forms follow Richer & Hurmuzlu (ASME JDSMC 2000, parts I and II) as
summarised in docs/MODEL.md §6. Absolute pressures (Pa), SI units.
Chamber 1 is the bore side (area A1, volume grows with x), chamber 2 the rod
side (area A2 = A1 - Ar, volume shrinks with x); Pa acts on the rod
cross-section Ar.

Orifice flow (eq 34, typos corrected)
-------------------------------------
With r = Pd/Pu and C1 = sqrt((k/R) (2/(k+1))^((k+1)/(k-1))),
C2 = sqrt(2k / (R (k-1))), both computed from ``heat_ratio`` k and
``gas_constant_jpkgk`` R (0.040418 and 0.156174 for air):

    mdot = Cf A C1 Pu / sqrt(T)                                    r <= r_cr (choked)
    mdot = Cf A C2 Pu / sqrt(T) r^(1/k) sqrt(1 - r^((k-1)/k))      r >  r_cr

The unchoked expression has its maximum, and equals the choked one exactly, at
r_cr = (2/(k+1))^(k/(k-1)) = 0.528282 for k = 1.4. The YAML rounds this to
``critical_pressure_ratio`` = 0.528; switching branch there would leave a jump
of a few 1e-8 relative (and a wrong branch on 0.528 < r < 0.52828). So the
switch uses r_cr derived from k, which makes the function exactly continuous
(and continuously differentiable) at the switch; the YAML value is therefore
redundant and only checked for consistency by :func:`check_pneumatic_params`.

:func:`mass_flow` is signed: positive from its first pressure argument to the
second, negative when the second is higher (the flow reverses; the upstream
of the formula is then the second argument), zero when they are equal. Near
equal pressures it behaves like the incompressible orifice,
mdot ~ Cf A sqrt(2 rho |dP|): not Lipschitz in the pressures (see the plant
notes in :func:`chamber_pressure_rates`).

Tubes (eq 33)
-------------
phi = exp(-R_t R T L / (2 P c)), R_t = 32 mu / D^2 (laminar), c = sqrt(k R T);
transport delay L / c. phi multiplies the mass flow that reaches the chamber;
P is the pressure in that tube, taken as the pressure of the chamber it feeds
(the valve orifice, not the tube, is the main restriction).

Valve (proportional 5/3)
------------------------
One spool position u (m, centre 0) sets both paths. u > 0 opens supply -> 1
and 2 -> exhaust ("path a", fills 1 and vents 2: more force); u < 0 opens
supply -> 2 and 1 -> exhaust ("path b"). Overlap: no path is open for
|u| <= ``spool_overlap_m``; beyond it the area grows linearly with the opening
|u| - overlap, reaching ``valve_max_area_m2`` at |u| = ``spool_max_m`` and
staying there (the spool stops). The static current map is
u = ``spool_max_m`` (i - ``valve_current_center_a``) / ``valve_current_span_a``.
A signed area (positive for path a) is the controller's handle:
:func:`spool_from_area` inverts the area map (with overlap compensation).

All functions except :func:`check_pneumatic_params` are numba kernels; ``act``
is ``params.kernel_params(ActuatorParams)``.
"""
from __future__ import annotations

import math

from hipwalk_control.core.kernel import kernel
from hipwalk_control.core.params import ActuatorParams, ConfigError, kernel_params

#: Largest accepted relative difference between the YAML critical pressure
#: ratio and the one derived from the heat ratio (consistency check only).
CRITICAL_RATIO_TOLERANCE_REL: float = 1e-3


@kernel
def critical_pressure_ratio(act) -> float:
    """Critical pressure ratio r_cr = (2/(k+1))^(k/(k-1)) derived from k (dimensionless).

    Parameters
    ----------
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        r_cr (0.528282 for k = 1.4).
    """
    k = act.heat_ratio
    return (2.0 / (k + 1.0)) ** (k / (k - 1.0))


@kernel
def flow_constants(act) -> tuple:
    """Flow constants C1 (choked) and C2 (unchoked) of eq 34, from k and R.

    Parameters
    ----------
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (c1, c2) : tuple of float
        sqrt(kg K / J) = s sqrt(K) / m; 0.040418 and 0.156174 for air.
    """
    k = act.heat_ratio
    r_gas = act.gas_constant_jpkgk
    c1 = math.sqrt((k / r_gas) * (2.0 / (k + 1.0)) ** ((k + 1.0) / (k - 1.0)))
    c2 = math.sqrt(2.0 * k / (r_gas * (k - 1.0)))
    return c1, c2


@kernel
def _flow_forward(p_up: float, p_down: float, area_m2: float, act) -> float:
    # p_up >= p_down > 0 here.
    k = act.heat_ratio
    c1, c2 = flow_constants(act)
    scale = act.discharge_coefficient * area_m2 * p_up / math.sqrt(act.temperature_k)
    r = p_down / p_up
    if r <= critical_pressure_ratio(act):
        return scale * c1
    rk = r ** ((k - 1.0) / k)
    return scale * c2 * r ** (1.0 / k) * math.sqrt(max(1.0 - rk, 0.0))


@kernel
def mass_flow(p_up: float, p_down: float, area_m2: float, act) -> float:
    """Signed orifice mass flow from ``p_up`` to ``p_down`` (eq 34).

    Parameters
    ----------
    p_up, p_down : float
        Absolute pressures (Pa) on the two sides; the names say which way is
        positive, not which is higher.
    area_m2 : float
        Orifice area (m^2), >= 0.
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)`` (k, R, T, Cf).

    Returns
    -------
    float
        kg/s, positive from ``p_up`` to ``p_down``, negative if
        ``p_down > p_up``, 0 at equal pressures or zero area;
        mass_flow(a, b) == -mass_flow(b, a).

    Raises
    ------
    ValueError
        If a pressure is not positive or the area is negative.
    """
    if area_m2 < 0.0:
        raise ValueError("orifice area must be >= 0")
    if not (p_up > 0.0 and p_down > 0.0):
        raise ValueError("absolute pressures must be > 0")
    if area_m2 == 0.0 or p_up == p_down:
        return 0.0
    if p_up > p_down:
        return _flow_forward(p_up, p_down, area_m2, act)
    return -_flow_forward(p_down, p_up, area_m2, act)


@kernel
def sound_speed_mps(act) -> float:
    """Speed of sound c = sqrt(k R T) (m/s)."""
    return math.sqrt(act.heat_ratio * act.gas_constant_jpkgk * act.temperature_k)


@kernel
def tube_attenuation(pressure_pa: float, act) -> float:
    """Tube attenuation phi = exp(-R_t R T L / (2 P c)), R_t = 32 mu / D^2 (eq 33).

    Parameters
    ----------
    pressure_pa : float
        Absolute pressure in the tube (Pa), > 0; use the pressure of the
        chamber the tube feeds.
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        phi in (0, 1] (1 for a tube of zero length).
    """
    if not pressure_pa > 0.0:
        raise ValueError("tube pressure must be > 0")
    d = act.tube_inner_diameter_m
    resistance = 32.0 * act.air_viscosity_pas / (d * d)
    return math.exp(-resistance * act.gas_constant_jpkgk * act.temperature_k * act.tube_length_m
                    / (2.0 * pressure_pa * sound_speed_mps(act)))


@kernel
def tube_delay_s(act) -> float:
    """Transport delay of a tube, L / sqrt(k R T) (s); about 2.9 ms per metre."""
    return act.tube_length_m / sound_speed_mps(act)


@kernel
def chamber_volumes(x_m: float, act) -> tuple:
    """Chamber volumes V1 = V01 + A1 x, V2 = V02 + A2 (L - x) (m^3).

    Parameters
    ----------
    x_m : float
        Piston position (m), 0 = retracted.
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (v1, v2) : tuple of float
        m^3.

    Raises
    ------
    ValueError
        If a volume is not positive (piston far outside the stroke).
    """
    v1 = act.dead_volume_1_m3 + act.piston_area_m2 * x_m
    v2 = act.dead_volume_2_m3 + act.annulus_area_m2 * (act.stroke_m - x_m)
    if not (v1 > 0.0 and v2 > 0.0):
        raise ValueError("chamber volume not positive: piston outside the cylinder")
    return v1, v2


@kernel
def chamber_pressure_rates(p1: float, p2: float, x_m: float, dx_mps: float,
                           mdot1_in: float, mdot1_out: float, mdot2_in: float, mdot2_out: float,
                           act) -> tuple:
    """Chamber pressure rates (Richer & Hurmuzlu energy balance).

        P1' = (R T / V1) (alpha_in mdot1_in - alpha_out mdot1_out) - alpha_work P1 A1 x' / V1
        P2' = (R T / V2) (alpha_in mdot2_in - alpha_out mdot2_out) + alpha_work P2 A2 x' / V2

    Closed chambers follow P V^alpha_work = const.

    Parameters
    ----------
    p1, p2 : float
        Chamber pressures (Pa, absolute).
    x_m, dx_mps : float
        Piston position (m) and velocity (m/s).
    mdot1_in, mdot1_out, mdot2_in, mdot2_out : float
        Mass flows into and out of each chamber (kg/s, each >= 0; see
        :func:`valve_chamber_flows`).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (dp1, dp2) : tuple of float
        Pa/s.

    Notes
    -----
    For a plant integrator: with the valve open the rates go like
    sqrt(|P_up - P|) near equal pressures (infinite slope, not Lipschitz),
    and the chambers are fast at small volumes (full-area choked filling from
    the supply: about 1.3e8 Pa/s at the 2e-6 m^3 dead volume, 2.2e7 Pa/s at
    mid-stroke). A fixed step h settles onto an equilibrium pressure with an
    overshoot or chatter of about (h K)^2 Pa, K = alpha_in R T Cf A sqrt(2 rho) / V
    (sqrt(Pa)/s): with the default valve wide open at 6 bar, about 13 Pa
    (h = 1e-5 s) or 1.3 kPa (h = 1e-4 s) at the dead volume, 0.35 Pa or 35 Pa
    at mid-stroke.
    """
    v1, v2 = chamber_volumes(x_m, act)
    rt = act.gas_constant_jpkgk * act.temperature_k
    dp1 = (rt / v1) * (act.alpha_in * mdot1_in - act.alpha_out * mdot1_out) \
        - act.alpha_work * p1 * act.piston_area_m2 * dx_mps / v1
    dp2 = (rt / v2) * (act.alpha_in * mdot2_in - act.alpha_out * mdot2_out) \
        + act.alpha_work * p2 * act.annulus_area_m2 * dx_mps / v2
    return dp1, dp2


@kernel
def valve_chamber_flows(p1: float, p2: float, area_a_m2: float, area_b_m2: float,
                        phi1: float, phi2: float, act) -> tuple:
    """Split the valve's orifice flows into each chamber's inflow and outflow.

    Path a (area ``area_a_m2``): supply -> 1 and 2 -> exhaust; path b: supply
    -> 2 and 1 -> exhaust. A reversed flow (e.g. P1 > Ps) counts as outflow of
    that chamber. The tube attenuations ``phi1``, ``phi2`` scale what reaches
    the chambers.

    Parameters
    ----------
    p1, p2 : float
        Chamber pressures (Pa).
    area_a_m2, area_b_m2 : float
        Orifice areas of path a and path b (m^2, >= 0).
    phi1, phi2 : float
        Tube attenuation of the tubes to chamber 1 and 2 (:func:`tube_attenuation`).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (mdot1_in, mdot1_out, mdot2_in, mdot2_out) : tuple of float
        kg/s, each >= 0, for :func:`chamber_pressure_rates`.
    """
    ps = act.supply_pressure_pa
    pa = act.ambient_pressure_pa
    f_s1 = mass_flow(ps, p1, area_a_m2, act)   # + into 1
    f_2e = mass_flow(p2, pa, area_a_m2, act)   # + out of 2
    f_s2 = mass_flow(ps, p2, area_b_m2, act)   # + into 2
    f_1e = mass_flow(p1, pa, area_b_m2, act)   # + out of 1
    mdot1_in = phi1 * (max(f_s1, 0.0) + max(-f_1e, 0.0))
    mdot1_out = phi1 * (max(-f_s1, 0.0) + max(f_1e, 0.0))
    mdot2_in = phi2 * (max(f_s2, 0.0) + max(-f_2e, 0.0))
    mdot2_out = phi2 * (max(-f_s2, 0.0) + max(f_2e, 0.0))
    return mdot1_in, mdot1_out, mdot2_in, mdot2_out


@kernel
def valve_areas(spool_m: float, act) -> tuple:
    """Orifice areas of the two valve paths at spool position ``spool_m``.

    Parameters
    ----------
    spool_m : float
        Spool position (m), 0 = centre, positive opens path a.
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (area_a_m2, area_b_m2) : tuple of float
        Path a = supply -> 1 and 2 -> exhaust; path b = supply -> 2 and
        1 -> exhaust. Never both nonzero; both zero in the overlap
        |u| <= spool_overlap_m; linear in |u| - overlap; valve_max_area_m2
        for |u| >= spool_max_m.
    """
    overlap = act.spool_overlap_m
    opening = min(abs(spool_m), act.spool_max_m) - overlap
    if opening <= 0.0:
        return 0.0, 0.0
    area = act.valve_max_area_m2 * opening / (act.spool_max_m - overlap)
    if spool_m > 0.0:
        return area, 0.0
    return 0.0, area


@kernel
def spool_from_area(signed_area_m2: float, act) -> float:
    """Spool position that opens a signed orifice area (inverse of :func:`valve_areas`).

    Parameters
    ----------
    signed_area_m2 : float
        Area (m^2): positive opens path a (fill 1, vent 2), negative path b
        (fill 2, vent 1); magnitudes above valve_max_area_m2 saturate.
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        Spool position (m): 0 for zero area, otherwise
        +-(overlap + |A|/A_max (spool_max - overlap)), i.e. the overlap is
        compensated, within [-spool_max_m, spool_max_m].
    """
    if signed_area_m2 == 0.0:
        return 0.0
    fraction = min(abs(signed_area_m2) / act.valve_max_area_m2, 1.0)
    u = act.spool_overlap_m + fraction * (act.spool_max_m - act.spool_overlap_m)
    return u if signed_area_m2 > 0.0 else -u


@kernel
def spool_from_current(current_a: float, act) -> float:
    """Static spool position for a valve current (m), saturated at +-spool_max_m.

    u = spool_max_m (i - valve_current_center_a) / valve_current_span_a.

    Parameters
    ----------
    current_a : float
        Valve current (A).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        Spool position (m).
    """
    u = act.spool_max_m * (current_a - act.valve_current_center_a) / act.valve_current_span_a
    return min(act.spool_max_m, max(-act.spool_max_m, u))


@kernel
def current_from_spool(spool_m: float, act) -> float:
    """Valve current for a spool position (A); the spool is clipped to +-spool_max_m first.

    Parameters
    ----------
    spool_m : float
        Spool position (m).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        Current (A) in [center - span, center + span] (4..20 mA by default).
    """
    u = min(act.spool_max_m, max(-act.spool_max_m, spool_m))
    return act.valve_current_center_a + act.valve_current_span_a * u / act.spool_max_m


@kernel
def actuator_force(p1: float, p2: float, act) -> float:
    """Pneumatic force on the piston, P1 A1 - P2 A2 - Pa Ar (N), positive extending.

    Parameters
    ----------
    p1, p2 : float
        Chamber pressures (Pa, absolute).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    float
        N; zero when both chambers are at ambient pressure.
    """
    return (p1 * act.piston_area_m2 - p2 * act.annulus_area_m2
            - act.ambient_pressure_pa * act.rod_area_m2)


@kernel
def reduced_chamber_rates(p1: float, p2: float, x_m: float, dx_mps: float, spool_m: float,
                          act) -> tuple:
    """Chamber pressure rates of the reduced-order model the force controller assumes.

    The spool is where it was commanded (no spool dynamics), the tubes add
    their attenuation but no delay.

    Parameters
    ----------
    p1, p2 : float
        Chamber pressures (Pa).
    x_m, dx_mps : float
        Piston position (m) and velocity (m/s).
    spool_m : float
        Spool position (m).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)``.

    Returns
    -------
    (dp1, dp2) : tuple of float
        Pa/s.
    """
    area_a, area_b = valve_areas(spool_m, act)
    m1i, m1o, m2i, m2o = valve_chamber_flows(p1, p2, area_a, area_b, tube_attenuation(p1, act),
                                             tube_attenuation(p2, act), act)
    return chamber_pressure_rates(p1, p2, x_m, dx_mps, m1i, m1o, m2i, m2o, act)


def check_pneumatic_params(act: ActuatorParams) -> float:
    """Check the YAML ``critical_pressure_ratio`` against the one derived from k.

    The flow function switches at the derived ratio (module docstring); the
    YAML value is only checked, so that a changed heat ratio cannot silently
    disagree with it.

    Parameters
    ----------
    act : ActuatorParams
        Actuator parameters (the dataclass; a kernel tuple is accepted too).

    Returns
    -------
    float
        The derived critical ratio.

    Raises
    ------
    ConfigError
        If the two differ by more than CRITICAL_RATIO_TOLERANCE_REL (relative).
    """
    kp = kernel_params(act) if isinstance(act, ActuatorParams) else act
    derived = critical_pressure_ratio(kp)
    if abs(kp.critical_pressure_ratio - derived) > CRITICAL_RATIO_TOLERANCE_REL * derived:
        raise ConfigError(f"actuator.critical_pressure_ratio = {kp.critical_pressure_ratio} "
                          f"disagrees with (2/(k+1))^(k/(k-1)) = {derived:.6f} for k = "
                          f"{kp.heat_ratio}")
    return derived
