"""The Jazzy type store with hipwalk's own messages, and the definitions rosbag2 embeds. No ROS in here.

hipwalk_msgs are registered from their installed ``.msg`` text (rosbags'
parser), so a bag can be written and read without rclpy; each channel of a
bag carries the ``.msg`` text with its comments, dependencies appended as
rosbag2 does (:func:`message_definition`).
"""
from __future__ import annotations

import os
from pathlib import Path


#: Message types of hipwalk_msgs (their .msg files are registered in the type store).
HIPWALK_TYPES = ("hipwalk_msgs/msg/ForceState", "hipwalk_msgs/msg/HipSensors",
                 "hipwalk_msgs/msg/HipTorque", "hipwalk_msgs/msg/ValveCommand")

#: 80 '=' between the definitions of a message and its dependencies (rosbag2's format).
DEFINITION_SEPARATOR = "=" * 80


def _share_dirs() -> list[Path]:
    """Folders that may hold ``<pkg>/msg/<Name>.msg`` (ament index, then the source tree)."""
    dirs: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "src" / "hipwalk_msgs" / "msg").is_dir():
            dirs.append(parent / "src")  # source tree: src/hipwalk_msgs/msg
            break
    return dirs


def find_msg_file(msgtype: str) -> Path | None:
    """The installed ``.msg`` file of ``pkg/msg/Name`` (None if not found)."""
    pkg, _, name = msgtype.partition("/msg/")
    if not name:
        return None
    try:  # the ament index knows installed packages even without AMENT_PREFIX_PATH tricks
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            candidate = Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg"
            if candidate.is_file():
                return candidate
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    for share in _share_dirs():
        candidate = share / pkg / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


_TYPESTORE = None


def hipwalk_typestore():
    """rosbags' ROS 2 Jazzy type store with hipwalk_msgs registered from their ``.msg`` text."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict = {}
        for msgtype in HIPWALK_TYPES:
            path = find_msg_file(msgtype)
            if path is None:
                raise FileNotFoundError(f"cannot find the .msg file of {msgtype} "
                                        "(source install/setup.bash)")
            types.update(get_types_from_msg(path.read_text(encoding="utf-8"), msgtype))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def _dependencies(store, msgtype: str) -> list[str]:
    """Nested message types of ``msgtype``, depth first, each once (rosbag2's order)."""
    order: list[str] = []

    def visit(name: str) -> None:
        for _, (kind, detail) in store.fielddefs[name][1]:
            nested = _nested_name(kind, detail)
            if nested is not None and nested not in order:
                order.append(nested)
                visit(nested)

    visit(msgtype)
    return order


def _nested_name(kind, detail) -> str | None:
    from rosbags.interfaces import Nodetype

    if kind == Nodetype.NAME:
        return detail
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        inner_kind, inner_detail = detail[0]
        return inner_detail if inner_kind == Nodetype.NAME else None
    return None


def message_definition(store, msgtype: str) -> str:
    """The ``ros2msg`` definition rosbag2 embeds: the ``.msg`` text, then each dependency.

    The original ``.msg`` files (with their comments) are used where
    installed, rosbags' generated text otherwise.
    """
    def text_of(name: str) -> str:
        path = find_msg_file(name)
        if path is not None:
            return path.read_text(encoding="utf-8").rstrip("\n")
        generated, _ = store.generate_msgdef(name, ros_version=2)
        return generated.split("\n" + DEFINITION_SEPARATOR + "\n", 1)[0].rstrip("\n")

    parts = [text_of(msgtype)]
    for dependency in _dependencies(store, msgtype):
        short = dependency.replace("/msg/", "/")
        parts.append(f"{DEFINITION_SEPARATOR}\nMSG: {short}\n{text_of(dependency)}")
    return "\n".join(parts) + "\n"
