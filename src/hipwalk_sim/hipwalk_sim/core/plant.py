"""The truth plant: leg with knee stop, cylinder, valve spool, tubes and sensors.

Everything the reduced-order controllers leave out (docs/MODEL.md §6, 8) is
here: the physical two-link leg (:mod:`hipwalk_control.core.leg_dynamics`, model
0) with a unilateral, stiff and damped knee stop; the cylinder chambers with
dead volumes (:mod:`hipwalk_control.core.pneumatics`); smoothed Coulomb plus
viscous piston friction; second-order valve spool dynamics; a transport
delay and attenuation in each tube; and sampled, quantised, noisy sensors.

State layout
------------
``state`` is a float64 array of :data:`PLANT_STATE_SIZE`:

====  =========================================================
0     theta1 (rad), upper-leg angle from the downward vertical
1     theta2 (rad), knee angle (flexion negative, stop at theta2 > stop angle)
2, 3  theta1', theta2' (rad/s)
4, 5  P1, P2 chamber pressures (Pa, absolute; at the chambers)
6, 7  spool position (m) and velocity (m/s)
8     step counter k (the plant time is k * h)
====  =========================================================

``hist`` is the tube memory, a ring buffer of :func:`history_length` rows
(row ``j mod n`` belongs to step time ``j h``) with the columns
:data:`HIST_COLUMNS`: the chamber pressures and the four mass flows the
valve passes into / out of each tube.

Physics, and why
----------------
* Leg: M q'' + C q' + G = (tau_cyl, tau_knee). The piston and rod weigh a
  few tens of grams; reflected to the hip through the moment arm
  (r < 0.1 m) that is below 5e-4 kg m^2, under 1 % of the reduced leg
  inertia (0.03-0.12 kg m^2), so the piston mass is neglected: the cylinder
  force acts on the leg directly, tau_cyl = -r F (geometry.torque_from_force).
* Cylinder force F = P1 A1 - P2 A2 - Pa Ar - beta x' - Fc tanh(x'/v_s):
  viscous plus Coulomb friction, the sign function smoothed over
  v_s = ``sim.coulomb_smoothing_mps`` so the fixed-step integrator sees a
  Lipschitz right-hand side.
* Knee stop: tau_knee = -max(0, k (theta2 - theta_s) + c theta2') only while
  theta2 > theta_s (it pushes, never pulls), in the knee row only
  (``robot.knee_stop_*``); ``sim.knee_stop_enabled`` switches it off.
* Valve spool: u'' = wn^2 (u_cmd - u) - 2 zeta wn u' (``actuator.spool_*``),
  with u_cmd clipped to the spool travel; the areas follow
  pneumatics.valve_areas(u).
* Tubes: a pressure wave takes Td = L/c (pneumatics.tube_delay_s) each way.
  The valve sees the chamber pressure of Td ago, P_valve(t) = P(t - Td); the
  mass flow it passes at time t reaches the chamber at t + Td, scaled by the
  attenuation phi(P_valve) (eq 33). Both are read from ``hist`` with linear
  interpolation, so the delay need not be a multiple of the step. The flows
  at the valve are computed once per step (from the spool state and the
  delayed pressures) and stored; the integrator stages read the delayed
  flows from the buffer. If Td < h (very short tubes) the delay is dropped
  and the flows are evaluated at every stage (attenuation kept).
* Cylinder end caps (:func:`end_caps`): after each step a piston beyond
  0 or the stroke L is put back on the cap it passed. Its motion into the
  cap reverses with the restitution ``sim.end_cap_restitution`` (0: it stops
  dead); the cap's impulse acts on the hip coordinate only (the cylinder
  joins hip and upper leg), so the knee rate changes by -m12/m22 times the
  hip rate's change (knee row of M dq' = (J, 0)). The chamber pressures
  follow the volume change polytropically (P V^alpha_work constant, the
  chambers' own gas law). Within one step the overshoot is far below the
  millimetres of dead volume, so a chamber never vanishes.
* Integration: classic RK4 with fixed step ``sim.step_s``
  (:func:`hipwalk_control.core.kernel.rk4_integrator` of :func:`plant_derivatives`,
  the right-hand side as one function of state, input and parameters); the
  spool command is held over a control period (zero-order hold).

Sensors: :mod:`hipwalk_sim.core.sensors` (:func:`~hipwalk_sim.core.sensors.sample_sensors`).
"""
from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from hipwalk_control.core.geometry import (moment_arm, piston_position, piston_velocity,
                                      theta1_from_piston)
