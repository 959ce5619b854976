"""Every process of a run talks over UDP: a killed one leaves nothing in shared memory.

Fast DDS's shared-memory transport hands a dead process's port to the next
process that opens it without telling the writers that still hold it; a
controller restarted after a SIGKILL then never heard the sim's sensor
stream again (2 of 20 restarts under load). bringup chooses loopback UDP
itself (hipwalk_control.ros.dds.choose_dds_transport), so this test starts
it without the choice the test run made for its own processes.
"""
from __future__ import annotations

from hipwalk_control.ros.dds import DISCOVERY_RANGE_ENV, PROFILE_ENV
from hipwalk_msgs.msg import HipTorque

from graph import Recorder, python_program, wait_until


def _shared_memory_maps(pid: int) -> list[str]:
    """The Fast DDS shared-memory files a process has mapped (segments and ports)."""
    with open(f"/proc/{pid}/maps", encoding="utf-8") as maps:
        return sorted({line.split()[-1] for line in maps if "/dev/shm/fastrtps" in line})


def test_no_process_of_a_recorded_run_maps_fast_dds_shared_memory(processes, ros_node, tmp_path):
    torque = Recorder(ros_node, HipTorque, "/hip/torque")
    bringup = processes.start("hipwalk_bringup", "bringup", "--quiet", "--record", str(tmp_path),
                              env={PROFILE_ENV: None, DISCOVERY_RANGE_ENV: None})  # lockstep
    wait_until(lambda: len(torque.messages) > 200, 120.0, ros_node.spin_once, "the graph running",
               lambda: processes.tails("bringup"))
    ros_node.destroy_subscription(torque.subscription)
    maps = {python_program(pid): _shared_memory_maps(pid) for pid in processes.tree(bringup)}
    assert sorted(maps) == ["bringup", "controllers_node", "record", "sim_node"], maps
    assert maps == dict.fromkeys(maps, []), maps
