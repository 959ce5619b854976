"""controllers_node: the trajectory and the force controller of one leg in one process.

The same two nodes as ``trajectory_node`` and ``force_node`` (same names,
topics, parameters and laws), spun by one executor in one process. Only the
trajectory node subscribes ``hip/sensors``; it hands each sample, and then
the hip torque it computed from it, to the force node by a call
(``ForceNode(direct_inputs=True)``), so a sample costs one DDS delivery
instead of three and one process wakes per sample instead of two.
``hip/torque`` is still published for every listener (bringup's monitor,
the recorder). This is bringup's default (``--controllers combined``);
docs/BENCHMARKS.md compares it with two processes (``--controllers separate``).

    controllers_node --ros-args -r __ns:=/left -p mirror_gait:=false
"""
from __future__ import annotations

from hipwalk_control.force_node import ForceNode
from hipwalk_control.node_util import run_node
from hipwalk_control.trajectory_node import TrajectoryNode


def _both() -> list:
    force = ForceNode(direct_inputs=True)
    try:
        return [force, TrajectoryNode(downstream=force)]
    except Exception:
        force.destroy_node()
        raise


def main(args: list[str] | None = None) -> int:
    return run_node(_both, "controllers_node", args)


if __name__ == "__main__":
    raise SystemExit(main())
