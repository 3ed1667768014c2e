"""The graph's nodes, written once: executable, module, role and scheduling of each.

Plain data, no ROS import. ``setup.py`` reads ``NODE_TABLE`` with
``ast.literal_eval`` (colcon and pip run it before the package is importable) and
installs one ``ros2 run`` launcher per row; the orchestrator takes its node lists
from the records below; ``core.schema.SCHEMA`` has a section for every node of a
configured role, and ``topics`` names only nodes of this table as publisher and
subscribers (both checked by ``test/test_registry.py``). Adding a node: its module
under ``nodes/``, a row here, a SCHEMA section (doc/architecture.md, "Where to add").
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["CONFIGURED_ROLES", "CONTAINER", "EXECUTABLES", "HARDWARE_PLANT", "LOOP_NODES",
           "NODES", "NODE_TABLE", "Node", "RECORDER", "favoured_nodes", "realtime_nodes"]

# One row a node: (executable name, module whose main() it runs, role, realtime, favoured).
#   role      loop: started by every `neuro-mrac run`; hardware: stands in for the simulated
#             plant with `plant: hardware`; recorder: started unless --no-bag; tool: started
#             by hand (`neuro-mrac replay`, `ros2 run`), never by the orchestrator;
#             container: hosts other nodes of this table in one process (`--compose`),
#             scheduled as the most demanding node it hosts (its own two columns unused).
#   realtime  when a sample waits for the process, so that in realtime mode it gets
#             SCHED_FIFO (--rt-priority): always, unpipelined (only when the identifier
#             and sensitivity branch is on the critical path), never.
#   favoured  the same choice for NEURO_MRAC_NICE: the processes left at niceness 0.
# A literal only: setup.py evaluates it without importing anything.
NODE_TABLE = (
    ("plant_sim", "neuro_mrac.nodes.plant_sim", "loop", "always", "always"),
    ("plant_hw", "neuro_mrac.nodes.plant_hw", "hardware", "always", "always"),
    ("reference_model", "neuro_mrac.nodes.reference_model", "loop", "never", "never"),
    ("identifier", "neuro_mrac.nodes.identifier", "loop", "unpipelined", "unpipelined"),
    ("controller", "neuro_mrac.nodes.controller", "loop", "always", "always"),
    ("augmented_output", "neuro_mrac.nodes.augmented_output", "loop", "always", "never"),
    ("sensitivity", "neuro_mrac.nodes.sensitivity", "loop", "unpipelined", "unpipelined"),
    ("recorder", "neuro_mrac.nodes.recorder", "recorder", "never", "never"),
    ("replay", "neuro_mrac.nodes.replay", "tool", "never", "never"),
    ("container", "neuro_mrac.nodes.container", "container", "never", "never"),
)
ROLES = ("loop", "hardware", "recorder", "tool", "container")
# Roles whose nodes read a section of their own in the config (SCHEMA).
CONFIGURED_ROLES = ("loop", "hardware")


@dataclass(frozen=True)
class Node:
    """One row of ``NODE_TABLE``."""

    name: str
    module: str
    role: str
    realtime: str
    favoured: str

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"node {self.name}: role {self.role!r} is not one of "
                             + ", ".join(ROLES))
        for column in ("realtime", "favoured"):
            if getattr(self, column) not in ("always", "unpipelined", "never"):
                raise ValueError(f"node {self.name}: {column} {getattr(self, column)!r} is "
                                 "not one of always, unpipelined, never")


def _when(choice: str, pipelined: bool) -> bool:
    return choice == "always" or (choice == "unpipelined" and not pipelined)


NODES: tuple[Node, ...] = tuple(Node(*row) for row in NODE_TABLE)
EXECUTABLES: dict[str, str] = {n.name: n.module for n in NODES}
LOOP_NODES: tuple[str, ...] = tuple(n.name for n in NODES if n.role == "loop")
HARDWARE_PLANT: str = next(n.name for n in NODES if n.role == "hardware")
RECORDER: str = next(n.name for n in NODES if n.role == "recorder")
CONTAINER: str = next(n.name for n in NODES if n.role == "container")


def realtime_nodes(pipelined: bool) -> set[str]:
    """The processes a sample waits for: SCHED_FIFO candidates in realtime mode."""
    return {n.name for n in NODES if _when(n.realtime, pipelined)}


def favoured_nodes(pipelined: bool) -> set[str]:
    """The processes ``NEURO_MRAC_NICE`` leaves at niceness 0 (the critical path)."""
    return {n.name for n in NODES if _when(n.favoured, pipelined)}
