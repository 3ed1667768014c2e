"""container: several nodes of the graph in one process, on one thread and one wait set.

``ros2 run neuro_mrac container [NODE ...] --ros-args --params-file CONFIG [-p NODE:NAME:=VALUE]``

Each named node (default: every loop node) is built exactly as its own executable
builds it: its own rclpy node, name, parameters (a params-file section applies by the
node's name, ``/**`` to all; ``-p NODE:NAME:=VALUE`` to one node, ``-p NAME:=VALUE`` to
every node), publishers and subscriptions, so the bag, ``ros2 topic echo``, ``ros2 node
info`` and ``ros2 param`` see the same graph as with one process per node. Only the
process is shared, as in a ROS 2 component container: one middleware participant,
messages between the hosted nodes delivered inside the process (Fast DDS's
intra-process delivery: no shared-memory transport, no context switch), and one spin
loop, :class:`~neuro_mrac.nodes.spinner.WaitSetSpinner` over every node's
:class:`~neuro_mrac.nodes.spinner.SpinTarget`, each node still waking only for the
inputs its next sample waits for. rclpy's EventsExecutor is not used: it measured no
better here (doc/graph.md) and has known faults with Fast DDS (a lock-order deadlock
with QoS-event callbacks, segfaults when entities are created during discovery or
when a callback raises).

Hosted ``plant_hw`` is the same lifecycle node with the same one commander
(``ros2 lifecycle set /plant_hw ...`` reaches it through the container's executor), and
its discovery stays on this host unless the environment says otherwise, as in its own
process. A node that fails stops the whole process (exit 1), as its own process would
have ended. SIGINT/SIGTERM stop every node at once; then, as the orchestrator stops
separate processes, the plant applies its safe command, every writer waits (bounded)
for its readers' acknowledgements, the recorder drains and closes its bag last. Each
node prints its own ``NEURO_MRAC_STATS`` line, and the container one more with the
CPU time of each node's own work on the shared thread.
"""

from __future__ import annotations

import gc
import importlib
import os
import sys
import time
from collections.abc import Callable
from typing import Any

from neuro_mrac import registry
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.loop_node import ACK_WAIT_S, LoopNode
from neuro_mrac.nodes.priming import prime_numpy
from neuro_mrac.nodes.process import NodeProcess, print_stats, run_node
from neuro_mrac.nodes.spinner import WaitSetSpinner

__all__ = ["Container", "HOSTABLE", "hosted_names", "main", "spin_order"]

NAME = registry.CONTAINER
# What a container may host: the nodes the orchestrator starts.
HOSTABLE = tuple(n.name for n in registry.NODES if n.role in ("loop", "hardware", "recorder"))
_RANK = {"always": 0, "unpipelined": 1, "never": 2}
# The recorder drains and flushes only when the next periodic call of another node (the
# realtime plant's sampling tick) is further away than this: its batch (~40 messages,
# a chunk flushed) then does not delay a sample.
RECORDER_DEFER_S = 0.0006
_ROWS = {n.name: n for n in registry.NODES}
USAGE = (f"usage: {NAME} [NODE ...] --ros-args ...  (NODE: {', '.join(HOSTABLE)}; "
         f"default: {', '.join(registry.LOOP_NODES)})")


def hosted_names(argv: list[str]) -> list[str]:
    """The node names before ``--ros-args`` (default: every loop node), checked.

    Raises
    ------
    UsageError
        An unknown or repeated name, two plants, or an option (one line).
    """
    names = argv[:argv.index("--ros-args")] if "--ros-args" in argv else list(argv)
    for name in names:
        if name.startswith("-"):
            raise UsageError(f"unknown option {name!r}; {USAGE}")
        if name not in HOSTABLE:
            raise UsageError(f"{name!r} is not a node a container hosts; {USAGE}")
    if len(set(names)) != len(names):
        raise UsageError(f"a node named twice in {' '.join(names)}")
    if registry.HARDWARE_PLANT in names and "plant_sim" in names:
        raise UsageError("plant_sim and plant_hw in one run: the graph has one plant")
    return names or list(registry.LOOP_NODES)


def spin_order(names: list[str]) -> list[str]:
    """The order the nodes are served in a round: what a sample waits for first, recorder last."""
    return sorted(names, key=lambda n: (_ROWS[n].role == "recorder", _RANK[_ROWS[n].realtime],
                                        HOSTABLE.index(n)))


