"""Closed-loop tests of the full cascade (valve, tubes, chambers, knee stop, sensors)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_sim.core import closed_loop as cl
from hipwalk_sim.core import draws as dr
from hipwalk_sim.core import metrics as mt
from hipwalk_sim.core.loop_kernel import CHANNELS

DURATION_S = 4.0
SETTLE_S = 2.0


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


@pytest.fixture(scope="module")
def runs(cfg):
    """The runs several tests look at (computed once)."""
    out = {}
    for gait in ("stroll", "average", "brisk"):
        out[gait] = cl.run_closed_loop(cfg, gait, duration_s=DURATION_S, settle_s=SETTLE_S)
    out["brisk_no_stop"] = cl.run_closed_loop(cfg, "brisk", duration_s=DURATION_S,
                                              settle_s=SETTLE_S, knee_stop=False)
    return out


@pytest.mark.parametrize("gait", ["stroll", "average"])
def test_tracks_stroll_and_average(cfg, runs, gait):
    m = runs[gait].metrics
    assert m["failed"] == 0.0
    # 0.3 rad amplitude; the boundary layer alone allows Phi/lambda = 0.025 rad.
    assert m["rms_error_rad"] < 0.012, m
    assert m["max_error_rad"] < 0.03, m
    assert m["rms_force_error_n"] < 5.0, m
    assert 0.3 < m["peak_torque_nm"] < 3.0, m
    s = runs[gait].series
    # The gait really is followed: the leg swings through most of the amplitude.
    late = s["t"] >= SETTLE_S
    assert np.ptp(s["theta1"][late]) > 0.9 * np.ptp(s["theta1d"][late]) > 0.25


def test_brisk_walk_suffers_from_the_knee_stop(runs):
    with_stop = runs["brisk"].metrics
    without = runs["brisk_no_stop"].metrics
    assert with_stop["knee_impacts"] > 0
    assert without["knee_impacts"] == 0
    assert without["rms_error_rad"] < 0.012
    assert with_stop["rms_error_rad"] > 3.0 * without["rms_error_rad"]
    # The knee-locked (negative) peak is the one that suffers (docs/MODEL.md §7).
    assert with_stop["error_neg_peak_rad"] > 3.0 * with_stop["error_pos_peak_rad"]


def test_series_are_consistent(cfg, runs):
    r = runs["average"]
    s = r.series
    n = int(round(DURATION_S * cfg.control.rate_hz))
    assert set(s) == set(CHANNELS)
    assert all(v.shape == (n,) for v in s.values())
    assert np.allclose(np.diff(s["t"]), cfg.control.period_s)
    g = cfg.gaits.get("average")
    assert np.allclose(s["theta1d"], -g.amplitude_rad * np.sin(g.omega_radps * s["t"]))
    assert np.allclose(s["error"], s["theta1"] - s["theta1d"])
    assert np.all(np.abs(s["torque"]) <= cfg.limits.hip_torque_nm)
    assert np.all(np.abs(s["spool"]) <= cfg.actuator.spool_max_m)
    assert np.all(s["p1"] > cfg.actuator.ambient_pressure_pa * 0.5)
    assert np.all(s["p1"] < cfg.actuator.supply_pressure_pa * 1.05)
    # The estimate follows the true velocity (10-bit sensors; a finite
    # difference of theta1 would be ~1 rad/s noisy, the gait peaks at ~0.94).
    # The truth has some fast jitter the observer does not follow.
    late = s["t"] >= SETTLE_S
    assert np.sqrt(np.mean((s["dtheta1_est"] - s["dtheta1"])[late] ** 2)) < 0.1


def test_online_metrics_equal_metrics_of_the_series(cfg, runs):
    # One implementation: the kernel's metrics and those of its recorded series are equal.
    for key in ("stroll", "brisk", "brisk_no_stop"):
        r = runs[key]
        offline = mt.compute_metrics(r.series, SETTLE_S, cfg.trajectory.boundary_layer_radps,
                                     cfg.force.boundary_layer_n, cfg.control.period_s,
                                     r.gait.omega_radps)
        for name in mt.METRIC_NAMES:
            a, b = r.metrics[name], offline[name]
            assert (math.isnan(a) and math.isnan(b)) or a == b, name


def test_a_knee_strike_counts_once_however_it_chatters(runs):
    # Each strike of the stop bounces and chatters (onsets a few ms apart); a gait
    # cycle holds one strike: average one in 2 s, brisk one a second.
    for key, strikes in (("average", 1), ("brisk", 2)):
        assert runs[key].metrics["knee_impacts_after_settle"] == strikes, key
    s = runs["average"].series
    contact = s["knee_contact"] != 0.0
    onsets = np.flatnonzero(contact[1:] & ~contact[:-1]) + 1
    assert np.count_nonzero(s["t"][onsets] >= SETTLE_S) > 5   # the chattering onsets


def _impacts(t: np.ndarray, contact: np.ndarray, min_free_s: float = mt.KNEE_MIN_FREE_S) -> int:
    acc = mt.new_accumulator()
    return sum(bool(mt.knee_impact(acc, float(ti), bool(ci), min_free_s))
               for ti, ci in zip(t, contact))


def test_a_knee_impact_is_an_onset_after_the_minimum_free_time():
    t = np.arange(2000) * 1e-3
    contact = np.zeros(t.size, dtype=bool)
    contact[:50] = True                       # at rest on the stop at the start: no impact
    contact[400:420] = True                   # a strike ...
    for start in range(440, 700, 40):         # ... chattering: free 20 ms at a time
        contact[start:start + 20] = True
    contact[1100:1200] = True                 # free 400 ms before: a second strike
    contact[1450:1460] = True                 # free 250 ms before: that strike's rebound
    assert mt.KNEE_MIN_FREE_S == 0.3
    assert _impacts(t, contact) == 2
    assert _impacts(t, contact, min_free_s=0.0) == 2 + 7 + 1
    free_start = contact.copy()
    free_start[:50] = False                   # free since before the first sample
    assert _impacts(t, free_start, min_free_s=0.5) == 1


def test_compute_metrics_on_a_synthetic_series():
    dt = 1e-3
    t = np.arange(0.0, 4.0, dt)
    w = math.pi
    th1d = -0.3 * np.sin(w * t)
    err = np.where(th1d > 0, 0.01, -0.04) * np.abs(np.sin(w * t))
    contact = np.zeros_like(t)
    contact[(t > 1.0) & (t < 1.5)] = 1.0   # onset before settle
    contact[(t > 2.5) & (t < 2.6)] = 1.0   # two onsets after
    contact[(t > 3.0) & (t < 3.2)] = 1.0
    s_traj = np.where(t < 1.234, 5.0, 0.0)
    series = dict(t=t, theta1d=th1d, error=err, torque=np.where(t > 3, -2.0, 1.0),
                  s_traj=s_traj, s_force=np.ones_like(t), force_desired=np.full_like(t, 3.0),
                  force_measured=np.full_like(t, 1.0), knee_contact=contact)
    m = mt.compute_metrics(series, 2.0, 0.5, 0.5, dt, w)
    assert m["knee_impacts"] == 3 and m["knee_impacts_after_settle"] == 2
    assert m["error_pos_peak_rad"] == pytest.approx(0.01, rel=1e-4)
    assert m["error_neg_peak_rad"] == pytest.approx(0.04, rel=1e-4)
    assert m["t_reach_traj_s"] == pytest.approx(1.234, abs=1.5 * dt)
    assert math.isnan(m["t_reach_force_s"])       # outside its layer to the end
    assert m["rms_force_error_n"] == pytest.approx(2.0)
    assert m["peak_torque_nm"] == 2.0
    assert m["max_error_rad"] == pytest.approx(0.04, rel=1e-3)
    assert m["torque_saturated_share"] == 0.0     # no limit given: none


@pytest.mark.parametrize("limit_nm, share", [(2.0, 0.5), (1.0, 1.0), (2.5, 0.0)])
def test_the_saturated_share_counts_settled_samples_at_the_torque_limit(limit_nm, share):
    # Torque 1 N m before t = 3 s, -2 N m after; settled from 2 s: half the settled samples at 2.
    dt = 1e-3
    t = np.arange(0.0, 4.0, dt)
    zeros = np.zeros_like(t)
    series = dict(t=t, theta1d=-0.3 * np.sin(math.pi * t), error=zeros,
                  torque=np.where(t >= 3.0 - dt / 2, -2.0, 1.0), s_traj=zeros, s_force=zeros,
                  force_desired=zeros, force_measured=zeros, knee_contact=zeros)
    m = mt.compute_metrics(series, 2.0 - dt / 2, 0.5, 0.5, dt, math.pi, torque_limit_nm=limit_nm)
    assert m["torque_saturated_share"] == pytest.approx(share)


def test_the_valve_saturated_share_counts_settled_samples_at_the_valve_limit():
    # The valve at its stroke limit from 1.5 to 3.5 s; settled from 2 s: 1.5 s of the 2 s.
    dt = 1e-3
    t = np.arange(0.0, 4.0, dt)
    zeros = np.zeros_like(t)
    series = dict(t=t, theta1d=-0.3 * np.sin(math.pi * t), error=zeros, torque=zeros,
                  s_traj=zeros, s_force=zeros, force_desired=zeros, force_measured=zeros,
                  knee_contact=zeros)
    assert mt.compute_metrics(series, 2.0 - dt / 2, 0.5, 0.5, dt, math.pi)[
        "valve_saturated_share"] == 0.0             # no such column: none
    series["valve_saturated"] = ((t >= 1.5 - dt / 2) & (t < 3.5 - dt / 2)).astype(float)
    m = mt.compute_metrics(series, 2.0 - dt / 2, 0.5, 0.5, dt, math.pi)
    assert m["valve_saturated_share"] == pytest.approx(0.75)


def test_metrics_of_a_series_with_missing_samples_use_its_sample_times():
    # A recorded graph run may lack samples: times come from t, not from the index.
    dt = 1e-3
    t_full = np.arange(0.0, 3.0, dt)
    keep = np.ones(t_full.size, dtype=bool)
    keep[100:600] = False                  # half a second lost before s enters its layer
    t = t_full[keep]
    s_traj = np.where(t < 1.5, 5.0, 0.0)
    ones = np.ones_like(t)
    series = dict(t=t, theta1d=-0.3 * np.sin(math.pi * t), error=0.0 * t, torque=ones,
                  s_traj=s_traj, s_force=0.0 * t, force_desired=ones, force_measured=ones,
                  knee_contact=0.0 * t)
    m = mt.compute_metrics(series, 1.0, 0.5, 0.5, dt, math.pi)
    assert m["t_reach_traj_s"] == pytest.approx(1.5, abs=1.5 * dt)   # index-based: 1.0
    assert m["t_reach_force_s"] == 0.0
    assert m["t_end_s"] == pytest.approx(3.0)


def test_vectorised_identical_draws_equal_the_single_run(cfg):
    single = cl.run_closed_loop(cfg, "average", duration_s=2.5, settle_s=1.0)
    many = dr.run_draws(cfg, dr.nominal_draws(cfg, 3), "average", duration_s=2.5, settle_s=1.0)
    for name in mt.METRIC_NAMES:
        values = many[name]
        assert values.shape == (3,)
        a = single.metrics[name]
        for v in values:
            assert (math.isnan(a) and math.isnan(v)) or v == a, name


def test_each_draw_changes_the_plant_only(cfg):
    """A draw must act like the same values given to the plant (controller nominal)."""
    nominal = dr.nominal_draws(cfg, 1)
    changes = {"upper_mass_kg": 1.15, "lower_mass_kg": 1.2, "upper_inertia_kgm2": 0.85,
               "lower_inertia_kgm2": 1.2, "viscous_friction_nspm": 0.8,
               "coulomb_friction_n": 1.2, "supply_pressure_pa": 0.85}
    draws = {k: np.repeat(v, len(changes) + 1) for k, v in nominal.items()}
    for i, (name, factor) in enumerate(changes.items()):
        draws[name][i] *= factor
    many = dr.run_draws(cfg, draws, "average", duration_s=1.5, settle_s=0.5)
    base = many["rms_error_rad"][-1]
    for i, name in enumerate(changes):
        value = float(draws[name][i])
        single = cl.run_closed_loop(cfg, "average", duration_s=1.5, settle_s=0.5,
                                    plant_overrides={name: value})
        for metric in ("rms_error_rad", "rms_force_error_n", "peak_torque_nm"):
            assert many[metric][i] == pytest.approx(single.metrics[metric], rel=1e-12), name
        assert many["rms_error_rad"][i] != base, name   # the draw did change something


def test_a_knee_stop_draw_changes_the_plants_stop_only(cfg):
    """A knee-stop draw acts like the same stop given to the plant (controller nominal)."""
    stop = cfg.robot
    changes = [{"knee_stop_angle_rad": stop.knee_stop_angle_rad + 0.015},
               {"knee_stop_stiffness_nm_per_rad": 0.6 * stop.knee_stop_stiffness_nm_per_rad},
               {"knee_stop_damping_nms_per_rad": 1.4 * stop.knee_stop_damping_nms_per_rad},
               {}]                                           # the nominal stop
    draws = dr.nominal_draws(cfg, len(changes) + 1)
    for name in cl.KNEE_STOP_FIELDS:
        section = getattr(cfg, cl.KNEE_STOP_FIELDS[name])
        draws[name] = np.full(len(changes) + 1, float(getattr(section, name)))
    for i, change in enumerate(changes):
        for name, value in change.items():
            draws[name][i] = value
    draws["knee_stop_enabled"][-1] = 0.0                    # and one without a stop
    many = dr.run_draws(cfg, draws, "brisk", duration_s=1.5, settle_s=0.5)
    for i, change in enumerate(changes):
        single = cl.run_closed_loop(cfg, "brisk", duration_s=1.5, settle_s=0.5,
                                    plant_overrides=change)
        assert many["rms_error_rad"][i] == pytest.approx(single.metrics["rms_error_rad"],
                                                         rel=1e-12), change
    assert len(set(many["rms_error_rad"][:3])) == 3 and many["rms_error_rad"][0] != many["rms_error_rad"][3]
    free = cl.run_closed_loop(cfg, "brisk", duration_s=1.5, settle_s=0.5, knee_stop=False)
    assert many["rms_error_rad"][-1] == pytest.approx(free.metrics["rms_error_rad"], rel=1e-12)
    assert many["knee_impacts"][-1] == 0.0 < many["knee_impacts"][3]


def test_knee_stop_draws_are_reproducible_spread_and_checked(cfg):
    d1 = dr.draw_knee_stops(cfg, 400, seed=5)
    assert all(np.array_equal(d1[k], v) for k, v in dr.draw_knee_stops(cfg, 400, seed=5).items())
    r = cfg.robot
    angle_error = d1["knee_stop_angle_rad"] - r.knee_stop_angle_rad
    assert np.abs(angle_error).max() <= 0.02 and np.std(angle_error) > 0.008
    for name in ("knee_stop_stiffness_nm_per_rad", "knee_stop_damping_nms_per_rad"):
        ratio = d1[name] / getattr(r, name)
        assert 0.5 <= ratio.min() and ratio.max() <= 1.5 and np.std(ratio) > 0.2
    assert set(np.unique(d1["knee_stop_enabled"])) == {0.0, 1.0}
    assert 0.12 < 1.0 - d1["knee_stop_enabled"].mean() < 0.28   # a fifth without a stop
    base = dr.nominal_draws(cfg, 2)
    for bad in ({"knee_stop_stiffness_nm_per_rad": np.array([200.0, 0.0])},
                {"knee_stop_enabled": np.array([1.0, 0.5])},
                {"knee_stop_angle_rad": np.array([0.0, np.nan])},
                {"knee_stop_damping_nms_per_rad": np.ones(3)}):
        with pytest.raises(ValueError, match="knee"):
            dr.run_draws(cfg, {**base, **bad}, "stroll", duration_s=0.1)
    for bad_args in ({"angle_error_rad": -0.1}, {"spread": 1.0}, {"no_stop_share": 1.5}):
        with pytest.raises(ValueError):
            dr.draw_knee_stops(cfg, 10, **bad_args)


def test_random_draws_are_reproducible_and_spread(cfg):
    d1 = dr.draw_parameters(cfg, 50, 0.2, seed=5)
    d2 = dr.draw_parameters(cfg, 50, 0.2, seed=5)
    for name, section in cl.DRAW_FIELDS.items():
        nominal = getattr(getattr(cfg, section), name)
        assert np.array_equal(d1[name], d2[name])
        assert np.all(np.abs(d1[name] / nominal - 1.0) <= 0.2 + 1e-12)
        assert np.std(d1[name] / nominal) > 0.05


def test_options(cfg):
    exact = cl.controller_gains(cfg, model_error=False)
    assert (exact.mass_factor, exact.coriolis_factor, exact.gravity_factor) == (1.0, 1.0, 1.0)
    assert cl.controller_gains(cfg, model_error=True) == cfg.trajectory
    g = cl.resolve_gait(cfg, "stroll", omega_radps=2.0)
    assert g.name == "custom" and g.omega_radps == 2.0
    assert g.amplitude_rad == cfg.gaits.get("stroll").amplitude_rad
    ideal = cl.run_closed_loop(cfg, "stroll", duration_s=0.5, settle_s=0.0, ideal_sensors=True)
    noisy = cl.run_closed_loop(cfg, "stroll", duration_s=0.5, settle_s=0.0)
    # Exact sensing: only the round trip theta1 -> x -> theta1 differs.
    assert np.allclose(ideal.series["error_measured"], ideal.series["error"], rtol=0, atol=1e-12)
    assert not np.array_equal(noisy.series["error_measured"], noisy.series["error"])
    with pytest.raises(ValueError):
        cl.run_closed_loop(cfg, "stroll", duration_s=-1.0)
    with pytest.raises(ValueError):
        cl.run_closed_loop(cfg, "stroll", duration_s=1.0, plant_overrides={"bogus": 1.0})
    with pytest.raises(ValueError):
        dr.run_draws(cfg, {"upper_mass_kg": np.ones(2)}, "stroll", duration_s=1.0)


@pytest.mark.parametrize("supply_factor", [0.8, 1.3])
def test_force_controller_survives_a_supply_pressure_it_does_not_know(supply_factor):
    """A true supply 30 % above the controller's belief drives the chambers beyond
    the believed Ps; the valve must still act (it once centred for good: RMS 0.36 rad)."""
    cfg = load_config(CONFIG_DIR)
    result = cl.run_closed_loop(cfg, "average", duration_s=4.0, plant_overrides={
        "supply_pressure_pa": supply_factor * cfg.actuator.supply_pressure_pa})
    assert result.metrics["failed"] == 0.0
    assert result.metrics["rms_error_rad"] < 0.01


def _synthetic_series(n: int, dt: float, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    th1d = -0.3 * np.sin(math.pi * t)
    contact = (rng.random(n) < 0.003).astype(float)  # short contacts, some on chunk edges
    s_traj = np.where(rng.random(n) < 0.002, 5.0, 0.0)
    return dict(t=t, theta1d=th1d, error=rng.normal(0.0, 0.01, n),
                torque=rng.normal(0.0, 1.0, n), s_traj=s_traj, s_force=rng.normal(0.0, 0.3, n),
                force_desired=rng.normal(0.0, 2.0, n), force_measured=rng.normal(0.0, 2.0, n),
                knee_contact=contact)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_metrics_fed_in_chunks_equal_the_metrics_of_the_whole_series(seed):
    dt, w = 1e-3, math.pi
    series = _synthetic_series(5003, dt, seed)
    series["knee_contact"][3495:3510] = 1.0
    whole = mt.compute_metrics(series, 1.0, 0.5, 0.5, dt, w)
    rng = np.random.default_rng(seed)
    # Chunk edges at random, and where a crossing of cos(wt) (between samples 1500 and
    # 1501, 2500 and 2501, ...) or that knee contact (3495 to 3509) spans two chunks.
    edges = sorted(set(rng.integers(1, 5003, 40).tolist()) | {1000, 1501, 2501, 3500})
    metrics = mt.TrackingMetrics(1.0, 0.5, 0.5, dt, w)
    for lo, hi in zip([0] + edges, edges + [5003]):
        metrics.add({key: value[lo:hi] for key, value in series.items()})
    chunked = metrics.result()
    assert whole["knee_impacts"] > 3 and whole["error_pos_peak_rad"] > 0
    for name in mt.METRIC_NAMES:
        a, b = whole[name], chunked[name]
        assert (math.isnan(a) and math.isnan(b)) or a == b, name


def test_a_chunk_ending_outside_the_layer_gets_its_reach_time_from_the_next_chunk():
    dt = 1e-3
    series = _synthetic_series(2000, dt, 4)
    series["s_traj"] = np.where(series["t"] < 0.9995, 5.0, 0.0)   # outside to sample 999
    metrics = mt.TrackingMetrics(0.5, 0.5, 0.5, dt, math.pi)
    metrics.add({key: value[:1000] for key, value in series.items()})
    assert math.isnan(metrics.result()["t_reach_traj_s"])          # outside at the last sample
    metrics.add({key: value[1000:] for key, value in series.items()})
    assert metrics.result()["t_reach_traj_s"] == pytest.approx(1.0)
