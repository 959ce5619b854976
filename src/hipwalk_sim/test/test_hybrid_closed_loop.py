"""The hybrid controller's measured goals and the passive gait, on the full plant (offline).

On the brisk walk the hybrid controller's RMS theta1 error after settling is
at most half the paper controller's, and no worse on stroll and average
(same plant, same seed). Short runs: 6 s, 2 s settling. Measured here (seed
1): stroll 0.0059 -> 0.0033, average 0.0045 -> 0.0031, brisk 0.118 -> 0.0070
rad; passive gait 0.029 -> 0.0069 rad. The brisk walk's goal over 10 s: at
most 0.008 rad with at most 0.5 % of the samples at the torque limit. And a contact model that is wrong
must not cost: with the plant's knee stop off its calibration by +-0.02 rad,
soft or stiff, or missing, the hybrid is no worse than the paper's law
(10 s runs, the six cells of docs/MODEL.md §9 and their knee-stop corners).
"""
from __future__ import annotations

import numpy as np
import pytest

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_sim.core import draws as dr
from hipwalk_sim.core.closed_loop import run_closed_loop
from hipwalk_sim.tools.offline_sim import main as offline_main

DURATION_S = 6.0
SETTLE_S = 2.0


def rms(gait: str, controller: str, **kwargs) -> dict:
    cfg = load_config(CONFIG_DIR, overrides={"trajectory.controller": controller})
    return run_closed_loop(cfg, gait, duration_s=DURATION_S, settle_s=SETTLE_S, **kwargs).metrics


@pytest.fixture(scope="module")
def results():
    return {(g, c): rms(g, c) for g in ("stroll", "average", "brisk", "passive")
            for c in ("paper", "hybrid")}


def test_hybrid_halves_the_brisk_error(results):
    paper, hybrid = results["brisk", "paper"], results["brisk", "hybrid"]
    assert paper["rms_error_rad"] > 0.08           # the paper's finding: brisk fails
    assert hybrid["rms_error_rad"] <= 0.5 * paper["rms_error_rad"]
    assert hybrid["rms_error_rad"] < 0.02          # measured 0.0070
    assert hybrid["failed"] == 0.0


def test_brisk_with_the_stop_meets_its_target_within_the_torque_limit():
    """The brisk walk's goal (docs/MODEL.md §9): RMS <= 0.008 rad over 10 s (2 s settling),
    with the torque at its limit on at most 0.5 % of the samples."""
    cfg = load_config(CONFIG_DIR, overrides={"trajectory.controller": "hybrid"})
    m = run_closed_loop(cfg, "brisk", duration_s=10.0, settle_s=SETTLE_S).metrics
    assert m["knee_impacts_after_settle"] >= 7     # the stop is hit every stride
    assert m["rms_error_rad"] <= 0.008             # measured 0.0068
    assert m["torque_saturated_share"] <= 0.005    # measured 0


@pytest.mark.parametrize("gait", ("stroll", "average"))
def test_hybrid_is_no_worse_on_stroll_and_average(results, gait):
    paper, hybrid = results[gait, "paper"], results[gait, "hybrid"]
    assert hybrid["rms_error_rad"] <= paper["rms_error_rad"]
    # The negative peak (leg back, knee locked) is where the locked-knee model helps.
    assert hybrid["error_neg_peak_rad"] <= paper["error_neg_peak_rad"]
    assert hybrid["max_error_rad"] < 0.015


def test_passive_gait_is_tracked(results):
    paper, hybrid = results["passive", "paper"], results["passive", "hybrid"]
    gait = load_config(CONFIG_DIR).gaits.get("passive")
    for m in (paper, hybrid):
        assert m["failed"] == 0.0
        assert m["rms_error_rad"] < 0.2 * gait.amplitude_rad  # measured 0.029 and 0.0069 rad
    assert hybrid["rms_error_rad"] < 0.015
    assert hybrid["rms_error_rad"] < paper["rms_error_rad"]


def test_scaling_the_passive_gait_keeps_its_shape():
    from hipwalk_sim.core.closed_loop import resolve_gait
    cfg = load_config(CONFIG_DIR)
    passive = cfg.gaits.get("passive")
    slower = resolve_gait(cfg, "passive", omega_radps=0.5 * passive.omega_radps)
    assert slower.fourier == passive.fourier and slower.amplitude_rad == passive.amplitude_rad
    result = run_closed_loop(cfg, slower, duration_s=1.0, settle_s=0.0)
    assert result.series["theta1d"][0] == pytest.approx(0.0, abs=1e-12)
    assert result.series["dtheta1d"][0] < 0.0   # from the shape, not the sine's formula


def test_offline_sim_takes_the_controller_and_the_passive_gait(capsys):
    assert offline_main(["--gait", "passive", "--controller", "hybrid", "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("hybrid controller; gait passive")
    assert offline_main(["--gait", "brisk", "--set", "trajectory.controller=hybrid",
                         "--duration", "0.5"]) == 0
    assert capsys.readouterr().out.startswith("hybrid controller; gait brisk")
    assert offline_main(["--controller", "clever"]) == 2


#: The plant's knee stop in each draw of the corner test: (angle off the calibrated
#: one, rad; stiffness and damping x nominal; a stop at all).
KNEE_STOP_CORNERS = [(angle, scale, scale, 1.0) for angle in (-0.02, 0.0, 0.02)
                     for scale in (0.5, 1.5)] + [(0.0, 1.0, 1.0, 0.0)]


@pytest.mark.parametrize("gait", ("stroll", "average", "brisk"))
def test_a_wrong_or_missing_knee_stop_never_makes_the_hybrid_worse(gait):
    """Per draw (nominal masses, the same noise): hybrid RMS <= 1.02 x the paper's; and
    where the stop is there, wherever it is, the hybrid still wins clearly."""
    cfg = load_config(CONFIG_DIR)
    n = len(KNEE_STOP_CORNERS)
    draws = dr.nominal_draws(cfg, n)
    corners = np.array(KNEE_STOP_CORNERS)
    robot = cfg.robot
    draws.update({
        "knee_stop_angle_rad": robot.knee_stop_angle_rad + corners[:, 0],
        "knee_stop_stiffness_nm_per_rad": robot.knee_stop_stiffness_nm_per_rad * corners[:, 1],
        "knee_stop_damping_nms_per_rad": robot.knee_stop_damping_nms_per_rad * corners[:, 2],
        "knee_stop_enabled": corners[:, 3]})
    errors = {}
    for controller in ("paper", "hybrid"):
        c_cfg = load_config(CONFIG_DIR, overrides={"trajectory.controller": controller})
        metrics = dr.run_draws(c_cfg, draws, gait, duration_s=10.0, settle_s=SETTLE_S)
        assert not metrics["failed"].any()
        errors[controller] = metrics["rms_error_rad"]
    ratio = errors["hybrid"] / errors["paper"]
    assert np.all(ratio <= 1.02), dict(zip(KNEE_STOP_CORNERS, ratio.round(3)))
    with_stop = corners[:, 3] == 1.0
    # Measured: at most 0.72 (average, the stop 0.02 rad beyond its calibration).
    assert np.all(ratio[with_stop] < 0.85), dict(zip(KNEE_STOP_CORNERS, ratio.round(3)))
