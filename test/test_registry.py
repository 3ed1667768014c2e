"""The node registry is the one list of nodes: setup.py, SCHEMA and the topics agree with it."""

import ast
import sys
from pathlib import Path

import pytest
from conftest import ROOT

from neuro_mrac import registry, topics
from neuro_mrac.core import schema
from neuro_mrac.orchestrator import children


def test_the_table_is_a_literal_setup_py_can_read():
    """NODE_TABLE evaluates from the source alone, to what the module holds."""
    tree = ast.parse((ROOT / "neuro_mrac" / "registry.py").read_text())
    value = next(n.value for n in tree.body if isinstance(n, ast.Assign)
                 and any(getattr(t, "id", None) == "NODE_TABLE" for t in n.targets))
    assert ast.literal_eval(value) == registry.NODE_TABLE


def test_every_node_has_a_launcher_running_its_module():
    """the install has one ros2 run launcher per row, each starting that row's module."""
    lib = Path(sys.prefix) / "lib" / "neuro_mrac"
    assert {p.name for p in lib.iterdir() if p.is_file()} >= set(registry.EXECUTABLES)
    for name, module in registry.EXECUTABLES.items():
        assert f"-m {module} " in (lib / name).read_text(), name


def test_schema_has_a_section_for_each_configured_node():
    """SCHEMA's node sections are the registry's nodes of a configured role, no more."""
    configured = {n.name for n in registry.NODES if n.role in registry.CONFIGURED_ROLES}
    assert set(schema.NODE_NAMES) == configured


@pytest.mark.parametrize("topic", topics.DATA_TOPICS, ids=lambda t: t.name)
def test_topics_name_only_registry_nodes(topic):
    """a topic's publisher and subscribers are nodes of the registry."""
    names = {topic.publisher, *topic.subscribers}
    assert names <= set(registry.EXECUTABLES), names - set(registry.EXECUTABLES)


def test_the_orchestrators_lists_come_from_the_registry():
    """loop nodes, stop order and the realtime set are the registry's."""
    assert registry.LOOP_NODES == ("plant_sim", "reference_model", "identifier",
                                   "controller", "augmented_output", "sensitivity")
    assert children.STOP_ORDER[-1] == (registry.RECORDER,)
    assert registry.realtime_nodes(pipelined=True) == {"plant_sim", "plant_hw", "controller",
                                                       "augmented_output"}
    assert registry.realtime_nodes(pipelined=False) - registry.realtime_nodes(True) == {
        "identifier", "sensitivity"}


def test_a_bad_row_is_refused():
    """a row with an unknown role or scheduling choice is a one-line error."""
    with pytest.raises(ValueError, match="role 'looop'"):
        registry.Node("x", "m", "looop", "never", "never")
    with pytest.raises(ValueError, match="realtime 'sometimes'"):
        registry.Node("x", "m", "loop", "sometimes", "never")
