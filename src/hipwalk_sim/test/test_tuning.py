"""Gain tuning: the search space, the objective, the Dask runner and the ``tune`` command."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import ConfigError
from hipwalk_sim.core import draws as dr
from hipwalk_sim.core import tuning
from hipwalk_sim.tools import draw_runners, tune
from source_tree import CONFIG_DIR

# Short runs: what is checked is the machinery, not the gains of a 10 s walk.
SHORT = ["--gait", "average", "--controller", "paper", "--draws", "3", "--trials", "5",
         "--duration", "1.5", "--settle", "0.5", "--seed", "3", "--no-progress", "--no-figures"]


def test_the_shipped_space_loads_for_both_controllers():
    for controller in ("paper", "hybrid"):
        dimensions, objective = tuning.load_space(CONFIG_DIR / tuning.SPACE_FILE, controller,
                                                  CONFIG_DIR)
        cfg = load_config(CONFIG_DIR)
        start = tuning.current_values(cfg, dimensions)
        # The configured gains lie inside the space: trial 0 is a point the search could reach.
        for d in dimensions:
            assert d.low <= start[d.key] <= d.high, d
        assert objective.rms_percentile == 90.0


@pytest.mark.parametrize("entry, words", [
    ({"trajectory.lambda_per_s": {"low": 30.0, "high": 10.0}}, "low must be below high"),
    ({"trajectory.eta_nm": {"low": 0.0, "high": 1.0, "log": True}}, "log scale needs low > 0"),
    ({"trajectory.lambda_per_s": {"low": -5.0, "high": 10.0}}, "trajectory.lambda_per_s"),
    ({"trajectory.no_such_gain": {"low": 1.0, "high": 2.0}}, "unknown parameter"),
    ({"trajectory.lambda_per_s": {"low": "fast", "high": 2.0}}, "finite number"),
    ({"trajectory.lambda_per_s": [1.0, 2.0]}, "must be {low: L, high: H"),
])
def test_a_bad_search_space_is_one_line_and_exit_2(tmp_path, capsys, entry, words):
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"objective": shipped_objective(), "space": {"paper": entry}}))
    with pytest.raises(ConfigError, match="space.paper"):
        tuning.load_space(space, "paper", CONFIG_DIR)
    status = tune.main([*SHORT, "--in-process", "--space", str(space), "--out", str(tmp_path)])
    error = capsys.readouterr().err
    assert status == 2
    assert error.count("\n") == 1 and error.startswith("tune: error: ") and words in error, error


def shipped_objective() -> dict:
    return yaml.safe_load((CONFIG_DIR / tuning.SPACE_FILE).read_text())["objective"]


@pytest.mark.parametrize("change", ["drop", "unknown"])
def test_the_objective_needs_every_key_and_no_other(tmp_path, capsys, change):
    """config/tune.yaml is the objective's one home: a file of that shape gives all of it."""
    objective = shipped_objective()
    if change == "drop":
        del objective["valve_saturation_penalty_rad"]
    else:
        objective["cost_per_joule"] = 1.0
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"objective": objective, "space": {
        "paper": {"trajectory.lambda_per_s": {"low": 10.0, "high": 30.0}}}}))
    status = tune.main([*SHORT, "--in-process", "--space", str(space), "--out", str(tmp_path)])
    error = capsys.readouterr().err
    assert status == 2
    assert error.count("\n") == 1 and "objective needs exactly" in error, error


def test_an_unreachable_scheduler_is_one_line_and_exit_2(tmp_path, capsys):
    status = tune.main([*SHORT, "--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "2",
                        "--out", str(tmp_path)])
    error = capsys.readouterr().err
    assert status == 2
    assert error.count("\n") == 1 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in error


def test_the_objective_is_the_percentile_plus_the_saturation_beyond_the_allowed_share():
    objective = tuning.Objective(rms_percentile=50.0, failure_rms_rad=1.0,
                                 saturation_allowed_share=0.01, saturation_penalty_rad=2.0,
                                 valve_saturation_allowed_share=0.1,
                                 valve_saturation_penalty_rad=3.0)
    metrics = {"rms_error_rad": np.array([0.01, 0.02, 0.03, np.nan]),
               "failed": np.array([0.0, 0.0, 0.0, 1.0]),
               "torque_saturated_share": np.array([0.0, 0.02, 0.02, np.nan]),
               "valve_saturated_share": np.array([0.2, 0.0, 0.4, np.nan])}
    score = tuning.robust_objective(metrics, objective)
    # Median of (0.01, 0.02, 0.03, 1.0) = 0.025; mean torque share (0 + 0.02 + 0.02 + 1) / 4
    # = 0.26; mean valve share (0.2 + 0 + 0.4 + 1) / 4 = 0.4.
    assert score["percentile_rms_rad"] == pytest.approx(0.025)
    assert score["saturated_share"] == pytest.approx(0.26)
    assert score["valve_saturated_share"] == pytest.approx(0.4)
    assert score["objective"] == pytest.approx(0.025 + 2.0 * (0.26 - 0.01) + 3.0 * (0.4 - 0.1))
    assert score["failures"] == 1.0 and score["max_rms_rad"] == 1.0
    # Within both allowed shares the objective is the percentile alone.
    calm = {**metrics, "failed": np.zeros(4), "rms_error_rad": np.array([0.01, 0.02, 0.03, 0.04]),
            "torque_saturated_share": np.zeros(4), "valve_saturated_share": np.full(4, 0.1)}
    assert tuning.robust_objective(calm, objective)["objective"] == pytest.approx(0.025)


