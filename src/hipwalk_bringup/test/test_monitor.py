"""bringup's monitor: knee contacts from the measured knee angle, with hysteresis."""
from __future__ import annotations

import numpy as np

from hipwalk_bringup.monitor import knee_contact


def test_flicker_on_the_stop_is_one_contact_and_a_real_release_ends_it():
    stop, release = 0.0, 0.02
    resting = np.array([-0.003, 0.0, -0.003, 0.0, 0.003, -0.003, 0.0])  # ADC flicker on the stop
    swing = np.linspace(-0.05, -0.5, 5)                                    # knee flexes: released
    contact = knee_contact(np.concatenate([[-0.2], resting, swing, resting]), stop, release)
    onsets = np.flatnonzero(np.diff(np.concatenate([[0.0], contact])) > 0)
    assert onsets.size == 2
    assert contact[0] == 0.0 and contact[2] == 1.0 and contact[len(resting) + 2] == 0.0
