"""Faults of the rig behind the emulated Arduino, switchable at run time (no ROS).

:class:`RigFaults` holds the faults ``rig_check`` must catch, one for each
line of its table (:mod:`hipwalk_driver.core.rig_check`), switched by the
emulator's ``--control`` datagrams (:mod:`hipwalk_driver.core.emulator`):

* ``sensor LEG NAME COUNTS``: leg LEG's sensor NAME (one of
  :data:`hipwalk_driver.core.calibration.SENSORS`) reads COUNTS whatever the
  plant does (0: a dead or open input; 2^adc_bits - 1: a saturated one);
* ``slow N``: the Arduino sends one frame every N periods (its clock,
  watchdog and plant run on; ``seq`` counts the frames sent), so the stream
  runs at rate_hz / N;
* ``jitter US``: each frame's ``t_us`` is off by a random amount in -US..+US
  (the sample instants wander);
* ``watchdog late MS``: the watchdog fires MS later than it should;
  ``watchdog never``: it never fires;
* ``reversed LEG``: leg LEG's valve is wired the wrong way round (the
  set-point is mirrored about the safe value: more current moves the piston
  the other way);
* ``estop unlatched``: an accepted command frame with a leg's enable bit set
  applies that leg's set-point even without its fresh bit, so a leg the host
  made safe (its e-stop) comes back on a stale value;
* ``clear`` (the emulator's, :mod:`hipwalk_driver.core.faults`): none of them.
"""
from __future__ import annotations

import random

from hipwalk_driver.core import codec
from hipwalk_driver.core.calibration import SENSORS
from hipwalk_driver.core.supervisor import ValveSupervisor

_U32 = 0xFFFFFFFF
#: The control-socket command words this module answers.
COMMANDS = ("sensor", "slow", "jitter", "watchdog", "reversed", "estop")


class RigFaults:
    """The rig faults in force (switched between two periods, under the emulator's lock).

    Parameters
    ----------
    n_legs : int
        Legs of the Arduino.
    adc_bits, dac_bits : int
        Resolution of its ADC and of the valve DAC.
    period_us : int
        The sample period, us (a jitter must stay below half of it).
    seed : int
        Seed of the jitter draws.
    """

    def __init__(self, n_legs: int, adc_bits: int, dac_bits: int, period_us: int,
                 seed: int = 0) -> None:
        self.n_legs = n_legs
        self.adc_bits = adc_bits
        self.dac_bits = dac_bits
        self.period_us = period_us
        self._rng = random.Random(seed)
        self.clear()

    # --- switching ------------------------------------------------------------------
    def clear(self) -> None:
        """No rig fault (the firmware's behaviour and a healthy rig)."""
        self.stuck: dict[tuple[int, int], int] = {}  # (leg, sensor index) -> ADC count
        self.send_every = 1           # slow: one frame sent every this many periods
        self.jitter_us = 0            # jitter: stamps off by up to +- this, us
        self.watchdog_late_us = 0     # watchdog late by this, us
        self.watchdog_off = False     # watchdog never
        self.reversed_legs: set[int] = set()  # valve wired the wrong way round
        self.estop_unlatched = False

    def control(self, name: str, args: list[str]) -> bool:
        """Switch on one fault (:data:`COMMANDS`); False if ``name`` is none of them.

        ValueError if the arguments are malformed or out of range.
        """
        if name not in COMMANDS:
            return False
        if name == "sensor" and len(args) == 3:
            leg, counts = int(args[0]), int(args[2])
            if not 0 <= leg < self.n_legs or args[1] not in SENSORS:
                raise ValueError(f"leg must be in 0..{self.n_legs - 1} and the sensor one of "
                                 f"{', '.join(SENSORS)}")
            if not 0 <= counts < 1 << self.adc_bits:
                raise ValueError(f"counts must fit the {self.adc_bits}-bit ADC")
            self.stuck[(leg, SENSORS.index(args[1]))] = counts
        elif name == "slow" and len(args) == 1 and int(args[0]) >= 1:
            self.send_every = int(args[0])
        elif name == "jitter" and len(args) == 1 and 0 <= int(args[0]) < self.period_us // 2:
            self.jitter_us = int(args[0])
        elif name == "watchdog" and args == ["never"]:
            self.watchdog_off = True
        elif name == "watchdog" and len(args) == 2 and args[0] == "late" and float(args[1]) >= 0.0:
            self.watchdog_late_us = round(float(args[1]) * 1000)
        elif name == "reversed" and len(args) == 1 and 0 <= int(args[0]) < self.n_legs:
            self.reversed_legs.add(int(args[0]))
        elif name == "estop" and args == ["unlatched"]:
            self.estop_unlatched = True
        else:
            raise ValueError(f"not a rig fault: {' '.join([name, *args])!r}")
        return True

    # --- applying -------------------------------------------------------------------
    def counts(self, leg: int, counts: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """Leg ``leg``'s ADC counts as the Arduino reads them (stuck sensors replaced)."""
        if not self.stuck:
            return counts
        return tuple(self.stuck.get((leg, i), count) for i, count in enumerate(counts))

    def frame_skipped(self, tick: int) -> bool:
        """'slow N': period ``tick`` sends no frame (one period in N does)."""
        return self.send_every > 1 and tick % self.send_every != 0

    def stamp(self, t_us: int) -> int:
        """The frame's ``t_us``: the clock, or with 'jitter' off it by up to +- the amount."""
        if not self.jitter_us:
            return t_us
        return (t_us + self._rng.randint(-self.jitter_us, self.jitter_us)) & _U32

    def watchdog_tick(self, supervisor: ValveSupervisor, t_us: int) -> None:
        """The supervisor's watchdog at ``t_us``, late or never with those faults."""
        if self.watchdog_off:
            return
        if not self.watchdog_late_us:
            supervisor.tick(t_us)
            return
        bound_us = supervisor.watchdog_us
        supervisor.watchdog_us = bound_us + self.watchdog_late_us
        try:
            supervisor.tick(t_us)
        finally:
            supervisor.watchdog_us = bound_us

    def valve_output(self, supervisor: ValveSupervisor, leg: int) -> int:
        """The DAC output that reaches leg ``leg``'s valve (mirrored about safe if reversed)."""
        counts = supervisor.outputs[leg]
        if leg not in self.reversed_legs:
            return counts
        top = (1 << self.dac_bits) - 1
        return min(top, max(0, 2 * supervisor.safe[leg] - counts))

    def unlatched_estop(self, supervisor: ValveSupervisor, frame: codec.CommandFrame,
                        t_us: int) -> None:
        """'estop unlatched': after the supervisor accepted ``frame``, a safe leg whose
        enable bit is set takes the set-point without its fresh bit (as a fresh one)."""
        if not self.estop_unlatched:
            return
        for i in range(self.n_legs):
            bit = 1 << i
            if frame.enable_mask & bit and not frame.fresh_mask & bit and supervisor.safe_mask & bit:
                supervisor.outputs[i] = min(supervisor.max[i], max(supervisor.min[i],
                                                                   frame.setpoints[i]))
                supervisor.last_us[i] = t_us & _U32
                supervisor.active_mask |= bit
                supervisor.safe_mask &= ~bit
                supervisor.watchdog_mask &= ~bit