from hipwalk_control.core.kernel import kernel, rk4_integrator
from hipwalk_control.core.leg_dynamics import PHYSICAL_MODEL, forward_dynamics, leg_energy, mass_matrix
from hipwalk_control.core.params import ActuatorParams, RobotParams, SimParams, kernel_params
from hipwalk_control.core.pneumatics import (actuator_force, chamber_pressure_rates, chamber_volumes,
                                        tube_attenuation, tube_delay_s, valve_areas,
                                        valve_chamber_flows)

#: Length of the plant state array (see the module docstring for the layout).
PLANT_STATE_SIZE: int = 9
THETA1, THETA2, DTHETA1, DTHETA2, P1, P2, SPOOL, DSPOOL, STEP = range(9)
#: Columns of the tube history.
HIST_COLUMNS = ("p1_pa", "p2_pa", "mdot1_in", "mdot1_out", "mdot2_in", "mdot2_out")
HIST_SIZE: int = 6

# Pressures passed to the flow functions are kept at least this (Pa): an
# integrator stage must not hand a non-positive pressure to the orifice law,
# which is undefined there. Far below any physical pressure of the rig.
_MIN_PRESSURE_PA = 1.0


# ----------------------------------------------------------------------------
# Pieces of the right-hand side
# ----------------------------------------------------------------------------

@kernel
def knee_stop_torque(theta2: float, dtheta2: float, robot, enabled: float) -> float:
    """Unilateral knee-stop torque on the knee row (N m).

    Parameters
    ----------
    theta2, dtheta2 : float
        Knee angle (rad) and rate (rad/s).
    robot : RobotParamsK
        ``kernel_params(RobotParams)`` (stop angle, stiffness, damping).
    enabled : float
        Non-zero to enable the stop (``sim.knee_stop_enabled``).

    Returns
    -------
    float
        -max(0, k (theta2 - stop) + c theta2') while theta2 > stop, else 0:
        never positive (it only pushes the knee back into flexion).
    """
    penetration = theta2 - robot.knee_stop_angle_rad
    if enabled == 0.0 or penetration <= 0.0:
        return 0.0
    push = (robot.knee_stop_stiffness_nm_per_rad * penetration
            + robot.knee_stop_damping_nms_per_rad * dtheta2)
    return -push if push > 0.0 else 0.0


@kernel
def friction_force(dx_mps: float, act, sim) -> float:
    """Piston friction beta x' + Fc tanh(x'/v_s) (N), opposing the motion.

    Parameters
    ----------
    dx_mps : float
        Piston velocity (m/s).
    act : ActuatorParamsK
        ``kernel_params(ActuatorParams)`` (viscous_friction_nspm, coulomb_friction_n).
    sim : SimParamsK
        ``kernel_params(SimParams)`` (coulomb_smoothing_mps).

    Returns
    -------
    float
        N, same sign as x'.
    """
    return (act.viscous_friction_nspm * dx_mps
            + act.coulomb_friction_n * math.tanh(dx_mps / sim.coulomb_smoothing_mps))


@kernel
def cylinder_force(theta1: float, dtheta1: float, p1: float, p2: float, act, sim) -> tuple:
    """Net rod force and hip torque of the cylinder.

    Parameters
    ----------
    theta1, dtheta1 : float
        Hip angle (rad) and rate (rad/s).
    p1, p2 : float
        Chamber pressures (Pa).
    act : ActuatorParamsK
    sim : SimParamsK

    Returns
    -------
    (force_n, hip_torque_nm, x_m, dx_mps) : tuple of float
        Net force along the cylinder (pneumatic minus friction, N,
        extension positive), hip torque -r F (N m), piston position (m) and
        velocity (m/s).
    """
    r = moment_arm(theta1, act)
    x = piston_position(theta1, act)
    dx = -r * dtheta1  # geometry.piston_velocity, with r computed once
    force = actuator_force(p1, p2, act) - friction_force(dx, act, sim)
    return force, -r * force, x, dx


