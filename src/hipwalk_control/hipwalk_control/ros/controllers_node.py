"""controllers_node: the trajectory and the force controller of one leg, or of every leg, in one process.

The same two nodes as ``trajectory_node`` and ``force_node`` (same names,
topics, parameters and laws), spun by one executor in one process. Only the
trajectory node subscribes ``hip/sensors``; it hands each sample, and then
the hip torque it computed from it, to the force node by a call
(``ForceNode(direct_inputs=True)``), so a sample costs one DDS delivery
instead of three and one process wakes per sample instead of two.
``hip/torque`` is still published for every listener (bringup's monitor,
the recorder).

One leg, in the namespace the command line gives (``-r __ns:=``), mirrored
if its ``mirror_gait`` parameter says so::

    controllers_node --ros-args -r __ns:=/left -p mirror_gait:=false

Every leg in one process (``--legs``): each leg's two nodes under ``/<leg>``,
``--mirrored`` naming the legs that track -theta1d (it sets each leg's
``mirror_gait``). The sim publishes every leg's sample at once, so one
process wakes once per period for all of them instead of one process per
leg competing for the cores (docs/BENCHMARKS.md)::

    controllers_node --legs left right --mirrored right --ros-args -p gait.name:=brisk

bringup's default is one process for every leg (``--controllers shared``);
``combined`` is one process per leg, ``separate`` two.
"""
from __future__ import annotations

import argparse
import re
import sys
from typing import Sequence

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.utilities import remove_ros_args

from hipwalk_control.core import cli
from hipwalk_control.ros.force_node import ForceNode
from hipwalk_control.ros.spin import run_node
from hipwalk_control.ros.trajectory_node import TrajectoryNode

PROGRAM = "controllers_node"
#: A leg name is one namespace token (rcl's rule for a name token).
LEG_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """The process's own options (``argv`` without the program name and the ROS arguments).

    Raises ``SystemExit(2)`` with one line on a bad option (:mod:`hipwalk_control.core.cli`);
    a bad leg list raises ``ValueError`` (:func:`check_legs`).
    """
    parser = cli.ArgumentParser(prog=PROGRAM, description=__doc__.splitlines()[0])
    parser.add_argument("--legs", nargs="+", metavar="LEG",
                        help="run every leg named here, each in namespace /LEG (default: one "
                             "leg, in the namespace of the command line)")
    parser.add_argument("--mirrored", nargs="+", metavar="LEG", default=[],
                        help="with --legs: the legs that track -theta1d (mirror_gait)")
    options = parser.parse_args(list(argv))
    check_legs(options.legs, options.mirrored)
    return options


def check_legs(legs: Sequence[str] | None, mirrored: Sequence[str]) -> None:
    """Refuse a leg list that cannot name namespaces, or a mirrored leg not in it (ValueError)."""
    if legs is None:
        if mirrored:
            raise ValueError("--mirrored needs --legs (one leg: -p mirror_gait:=true)")
        return
    bad = [leg for leg in legs if not LEG_NAME.match(leg)]
    if bad:
        raise ValueError(f"--legs: {', '.join(map(repr, bad))} is not a namespace name "
                         "(a letter, then letters, digits, _)")
    if len(set(legs)) != len(legs):
        raise ValueError(f"--legs names a leg twice: {' '.join(legs)}")
    unknown = sorted(set(mirrored) - set(legs))
    if unknown:
        raise ValueError(f"--mirrored names legs not in --legs: {', '.join(unknown)}")


def leg_nodes(namespace: str | None = None, mirrored: bool | None = None) -> list[Node]:
    """The force and the trajectory node of one leg, wired by calls.

    Parameters
    ----------
    namespace : str, optional
        The leg's namespace (``/left``); None: the command line's.
    mirrored : bool, optional
        Overrides the trajectory node's ``mirror_gait``; None: its parameter decides.
    """
    options = {} if namespace is None else {"namespace": namespace}
    force = ForceNode(direct_inputs=True, **options)
    try:
        overrides = ([] if mirrored is None
                     else [Parameter("mirror_gait", Parameter.Type.BOOL, mirrored)])
        trajectory = TrajectoryNode(downstream=force, parameter_overrides=overrides, **options)
    except Exception:
        force.destroy_node()
        raise
    return [force, trajectory]


def every_leg_nodes(legs: Sequence[str], mirrored: Sequence[str]) -> list[Node]:
    """Both nodes of each leg in ``legs``, under ``/<leg>``; ValueError if a remap moved them.

    A namespace remap of the command line (``-r __ns:=``) applies to every
    node of the process and would put all legs on the same topics.
    """
    nodes: list[Node] = []
    try:
        for leg in legs:
            made = leg_nodes(f"/{leg}", leg in mirrored)
            nodes += made
            moved = [node.get_fully_qualified_name() for node in made
                     if node.get_namespace() != f"/{leg}"]
            if moved:
                raise ValueError(f"with --legs every leg has its own namespace, but the command "
                                 f"line's remap moved {', '.join(moved)}: drop -r __ns:=")
    except Exception:
        for node in nodes:
            node.destroy_node()
        raise
    return nodes


def main(args: list[str] | None = None) -> int:
    argv = sys.argv if args is None else args
    try:
        options = parse_args(remove_ros_args(args=argv)[1:])
    except ValueError as exc:
        print(f"{PROGRAM}: {exc}", file=sys.stderr, flush=True)
        return 2
    if options.legs is None:
        return run_node(leg_nodes, PROGRAM, args)
    return run_node(lambda: every_leg_nodes(options.legs, options.mirrored), PROGRAM, args)


if __name__ == "__main__":
    raise SystemExit(main())
