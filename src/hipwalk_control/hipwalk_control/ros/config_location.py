"""Which configuration folder a node or a tool uses: the one place that decides.

In order: an explicit folder (a tool's ``--config-dir``), the environment
variable ``HIPWALK_CONFIG_DIR``, else the installed share folder of
hipwalk_bringup (``<prefix>/share/hipwalk_bringup/config``, through the
ament index). The core loaders never look for the folder themselves
(:func:`hipwalk_control.core.config.load_config` takes it as an argument);
the tests pin it to the source folder ``src/hipwalk_bringup/config``
(``conftest.py`` at the repository root).

Imports no rclpy: the ament index is a plain file lookup.
"""
from __future__ import annotations

import os
from pathlib import Path

from hipwalk_control.core.params import ConfigError

#: Environment variable naming the configuration folder.
CONFIG_DIR_ENV = "HIPWALK_CONFIG_DIR"
#: The package whose share folder holds the installed configuration.
CONFIG_PACKAGE = "hipwalk_bringup"


def config_dir(explicit: str | Path | None = None) -> Path:
    """The configuration folder to load.

    Parameters
    ----------
    explicit : str or Path, optional
        A folder given on the command line; wins over everything else.

    Returns
    -------
    Path
        ``explicit``, else ``$HIPWALK_CONFIG_DIR``, else the installed
        ``share/hipwalk_bringup/config``.

    Raises
    ------
    ConfigError
        One line: neither is set and hipwalk_bringup is not installed (or
        the ament index cannot be read).
    """
    if explicit:
        return Path(explicit)
    env = os.environ.get(CONFIG_DIR_ENV)
    if env:
        return Path(env)
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        raise ConfigError(f"no configuration folder: set {CONFIG_DIR_ENV} (the ament index "
                          f"is not available to find {CONFIG_PACKAGE})") from None
    try:
        return Path(get_package_share_directory(CONFIG_PACKAGE)) / "config"
    except (PackageNotFoundError, ValueError):
        raise ConfigError(f"no configuration folder: {CONFIG_PACKAGE} is not installed "
                          f"(source install/setup.bash) and {CONFIG_DIR_ENV} is not set") from None


def config_file(name: str, explicit: str | Path | None = None) -> Path:
    """A file of the configuration folder (``driver.yaml``), unless one is named.

    Parameters
    ----------
    name : str
        The file's name inside :func:`config_dir`.
    explicit : str or Path, optional
        A file given on the command line; wins.
    """
    return Path(explicit) if explicit else config_dir() / name
