"""docs/parameters.md is generated from parameters.schema.yaml and must be current."""
from __future__ import annotations

from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import flatten
from hipwalk_control.tools import parameters_doc
from source_tree import CONFIG_DIR, PARAMETERS_DOC


def test_docs_parameters_md_is_current():
    expected = parameters_doc.render(CONFIG_DIR)
    current = PARAMETERS_DOC.read_text(encoding="utf-8") if PARAMETERS_DOC.is_file() else ""
    assert current == expected, (
        f"{PARAMETERS_DOC} is stale; regenerate it from the repository's top folder with: "
        f"{parameters_doc.REGENERATE}")


def test_every_parameter_is_in_the_reference():
    text = parameters_doc.render(CONFIG_DIR)
    for dotted in flatten(load_config(CONFIG_DIR)):
        assert f"| `{dotted.rsplit('.', 1)[1]}` |" in text, dotted
    assert "| `lambda_per_s` | double | 1/s | > 0 | 20.0 |" in text
    assert "| `name` | string |  | one of stroll, average, brisk, custom, passive | 'average' |" in text


def test_the_driver_calibrate_and_runtime_sections_are_in_the_reference():
    text = parameters_doc.render(CONFIG_DIR)
    assert "## `driver` (driver.yaml)" in text
    assert "| `watchdog_ms` | int | ms | > 0, <= 50 | 50 |" in text
    assert "## `driver.calibration.&lt;leg0, leg1&gt;.valve` (driver.yaml)" in text
    assert "| `gain_counts_per_a` | double | 1/A | finite | leg0: 255937.5, leg1: 255937.5 |" in text
    assert "## `calibrate` (calibrate.yaml)" in text and "| `valve_retries` | int | 1 | >= 1 | 3 |" in text
    # No file holds the runtime parameters: the value shown is the schema's default.
    assert "## `runtime` (default in the schema)" in text
    assert "| `realtime_priority` | int | 1 | 0..99 | 0 |" in text
    assert "| `cpus` | int_array | 1 | distinct, each >= 0 | [] |" in text


def test_check_mode_reports_a_stale_file_with_the_command(tmp_path, capsys):
    stale = tmp_path / "parameters.md"
    stale.write_text("# Parameters\n")
    assert parameters_doc.main(["--config-dir", str(CONFIG_DIR), "--output", str(stale),
                                "--check"]) == 1
    assert parameters_doc.REGENERATE in capsys.readouterr().err
    assert parameters_doc.main(["--config-dir", str(CONFIG_DIR), "--output", str(stale)]) == 0
    assert parameters_doc.main(["--config-dir", str(CONFIG_DIR), "--output", str(stale),
                                "--check"]) == 0


def test_a_bad_folder_is_one_line_and_exit_2(tmp_path, capsys):
    assert parameters_doc.main(["--config-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing parameter schema" in err
