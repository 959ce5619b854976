"""Gait references with a Fourier shape, and the sine gaits through the same kernel."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core.gaits import (SINE_SHAPE, gait_kernel_args, gait_range, gait_reference,
                                   reference_for_gait, shaped_reference)
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import ConfigError, Gait
from source_tree import CONFIG_DIR


@pytest.mark.parametrize("name", ("stroll", "average", "brisk"))
def test_empty_shape_is_the_sine_bit_for_bit(name):
    gait = load_config(CONFIG_DIR).gaits.get(name)
    amplitude, omega, shape = gait_kernel_args(gait)
    assert shape.size == 0 and amplitude == gait.amplitude_rad
    for t in np.linspace(0.0, 7.3, 101):
        assert shaped_reference(t, amplitude, omega, shape) == gait_reference(t, amplitude, omega)
    # Mirrored sine: the negated amplitude, as before.
    assert gait_kernel_args(gait, mirrored=True)[0] == -gait.amplitude_rad


def test_one_harmonic_is_a_sine():
    # a0 = 0, a1 = 0, b1 = -1: theta1d = -A sin(w t), the paper's form.
    shape = np.array([0.0, 0.0, -1.0])
    for t in (0.0, 0.2, 1.7):
        np.testing.assert_allclose(shaped_reference(t, 0.3, 2.0, shape),
                                   gait_reference(t, 0.3, 2.0), atol=1e-15)


def test_fourier_derivatives_match_finite_differences():
    rng = np.random.default_rng(5)
    shape = rng.normal(size=9) * 0.3
    amplitude, omega, h = 0.2, 4.0, 1e-6
    for t in rng.uniform(0, 3, 10):
        th, dth, ddth = shaped_reference(t, amplitude, omega, shape)
        th_p, dth_p, _ = shaped_reference(t + h, amplitude, omega, shape)
        th_m, dth_m, _ = shaped_reference(t - h, amplitude, omega, shape)
        assert dth == pytest.approx((th_p - th_m) / (2 * h), rel=1e-6, abs=1e-8)
        assert ddth == pytest.approx((dth_p - dth_m) / (2 * h), rel=1e-5, abs=1e-6)
        # The value itself, summed here term by term.
        phase = omega * t
        expected = shape[0] + sum(shape[2 * k - 1] * math.cos(k * phase) + shape[2 * k]
                                  * math.sin(k * phase) for k in range(1, 5))
        assert th == pytest.approx(amplitude * expected, rel=1e-12)


def test_shaped_gait_mirror_range_and_array_times():
    gait = Gait("custom", 0.25, 3.0, fourier=(0.1, 0.0, -1.0, 0.2, 0.0))
    amplitude, omega, shape = gait_kernel_args(gait)
    _, _, mirrored = gait_kernel_args(gait, mirrored=True)
    half = math.pi / omega
    np.testing.assert_allclose(shaped_reference(0.4, amplitude, omega, mirrored),
                               shaped_reference(0.4 + half, amplitude, omega, shape), atol=1e-12)
    lo, hi = gait_range(gait)
    t = np.linspace(0.0, 2 * math.pi / omega, 5000)
    values = reference_for_gait(t, gait)[0]
    assert lo == pytest.approx(values.min(), abs=1e-4) and hi == pytest.approx(values.max(), abs=1e-4)
    assert gait_range(load_config(CONFIG_DIR).gaits.get("brisk")) == (-0.3, 0.3)
    assert SINE_SHAPE.size == 0


def test_gait_shape_is_validated():
    with pytest.raises(ConfigError, match="a0 and"):
        Gait("custom", 0.3, 1.0, fourier=(0.0, 1.0))
    with pytest.raises(ConfigError, match="finite"):
        Gait("custom", 0.3, 1.0, fourier=(0.0, math.nan, 1.0))


def test_matching_phase_keeps_theta1d_continuous_across_a_switch():
    from hipwalk_control.core.gaits import matching_phase

    gaits = load_config(CONFIG_DIR).gaits
    average, brisk, passive = gaits.get("average"), gaits.get("brisk"), gaits.get("passive")
    # Sine to sine of one amplitude: the phase itself (the old behaviour).
    assert matching_phase(average, 1.234, brisk) == 1.234
    for old, new in ((average, passive), (passive, brisk), (passive, average)):
        for mirrored in (False, True):
            a0, w0, s0 = gait_kernel_args(old, mirrored)
            a1, w1, s1 = gait_kernel_args(new, mirrored)
            lo, hi = gait_range(new, mirrored)
            for phase in np.linspace(0.1, 6.2, 13):
                th, dth, _ = shaped_reference(phase / w0, a0, w0, s0)
                new_phase = matching_phase(old, phase, new, mirrored)
                th_new, dth_new, _ = shaped_reference(new_phase / w1, a1, w1, s1)
                if lo < th < hi:
                    assert th_new == pytest.approx(th, abs=1e-6), (old.name, new.name, phase)
                    assert np.sign(dth_new) == np.sign(dth) or abs(dth) < 1e-9
                else:  # out of the new gait's range: its nearest extreme
                    assert abs(th_new - th) == pytest.approx(th - hi if th >= hi else lo - th,
                                                             abs=2e-3)


def test_an_amplitude_ramp_starts_and_ends_at_rest_and_is_smooth_in_between():
    from hipwalk_control.core.gaits import amplitude_ramp

    start, length = 1.0, 2.0
    assert amplitude_ramp(0.5, start, length, 0.0, 1.0) == (0.0, 0.0, 0.0)   # before
    assert amplitude_ramp(3.5, start, length, 0.0, 1.0) == (1.0, 0.0, 0.0)   # after
    assert amplitude_ramp(2.0, start, length, 0.0, 1.0)[0] == pytest.approx(0.5)  # half way
    for t in (start + 1e-9, start + length - 1e-9):                          # both ends at rest
        _, rate, curvature = amplitude_ramp(t, start, length, 0.0, 1.0)
        assert abs(rate) < 1e-6 and abs(curvature) < 1e-5
    h = 1e-5
    for t in np.linspace(start + 0.01, start + length - 0.01, 37):
        r, dr, ddr = amplitude_ramp(t, start, length, 0.8, 0.0)              # a ramp down
        lo = amplitude_ramp(t - h, start, length, 0.8, 0.0)
        hi = amplitude_ramp(t + h, start, length, 0.8, 0.0)
        assert dr == pytest.approx((hi[0] - lo[0]) / (2 * h), rel=1e-6, abs=1e-9)
        assert ddr == pytest.approx((hi[1] - lo[1]) / (2 * h), rel=1e-5, abs=1e-7)
        assert dr <= 0.0 and 0.0 <= r <= 0.8


def test_a_ramped_gait_has_the_rate_and_acceleration_of_its_angle():
    from hipwalk_control.core.gaits import NO_RAMP, amplitude_ramp, ramped_reference

    gait = load_config(CONFIG_DIR).gaits.get("brisk")
    amplitude, omega, shape = gait_kernel_args(gait)

    def reference(t):
        ramp = np.array(amplitude_ramp(t, 0.0, 1.5, 0.0, 1.0))
        return ramped_reference(shaped_reference(t, amplitude, omega, shape), ramp)

    h = 1e-5
    for t in np.linspace(0.05, 1.45, 29):
        value, rate, acceleration = reference(t)
        assert rate == pytest.approx((reference(t + h)[0] - reference(t - h)[0]) / (2 * h),
                                     rel=1e-6, abs=1e-9)
        assert acceleration == pytest.approx((reference(t + h)[1] - reference(t - h)[1]) / (2 * h),
                                             rel=1e-5, abs=1e-7)
        assert abs(value) <= abs(amplitude)
    assert reference(0.0) == (0.0, 0.0, 0.0)                       # at rest when it starts
    for t in (0.3, 1.7, 4.2):                                       # no ramp: the gait, to the bit
        plain = shaped_reference(t, amplitude, omega, shape)
        assert ramped_reference(plain, NO_RAMP) == plain
