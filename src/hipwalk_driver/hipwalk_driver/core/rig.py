"""What a person does to the rig by hand, for the emulator (no ROS).

The calibration (``calibrate``, :mod:`hipwalk_driver.tools.calibrate`) asks for
human actions on the real rig: the air supply off (chambers vented) or on,
the piston held at an end stop, the knee held on its stop or at a measured
angle, a regulated source with a gauge on one chamber. :class:`RigState`
stands in for them in :mod:`hipwalk_driver.core.arduino_rig`: after every plant
period it forces the held quantities onto the plant's state, so the
sensors read them (with the plant's noise, through the inverse of the
emulator's calibration). Switched at run time by the emulator's
``--control`` datagrams:

* ``supply off``: the supply dumped and both chambers of every leg vented:
  their pressures held at ambient (``actuator.ambient_pressure_pa``);
  ``supply on``: the supply back, the chambers closed again (they start
  from where they were);
* ``piston L retracted | extended | free``: leg L's piston held at x = 0 or
  at the stroke (``actuator.stroke_m``), at rest; ``free`` lets go;
* ``knee L stop | ANGLE | free``: leg L's knee held on its stop
  (``robot.knee_stop_angle_rad``) or at ANGLE (rad), at rest;
* ``gauge L C PA | off``: chamber C (1 or 2) of leg L held at PA (Pa,
  absolute: a regulated source with its gauge); ``off`` disconnects it.
"""
from __future__ import annotations

import math
import threading

from hipwalk_control.core.geometry import theta1_from_piston
from hipwalk_control.core.params import Config, kernel_params
from hipwalk_sim.core.plant import DTHETA1, DTHETA2, P1, P2, THETA1, THETA2

#: The control-socket command words this module answers.
COMMANDS = ("supply", "piston", "knee", "gauge")
#: Piston holds by name: the end stop's position as a share of the stroke.
PISTON_STOPS = {"retracted": 0.0, "extended": 1.0}


class RigState:
    """The held quantities of every leg (set from any thread, applied in the emulator's).

    Parameters
    ----------
    config : Config
        Ambient pressure, stroke and lever geometry (actuator.yaml), knee
        stop angle (robot.yaml).
    n_legs : int
        Legs of the emulated Arduino.
    """

    def __init__(self, config: Config, n_legs: int) -> None:
        self._act = kernel_params(config.actuator)
        self._ambient_pa = config.actuator.ambient_pressure_pa
        self._stroke_m = config.actuator.stroke_m
        self._knee_stop_rad = config.robot.knee_stop_angle_rad
        self.n_legs = n_legs
        self._lock = threading.Lock()
        self.supply_on = True
        self.theta1_rad: list[float | None] = [None] * n_legs   # piston hold, as the hip angle
        self.theta2_rad: list[float | None] = [None] * n_legs   # knee hold
        self.chamber_pa: list[list[float | None]] = [[None, None] for _ in range(n_legs)]

    def control(self, name: str, args: list[str]) -> None:
        """Apply one command (:data:`COMMANDS`); ValueError with the reason if it is malformed."""
        if name == "supply" and args in (["on"], ["off"]):
            with self._lock:
                self.supply_on = args == ["on"]
            return
        if name not in ("piston", "knee", "gauge") or len(args) < 2:
            raise ValueError("expected supply on|off, piston L retracted|extended|free, "
                             "knee L stop|ANGLE|free or gauge L 1|2 PA|off")
        leg = int(args[0])
        if not 0 <= leg < self.n_legs:
            raise ValueError(f"leg {leg} not in 0..{self.n_legs - 1}")
        if name == "piston" and len(args) == 2:
            self._hold_piston(leg, args[1])
        elif name == "knee" and len(args) == 2:
            self._hold_knee(leg, args[1])
        elif name == "gauge" and len(args) == 3:
            self._hold_gauge(leg, args[1], args[2])
        else:
            raise ValueError(f"wrong number of arguments for {name}")

    def _hold_piston(self, leg: int, where: str) -> None:
        if where == "free":
            theta1 = None
        elif where in PISTON_STOPS:
            theta1 = float(theta1_from_piston(PISTON_STOPS[where] * self._stroke_m, self._act))
        else:
            raise ValueError(f"piston position must be retracted, extended or free, got {where!r}")
        with self._lock:
            self.theta1_rad[leg] = theta1

    def _hold_knee(self, leg: int, where: str) -> None:
        if where == "free":
            theta2 = None
        elif where == "stop":
            theta2 = self._knee_stop_rad
        else:
            theta2 = float(where)
            if not math.isfinite(theta2) or theta2 > self._knee_stop_rad:
                raise ValueError(f"knee angle must be finite and at most the stop "
                                 f"({self._knee_stop_rad} rad), got {where!r}")
        with self._lock:
            self.theta2_rad[leg] = theta2

    def _hold_gauge(self, leg: int, chamber: str, value: str) -> None:
        if chamber not in ("1", "2"):
            raise ValueError(f"chamber must be 1 or 2, got {chamber!r}")
        pressure = None if value == "off" else float(value)
        if pressure is not None and not (math.isfinite(pressure) and pressure > 0.0):
            raise ValueError(f"gauge pressure must be a positive absolute pressure (Pa), "
                             f"got {value!r}")
        with self._lock:
            self.chamber_pa[leg][int(chamber) - 1] = pressure

    def hold(self, leg: int, state) -> None:
        """Force leg ``leg``'s held quantities onto its plant ``state`` (after a period).

        A held angle is at rest (its rate 0); a gauge wins over the venting
        of ``supply off`` on its chamber.
        """
        with self._lock:
            theta1 = self.theta1_rad[leg]
            theta2 = self.theta2_rad[leg]
            pressures = list(self.chamber_pa[leg])
            vented = not self.supply_on
        if theta1 is not None:
            state[THETA1] = theta1
            state[DTHETA1] = 0.0
        if theta2 is not None:
            state[THETA2] = theta2
            state[DTHETA2] = 0.0
        for index, chamber in ((0, P1), (1, P2)):
            if pressures[index] is not None:
                state[chamber] = pressures[index]
            elif vented:
                state[chamber] = self._ambient_pa
