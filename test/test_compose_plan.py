"""--compose: which nodes share the container, how each is addressed, how it is scheduled."""

from pathlib import Path

import pytest

from neuro_mrac import registry
from neuro_mrac.cli import build_parser
from neuro_mrac.core.config import load_config
from neuro_mrac.errors import UsageError
from neuro_mrac.orchestrator.plan import GraphPlan
from neuro_mrac.simulate import overrides_from

CONFIGS = Path(__file__).resolve().parent.parent / "config"
PREFIX = Path("/p")


def plan_of(config: Path, *argv: str) -> GraphPlan:
    args = build_parser().parse_args(["run", str(config), *argv])
    overrides = overrides_from(args)
    return GraphPlan(load_config(config, overrides), args, overrides)


def test_compose_alone_puts_every_node_and_the_recorder_in_one_process():
    """the container hosts the whole graph; nothing else is started."""
    plan = plan_of(CONFIGS / "example1.yaml", "--compose")
    assert plan.processes == [("container", (*registry.LOOP_NODES, "recorder"))]
    assert plan_of(CONFIGS / "example1.yaml").processes == [
        (n, (n,)) for n in (*registry.LOOP_NODES, "recorder")]


def test_a_hardware_plant_and_then_the_recorder_keep_their_own_processes():
    """plant_hw is a device driver's process; the recorder stops after it."""
    plan = plan_of(CONFIGS / "example5_modbus.yaml", "--compose")
    hosted = dict(plan.processes)["container"]
    assert "plant_hw" not in hosted and "recorder" not in hosted
    assert [p for p, _ in plan.processes] == ["container", "plant_hw", "recorder"]


def test_the_container_command_names_its_nodes_and_addresses_each_parameter(monkeypatch):
    """the exact command: hosted nodes before --ros-args, every -p addressed to one node."""
    import neuro_mrac.orchestrator.plan as plan_module
    monkeypatch.setattr(plan_module, "executable", lambda prefix, exe: prefix / exe)
    plan = plan_of(CONFIGS / "example1.yaml", "--compose", "-p", "rate_a0:=0.5",
                   "--seed", "3")
    cmd = plan.node_command(PREFIX, "container")
    i = cmd.index("--ros-args")
    assert cmd[1:i] == [*registry.LOOP_NODES, "recorder"]
    params = [cmd[j + 1] for j in range(i, len(cmd)) if cmd[j] == "-p"]
    assert "controller:rate_a0:=0.5" in params
    assert not any(p.startswith("plant_sim:rate_a0") for p in params)  # not its parameter
    assert {p.split(":", 1)[0] for p in params} <= set(cmd[1:i])    # all addressed
    assert "recorder:seed:=3" in params and "controller:seed:=3" in params


def test_a_chosen_subset_and_its_scheduling():
    """--compose a,b: those share a process, scheduled as the neediest of them."""
    plan = plan_of(CONFIGS / "example1.yaml", "--compose", "reference_model,controller",
                   "--mode", "realtime", "--rt-priority", "0")
    assert plan.processes[0] == ("container", ("reference_model", "controller"))
    assert {p for p, _ in plan.processes[1:]} == {"plant_sim", "identifier",
                                                  "augmented_output", "sensitivity",
                                                  "recorder"}
    plan.rt_priority = 10                   # as where permitted
    assert plan.scheduling("container") == (0, 10)     # the controller's
    assert plan.scheduling("recorder") == (0, 0)


@pytest.mark.parametrize("choice, what", [
    ("controller,no_such", "'no_such' is not a node of this run"),
    ("recorder,controller", "the recorder stops after the plant"),
])
def test_a_bad_choice_is_one_line(choice, what):
    """a node not in the run, or the recorder without the plant it must outlast."""
    with pytest.raises(UsageError, match=what):
        plan_of(CONFIGS / "example1.yaml", "--compose", choice)
