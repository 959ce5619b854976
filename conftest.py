"""Set-up shared by every test folder: the configuration is the source tree's.

The tests pass ``source_tree.CONFIG_DIR`` to the loaders themselves; the
processes and tools they start resolve the folder like any node
(hipwalk_control/ros/config_location.py), so the same folder is named to
them through ``HIPWALK_CONFIG_DIR``.
"""
from __future__ import annotations

import os

from source_tree import CONFIG_DIR

os.environ["HIPWALK_CONFIG_DIR"] = str(CONFIG_DIR)
