"""The rig as the Arduino sees it: the plant behind its ADC inputs and its valve DAC (no ROS).

One model for both harnesses that stand in for the rig, the emulator
(:mod:`hipwalk_driver.core.emulator`) and the firmware binary under simavr
(:mod:`hipwalk_driver.core.simavr`). Per leg the plant is
:class:`hipwalk_sim.core.simulated_leg.SimulatedLeg` (truth plant and sensor
noise of sim.yaml); its sensors are turned into ADC counts once, with the
inverse of driver.yaml's calibration (rounded and clipped to the ADC), and a
valve DAC output is turned back into a valve current with the inverse of the
valve calibration. After every plant period the hand actions of
:class:`hipwalk_driver.core.rig.RigState` (calibrate's steps) are forced onto
the plant's state.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from hipwalk_control.core.params import Config, ConfigError, kernel_params
from hipwalk_driver.core import rig
from hipwalk_driver.core.calibration import DriverConfig


@dataclass
class RigCounters:
    """What happened to the plant (for tests and the exit summary)."""

    end_stops: int = 0        # periods that ended with the piston on an end cap
    plant_failures: int = 0   # a leg's plant state became unusable and was reset to rest


class ArduinoRig:
    """The plant, its sensors and its valve of every leg, in ADC and DAC counts.

    Parameters
    ----------
    config : Config
        Plant, sensor and control parameters (the YAML files of hipwalk_bringup).
    driver : DriverConfig
        Calibration (its inverse turns SI values into counts) and ADC/DAC bits.
    n_legs : int
        Legs of the Arduino (leg slot i uses calibration slot i).
    on_failure : callable, optional
        Called with ``(leg, error)`` when a leg's plant refused its state and
        was put back at rest.
    """

    def __init__(self, config: Config, driver: DriverConfig, n_legs: int,
                 on_failure: Callable[[int, ValueError], None] | None = None) -> None:
        # numba compile/cache load: not at import, and not in the first period either
        # (a cold cache would stall the Arduino's first period by seconds).
        from hipwalk_sim.core.simulated_leg import SimulatedLeg, warm_up

        warm_up(config)

        if not 1 <= n_legs <= len(driver.calibration):
            raise ConfigError(f"n_legs must be in 1..{len(driver.calibration)} (calibration slots "
                              f"of driver.yaml), got {n_legs}")
        self.config = config
        self.driver = driver
        self.n_legs = n_legs
        self._act = kernel_params(config.actuator)
        self._new_plant = lambda leg: SimulatedLeg(config, config.sim.seed + leg)
        self.plants = [self._new_plant(i) for i in range(n_legs)]
        self.holds = rig.RigState(config, n_legs)  # human actions on the rig (calibrate's steps)
        self.counters = RigCounters()
        self._on_failure = on_failure

    def sample_counts(self, leg: int) -> tuple[int, int, int, int]:
        """Leg ``leg``'s sensors now as raw ADC counts (chamber 1, chamber 2, piston, knee)."""
        # One ADC, the calibration's: the sim's own quantisation (sim.yaml's ranges) on top
        # would put a calibration other than that grid up to half a count off its own inverse.
        piston_m, theta2_rad, p1_pa, p2_pa = self.plants[leg].sample_analog()
        return self.driver.calibration[leg].to_adc(p1_pa, p2_pa, piston_m, theta2_rad,
                                                   self.driver.adc_bits)

    def advance_plant(self, leg: int, dac_counts: int | None) -> None:
        """Advance leg ``leg``'s plant one period with the valve at ``dac_counts``.

        Parameters
        ----------
        leg : int
            Leg slot (its calibration slot in driver.yaml).
        dac_counts : int or None
            The valve DAC's output, turned into a current with the inverse of
            the valve calibration; None: spool centred (no current set).
        """
        current = None if dac_counts is None else self.driver.calibration[leg].valve.to_current(dac_counts)
        try:
            self.plants[leg].advance(current)
            self.holds.hold(leg, self.plants[leg].state)
            self._end_stops(leg)
        except ValueError as exc:
            self._plant_failure(leg, exc)

    def _end_stops(self, leg: int) -> None:
        """Count a period that ended with the piston on an end cap.

        The caps themselves are the plant's (:func:`hipwalk_sim.core.plant.end_caps`).
        """
        from hipwalk_control.core.geometry import piston_position
        from hipwalk_sim.core.plant import THETA1

        x = piston_position(float(self.plants[leg].state[THETA1]), self._act)
        if x <= 1e-9 or x >= self._act.stroke_m - 1e-9:  # on a cap (within a nanometre)
            self.counters.end_stops += 1

    def _plant_failure(self, leg: int, exc: ValueError) -> None:
        """The plant refused its state: put the leg back at rest, as an operator would."""
        self.counters.plant_failures += 1
        self.plants[leg] = self._new_plant(leg)
        if self._on_failure is not None:
            self._on_failure(leg, exc)
