"""The Fast DDS profile a process chooses: loopback UDP on one host, or the user's choice."""
import os

import pytest

from hipwalk_control.ros.dds import (DISCOVERY_RANGE_ENV, LOCALHOST_PROFILE, PROFILE_ENV,
                                     RECORDING_PROFILE, choose_dds_transport,
                                     use_recording_profile)


def test_on_one_host_fast_dds_gets_the_loopback_profile_and_a_range_that_keeps_it():
    environ = {DISCOVERY_RANGE_ENV: "LOCALHOST"}
    assert "loopback" in choose_dds_transport(environ)
    assert environ[PROFILE_ENV].endswith(LOCALHOST_PROFILE) and os.path.isfile(environ[PROFILE_ENV])
    # rmw_fastrtps replaces a profile's transports with its own for LOCALHOST only.
    assert environ[DISCOVERY_RANGE_ENV] == "SUBNET"
    inherited = {**environ, DISCOVERY_RANGE_ENV: "LOCALHOST"}  # a child that asks for it again
    choose_dds_transport(inherited)
    assert inherited == environ


@pytest.mark.parametrize("environ", [
    {},                                                                # beyond this host
    {DISCOVERY_RANGE_ENV: "SUBNET"},
    {DISCOVERY_RANGE_ENV: "LOCALHOST", PROFILE_ENV: "/etc/mine.xml"},  # the user's profile
    {DISCOVERY_RANGE_ENV: "LOCALHOST", "RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"},
])
def test_any_other_choice_of_the_environment_is_left_alone(environ):
    before = dict(environ)
    choose_dds_transport(environ)
    assert environ == before


def test_a_recorded_run_gets_the_recording_profile_unless_one_is_chosen():
    environ: dict[str, str] = {}
    profile = use_recording_profile(environ, recorder=False)
    assert profile.endswith(RECORDING_PROFILE) and environ == {PROFILE_ENV: profile}
    recorder = use_recording_profile({}, recorder=True)
    assert recorder == profile
    mine = {PROFILE_ENV: "/etc/mine.xml"}
    assert use_recording_profile(mine, recorder=True) == "/etc/mine.xml"
    assert mine == {PROFILE_ENV: "/etc/mine.xml"}  # the readers' QoS left to the user's profile
