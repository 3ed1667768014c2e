"""A node process from start to exit: rclpy, the node, its spin loop, the stats line.

Every node executable's ``main(args=None)`` calls :func:`run_node`, which follows
ros2/demos: ``rclpy.init`` as a context manager (rclpy shut down however the
block is left), Ctrl-C and an external shutdown ending the process without a
traceback. rclpy's own signal handlers are off: SIGINT/SIGTERM ask the node to
stop (:meth:`NodeProcess.request_stop`), the node ends its spin loop and finishes
(a loop node waits until its readers acknowledged what it sent, the recorder
drains and closes its bag) and prints one line ``NEURO_MRAC_STATS {json}`` with
its counters, which the orchestrator reads.

A stop that comes before the node exists (rclpy still starting, the node being
built) is kept and handed to it once built (:class:`StopSignals`), so a node
stopped during its start-up exits 0 without a traceback, even when its parent
ignored SIGINT. Only the imports of the node's own module come before that.

A parameter the node does not know is refused before its DDS participant is
created (``nodes.parameters.refuse_unknown_arguments``), so a refused node never
joins the graph: peers starting beside it would discover it and then see it go.

Exit codes: 0 (the run ended, or the node was stopped), 1 (the node failed, or
crashed: its counters are still printed; or the middleware could not create it: one
line), 2 (bad parameters: one line on stderr).
"""

from __future__ import annotations

import contextlib
import json
import signal
import sys
import traceback
from collections.abc import Callable, Iterator
from typing import Any, Protocol

from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.middleware import use_middleware_profile
from neuro_mrac.nodes.parameters import refuse_unknown_arguments

__all__ = ["STATS_PREFIX", "NodeProcess", "StopSignals", "destroyed_on_error", "print_stats",
           "run_node"]

STATS_PREFIX = "NEURO_MRAC_STATS "


class NodeProcess(Protocol):
    """What :func:`run_node` runs: a node that spins until stopped, then finishes."""

    failure: str | None

    def spin(self) -> None:
        """Spin until the run ends or a stop is requested."""

    def request_stop(self) -> None:
        """Stop spinning (called from a signal handler)."""

    def finish(self) -> None:
        """After spinning: complete the node's work, print its stats line, destroy it."""


def print_stats(stats: dict[str, Any]) -> None:
    """The one ``NEURO_MRAC_STATS {json}`` line of a process, on stdout."""
    print(STATS_PREFIX + json.dumps(stats, sort_keys=True), flush=True)


@contextlib.contextmanager
def destroyed_on_error(node: Any) -> Iterator[Any]:
    """Destroy ``node`` (an rclpy node) if the block building around it raises.

    A node whose construction failed (bad parameters, say) is otherwise left to the
    garbage collector, which may finalise it after rclpy has shut down; on the way
    out that ends the process with SIGSEGV instead of the node's exit code.
    """
    try:
        yield node
    except BaseException:
        with contextlib.suppress(Exception):
            node.destroy_node()
        raise


class StopSignals:
    """SIGINT/SIGTERM for a node process, from before its node exists to its exit.

    A signal that comes while rclpy starts or the node is being built is kept and
    handed to the node once it exists (``attach``): raising KeyboardInterrupt there
    instead would abandon a half-built node inside the middleware. Each signal
    reaches ``request_stop`` once (the recorder counts them: drain, then close now).
    """

    def __init__(self) -> None:
        self.node: NodeProcess | None = None
        self.pending = 0          # signals that came before the node existed
        signal.signal(signal.SIGINT, self._handler)
        signal.signal(signal.SIGTERM, self._handler)

    def _handler(self, signum: int, frame: Any) -> None:
        node = self.node
        if node is not None:
            node.request_stop()
        else:
            self.pending += 1

    @property
    def requested(self) -> bool:
        """A stop came before the node existed."""
        return self.pending > 0

    def attach(self, node: NodeProcess) -> None:
        """From now on signals go to ``node``; the ones that came before go now."""
        self.node = node
        # a signal from here on goes straight to the node and leaves pending alone
        early, self.pending = self.pending, 0
        for _ in range(early):
            node.request_stop()


def run_node(build: Callable[[], NodeProcess], name: str, args: list[str] | None = None,
             *, middleware_profile: bool = True) -> int:
    """Init rclpy, ``build()`` the node, spin it, finish it; return the exit code.

    ``middleware_profile``: run with the loop's Fast DDS profile
    (:func:`~neuro_mrac.nodes.middleware.use_middleware_profile`). A stop signal
    before the node exists ends the process with 0 once rclpy is up or the node is
    built (whichever comes first), without a traceback.
    """
    stop = StopSignals()      # first: importing rclpy takes a second on a loaded machine
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.signals import SignalHandlerOptions

    try:
        # a misspelt parameter is refused before the node's DDS participant exists
        refuse_unknown_arguments(name, sys.argv if args is None else args)
    except UsageError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
        return 2
    try:
        if middleware_profile:
            use_middleware_profile()
        with rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO):
            if stop.requested:
                return 0   # stopped before the node existed
            try:
                node = build()
            except UsageError as exc:
                print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
                return 2
            except _rclpy.RCLError as exc:   # the middleware refused (a profile it rejects)
                print(f"{name}: error: the middleware could not create the node: "
                      f"{str(exc).splitlines()[0]}", file=sys.stderr, flush=True)
                return 1
            stop.attach(node)
            return _spin_and_finish(node)
    except ExternalShutdownException:
        return 0


def _spin_and_finish(node: NodeProcess) -> int:
    from rclpy.executors import ExternalShutdownException

    code = 0
    try:
        node.spin()
        code = 1 if node.failure else 0
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    except Exception as exc:  # a crash still reports its counters
        node.failure = f"{type(exc).__name__}: {exc}"
        traceback.print_exc()
        code = 1
    finally:
        node.finish()
    return code
