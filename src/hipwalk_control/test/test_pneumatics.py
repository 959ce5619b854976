"""Orifice flow, tubes, chambers, valve and force: analytic and textbook facts."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core import pneumatics as pn
from hipwalk_control.core.config import load_config
from hipwalk_control.core.kernel import rk4_integrator
from hipwalk_control.core.params import ConfigError, kernel_params, replace
from source_tree import CONFIG_DIR


@pytest.fixture(scope="module")
def actuator():
    return load_config(CONFIG_DIR).actuator


@pytest.fixture(scope="module")
def act(actuator):
    return kernel_params(actuator)


# --- orifice flow -------------------------------------------------------------

def test_flow_constants_match_the_printed_values(act):
    # docs/MODEL.md §6 / Richer & Hurmuzlu: C1 = 0.040418, C2 = 0.156174 for air.
    c1, c2 = pn.flow_constants(act)
    assert c1 == pytest.approx(0.040418, rel=2e-5)
    assert c2 == pytest.approx(0.156174, rel=2e-5)
    assert pn.critical_pressure_ratio(act) == pytest.approx(0.528282, abs=1e-6)


def test_yaml_critical_ratio_consistency_check(actuator):
    assert pn.check_pneumatic_params(actuator) == pytest.approx(0.528282, abs=1e-6)
    with pytest.raises(ConfigError, match="critical_pressure_ratio"):
        pn.check_pneumatic_params(replace(actuator, critical_pressure_ratio=0.6))


@pytest.mark.parametrize("p_up", [1.5e5, 6.0e5])
def test_flow_continuous_at_critical_ratio(act, p_up):
    r_cr = pn.critical_pressure_ratio(act)
    area = 1e-6
    at = pn.mass_flow(p_up, r_cr * p_up, area, act)
    for eps in (1e-12, 1e-10):
        left = pn.mass_flow(p_up, r_cr * (1 - eps) * p_up, area, act)
        right = pn.mass_flow(p_up, r_cr * (1 + eps) * p_up, area, act)
        assert right == pytest.approx(left, rel=1e-9)
        assert at == pytest.approx(left, rel=1e-9)


def test_flow_has_no_jump_near_critical_ratio(act):
    # Switching at the YAML's rounded 0.528 instead of the exact ratio would leave a
    # relative jump of ~1.7e-7; the smooth function changes by < 1e-8 per 1e-6 of r here.
    p_up = 5e5
    ratios = np.linspace(0.527, 0.5295, 2501)
    flows = np.array([pn.mass_flow(p_up, r * p_up, 1e-6, act) for r in ratios])
    assert np.max(np.abs(np.diff(flows))) / flows[0] < 2e-8


def test_flow_zero_at_equal_pressures(act):
    for p in (1.01325e5, 3e5, 6e5):
        assert pn.mass_flow(p, p, 2e-6, act) == 0.0
    assert pn.mass_flow(6e5, 1e5, 0.0, act) == 0.0


def test_flow_antisymmetric(act):
    for p_a in np.linspace(1.0e5, 6.0e5, 11):
        for p_b in np.linspace(1.0e5, 6.0e5, 13):
            fwd = pn.mass_flow(p_a, p_b, 1.5e-6, act)
            assert pn.mass_flow(p_b, p_a, 1.5e-6, act) == -fwd
            assert (fwd > 0) == (p_a > p_b) or p_a == p_b


def test_choked_flow_independent_of_downstream(act):
    p_up = 6e5
    r_cr = pn.critical_pressure_ratio(act)
    ref = pn.mass_flow(p_up, 1e3, 1e-6, act)
    for p_down in np.linspace(1e3, 0.999 * r_cr * p_up, 17):
        assert pn.mass_flow(p_up, p_down, 1e-6, act) == pytest.approx(ref, rel=1e-14)
    # ... and not so beyond the critical ratio
    assert pn.mass_flow(p_up, 0.8 * p_up, 1e-6, act) < 0.99 * ref


def test_flow_matches_textbook_nozzle_formulas(act):
    k, r_gas, t, cf = act.heat_ratio, act.gas_constant_jpkgk, act.temperature_k, \
        act.discharge_coefficient
    area, p0 = 1e-6, 6e5
    # Choked: mdot = Cd A p0 sqrt(k/(R T)) (2/(k+1))^((k+1)/(2(k-1)))
    choked = (cf * area * p0 * math.sqrt(k / (r_gas * t))
              * (2 / (k + 1)) ** ((k + 1) / (2 * (k - 1))))
    assert pn.mass_flow(p0, 1.01325e5, area, act) == pytest.approx(choked, rel=1e-12)
    # Hand-computed: 0.8 * 1e-6 * 0.040418 * 6e5 / sqrt(293.15) = 1.1331e-3 kg/s.
    assert pn.mass_flow(p0, 1.01325e5, area, act) == pytest.approx(1.1331e-3, rel=1e-4)
    # Subsonic isentropic nozzle: mdot = Cd A p0 sqrt(2k/((k-1) R T) (r^(2/k) - r^((k+1)/k)))
    for r in (0.6, 0.8, 0.95):
        sub = cf * area * p0 * math.sqrt(2 * k / ((k - 1) * r_gas * t)
                                         * (r ** (2 / k) - r ** ((k + 1) / k)))
        assert pn.mass_flow(p0, r * p0, area, act) == pytest.approx(sub, rel=1e-12)


def test_flow_incompressible_limit(act):
    # Near equal pressures the orifice is Bernoulli's: mdot = Cd A sqrt(2 rho dP).
    p_up, area = 4e5, 1e-6
    rho = p_up / (act.gas_constant_jpkgk * act.temperature_k)
    for dp in (1.0, 10.0, 100.0):
        bern = act.discharge_coefficient * area * math.sqrt(2 * rho * dp)
        assert pn.mass_flow(p_up, p_up - dp, area, act) == pytest.approx(bern, rel=1e-3)


def test_flow_monotone_in_downstream_pressure(act):
    p_up = 6e5
    flows = [pn.mass_flow(p_up, p, 1e-6, act) for p in np.linspace(0.53 * p_up, p_up, 200)]
    assert np.all(np.diff(flows) < 0.0)


def test_flow_rejects_bad_input(act):
    with pytest.raises(ValueError, match="area"):
        pn.mass_flow(6e5, 1e5, -1e-7, act)
    with pytest.raises(ValueError, match="pressure"):
        pn.mass_flow(6e5, 0.0, 1e-7, act)


# --- tubes ---------------------------------------------------------------------

def test_tube_attenuation_and_delay(actuator, act):
    mu, r_gas, t, length, d, k = (act.air_viscosity_pas, act.gas_constant_jpkgk,
                                  act.temperature_k, act.tube_length_m,
                                  act.tube_inner_diameter_m, act.heat_ratio)
    c = math.sqrt(k * r_gas * t)
    assert c == pytest.approx(343.2, abs=0.1)
    for p in (1.2e5, 6e5):
        # eq 33 as printed: exp(-32 mu R T L / (2 c P D^2))
        phi = math.exp(-32 * mu * r_gas * t * length / (2 * c * p * d * d))
        assert pn.tube_attenuation(p, act) == pytest.approx(phi, rel=1e-12)
        assert 0.9 < pn.tube_attenuation(p, act) < 1.0
    assert pn.tube_attenuation(1.2e5, act) < pn.tube_attenuation(6e5, act)
    assert pn.tube_delay_s(act) == pytest.approx(0.3 / 343.2, rel=1e-3)  # about 0.874 ms
    short = kernel_params(replace(actuator, tube_length_m=0.0))
    assert pn.tube_attenuation(3e5, short) == 1.0
    assert pn.tube_delay_s(short) == 0.0


# --- chambers ------------------------------------------------------------------

def test_chamber_volumes(act):
    a1 = math.pi * act.bore_m ** 2 / 4
    a2 = a1 - math.pi * act.rod_m ** 2 / 4
    v1, v2 = pn.chamber_volumes(0.0, act)
    assert v1 == pytest.approx(act.dead_volume_1_m3)
    assert v2 == pytest.approx(act.dead_volume_2_m3 + a2 * act.stroke_m)
    v1, v2 = pn.chamber_volumes(act.stroke_m, act)
    assert v1 == pytest.approx(act.dead_volume_1_m3 + a1 * act.stroke_m)
    assert v2 == pytest.approx(act.dead_volume_2_m3)
    with pytest.raises(ValueError, match="volume"):
        pn.chamber_volumes(-1.0, act)


def _rk4(f, y, t, h):
    # f(t, y): the input of the project's integrator is the stage time.
    return rk4_integrator(lambda state, t_s, _params: f(t_s, state))(y, t, t + h / 2, t + h,
                                                                      None, h)


def test_closed_chambers_follow_polytropic_law(act):
    # Zero valve area, piston driven by x(t): P V^alpha_work = const in each chamber.
    def motion(t):
        w = 2 * math.pi * 3.0
        return 0.05 + 0.04 * math.sin(w * t), 0.04 * w * math.cos(w * t)

    def rhs(t, y):
        x, dx = motion(t)
        return np.array(pn.chamber_pressure_rates(y[0], y[1], x, dx, 0.0, 0.0, 0.0, 0.0, act))

    y = np.array([2.0e5, 3.0e5])
    alpha = act.alpha_work
    v1, v2 = pn.chamber_volumes(motion(0.0)[0], act)
    inv1, inv2 = y[0] * v1 ** alpha, y[1] * v2 ** alpha
    h, t = 2e-4, 0.0
    worst = 0.0
    p1_seen = [y[0]]
    for _ in range(2500):   # 0.5 s, 1.5 cycles of +-40 mm
        y = _rk4(rhs, y, t, h)
        t += h
        v1, v2 = pn.chamber_volumes(motion(t)[0], act)
        worst = max(worst, abs(y[0] * v1 ** alpha / inv1 - 1), abs(y[1] * v2 ** alpha / inv2 - 1))
        p1_seen.append(y[0])
    assert worst < 1e-6
    # ... and the pressures did change a lot (the check is not vacuous)
    assert max(p1_seen) / min(p1_seen) > 3.0


def test_isothermal_mass_balance(actuator):
    # With all alphas = 1, m = P V / (R T) and dm/dt = mdot_in - mdot_out.
    kp = kernel_params(replace(actuator, alpha_in=1.0, alpha_out=1.0, alpha_work=1.0))
    rt = kp.gas_constant_jpkgk * kp.temperature_k
    x, dx, p1, p2 = 0.03, 0.2, 2.5e5, 3.5e5
    m1i, m1o, m2i, m2o = 1.1e-4, 0.3e-4, 0.2e-4, 0.7e-4
    dp1, dp2 = pn.chamber_pressure_rates(p1, p2, x, dx, m1i, m1o, m2i, m2o, kp)
    v1, v2 = pn.chamber_volumes(x, kp)
    dm1 = (dp1 * v1 + p1 * kp.piston_area_m2 * dx) / rt       # V1' = A1 x'
    dm2 = (dp2 * v2 - p2 * kp.annulus_area_m2 * dx) / rt      # V2' = -A2 x'
    assert dm1 == pytest.approx(m1i - m1o, rel=1e-12)
    assert dm2 == pytest.approx(m2i - m2o, rel=1e-12)


def test_valve_chamber_flows_directions(act):
    ps, pa = act.supply_pressure_pa, act.ambient_pressure_pa
    m = pn.valve_chamber_flows(3e5, 2e5, 1e-6, 0.0, 1.0, 1.0, act)
    assert m[0] == pytest.approx(pn.mass_flow(ps, 3e5, 1e-6, act))
    assert m[3] == pytest.approx(pn.mass_flow(2e5, pa, 1e-6, act))
    assert m[1] == 0.0 and m[2] == 0.0
    m = pn.valve_chamber_flows(3e5, 2e5, 0.0, 1e-6, 0.5, 0.8, act)
    assert m[1] == pytest.approx(0.5 * pn.mass_flow(3e5, pa, 1e-6, act))
    assert m[2] == pytest.approx(0.8 * pn.mass_flow(ps, 2e5, 1e-6, act))
    assert m[0] == 0.0 and m[3] == 0.0
    # Chamber 1 above supply: path a makes it an outflow of chamber 1.
    m = pn.valve_chamber_flows(7e5, 2e5, 1e-6, 0.0, 1.0, 1.0, act)
    assert m[0] == 0.0 and m[1] > 0.0


# --- valve ---------------------------------------------------------------------

def test_valve_paths_exclusive_dead_band_and_saturation(act):
    umax, overlap, amax = act.spool_max_m, act.spool_overlap_m, act.valve_max_area_m2
    for u in np.linspace(-2 * umax, 2 * umax, 4001):
        a, b = pn.valve_areas(u, act)
        assert a == 0.0 or b == 0.0
        assert 0.0 <= a <= amax and 0.0 <= b <= amax
        if abs(u) <= overlap:
            assert a == 0.0 and b == 0.0
        if u > overlap:
            assert a > 0.0
        if u < -overlap:
            assert b > 0.0
        if abs(u) >= umax:
            assert max(a, b) == pytest.approx(amax, rel=1e-12)
    # linear in the opening: half the opening, half the area
    half = overlap + 0.5 * (umax - overlap)
    assert pn.valve_areas(half, act)[0] == pytest.approx(amax / 2, rel=1e-12)
    assert pn.valve_areas(-half, act)[1] == pytest.approx(amax / 2, rel=1e-12)


def test_current_spool_round_trip(act):
    umax = act.spool_max_m
    for u in np.linspace(-umax, umax, 101):
        back = pn.spool_from_current(pn.current_from_spool(u, act), act)
        assert back == pytest.approx(u, abs=1e-15)
    # 4..20 mA valve: 12 mA centre, 4 and 20 mA full travel
    assert pn.spool_from_current(0.012, act) == pytest.approx(0.0, abs=1e-15)
    assert pn.spool_from_current(0.020, act) == pytest.approx(umax)
    assert pn.spool_from_current(0.004, act) == pytest.approx(-umax)
    assert pn.spool_from_current(0.030, act) == pytest.approx(umax)   # saturated
    assert pn.current_from_spool(5 * umax, act) == pytest.approx(0.020)


def test_spool_from_area_inverts_valve_areas(act):
    amax = act.valve_max_area_m2
    for area in np.linspace(-amax, amax, 201):
        u = pn.spool_from_area(area, act)
        a, b = pn.valve_areas(u, act)
        assert a - b == pytest.approx(area, rel=1e-12, abs=1e-18)
    assert pn.spool_from_area(0.0, act) == 0.0
    assert pn.spool_from_area(3 * amax, act) == pytest.approx(act.spool_max_m)
    assert pn.spool_from_area(-3 * amax, act) == pytest.approx(-act.spool_max_m)


# --- force ---------------------------------------------------------------------

def test_actuator_force(act):
    pa = act.ambient_pressure_pa
    assert pn.actuator_force(pa, pa, act) == pytest.approx(0.0, abs=1e-12)
    a1 = math.pi * act.bore_m ** 2 / 4
    a2 = a1 - math.pi * act.rod_m ** 2 / 4
    base = pn.actuator_force(3e5, 2e5, act)
    assert pn.actuator_force(3e5 + 1e4, 2e5, act) - base == pytest.approx(1e4 * a1, rel=1e-9)
    assert pn.actuator_force(3e5, 2e5 + 1e4, act) - base == pytest.approx(-1e4 * a2, rel=1e-9)
    # full supply on the bore side, ambient on the rod side: (Ps - Pa) A1
    ps = act.supply_pressure_pa
    assert pn.actuator_force(ps, pa, act) == pytest.approx((ps - pa) * a1, rel=1e-12)


def test_reduced_chamber_rates_fill_and_vent(act):
    dp1, dp2 = pn.reduced_chamber_rates(3e5, 3e5, 0.05, 0.0, act.spool_max_m, act)
    assert dp1 > 0.0 and dp2 < 0.0
    dp1, dp2 = pn.reduced_chamber_rates(3e5, 3e5, 0.05, 0.0, -act.spool_max_m, act)
    assert dp1 < 0.0 and dp2 > 0.0
    assert pn.reduced_chamber_rates(3e5, 3e5, 0.05, 0.0, 0.0, act) == (0.0, 0.0)