@kernel
def valve_flows(p1_valve: float, p2_valve: float, spool_m: float, act) -> tuple:
    """Mass flows the valve passes into / out of each tube, attenuated (kg/s).

    Parameters
    ----------
    p1_valve, p2_valve : float
        Pressures at the valve end of the tubes (Pa).
    spool_m : float
        Spool position (m).
    act : ActuatorParamsK

    Returns
    -------
    (mdot1_in, mdot1_out, mdot2_in, mdot2_out) : tuple of float
        kg/s, each >= 0, already multiplied by the tube attenuation.
    """
    p1v = max(p1_valve, _MIN_PRESSURE_PA)
    p2v = max(p2_valve, _MIN_PRESSURE_PA)
    area_a, area_b = valve_areas(spool_m, act)
    if area_a == 0.0 and area_b == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    return valve_chamber_flows(p1v, p2v, area_a, area_b, tube_attenuation(p1v, act),
                               tube_attenuation(p2v, act), act)


class PlantParams(NamedTuple):
    """The plant's parameters, as :func:`plant_derivatives` takes them."""

    robot: Any  # kernel_params(RobotParams)
    act: Any    # kernel_params(ActuatorParams)
    sim: Any    # kernel_params(SimParams)


@kernel
def plant_derivatives(x: tuple, u: tuple, params: PlantParams) -> tuple:
    """Right-hand side of the plant, x' = f(x, u, params), for given chamber mass flows.

    Parameters
    ----------
    x : tuple of 8 float
        state[0:8] (module docstring): theta1, theta2 (rad), theta1', theta2'
        (rad/s), P1, P2 (Pa), spool position (m) and velocity (m/s).
    u : tuple of 5 float
        Commanded spool position (m, already clipped to the travel), then the
        mass flows into / out of chamber 1, into / out of chamber 2 (kg/s, >= 0).
    params : PlantParams

    Returns
    -------
    tuple of 8 float
        Time derivatives of ``x``.
    """
    theta1, theta2, dtheta1, dtheta2, p1, p2, spool, dspool = x
    spool_cmd_m, mdot1_in, mdot1_out, mdot2_in, mdot2_out = u
    robot, act, sim = params
    force, hip_torque, x_m, dx_mps = cylinder_force(theta1, dtheta1, p1, p2, act, sim)
    knee_torque = knee_stop_torque(theta2, dtheta2, robot, sim.knee_stop_enabled)
    dd1, dd2 = forward_dynamics(theta1, theta2, dtheta1, dtheta2, hip_torque, knee_torque,
                                robot, PHYSICAL_MODEL)
    dp1, dp2 = chamber_pressure_rates(p1, p2, x_m, dx_mps, mdot1_in, mdot1_out, mdot2_in,
                                      mdot2_out, act)
    wn = 2.0 * math.pi * act.spool_natural_freq_hz
    ddspool = wn * wn * (spool_cmd_m - spool) - 2.0 * act.spool_damping_ratio * wn * dspool
    return dtheta1, dtheta2, dd1, dd2, dp1, dp2, dspool, ddspool


@kernel
def plant_derivatives_undelayed(x: tuple, u: tuple, params: PlantParams) -> tuple:
    """:func:`plant_derivatives` with the valve at the chambers (tubes shorter than a step).

    The valve's flows follow from ``x`` (its pressures and spool); only ``u[0]``,
    the spool command (m), is read.
    """
    flows = valve_flows(x[4], x[5], x[6], params.act)
    return plant_derivatives(x, (u[0], flows[0], flows[1], flows[2], flows[3]), params)


_rk4_delayed = rk4_integrator(plant_derivatives)
_rk4_undelayed = rk4_integrator(plant_derivatives_undelayed)


# ----------------------------------------------------------------------------
# Tube memory
# ----------------------------------------------------------------------------

