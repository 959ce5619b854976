"""Gait references (eqs 39-41) against finite differences and closed-form values."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hipwalk_control.core.gaits import gait_reference, reference_for_gait
from hipwalk_control.core.config import load_config
from hipwalk_control.core.params import Gait
from source_tree import CONFIG_DIR

GAIT_NAMES = ("stroll", "average", "brisk")


@pytest.fixture(scope="module")
def gaits():
    return load_config(CONFIG_DIR).gaits


def test_paper_gaits_in_config(gaits):
    # Eqs (39)-(41): theta1d = -0.3 sin(omega t), omega = pi/2, pi, 2 pi rad/s.
    for name, omega in zip(GAIT_NAMES, (0.5 * math.pi, math.pi, 2.0 * math.pi)):
        assert gaits.get(name).amplitude_rad == pytest.approx(0.3)
        assert gaits.get(name).omega_radps == pytest.approx(omega)


@pytest.mark.parametrize("name", GAIT_NAMES)
@pytest.mark.parametrize("mirror", (1.0, -1.0))
def test_derivatives_match_finite_differences(gaits, name, mirror):
    gait = gaits.get(name)
    amplitude = mirror * gait.amplitude_rad
    h = 1e-5  # s; central-difference error ~ A omega^5 h^2 / 6 < 1e-8
    for t in np.linspace(0.0, 5.0, 101):
        th, dth, ddth = gait_reference(t, amplitude, gait.omega_radps)
        th_p, dth_p, _ = gait_reference(t + h, amplitude, gait.omega_radps)
        th_m, dth_m, _ = gait_reference(t - h, amplitude, gait.omega_radps)
        assert dth == pytest.approx((th_p - th_m) / (2 * h), abs=1e-7)
        assert ddth == pytest.approx((dth_p - dth_m) / (2 * h), abs=1e-6)


def test_closed_form_values():
    amplitude, omega = 0.3, 2.0 * math.pi
    assert gait_reference(0.0, amplitude, omega) == pytest.approx((0.0, -amplitude * omega, 0.0))
    # Quarter period: the leg is fully back (theta1d = -A), at rest, accelerating forward.
    quarter = 0.5 * math.pi / omega
    np.testing.assert_allclose(gait_reference(quarter, amplitude, omega),
                               (-amplitude, 0.0, amplitude * omega ** 2), atol=1e-12)
    # Brisk peak acceleration ~ 0.3 (2 pi)^2 ~ 11.8 rad/s^2 (docs/MODEL.md §4).
    assert amplitude * omega ** 2 == pytest.approx(11.84, abs=0.01)
    # Periodic.
    np.testing.assert_allclose(gait_reference(0.37 + 2 * math.pi / omega, amplitude, omega),
                               gait_reference(0.37, amplitude, omega), atol=1e-12)


def test_reference_for_gait_scalar_array_and_mirror(gaits):
    gait = gaits.get("average")
    t = np.linspace(0.0, 2.0, 7).reshape(7, 1)
    th, dth, ddth = reference_for_gait(t, gait)
    assert th.shape == dth.shape == ddth.shape == (7, 1)
    np.testing.assert_allclose(th[:, 0], -gait.amplitude_rad * np.sin(gait.omega_radps * t[:, 0]), atol=1e-15)
    mirrored = reference_for_gait(t, gait, mirrored=True)
    for a, b in zip(mirrored, (th, dth, ddth)):
        np.testing.assert_allclose(a, -b)
    scalar = reference_for_gait(0.3, gait)
    assert all(isinstance(v, float) for v in scalar)
    assert scalar == pytest.approx(gait_reference(0.3, gait.amplitude_rad, gait.omega_radps))


def test_reference_for_gait_rejects_non_gait():
    with pytest.raises(ValueError):
        reference_for_gait(0.0, (0.3, 1.0))
    with pytest.raises(ValueError):
        Gait("custom", 0.3, 0.0)  # omega must be > 0 (params validation)
