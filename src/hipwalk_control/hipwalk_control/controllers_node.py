"""controllers_node: the trajectory and the force controller of one leg in one process.

The same two nodes as ``trajectory_node`` and ``force_node`` (same names,
topics, parameters and laws), spun by one executor in one process: the hip
torque goes from one to the other inside the process (Fast DDS delivers
between endpoints of one participant without a transport), and one process
wakes per sample instead of two. ``bringup --controllers combined`` starts
this instead of the two processes; docs/BENCHMARKS.md compares them.

    controllers_node --ros-args -r __ns:=/left -p mirror_gait:=false
"""
from __future__ import annotations

from hipwalk_control.force_node import ForceNode
from hipwalk_control.node_util import run_node
from hipwalk_control.trajectory_node import TrajectoryNode


def _both() -> list:
    # The force node first: it subscribes hip/torque before the first torque exists.
    force = ForceNode()
    try:
        return [force, TrajectoryNode()]
    except Exception:
        force.destroy_node()
        raise


def main(args: list[str] | None = None) -> int:
    return run_node(_both, "controllers_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
