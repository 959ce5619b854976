"""Where installed hipwalk executables are (no rclpy import; ament index only)."""
from __future__ import annotations

from pathlib import Path


def executable(package: str, name: str) -> Path:
    """``<prefix of package>/lib/<package>/<name>``, where ``ros2 run`` looks."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError as exc:
        raise FileNotFoundError(f"package {package} is not installed (source install/setup.bash)") from exc
    path = prefix / "lib" / package / name
    if not path.exists():
        raise FileNotFoundError(f"{path} not found")
    return path
