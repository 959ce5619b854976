"""The plant of one leg as the sim node steps it (no ROS in here).

Per control period, exactly as the offline closed loop
(:mod:`hipwalk_sim.core.closed_loop`) does it: :meth:`SimulatedLeg.sample` the
sensors (one row of four standard-normal draws from a seeded numpy
Generator), then :meth:`SimulatedLeg.advance` the plant one period with the
commanded spool held. The same seed gives the same noise sequence in both,
which is what lets the lockstep graph reproduce the offline run.
"""
from __future__ import annotations

import math

import numpy as np

from hipwalk_control.core.params import Config, ConfigError, kernel_params
from hipwalk_control.core.pneumatics import spool_from_current
from hipwalk_control.core.geometry import piston_position
from hipwalk_control.core.kernel import specialised
from hipwalk_sim.core import plant_range
from hipwalk_sim.core.plant import DSPOOL, DTHETA1, P1, P2, THETA1, THETA2, new_plant, plant_advance
from hipwalk_sim.core.plant_range import plant_in_range
from hipwalk_sim.core.sensors import sample_sensors


class PlantFailure(ValueError):
    """The plant left its physical range (:func:`hipwalk_sim.core.plant_range.plant_in_range`)."""


def steps_per_period(period_s: float, step_s: float) -> int:
    """Whole plant steps in one control period; ConfigError if they do not divide."""
    n_sub = int(round(period_s / step_s))
    if n_sub < 1 or abs(n_sub * step_s - period_s) > 1e-9 * period_s:
        raise ConfigError(f"sim.step_s = {step_s} s must divide the control period "
                          f"{period_s} s into whole steps")
    return n_sub


class SimulatedLeg:
    """Truth plant, sensors and noise of one leg.

    Parameters
    ----------
    config : Config
        Plant parameters (robot, actuator, sim, sensors, control).
    seed : int
        Sensor-noise seed of this leg.
    initial_theta1_rad : float
        Initial hip angle (rad), at rest, knee on its stop.
    """

    def __init__(self, config: Config, seed: int, initial_theta1_rad: float = 0.0) -> None:
        self.state, self.hist = new_plant(config.robot, config.actuator, config.sim,
                                          theta1_rad=initial_theta1_rad)
        self._rng = np.random.default_rng(seed)
        self._n_sub = steps_per_period(config.control.period_s, config.sim.step_s)
        self._robot = kernel_params(config.robot)
        self._act = kernel_params(config.actuator)
        self._sim = kernel_params(config.sim)
        self._sensors = kernel_params(config.sensors)
        self.knee_contact = False
        # Each kernel's code for this leg's arrays and tuples, called without numba's
        # per-call typing (hipwalk_control.core.kernel.specialised).
        self._sample_sensors = specialised(sample_sensors, self.state, 0.0, 0.0, 0.0, 0.0,
                                           self._sensors, self._act, False)
        self._spool_from_current = specialised(spool_from_current, 0.0, self._act)
        self._plant_advance = specialised(plant_advance, self.state, self.hist, 0.0, self._n_sub,
                                          self._robot, self._act, self._sim)
        self._plant_in_range = specialised(plant_in_range, self.state, self._act)

    def sample(self) -> tuple[float, float, float, float]:
        """Sensor sample: piston position (m), knee angle (rad), P1, P2 (Pa)."""
        noise = self._rng.standard_normal(4)
        return self._sample_sensors(self.state, noise[0], noise[1], noise[2], noise[3],
                                    self._sensors, self._act, False)

    def sample_analog(self) -> tuple[float, float, float, float]:
        """The sensors before any ADC: piston (m), knee (rad), P1, P2 (Pa), truth plus noise.

        The same draws as :meth:`sample` (one row of four), without its
        quantisation onto sim.yaml's ranges: for a caller whose ADC is its
        own (the Arduino emulator's calibration).
        """
        noise = self._rng.standard_normal(4)
        x, th2, p1, p2 = self._sample_sensors(self.state, 0.0, 0.0, 0.0, 0.0, self._sensors,
                                              self._act, True)
        s = self._sensors
        return (x + s.position_noise_m * noise[0], th2 + s.knee_noise_rad * noise[1],
                p1 + s.pressure_noise_pa * noise[2], p2 + s.pressure_noise_pa * noise[3])

    def advance(self, valve_current_a: float | None) -> None:
        """One control period with the valve current held; ``None`` is the safe state."""
        if valve_current_a is None or not math.isfinite(valve_current_a):
            spool_m = 0.0  # safe state: spool centred, both chambers closed
        else:
            spool_m = self._spool_from_current(float(valve_current_a), self._act)
        contact = self._plant_advance(self.state, self.hist, spool_m, self._n_sub, self._robot,
                                      self._act, self._sim)
        self.knee_contact = contact != 0.0
        if not self._plant_in_range(self.state, self._act):
            raise PlantFailure(f"plant outside its physical range ({self._out_of_range()}): "
                               f"the integration diverged")

    def _out_of_range(self) -> str:
        """What :func:`~hipwalk_sim.core.plant_range.plant_range_violation` found wrong, in words."""
        state, act = self.state, self._act
        code = plant_range.plant_range_violation(state, act)
        if code == plant_range.RANGE_PISTON:
            return (f"piston x = {piston_position(state[THETA1], act):.4g} m outside "
                    f"0 .. {act.stroke_m:g} m")
        if code in (plant_range.RANGE_P1, plant_range.RANGE_P2):
            name, index = ("P1", P1) if code == plant_range.RANGE_P1 else ("P2", P2)
            return (f"{name} = {state[index]:.4g} Pa below "
                    f"{plant_range.MIN_PRESSURE_FRACTION:.0%} of ambient")
        name, index = {plant_range.RANGE_DTHETA1: ("theta1'", DTHETA1),
                       plant_range.RANGE_THETA2: ("theta2", THETA2),
                       plant_range.RANGE_DSPOOL: ("spool rate", DSPOOL)}[code]
        return f"{name} = {float(state[index])!r}"

    @property
    def theta1_rad(self) -> float:
        """True hip angle (rad)."""
        return float(self.state[THETA1])

    @property
    def theta2_rad(self) -> float:
        """True knee angle (rad)."""
        return float(self.state[THETA2])


def warm_up(config: Config) -> None:
    """Compile (or load from numba's cache) the plant kernels on a scratch leg.

    Called before a node starts its clock: the first call of a kernel
    otherwise stalls the first control period by seconds.
    """
    leg = SimulatedLeg(config, seed=0)
    leg.sample()
    leg.advance(None)
