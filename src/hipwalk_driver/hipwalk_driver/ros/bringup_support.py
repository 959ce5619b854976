"""What bringup needs to run the graph on the Arduino (``bringup --hardware --port PORT``).

bringup (hipwalk_bringup, another owner) starts the driver instead of the
sim node with the command line :func:`driver_command` returns; the
controllers then run on the Arduino's clock (no ``use_sim_time``: the
driver publishes no /clock). With the emulator::

    arduino_emulator --link /tmp/hipwalk_arduino &
    bringup --hardware --port /tmp/hipwalk_arduino --duration 10

No ROS import here (only the ament index to find the executables).
"""
from __future__ import annotations

from hipwalk_control.ros.install_paths import executable  # noqa: F401  (re-exported)



def legs_parameter(legs: list[str]) -> str:
    """The ``legs:=`` value for a list of leg namespaces (``['']``, ``['left','right']``)."""
    return "['" + "','".join(legs) + "']"


def driver_command(port: str, legs: list[str], common_args: list[str],
                   duration_s: float = 0.0) -> list[str]:
    """Command line of the driver node for bringup's hardware mode.

    Parameters
    ----------
    port : str
        Serial device of the Arduino (or the emulator's ``--link``).
    legs : list of str
        ``['']`` for one leg, ``['left', 'right']`` for two (as for sim_node).
    common_args : list of str
        ROS arguments bringup forwards to every node (``--params-file F``,
        ``-p name:=value``), placed after ``--ros-args``; a params file
        with a ``driver`` section overrides driver.yaml.
    duration_s : float
        Stop after this much Arduino time (s) of published samples and exit
        0, as sim_node's ``duration_s`` does (0: run until stopped).

    Returns
    -------
    list of str
        ``[driver_node, '--ros-args', *common_args, -p legs:=..., -p driver.port:=PORT, ...]``.
    """
    if not port:
        raise ValueError("driver_command: a port is required")
    return [str(executable("hipwalk_driver", "driver_node")), "--ros-args", *common_args,
            "-p", f"legs:={legs_parameter(legs)}", "-p", f"driver.port:={port}",
            "-p", f"duration_s:={float(duration_s)}"]


def emulator_command(link: str, legs: int, events: str | None = None,
                     control: str | None = None, host_lockstep_s: float = 0.0) -> list[str]:
    """Command line of the Arduino emulator serving ``legs`` legs on the pty ``link``.

    ``host_lockstep_s`` > 0: ``--host-lockstep S`` (each period held for the
    host's answer, at most S s; the emulator's clock is then independent of
    the host's load). 0: the wall clock, as the Arduino.
    """
    command = [str(executable("hipwalk_driver", "arduino_emulator")), "--legs", str(legs),
               "--link", link]
    if host_lockstep_s:
        command += ["--host-lockstep", f"{float(host_lockstep_s):g}"]
    if events:
        command += ["--events", events]
    if control:
        command += ["--control", control]
    return command
