"""bringup --controllers: which controller processes a run starts, and with what."""
from __future__ import annotations

from hipwalk_bringup.ros.bringup import build_children, cpu_plan, parse_args


def _children(*argv: str) -> dict[str, list[str]]:
    group, _ = build_children(parse_args(list(argv)))
    return {child.name: child.command for child in group.children}


def test_shared_is_the_default_and_two_legs_run_in_one_controllers_process():
    assert parse_args([]).controllers == "shared"
    children = _children("--legs", "2")
    assert list(children) == ["sim_node", "controllers_node"]
    args = children["controllers_node"][1:]  # after the program
    assert args[:args.index("--ros-args")] == ["--legs", "left", "right", "--mirrored", "right"]
    assert not any(arg.startswith("__ns:=") or arg.startswith("mirror_gait") for arg in args)
    # Two processes on a two-core machine: each gets a CPU of its own.
    assert cpu_plan(list(children), [0, 1]) == {"sim_node": 0, "controllers_node": 1}


def test_one_leg_shared_starts_the_same_processes_as_combined():
    assert _children() == _children("--controllers", "combined")
    assert list(_children()) == ["sim_node", "controllers_node"]
    assert "--legs" not in _children()["controllers_node"]


def test_combined_two_legs_is_one_process_per_leg_the_right_one_mirrored():
    children = _children("--legs", "2", "--controllers", "combined")
    assert list(children) == ["sim_node", "left/controllers_node", "right/controllers_node"]
    assert "-r" in children["left/controllers_node"]
    assert "__ns:=/left" in children["left/controllers_node"]
    assert "mirror_gait:=true" not in children["left/controllers_node"]
    assert "mirror_gait:=true" in children["right/controllers_node"]


def test_separate_two_legs_is_two_processes_per_leg():
    children = _children("--legs", "2", "--controllers", "separate")
    assert list(children) == ["sim_node", "left/trajectory_node", "left/force_node",
                              "right/trajectory_node", "right/force_node"]
    assert "mirror_gait:=true" in children["right/trajectory_node"]
    assert "mirror_gait:=true" not in children["right/force_node"]


def test_every_controller_process_runs_on_the_sims_clock_in_lockstep_only():
    for layout in ("shared", "combined", "separate"):
        for legs in ("1", "2"):
            lockstep = _children("--legs", legs, "--controllers", layout)
            realtime = _children("--legs", legs, "--controllers", layout, "--timing", "realtime")
            for name in lockstep:
                if name == "sim_node":
                    continue
                assert "use_sim_time:=true" in lockstep[name], (layout, legs, name)
                assert "use_sim_time:=true" not in realtime[name], (layout, legs, name)


def test_parameters_reach_every_controller_process():
    children = _children("--legs", "2", "--gait", "brisk", "-p", "trajectory.lambda_per_s:=30")
    for name, command in children.items():
        assert "gait.name:=brisk" in command and "trajectory.lambda_per_s:=30" in command, name


def test_every_loop_process_spins_the_executor_bringup_is_told_events_by_default():
    for layout in ("shared", "combined", "separate"):
        for name, command in _children("--legs", "2", "--controllers", layout).items():
            args = command[command.index("--ros-args"):]
            assert "runtime.executor:=events" in args, (layout, name)
        for name, command in _children("--controllers", layout, "--executor", "single").items():
            assert "runtime.executor:=single" in command, (layout, name)
            assert "runtime.executor:=events" not in command, (layout, name)
