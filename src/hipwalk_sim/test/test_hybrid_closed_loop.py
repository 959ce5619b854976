"""The hybrid controller's measured goal and the passive gait, on the full plant (offline).

Issue 9: on the brisk walk the hybrid controller's RMS theta1 error after
settling is at most half the paper controller's, and no worse on stroll and
average (same plant, same seed). Short runs: 6 s, 2 s settling. Measured
here (seed 1): stroll 0.0059 -> 0.0034, average 0.0045 -> 0.0034, brisk
0.118 -> 0.011 rad; passive gait 0.029 -> 0.0074 rad.
"""
from __future__ import annotations

import pytest

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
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
    assert hybrid["rms_error_rad"] < 0.02          # measured 0.011
    assert hybrid["failed"] == 0.0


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
        assert m["rms_error_rad"] < 0.2 * gait.amplitude_rad  # measured 0.029 and 0.0074 rad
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
