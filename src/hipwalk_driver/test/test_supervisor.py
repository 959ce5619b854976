"""The failsafe rules of the Python ValveSupervisor (the emulator's; the C++ twin is
checked against it in test_cpp_interop.py)."""
from __future__ import annotations

import pytest

from hipwalk_driver.core.codec import CommandFrame, ConfigFrame
from hipwalk_driver.core.supervisor import ValveSupervisor

CONFIG = ConfigFrame(1, 50, 1000, ((2048, 100, 4000), (2048, 100, 4000)))


def command(heartbeat: int, enable: int = 3, fresh: int = 3, setpoints=(3000, 1000)) -> CommandFrame:
    return CommandFrame(heartbeat, heartbeat, enable, fresh, setpoints)


def test_commands_are_ignored_until_configured_and_a_too_long_watchdog_is_refused():
    sup = ValveSupervisor(2, 2048)
    assert not sup.on_command(command(1), 0)
    assert sup.outputs == [2048, 2048] and sup.safe_mask == 3
    assert not sup.on_config(ConfigFrame(1, 51, 1000, CONFIG.legs))
    assert not sup.on_config(ConfigFrame(1, 50, 1000, CONFIG.legs[:1]))  # wrong leg count
    assert not sup.on_config(ConfigFrame(1, 50, 1000, ((5, 100, 4000), (2048, 100, 4000))))
    assert sup.on_config(CONFIG) and sup.configured


@pytest.mark.parametrize("start_us", [0, 0xFFFFFFFF - 20_000])  # also across the 2^32 wrap
def test_the_watchdog_trips_after_more_than_50_ms_checked_once_per_period(start_us):
    sup = ValveSupervisor(2, 2048)
    sup.on_config(CONFIG)
    assert sup.on_command(command(1, setpoints=(5000, 10)), start_us)
    assert sup.outputs == [4000, 100] and sup.safe_mask == 0  # clamped to [min, max]
    for k in range(1, 51):
        assert sup.tick((start_us + 1000 * k) & 0xFFFFFFFF) == 0  # 50 ms: still commanded
    assert sup.tick((start_us + 51_000) & 0xFFFFFFFF) == 3
    assert sup.safe_mask == 3 and sup.watchdog_mask == 3 and sup.outputs == [2048, 2048]


def test_heartbeat_enable_and_fresh_rules():
    sup = ValveSupervisor(2, 2048)
    sup.on_config(CONFIG)
    sup.on_command(command(1), 0)
    assert not sup.on_command(command(1, setpoints=(1500, 1500)), 1000)  # repeated heartbeat
    assert sup.outputs == [3000, 1000]
    sup.on_command(command(2, fresh=1, setpoints=(1500, 1500)), 2000)    # only leg 0 is fresh
    assert sup.outputs == [1500, 1000]
    for k in range(3, 52):
        sup.tick(1000 * k)
    assert sup.safe_mask == 2 and sup.watchdog_mask == 2  # leg 1 was not fed: it tripped alone
    sup.on_command(command(3, enable=2, fresh=2), 52_000)  # leg 0 disabled, leg 1 fed again
    assert sup.safe_mask == 1 and sup.watchdog_mask == 0 and sup.outputs == [2048, 1000]