def _builder(name: str) -> Callable[[], Any]:
    """How ``name``'s own executable builds it: its module's ``build``, or its LoopNode class."""
    module = importlib.import_module(registry.EXECUTABLES[name])
    build = getattr(module, "build", None)
    if callable(build):
        return build
    for obj in vars(module).values():
        if isinstance(obj, type) and issubclass(obj, LoopNode) and obj.NAME == name:
            return obj
    raise RuntimeError(f"{registry.EXECUTABLES[name]} has no node class named {name}")


class Container:
    """The hosted nodes: built one by one, spun on one wait set, finished in stop order."""

    def __init__(self, names: list[str]) -> None:
        self.failure: str | None = None
        self._stop = False
        self.names = spin_order(names)
        self.nodes: dict[str, Any] = {}
        self.cpu_s: dict[str, float] = {}
        try:
            for name in self.names:
                try:
                    self.nodes[name] = _builder(name)()
                except UsageError as exc:
                    text = str(exc)
                    raise UsageError(text if text.startswith(name) else f"{name}: {text}"
                                     ) from None
        except BaseException:
            for node in self.nodes.values():
                try:
                    node.node.destroy_node()
                except Exception:  # noqa: BLE001 - giving up anyway
                    pass
            raise

    @property
    def loop_nodes(self) -> list[Any]:
        """The hosted nodes other than the recorder, in spin order."""
        return [n for name, n in self.nodes.items() if name != registry.RECORDER]

    def request_stop(self) -> None:
        """Stop every node (from a signal handler; a second signal: the recorder closes now)."""
        self._stop = True
        for node in self.nodes.values():
            node.request_stop()

    def spin(self) -> None:
        """Spin every node until a stop, or until one of them stops by itself."""
        from rclpy.executors import SingleThreadedExecutor

        prime_numpy()  # as a node process does (LoopNode.spin): numpy's lazy first uses,
        gc.collect()   # the start-up heap out of the collector's way
        gc.freeze()
        for node in self.loop_nodes:   # and the first log line's lookup (LoopNode.spin)
            node.prime_logging()
        executor = SingleThreadedExecutor()   # serves every node's parameter services
        for node in self.nodes.values():
            executor.add_node(node.node)
        try:
            targets = [node.spin_target() for node in self.nodes.values()]
            loop_targets = [t for t in targets if t.name != registry.RECORDER]
            for t in targets:
                if t.name == registry.RECORDER:   # no sample waits for it: the slack
                    t.defer_s = RECORDER_DEFER_S
            try:
                WaitSetSpinner(targets, executor, measure_cpu=True).spin(
                    until=lambda: self._stop or not all(t.running() for t in loop_targets))
            finally:
                self.cpu_s = {t.name: t.cpu_s for t in targets}
                for node in self.loop_nodes:
                    node.spin_ended()
            self.failure = next((n.failure for n in self.nodes.values() if n.failure), None)
            if not self._stop:   # a node that failed ends the process, as its own would
                self.request_stop()   # (once: a second stop tells the recorder to close now)
            self._flush_all()
            recorder = self.nodes.get(registry.RECORDER)
            if recorder is not None:   # last: it records what the others sent as they stopped
                WaitSetSpinner([recorder.spin_target()], executor).spin()
        finally:
            for node in self.nodes.values():
                executor.remove_node(node.node)
            executor.shutdown(timeout_sec=0.1)

    def _flush_all(self) -> None:
        """Every writer's readers acknowledged what it sent: one deadline for all nodes."""
        deadline = time.monotonic() + ACK_WAIT_S
        for node in self.loop_nodes:
            left = deadline - time.monotonic()
            if left <= 0 or not node.flush(left):
                break

    def finish(self) -> None:
        """Each node's own finish (stats line, destroy), the recorder last; then our line."""
        for name, node in self.nodes.items():
            if name != registry.RECORDER:
                node.finish()
        recorder = self.nodes.get(registry.RECORDER)
        if recorder is not None:
            recorder.finish()
        print_stats({"node": NAME, "hosts": list(self.nodes), "cpu_s": self.cpu_s,
                     "failure": self.failure})


def run(args: list[str] | None = None) -> int:
    """Host the named nodes until SIGINT/SIGTERM or a failure; return the exit code."""
    argv = sys.argv[1:] if args is None else list(args)
    if argv[:1] in (["-h"], ["--help"]):
        print(USAGE)
        return 0
    try:
        names = hosted_names(argv)
    except UsageError as exc:
        print(f"{NAME}: error: {exc}", file=sys.stderr, flush=True)
        return 2

    if registry.HARDWARE_PLANT in names:   # as plant_hw's own process: this host only
        os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

    def build() -> NodeProcess:
        return Container(names)
    return run_node(build, NAME, args)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac container``."""
    sys.exit(run(args))


if __name__ == "__main__":
    main()