@pytest.fixture(scope="module")
def cluster():
    """A local Dask cluster of two single-threaded workers, shared by the tests below."""
    runner = draw_runners.DaskRunner(load_config(CONFIG_DIR), workers=2, chunks_per_thread=2)
    try:
        yield runner
    finally:
        runner.close()


def test_a_dask_run_equals_the_in_process_run_draw_for_draw(cluster):
    cfg = load_config(CONFIG_DIR, {"trajectory.controller": "hybrid"})
    draws = dr.draw_parameters(cfg, 7, seed=5)
    draws.update(dr.draw_knee_stops(cfg, 7, seed=5))
    options = dict(gait="brisk", duration_s=1.5, settle_s=0.5, seed=5)
    expected = draw_runners.InProcessRunner().run(cfg, draws, options)
    done = []
    got = cluster.run(cfg, draws, options, done.append)
    assert cluster.workers == 2
    assert sum(done) == 7 and len(done) == 4   # ceil(7 / (2 chunks x 2 workers)) = 2 a chunk
    for name, values in expected.items():
        np.testing.assert_array_equal(got[name], values, err_msg=name)


def _narrow_space(tmp_path):
    # Two gains, from a deliberately slow start (lambda 5 1/s at the edge, against the
    # shipped 20): nearly every candidate is better, so five trials must find one.
    space = tmp_path / "space.yaml"
    space.write_text(yaml.safe_dump({"objective": shipped_objective(), "space": {"paper": {
        "trajectory.lambda_per_s": {"low": 5.0, "high": 40.0, "log": True},
        "trajectory.eta_nm": {"low": 0.4, "high": 1.6}}}}))
    return ["--space", str(space), "--set", "trajectory.lambda_per_s=5.0"]


def test_a_short_tuning_run_improves_the_objective_and_its_file_loads(tmp_path, capsys, cluster):
    start = _narrow_space(tmp_path)
    assert tune.main([*SHORT, *start, "--in-process", "--out", str(tmp_path / "a")]) == 0
    result = json.loads((tmp_path / "a" / "tune.json").read_text())
    configured, tuned = result["tuning"]["configured"], result["tuning"]["tuned"]
    assert tuned["objective"] < 0.9 * configured["objective"], (configured, tuned)
    assert configured["trial"] == 0 and configured["trajectory.lambda_per_s"] == 5.0
    fresh = result["validation"]
    assert fresh["tuned"]["score"]["objective"] < fresh["configured"]["score"]["objective"]
    # The parameters file is what offline_sim and bringup load (load_config's extra files).
    cfg = load_config(CONFIG_DIR, extra_files=[tmp_path / "a" / "tuned.yaml"])
    assert cfg.trajectory.controller == "paper"
    for key, value in result["tuned"].items():
        section, _, name = key.partition(".")
        assert getattr(getattr(cfg, section), name) == pytest.approx(value, rel=1e-12), key
    # The same seed gives the same trials on an existing Dask cluster of two workers.
    assert tune.main([*SHORT, *start, "--scheduler", cluster.address,
                      "--out", str(tmp_path / "b")]) == 0
    again = json.loads((tmp_path / "b" / "tune.json").read_text())
    assert again["engine"] == "DaskRunner" and again["workers"] == 2
    assert again["trial_table"] == result["trial_table"]
    assert again["tuned"] == result["tuned"]
    assert "| fresh | tuned |" in capsys.readouterr().out


def test_the_tuned_file_reproduces_the_best_trial_in_the_offline_simulator(tmp_path):
    start = _narrow_space(tmp_path)
    assert tune.main([*SHORT, *start, "--in-process", "--trials", "3", "--out", str(tmp_path)]) == 0
    result = json.loads((tmp_path / "tune.json").read_text())
    best = result["tuning"]["tuned"]
    assert best["trial"] > 0   # not the start: the file holds searched gains
    cfg = load_config(CONFIG_DIR, extra_files=[tmp_path / "tuned.yaml"])
    draws = dr.draw_parameters(cfg, 3, 0.2, 3)
    metrics = dr.run_draws(cfg, draws, "average", duration_s=1.5, settle_s=0.5, seed=3)
    score = tuning.robust_objective(metrics, tuning.Objective(**result["objective"]))
    assert math.isclose(score["objective"], best["objective"], rel_tol=1e-12)
