"""bringup's CPU plan: a CPU of its own for each process of the loop, or none."""
import pytest

from hipwalk_bringup.ros.bringup import cpu_plan, parse_args


def test_each_process_of_the_loop_gets_a_cpu_of_its_own_the_source_the_first():
    assert cpu_plan(["sim_node", "controllers_node"], [0, 1]) == {
        "sim_node": 0, "controllers_node": 1}
    assert cpu_plan(["sim_node", "left/controllers_node", "right/controllers_node"],
                    [2, 3, 5, 7]) == {"sim_node": 2, "left/controllers_node": 3,
                                      "right/controllers_node": 5}


def test_no_pinning_without_a_cpu_for_every_process():
    # Two controller processes on one core answered later than unpinned ones.
    assert cpu_plan(["sim_node", "left/controllers_node", "right/controllers_node"], [0, 1]) == {}
    assert cpu_plan(["sim_node", "controllers_node"], [0]) == {}


def test_pinning_is_on_by_default_and_can_be_turned_off():
    assert parse_args([]).cpu_pinning == "auto"
    assert parse_args(["--cpu-pinning", "off"]).cpu_pinning == "off"


@pytest.mark.parametrize("value", ["auto", "hold", "off"])
def test_the_cpu_latency_hold_is_on_by_default_and_can_be_narrowed_or_turned_off(value):
    assert parse_args([]).cpu_latency == "auto"
    assert parse_args(["--cpu-latency", value]).cpu_latency == value
