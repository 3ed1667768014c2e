"""What a run starts and how: the node list, each node's exact command, environment, priority.

Decided once from the config and the command line, before any process starts; the
node names come from ``neuro_mrac.registry``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from neuro_mrac import registry, topics
from neuro_mrac.core.config import Config
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.parameters import PLUMBING_PARAMS
from neuro_mrac.orchestrator.children import niceness_of, rt_permitted
from neuro_mrac.orchestrator.domains import apply_discovery
from neuro_mrac.orchestrator.lookup import executable

__all__ = ["COMPOSE_DEFAULT", "DEFAULT_RT_PRIORITY", "GraphPlan", "PLANT"]

DEFAULT_RT_PRIORITY = 10
COMPOSE_DEFAULT = "default"   # --compose without a node list
PLANT = topics.PLANT_OUTPUT.publisher   # the simulated plant's role in the topic contract


def _ros_value(value: Any) -> str:
    """A ``-p name:=value`` value that rcl's YAML parser reads back as ``value``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _yaml_str(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_ros_value(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else str(value)


def _yaml_str(text: str) -> str:
    """A ``-p name:=value`` value that rcl's YAML parser reads back as this string."""
    return "'" + text.replace("'", "''") + "'"


@dataclass
class GraphPlan:
    """The processes of one run, in start order, and everything needed to start them."""

    config: Config
    args: argparse.Namespace
    overrides: dict[str, Any]

    def __post_init__(self) -> None:
        exp = self.config.experiment
        self.exp = exp
        self.samples = self.config.samples
        # (n, r): the config plant's outputs and inputs; every node is started with them
        self.sizes = (self.config.n_outputs, self.config.n_inputs)
        self.pipelined = bool(exp["pipelined"])
        # realtime against a simulated plant: the wall clock N times faster than Ts
        self.speedup = float(self.overrides.get("speedup", 1.0))
        self.external_plant = exp["plant"] == "external"
        self.hardware_plant = exp["plant"] == "hardware"
        self.record = bool(exp["record"]) and not self.args.no_bag
        self.nodes = [self.node_of(n) for n in registry.LOOP_NODES
                      if not (self.external_plant and n == PLANT)]
        self.graph = self.nodes + ([registry.RECORDER] if self.record else [])
        # --compose: these nodes share one process (nodes.container), the rest one each
        self.composed = self.composed_nodes(getattr(self.args, "compose", None))
        self.processes: list[tuple[str, tuple[str, ...]]] = (
            [(registry.CONTAINER, self.composed)] if self.composed else []) + [
            (n, (n,)) for n in self.graph if n not in self.composed]
        # the orchestrator subscribes to the loop topics itself when asked to save them,
        # or when there is no bag to read them back from
        self.live_capture = bool(self.args.trajectory) or not self.record
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        bag_dir = getattr(self.args, "bag_dir", None) or exp["bag_dir"]
        self.bag_path = (Path(bag_dir) / f"{self.config.name}-{stamp}").resolve() \
            if self.record else None
        self.progress = not self.args.quiet and sys.stderr.isatty()
        # realtime: the processes a sample waits for may get a realtime scheduling class
        prio = self.args.rt_priority
        if prio is None:
            prio = DEFAULT_RT_PRIORITY if exp["mode"] == "realtime" else 0
        self.rt_priority = prio if rt_permitted(prio) else 0
        self.rt_nodes = registry.realtime_nodes(self.pipelined)

    def composed_nodes(self, choice: str | None) -> tuple[str, ...]:
        """The nodes ``--compose`` puts in one process (none without it), in graph order.

        ``--compose`` alone: every node of the graph but ``plant_hw`` (a device driver
        keeps its own process) and then the recorder too, which stops after the plant;
        ``--compose a,b,...``: those nodes.
        """
        if choice is None:
            return ()
        if choice == COMPOSE_DEFAULT:
            names = [n for n in self.graph if n != registry.HARDWARE_PLANT]
            if registry.HARDWARE_PLANT in self.graph:
                names = [n for n in names if n != registry.RECORDER]
            return tuple(names)
        names = [n.strip() for n in choice.split(",") if n.strip()]
        for n in names:
            if n not in self.graph:
                raise UsageError(f"--compose: {n!r} is not a node of this run (its nodes: "
                                 f"{', '.join(self.graph)})")
        plant = self.node_of(PLANT)
        if registry.RECORDER in names and plant in self.graph and plant not in names:
            raise UsageError(f"--compose: the recorder stops after the plant, to record its "
                             f"safe stop: compose it with {plant}, or leave it out")
        return tuple(n for n in self.graph if n in names)

    def hosts(self, process: str) -> tuple[str, ...]:
        """The nodes a process of the run hosts."""
        return dict(self.processes)[process]

    def node_of(self, role: str) -> str:
        """The node that plays a contract role (``plant_sim``: plant_hw on hardware)."""
        return registry.HARDWARE_PLANT if role == PLANT and self.hardware_plant else role

    def scheduling(self, name: str) -> tuple[int, int]:
        """(niceness, SCHED_FIFO priority or 0) of a process: a container as its neediest node."""
        hosts = self.hosts(name) if name == registry.CONTAINER else (name,)
        return (min(niceness_of(n, self.pipelined) for n in hosts),
                self.rt_priority if any(n in self.rt_nodes for n in hosts) else 0)

    def node_command(self, prefix: Path, exe: str) -> list[str]:
        """The exact command ``ros2 run neuro_mrac <exe> [NODE ...] --ros-args ...`` runs.

        A container is named its nodes, and each node's parameters are addressed to it
        (``-p NODE:NAME:=VALUE``), as separate processes are handed theirs.
        """
        if exe == registry.CONTAINER:
            cmd = [str(executable(prefix, exe)), *self.composed, "--ros-args",
                   *self._rosout()]
            if any(n != registry.RECORDER for n in self.composed):
                cmd += ["--params-file", str(Path(self.config.path).resolve())]
            for n in self.composed:
                cmd += self._params(n, f"{n}:")
            return cmd
        cmd = [str(executable(prefix, exe)), "--ros-args", *self._rosout()]
        if exe != registry.RECORDER:
            cmd += ["--params-file", str(Path(self.config.path).resolve())]
        return cmd + self._params(exe, f"{exe}:")

    def _rosout(self) -> list[str]:
        """``--disable-rosout-logs`` when the config turns /rosout off (stderr only)."""
        return [] if self.exp["rosout"] else ["--disable-rosout-logs"]

    def _params(self, exe: str, target: str = "") -> list[str]:
        """The ``-p`` arguments of one node (each prefixed with ``target``)."""
        cmd = []
        if exe == registry.RECORDER:
            params = {n: self.config.params(n) for n in self.config.sections}
            for name, value in (("bag_path", str(self.bag_path)),
                                ("config_path", str(Path(self.config.path).resolve())),
                                ("node_parameters_json", json.dumps(params, sort_keys=True))):
                cmd += ["-p", f"{target}{name}:={_yaml_str(value)}"]
            return cmd + ["-p", f"{target}seed:={int(self.exp['seed'])}"]
        # Each override as the loaded config resolved it for this node, so the node runs
        # with exactly the values the orchestrator counts with. Scoped to the node
        # (`-p NODE:NAME:=VALUE`): rcl lets a params file's own section for the node win
        # over an unscoped -p, which would leave a key the config sets there unchanged.
        section = self.config.params(exe)
        for key, value in self.overrides.items():
            if key in PLUMBING_PARAMS:
                pass
            elif key in section:
                value = section[key]
            else:
                continue    # not a parameter of this node (it would refuse it)
            cmd += ["-p", f"{target}{key}:={_ros_value(value)}"]
        if self.sizes != (1, 1):   # SISO: the plumbing defaults (and the commands of old)
            cmd += ["-p", f"{target}n_outputs:={self.sizes[0]}",
                    "-p", f"{target}n_inputs:={self.sizes[1]}"]
        return cmd

    def child_env(self, domain: int) -> dict[str, str]:
        """The children's environment: our domain, the config's discovery settings."""
        env = dict(os.environ)
        env["ROS_DOMAIN_ID"] = str(domain)
        apply_discovery(env, self.exp)
        env["PYTHONUNBUFFERED"] = "1"
        return env
