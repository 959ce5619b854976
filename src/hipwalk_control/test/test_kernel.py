"""kernel.specialised: the same machine code as the dispatcher, for the example's types."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core.cascade import (SensorSample, force_params, force_step, gait_args,
                                          new_trajectory_state, trajectory_params,
                                          trajectory_step)
from hipwalk_control.core.config import load_config
from hipwalk_control.core.estimator import new_estimator_state
from hipwalk_control.core.gaits import NO_RAMP, gait_kernel_args
from hipwalk_control.core.kernel import kernel, specialised
from hipwalk_control.core.params import replace
from source_tree import CONFIG_DIR

PERIOD_S = 1e-3


@pytest.fixture(scope="module")
def cfg():
    return load_config(CONFIG_DIR)


def _samples(count: int):
    """A piston stroke and a swinging knee with pressures in range, one sample per period."""
    for k in range(count):
        t = k * PERIOD_S
        yield t, SensorSample(0.05 + 0.01 * math.sin(3.0 * t), 0.2 * math.sin(5.0 * t),
                              3e5 + 1e4 * math.cos(4.0 * t), 3e5 - 1e4 * math.cos(4.0 * t))


@pytest.mark.parametrize("controller", ["paper", "hybrid"])
def test_trajectory_step_specialised_matches_the_dispatcher(cfg, controller):
    config = replace(cfg, trajectory=replace(cfg.trajectory, controller=controller))
    law, gait, ramp = (trajectory_params(config),
                       gait_args(*gait_kernel_args(config.gait, False)), NO_RAMP.copy())
    by_dispatch, by_code = new_trajectory_state(), new_trajectory_state()
    step = specialised(trajectory_step, by_code, 0.0, SensorSample(0.05, 0.0, 3e5, 3e5),
                       PERIOD_S, gait, ramp, law)
    for t, sample in _samples(500):
        expected = trajectory_step(by_dispatch, t, sample, PERIOD_S, gait, ramp, law)
        assert step(by_code, t, sample, PERIOD_S, gait, ramp, law) == expected
    np.testing.assert_array_equal(by_code, by_dispatch)
    assert np.any(by_code != 0.0)  # the estimator did move


def test_force_step_specialised_matches_the_dispatcher(cfg):
    params = force_params(cfg)
    by_dispatch, by_code = new_estimator_state(), new_estimator_state()
    step = specialised(force_step, by_code, 0.0, SensorSample(0.05, 0.0, 3e5, 3e5), PERIOD_S,
                       params)
    for t, sample in _samples(500):
        torque_nm = 3.0 * math.sin(2.0 * math.pi * t)
        expected = force_step(by_dispatch, torque_nm, sample, PERIOD_S, params)
        assert step(by_code, torque_nm, sample, PERIOD_S, params) == expected
    np.testing.assert_array_equal(by_code, by_dispatch)


def test_specialised_is_the_overload_for_the_example_types():
    @kernel
    def scaled(values, factor: float):
        return values * factor

    values = np.arange(3.0)
    as_floats = specialised(scaled, values, 2.0)
    np.testing.assert_array_equal(as_floats(values, 2.5), [0.0, 2.5, 5.0])
    # One compiled overload per argument types, and the one the dispatcher calls.
    assert specialised(scaled, values, 0.5) is as_floats
    assert list(scaled.overloads) == [scaled.signatures[0]]
    np.testing.assert_array_equal(scaled(values, 2.5), as_floats(values, 2.5))
    assert list(scaled.overloads) == [scaled.signatures[0]]  # no second compilation


def test_a_plain_function_is_returned_as_it_is():
    def plain(x: float) -> float:  # what a kernel is under NUMBA_DISABLE_JIT=1
        return 2.0 * x

    assert specialised(plain, 1.0) is plain