def history_length(act, step_s: float) -> int:
    """Rows of the tube ring buffer for the delay of ``act`` at step ``step_s``.

    Parameters
    ----------
    act : ActuatorParams or ActuatorParamsK
    step_s : float
        Integration step (s).

    Returns
    -------
    int
        ceil(Td / h) + 3 (the interpolation reaches back Td plus one step).
    """
    kp = kernel_params(act) if isinstance(act, ActuatorParams) else act
    return int(math.ceil(tube_delay_s(kp) / step_s)) + 3


@kernel
def _hist_interp(hist, position: float, column: int) -> float:
    # Linear interpolation of hist[:, column] at fractional step index
    # ``position`` (ring buffer, row j mod n holds step j).
    n = hist.shape[0]
    j0 = math.floor(position)
    frac = position - j0
    i0 = int(j0) % n
    v0 = hist[i0, column]
    if frac == 0.0:
        return v0
    i1 = i0 + 1
    if i1 == n:
        i1 = 0
    return v0 + frac * (hist[i1, column] - v0)


@kernel
def _delayed_flows(hist, row0: int, frac: float) -> tuple:
    # The four flow columns interpolated between rows row0 and row0 + 1.
    n = hist.shape[0]
    row1 = row0 + 1
    if row1 == n:
        row1 = 0
    g = 1.0 - frac
    return (g * hist[row0, 2] + frac * hist[row1, 2], g * hist[row0, 3] + frac * hist[row1, 3],
            g * hist[row0, 4] + frac * hist[row1, 4], g * hist[row0, 5] + frac * hist[row1, 5])


# ----------------------------------------------------------------------------
# End caps
# ----------------------------------------------------------------------------

@kernel
def end_caps(state, robot, act, sim) -> float:
    """Put a piston that passed an end cap back on it (see the module docstring).

    Parameters
    ----------
    state : ndarray of float64, shape (PLANT_STATE_SIZE,)
        Plant state, updated in place.
    robot, act, sim
        ``kernel_params`` of RobotParams, ActuatorParams, SimParams.

    Returns
    -------
    float
        1.0 if the piston had passed a cap (and was put back), else 0.0.
    """
    theta1 = state[THETA1]
    x = piston_position(theta1, act)
    if 0.0 <= x <= act.stroke_m:
        return 0.0
    x_cap = min(max(x, 0.0), act.stroke_m)
    v1, v2 = chamber_volumes(x, act)
    w1, w2 = chamber_volumes(x_cap, act)
    state[P1] *= (v1 / w1) ** act.alpha_work
    state[P2] *= (v2 / w2) ** act.alpha_work
    dx = piston_velocity(theta1, state[DTHETA1], act)
    theta1_cap = theta1_from_piston(x_cap, act)
    state[THETA1] = theta1_cap
    if (x > act.stroke_m and dx > 0.0) or (x < 0.0 and dx < 0.0):
        rebound = -sim.end_cap_restitution * state[DTHETA1]
        _, m12, m22 = mass_matrix(theta1_cap, state[THETA2], robot, PHYSICAL_MODEL)
        state[DTHETA2] -= m12 / m22 * (rebound - state[DTHETA1])
        state[DTHETA1] = rebound
    return 1.0


# ----------------------------------------------------------------------------
# Integrator
# ----------------------------------------------------------------------------

