"""A node's command line is checked for unknown parameters before it joins the ROS graph."""

import pytest
from conftest import CONFIGS

from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.parameters import refuse_unknown_arguments


def test_a_misspelt_p_override_is_refused_naming_the_nearest_parameter():
    """-p hidden_units:=4 (identifier): refused, naming 'hidden'."""
    with pytest.raises(UsageError, match=r"identifier: unknown parameter 'hidden_units'.*hidden"):
        refuse_unknown_arguments("identifier", ["x", "--ros-args", "-p", "hidden_units:=4"])


def test_every_config_passes_for_every_node_it_has_a_section_for():
    """the shipped configs (and the shared keys in /**) are accepted by every loop node."""
    from neuro_mrac.registry import LOOP_NODES
    for config in sorted(CONFIGS.rglob("*.yaml")):
        for node in LOOP_NODES:
            refuse_unknown_arguments(node, ["x", "--ros-args", "--params-file", str(config),
                                            "-p", "stall_timeout:=3"])


def test_a_params_file_section_counts_only_for_its_node(tmp_path):
    """a key in the controller's section is no concern of the identifier; in its own, it is."""
    params = tmp_path / "p.yaml"
    params.write_text("controller:\n  ros__parameters:\n    rate_a0: 0.2\n"
                      "/**:\n  ros__parameters:\n    seed: 3\n")
    refuse_unknown_arguments("identifier", ["x", "--ros-args", "--params-file", str(params)])
    with pytest.raises(UsageError, match="'rate_a0'"):
        refuse_unknown_arguments("sensitivity", ["x", "--ros-args", "-r", "__node:=controller",
                                                 "--params-file", str(params)])


def test_what_cannot_be_told_from_the_command_line_is_left_to_the_node(tmp_path):
    """wildcard sections, an unreadable file, a node of its own parameters: not refused here."""
    params = tmp_path / "p.yaml"
    params.write_text("/*/identifier:\n  ros__parameters:\n    no_such_knob: 1\n")
    refuse_unknown_arguments("identifier", ["x", "--ros-args", "--params-file", str(params)])
    refuse_unknown_arguments("identifier", ["x", "--ros-args", "--params-file",
                                            str(tmp_path / "missing.yaml")])
    refuse_unknown_arguments("recorder", ["x", "--ros-args", "-p", "bag_path:=b"])
    refuse_unknown_arguments("identifier", ["x", "-p", "no_such_knob:=1"])   # not ROS args


def test_a_scoped_p_counts_for_its_node_only():
    """-p NODE:NAME:=VALUE (what the orchestrator hands each node): checked by that node,
    no concern of another."""
    args = ["x", "--ros-args", "-p", "controller:hidden:=7", "-p", "plant_sim:model:=p1"]
    refuse_unknown_arguments("controller", args)
    with pytest.raises(UsageError, match=r"controller: unknown parameter 'hiden'.*hidden"):
        refuse_unknown_arguments("controller", ["x", "--ros-args", "-p", "controller:hiden:=7"])
    refuse_unknown_arguments("identifier", ["x", "--ros-args", "-p", "controller:rate_a0:=1"])
