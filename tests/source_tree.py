"""The source tree's folders that the tests read: the one home of these paths.

Every test folder imports it (pytest.ini puts tests/ on the path): the
tests load the configuration of the source folder explicitly,
``load_config(CONFIG_DIR)``; the root ``conftest.py`` also hands the folder
to the processes the tests start (``HIPWALK_CONFIG_DIR``).
"""
from __future__ import annotations

from pathlib import Path

#: The repository's top folder.
REPOSITORY = Path(__file__).resolve().parents[1]
#: The configuration folder of the source tree (values and parameters.schema.yaml).
CONFIG_DIR = REPOSITORY / "src" / "hipwalk_bringup" / "config"
#: The generated parameter reference.
PARAMETERS_DOC = REPOSITORY / "docs" / "parameters.md"
#: The driver's configuration file and calibrate's settings in that folder.
DRIVER_FILE = CONFIG_DIR / "driver.yaml"
CALIBRATE_FILE = CONFIG_DIR / "calibrate.yaml"