@kernel
def plant_step(state, hist, spool_cmd_m: float, robot, act, sim) -> float:
    """Advance the plant by one RK4 step of ``sim.step_s`` with the spool command held,
    then apply the cylinder's end caps (:func:`end_caps`).

    Parameters
    ----------
    state : ndarray of float64, shape (PLANT_STATE_SIZE,)
        Plant state, updated in place (the step counter too).
    hist : ndarray of float64, shape (history_length, HIST_SIZE)
        Tube memory, updated in place.
    spool_cmd_m : float
        Commanded spool position (m); clipped to +-spool_max_m.
    robot, act, sim
        ``kernel_params`` of RobotParams, ActuatorParams, SimParams (the
        plant's true parameters).

    Returns
    -------
    float
        1.0 if the knee is on its stop (penetrating) at the end of the step, else 0.0.
    """
    h = sim.step_s
    limit = act.spool_max_m
    cmd = min(limit, max(-limit, spool_cmd_m))
    k = state[STEP]
    n = hist.shape[0]
    row = int(k) % n
    x = (state[THETA1], state[THETA2], state[DTHETA1], state[DTHETA2], state[P1], state[P2],
         state[SPOOL], state[DSPOOL])
    params = PlantParams(robot, act, sim)
    delay_steps = tube_delay_s(act) / h
    hist[row, 0] = x[4]
    hist[row, 1] = x[5]
    if delay_steps >= 1.0:
        # The valve sees the chamber pressures of Td ago and passes this
        # step's flows into the tubes; the chambers receive those of Td ago.
        p1v = _hist_interp(hist, k - delay_steps, 0)
        p2v = _hist_interp(hist, k - delay_steps, 1)
        f1i, f1o, f2i, f2o = valve_flows(p1v, p2v, x[6], act)
        hist[row, 2] = f1i
        hist[row, 3] = f1o
        hist[row, 4] = f2i
        hist[row, 5] = f2o
        # Chamber-side flows at the stage times t, t + h/2, t + h, i.e. the
        # valve flows at fractional steps pos, pos + 1/2, pos + 1 (<= k).
        pos = k - delay_steps
        j0 = math.floor(pos)
        frac = pos - j0
        r0 = int(j0) % n
        r1 = r0 + 1
        if r1 == n:
            r1 = 0
        a1i, a1o, a2i, a2o = _delayed_flows(hist, r0, frac)
        if frac < 0.5:
            b1i, b1o, b2i, b2o = _delayed_flows(hist, r0, frac + 0.5)
        else:
            b1i, b1o, b2i, b2o = _delayed_flows(hist, r1, frac - 0.5)
        c1i, c1o, c2i, c2o = _delayed_flows(hist, r1, frac)
        x = _rk4_delayed(x, (cmd, a1i, a1o, a2i, a2o),
                     (cmd, b1i, b1o, b2i, b2o), (cmd, c1i, c1o, c2i, c2o), params, h)
    else:
        a1i, a1o, a2i, a2o = valve_flows(x[4], x[5], x[6], act)
        hist[row, 2] = a1i
        hist[row, 3] = a1o
        hist[row, 4] = a2i
        hist[row, 5] = a2o
        held = (cmd, 0.0, 0.0, 0.0, 0.0)
        x = _rk4_undelayed(x, held, held, held, params, h)
    state[THETA1] = x[0]
    state[THETA2] = x[1]
    state[DTHETA1] = x[2]
    state[DTHETA2] = x[3]
    state[P1] = x[4]
    state[P2] = x[5]
    state[SPOOL] = x[6]
    state[DSPOOL] = x[7]
    state[STEP] = k + 1.0
    end_caps(state, robot, act, sim)
    if sim.knee_stop_enabled != 0.0 and state[THETA2] > robot.knee_stop_angle_rad:
        return 1.0
    return 0.0


@kernel
def plant_advance(state, hist, spool_cmd_m: float, n_steps: int, robot, act, sim) -> float:
    """``n_steps`` RK4 steps with the spool command held (one control period).

    Parameters
    ----------
    state, hist : ndarray
        Plant state and tube memory (updated in place).
    spool_cmd_m : float
        Commanded spool position (m), held (zero-order hold).
    n_steps : int
        Number of steps of ``sim.step_s``.
    robot, act, sim
        ``kernel_params`` of the plant's true parameters.

    Returns
    -------
    float
        1.0 if the knee was on its stop after any of the steps, else 0.0.
    """
    contact = 0.0
    for _ in range(n_steps):
        if plant_step(state, hist, spool_cmd_m, robot, act, sim) != 0.0:
            contact = 1.0
    return contact


# ----------------------------------------------------------------------------
# Energy (for checks) and set-up
# ----------------------------------------------------------------------------

