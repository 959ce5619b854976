"""Which Fast DDS profile a process uses: loopback UDP on one host, deeper buffers when recording.

Both are chosen through the environment before the process's DDS participant
exists (before ``rclpy.init`` and the first node), and children inherit them.
"""
from __future__ import annotations

import os
from pathlib import Path


#: Fast DDS profile of a graph on one host: UDP on loopback, no shared memory (beside
#: the YAML files; the file says what it sets).
LOCALHOST_PROFILE = "fastdds_localhost.xml"
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"
DISCOVERY_RANGE_ENV = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def choose_dds_transport(environ: dict[str, str] | None = None) -> str:
    """On one host, let Fast DDS talk over loopback UDP instead of shared memory; says what it did.

    Called before ``rclpy.init`` (and before bringup starts its children, who
    inherit the choice). Only for ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    (bringup's default, and the tests'), only with Fast DDS, and only if no
    Fast DDS profile is set already: then it points Fast DDS at
    :data:`LOCALHOST_PROFILE` and sets the range to SUBNET, because
    rmw_fastrtps builds its own transports for LOCALHOST (shared memory and
    UDP) and would ignore the profile's. The profile keeps the graph on this
    host as LOCALHOST does (UDP bound to 127.0.0.1, discovery by unicast to
    the local participants), so any other node on the machine still finds it.

    Why not shared memory: a process killed with SIGKILL leaves its ports
    behind, and Fast DDS 2.14 gives a dead reader's port to the next process
    that opens it without telling the writers that still hold it. A force
    node restarted after a SIGKILL then never heard the sim's sensor stream
    (0 samples in 114 s, 2 of 20 restarts under load), and the segments of
    every killed process stayed in /dev/shm (docs/SAFETY.md, "DDS
    transport").
    """
    from hipwalk_control.ros.config_location import config_dir

    environ = os.environ if environ is None else environ
    if environ.get(DISCOVERY_RANGE_ENV, "").strip().upper() != "LOCALHOST":
        return "DDS transports: the middleware's defaults (discovery beyond this host)"
    if environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return f"DDS transports: {environ['RMW_IMPLEMENTATION']}'s own"
    profile = config_dir() / LOCALHOST_PROFILE
    chosen = environ.get(PROFILE_ENV) or environ.get("FASTDDS_DEFAULT_PROFILES_FILE")
    if chosen and chosen != str(profile):
        return "DDS transports: the Fast DDS profile already set"
    if not profile.is_file():
        return f"DDS transports: the middleware's defaults ({profile} is missing)"
    environ[PROFILE_ENV] = str(profile)
    environ[DISCOVERY_RANGE_ENV] = "SUBNET"  # the profile's transports keep it on this host
    return "DDS transports: UDP on loopback (no shared memory)"


#: Fast DDS profile of recorded runs (beside the YAML files; see its comments).
RECORDING_PROFILE = "fastdds_recording.xml"


def recording_profile() -> Path:
    """The installed Fast DDS profile of recorded runs."""
    from hipwalk_control.ros.config_location import config_dir

    return config_dir() / RECORDING_PROFILE


def use_recording_profile(environ: dict, recorder: bool) -> str:
    """Point Fast DDS at :func:`recording_profile` in ``environ``, unless a profile is set already.

    ``recorder``: also let the recorder's readers take their QoS from it (no
    data sharing). Returns the profile file in use ('' if none).
    """
    profile = str(recording_profile())
    if not Path(profile).is_file():
        return environ.get(PROFILE_ENV, "")
    environ.setdefault(PROFILE_ENV, profile)
    if recorder and environ[PROFILE_ENV] == profile:
        environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
    return environ[PROFILE_ENV]
