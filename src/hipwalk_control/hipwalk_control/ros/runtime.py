"""The runtime parameters of a node's process: its executor, SCHED_FIFO priority and CPUs.

How a process runs, not what it computes: these are not configuration (not
in the YAML files under src/hipwalk_bringup/config, not in its schema) and
are declared here only. Every node a process spins declares them, read-only,
with a descriptor (``ros2 param describe``), and they are read once at
start-up (:func:`hipwalk_control.ros.spin.run_node`). A node started on its
own (``ros2 run``) spins rclpy's ``SingleThreadedExecutor`` under the normal
scheduler on every CPU unless its command line says otherwise::

    sim_node --ros-args -p runtime.executor:=events -p runtime.realtime_priority:=50 \\
        -p runtime.cpus:=[0]

bringup passes them to each child (:func:`ros_args`) from its own options
(``--executor``, ``--rt-priority``, ``--cpu-pinning``; src/hipwalk_bringup/hipwalk_bringup/ros/bringup.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter

#: The executor the process spins its nodes in (:func:`hipwalk_control.ros.spin.make_executor`).
EXECUTOR = "runtime.executor"
#: The SCHED_FIFO priority of every thread of the process (0: the normal scheduler).
REALTIME_PRIORITY = "runtime.realtime_priority"
#: The CPUs every thread of the process runs on (unset: every CPU).
CPUS = "runtime.cpus"

#: The executors :data:`EXECUTOR` may name.
EXECUTORS = ("single", "events")
#: Highest SCHED_FIFO priority (Linux).
MAX_REALTIME_PRIORITY = 99


@dataclass(frozen=True)
class Runtime:
    """What a process's runtime parameters say.

    Attributes
    ----------
    executor : str
        ``single`` (rclpy's ``SingleThreadedExecutor``) or ``events`` (its ``EventsExecutor``).
    realtime_priority : int
        SCHED_FIFO priority 1..99 of every thread; 0: the normal scheduler.
    cpus : tuple of int
        CPU numbers every thread runs on; empty: every CPU.
    """

    executor: str = "single"
    realtime_priority: int = 0
    cpus: tuple[int, ...] = ()


def _descriptors() -> list[tuple[str, object, ParameterDescriptor]]:
    """(name, default or type, descriptor) of each runtime parameter."""
    return [
        (EXECUTOR, Runtime.executor, ParameterDescriptor(
            description=f"executor the process spins its nodes in: {' or '.join(EXECUTORS)} "
                        "(rclpy's SingleThreadedExecutor or its C++ EventsExecutor; "
                        "bringup: --executor)",
            read_only=True)),
        (REALTIME_PRIORITY, Runtime.realtime_priority, ParameterDescriptor(
            description="SCHED_FIFO priority of every thread of the process, 1..99 "
                        "(0: the normal scheduler; bringup: --rt-priority)",
            read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=MAX_REALTIME_PRIORITY, step=1)])),
        (CPUS, Parameter.Type.INTEGER_ARRAY, ParameterDescriptor(
            description="CPU numbers every thread of the process runs on, e.g. [1] or [0, 2] "
                        "(unset: every CPU; bringup: --cpu-pinning)",
            read_only=True)),
    ]


def declare_runtime_parameters(node: Node) -> Runtime:
    """Declare the runtime parameters on ``node`` and read them.

    Raises
    ------
    rclpy.exceptions.ParameterException
        A value of the wrong type, or a priority outside 0..99.
    ValueError
        An executor not in :data:`EXECUTORS`, or a negative or repeated CPU number.
    """
    for name, default, descriptor in _descriptors():
        node.declare_parameter(name, default, descriptor)
    executor = node.get_parameter(EXECUTOR).value
    if executor not in EXECUTORS:
        raise ValueError(f"{EXECUTOR}:={executor!r}: expected one of {', '.join(EXECUTORS)}")
    try:
        cpus = tuple(node.get_parameter(CPUS).value)
    except ParameterUninitializedException:
        cpus = ()
    if any(cpu < 0 for cpu in cpus) or len(set(cpus)) != len(cpus):
        raise ValueError(f"{CPUS}:={list(cpus)}: expected distinct CPU numbers, e.g. [1] or [0, 2]")
    return Runtime(executor, node.get_parameter(REALTIME_PRIORITY).value, cpus)


def runtime_of(nodes: Sequence[Node]) -> Runtime:
    """The runtime parameters of a process's ``nodes`` (declared on each); ValueError if they differ.

    They hold for the whole process: a node-specific override
    (``-p force_controller:runtime.cpus:=[1]``) that gives its nodes
    different values is refused.
    """
    found = {node.get_fully_qualified_name(): declare_runtime_parameters(node) for node in nodes}
    if not found:
        return Runtime()
    distinct = set(found.values())
    if len(distinct) > 1:
        raise ValueError("the runtime parameters hold for the whole process, but its nodes have "
                         + "; ".join(f"{name}: {value}" for name, value in found.items()))
    return distinct.pop()


def ros_args(executor: str | None = None, realtime_priority: int | None = None,
             cpus: Sequence[int] | None = None) -> list[str]:
    """``-p name:=value`` arguments (for after ``--ros-args``) of the values given (None: left out)."""
    args: list[str] = []
    if executor is not None:
        args += ["-p", f"{EXECUTOR}:={executor}"]
    if realtime_priority is not None:
        args += ["-p", f"{REALTIME_PRIORITY}:={int(realtime_priority)}"]
    if cpus is not None:
        args += ["-p", f"{CPUS}:=[{','.join(str(int(cpu)) for cpu in cpus)}]"]
    return args
