"""Robustness study: structure, statistics and files, on a few short draws."""
from __future__ import annotations

import json

import numpy as np
import pytest

from hipwalk_control.core.config import load_config
from source_tree import CONFIG_DIR
from hipwalk_sim.core import robustness
from hipwalk_sim.core.closed_loop import DRAW_FIELDS
from hipwalk_sim.tools.offline_sim import main as offline_main

N_DRAWS = 20


@pytest.fixture(scope="module")
def study():
    return robustness.run_study(load_config(CONFIG_DIR), N_DRAWS, gaits=("average", "brisk"),
                                duration_s=3.0, settle_s=1.0)


def test_every_combination_runs_the_same_draws(study):
    assert set(study["rms"]) == {"average", "brisk"}
    for per_controller in study["rms"].values():
        assert set(per_controller) == {"paper", "hybrid"}
        for values in per_controller.values():
            assert values.shape == (N_DRAWS,)
    cfg = load_config(CONFIG_DIR)
    assert set(study["parameters"]) == set(DRAW_FIELDS)
    for name, values in study["parameters"].items():
        nominal = getattr(getattr(cfg, DRAW_FIELDS[name]), name)
        assert np.all(np.abs(values / nominal - 1.0) <= 0.2 + 1e-12)


def test_summary_statistics(study):
    for gait, per_controller in study["summary"].items():
        for controller, s in per_controller.items():
            values = np.sort(study["rms"][gait][controller])
            assert s["failures"] == 0 and s["draws"] == N_DRAWS
            assert s["median"] == pytest.approx(0.5 * (values[9] + values[10]))
            assert s["max"] == values[-1]
            assert values[17] <= s["p90"] <= values[18]
    # The draws do not hide the finding: on brisk the hybrid is far better at every quantile.
    brisk = study["summary"]["brisk"]
    assert brisk["hybrid"]["max"] < 0.5 * brisk["paper"]["median"]


def test_outputs_are_written(study, tmp_path):
    paths = robustness.write_study(study, tmp_path)
    assert {p.name for p in paths} == {"robustness.md", "robustness.json", "robustness.png"}
    table = (tmp_path / "robustness.md").read_text()
    assert table.count("\n| ") == 1 + 4  # header + 2 gaits x 2 controllers
    data = json.loads((tmp_path / "robustness.json").read_text())
    assert len(data["rms_error_rad"]["brisk"]["hybrid"]) == N_DRAWS
    assert data["summary"]["average"]["paper"]["draws"] == N_DRAWS
    assert (tmp_path / "robustness.png").stat().st_size > 10_000


def test_offline_sim_study_option(tmp_path, capsys):
    assert offline_main(["--study"]) == 2  # needs --draws and --out
    assert offline_main(["--study", "--draws", "3", "--duration", "1", "--settle", "0.5",
                         "--study-gaits", "average", "--no-figures", "--out", str(tmp_path)]) == 0
    assert "| average | hybrid |" in capsys.readouterr().out
    assert (tmp_path / "robustness.md").is_file() and not (tmp_path / "robustness.png").exists()


def test_the_study_draws_the_knee_stop_on_request(tmp_path, capsys):
    cfg = load_config(CONFIG_DIR)
    study = robustness.run_study(cfg, N_DRAWS, gaits=("average",), duration_s=2.0,
                                 settle_s=1.0, knee_stops=True)
    assert study["options"]["knee_stops"] is True
    stops = study["parameters"]["knee_stop_enabled"]
    assert stops.shape == (N_DRAWS,) and set(np.unique(stops)) <= {0.0, 1.0}
    assert np.ptp(study["parameters"]["knee_stop_angle_rad"]) > 0.0
    table = robustness.markdown_table(study)
    assert "the knee stop drawn too" in table and "| median / first | p90 / first |" in table
    assert "| average | paper | " in table and table.splitlines()[-2].endswith(" 1.000 | 1.000 |")
    # Without the knee-stop draws the same seed gives the same other draws.
    plain = robustness.run_study(cfg, N_DRAWS, gaits=("average",), duration_s=0.5,
                                 settle_s=0.0)
    assert np.array_equal(plain["parameters"]["upper_mass_kg"],
                          study["parameters"]["upper_mass_kg"])
    assert offline_main(["--knee-stops"]) == 2                       # needs --draws
    assert offline_main(["--knee-stops", "--draws", "2", "--no-knee-stop"]) == 2
    assert "--knee-stops needs --draws" in capsys.readouterr().err
