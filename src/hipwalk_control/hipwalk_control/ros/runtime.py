"""The runtime parameters of a node's process: its executor, SCHED_FIFO priority and CPUs.

How a process runs, not what it computes: no YAML file under
src/hipwalk_bringup/config holds them; their type, default, validation and
description are the ``runtime`` section of its parameters.schema.yaml (its
``default_value``), checked against :class:`Runtime`'s fields both ways.
Every node a process spins declares them, read-only, with the descriptor
:func:`hipwalk_control.ros.ros_params.descriptor` makes of the schema entry
(``ros2 param describe``), and they are read once at start-up
(:func:`hipwalk_control.ros.spin.run_node`). A node started on its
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

from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node

from hipwalk_control.core.config import Schema, check_section, read_schema
from hipwalk_control.core.params import ConfigError
from hipwalk_control.ros.config_location import config_dir
from hipwalk_control.ros.node_parameters import declared_default
from hipwalk_control.ros.ros_params import descriptor

SECTION = "runtime"
#: The executor the process spins its nodes in (:func:`hipwalk_control.ros.spin.make_executor`).
EXECUTOR = "runtime.executor"
#: The SCHED_FIFO priority of every thread of the process (0: the normal scheduler).
REALTIME_PRIORITY = "runtime.realtime_priority"
#: The CPUs every thread of the process runs on (unset: every CPU).
CPUS = "runtime.cpus"

#: The executors :data:`EXECUTOR` may name (the schema's ``one_of<>`` must list the same).
EXECUTORS = ("single", "events")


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

    executor: str
    realtime_priority: int
    cpus: tuple[int, ...]


def runtime_schema() -> Schema:
    """The checked schema of the configuration folder, its ``runtime`` section too.

    Raises
    ------
    ConfigError
        One line: the schema is invalid, its ``runtime`` section does not
        declare exactly :class:`Runtime`'s fields, or lists other executors
        than :data:`EXECUTORS`.
    """
    schema = read_schema(config_dir())
    check_section(schema, SECTION, Runtime)
    if schema[SECTION]["executor"].choices != EXECUTORS:
        raise ConfigError(f"parameters.schema.yaml: {EXECUTOR}: one_of<> must list "
                          f"{', '.join(EXECUTORS)}")
    return schema


def default_runtime(schema: Schema) -> Runtime:
    """The :class:`Runtime` of the schema's ``default_value`` entries (a process with no node)."""
    specs = schema[SECTION]
    return Runtime(specs["executor"].default_value, specs["realtime_priority"].default_value,
                   tuple(specs["cpus"].default_value))


def declare_runtime_parameters(node: Node, schema: Schema | None = None) -> Runtime:
    """Declare the runtime parameters on ``node`` and read them.

    Parameters
    ----------
    node : Node
        The node.
    schema : Mapping, optional
        :func:`runtime_schema` (read when not given).

    Raises
    ------
    rclpy.exceptions.ParameterException
        A value of the wrong type, or a priority outside the schema's bounds.
    ValueError
        An executor not in :data:`EXECUTORS`, or a negative or repeated CPU number.
    """
    schema = runtime_schema() if schema is None else schema
    specs = schema[SECTION]
    for name, spec in specs.items():
        # An empty list says no type: the array is declared by its type alone (unset).
        node.declare_parameter(f"{SECTION}.{name}", declared_default(spec), descriptor(spec, ranged=False,
                                                                         read_only=True))
    executor = node.get_parameter(EXECUTOR).value
    try:
        specs["executor"].check(SECTION, executor)
    except ConfigError:
        raise ValueError(f"{EXECUTOR}:={executor!r}: expected one of "
                         f"{', '.join(specs['executor'].choices)}") from None
    try:
        cpus = tuple(node.get_parameter(CPUS).value)
    except ParameterUninitializedException:
        cpus = ()
    try:
        specs["cpus"].check(SECTION, cpus)
    except ConfigError:
        raise ValueError(f"{CPUS}:={list(cpus)}: expected distinct CPU numbers, "
                         f"e.g. [1] or [0, 2]") from None
    return Runtime(executor, node.get_parameter(REALTIME_PRIORITY).value, cpus)


def runtime_of(nodes: Sequence[Node]) -> Runtime:
    """The runtime parameters of a process's ``nodes`` (declared on each); ValueError if they differ.

    They hold for the whole process: a node-specific override
    (``-p force_controller:runtime.cpus:=[1]``) that gives its nodes
    different values is refused.
    """
    schema = runtime_schema()
    found = {node.get_fully_qualified_name(): declare_runtime_parameters(node, schema)
             for node in nodes}
    if not found:
        return default_runtime(schema)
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