@kernel
def plant_energy(state, robot, act, sim) -> tuple:
    """Mechanical and gas energy of the plant (J), for conservation checks.

    The gas in a closed chamber with P V^alpha = const stores
    P V / (alpha - 1) (alpha = ``alpha_work``); the ambient pressure on the rod
    adds Pa Ar x; the knee stop spring k pen^2 / 2 while penetrating.

    Returns
    -------
    (leg_kinetic_j, leg_potential_j, gas_j, other_j) : tuple of float
    """
    th1 = state[THETA1]
    kinetic, potential = leg_energy(th1, state[THETA2], state[DTHETA1], state[DTHETA2], robot,
                                    PHYSICAL_MODEL)
    x = piston_position(th1, act)
    v1, v2 = chamber_volumes(x, act)
    gas = (state[P1] * v1 + state[P2] * v2) / (act.alpha_work - 1.0)
    other = act.ambient_pressure_pa * act.rod_area_m2 * x
    pen = state[THETA2] - robot.knee_stop_angle_rad
    if sim.knee_stop_enabled != 0.0 and pen > 0.0:
        other += 0.5 * robot.knee_stop_stiffness_nm_per_rad * pen * pen
    return kinetic, potential, gas, other


def balanced_pressures(act: ActuatorParams, p2_pa: float | None = None) -> tuple[float, float]:
    """Chamber pressures with zero pneumatic force: P1 A1 = P2 A2 + Pa Ar.

    Parameters
    ----------
    act : ActuatorParams
    p2_pa : float, optional
        Rod-side pressure (Pa); default halfway between ambient and supply.

    Returns
    -------
    (p1_pa, p2_pa) : tuple of float
    """
    if p2_pa is None:
        p2_pa = 0.5 * (act.supply_pressure_pa + act.ambient_pressure_pa)
    p1_pa = (p2_pa * act.annulus_area_m2 + act.ambient_pressure_pa * act.rod_area_m2) \
        / act.piston_area_m2
    return float(p1_pa), float(p2_pa)


def new_plant(robot: RobotParams, act: ActuatorParams, sim: SimParams, theta1_rad: float = 0.0,
              theta2_rad: float | None = None, dtheta1_radps: float = 0.0,
              dtheta2_radps: float = 0.0, p1_pa: float | None = None,
              p2_pa: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Initial plant state and tube memory (the past is at rest at the initial pressures).

    Parameters
    ----------
    robot, act, sim : RobotParams, ActuatorParams, SimParams
    theta1_rad, theta2_rad : float
        Initial angles (rad); theta2 defaults to the knee-stop angle (straight leg).
    dtheta1_radps, dtheta2_radps : float
        Initial rates (rad/s).
    p1_pa, p2_pa : float, optional
        Initial chamber pressures (Pa); default :func:`balanced_pressures`.

    Returns
    -------
    (state, hist) : tuple of ndarray
        Shapes (PLANT_STATE_SIZE,) and (history_length, HIST_SIZE).

    Raises
    ------
    ValueError
        If the initial piston position is outside the stroke or a pressure
        is not positive.
    """
    for value, cls, name in ((robot, RobotParams, "robot"), (act, ActuatorParams, "act"),
                             (sim, SimParams, "sim")):
        if not isinstance(value, cls):
            raise ValueError(f"{name} must be a params.{cls.__name__}, got {type(value).__name__}")
    bp1, bp2 = balanced_pressures(act, p2_pa)
    p1 = bp1 if p1_pa is None else float(p1_pa)
    p2 = bp2 if p2_pa is None else float(p2_pa)
    if not (p1 > 0.0 and p2 > 0.0):
        raise ValueError(f"initial pressures must be > 0 Pa, got {p1!r}, {p2!r}")
    x = piston_position(float(theta1_rad), kernel_params(act))
    if not 0.0 <= x <= act.stroke_m:
        raise ValueError(f"initial theta1 = {theta1_rad!r} rad puts the piston at x = {x:.4f} m, "
                         f"outside [0, {act.stroke_m}] m")
    th2 = robot.knee_stop_angle_rad if theta2_rad is None else float(theta2_rad)
    state = np.zeros(PLANT_STATE_SIZE)
    state[THETA1] = theta1_rad
    state[THETA2] = th2
    state[DTHETA1] = dtheta1_radps
    state[DTHETA2] = dtheta2_radps
    state[P1] = p1
    state[P2] = p2
    hist = np.zeros((history_length(act, sim.step_s), HIST_SIZE))
    hist[:, 0] = p1
    hist[:, 1] = p2
    return state, hist
