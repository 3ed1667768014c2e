"""The parameter and diagnostic hooks of a loop node (mixed into ``LoopNode``).

At start-up the node's resolved parameters are checked against the sizes it was
started with (a MIMO params file without its sizes stops in one line), and its
dynamic parameters are handed to :class:`~neuro_mrac.nodes.parameters.Tunables`. A set
accepted while the node runs is applied before its next sample (:meth:`Tuning.retune`:
:meth:`Tuning.on_retune` hands it to the block) and recorded on ``graph/status`` as an
event (k, name, old, new). About once a second the node reports on /diagnostics
(:mod:`neuro_mrac.nodes.diagnostics`) from counters it keeps anyway.
"""

from __future__ import annotations

from typing import Any

from neuro_mrac.nodes import diagnostics
from neuro_mrac.nodes.parameters import Tunables, check_node_section, event

__all__ = ["Tuning"]


class Tuning:
    """Dynamic parameters and /diagnostics of a node with ``node``, ``params`` and sizes."""

    NAME: str
    DIAGNOSTIC_TASK = "loop"   # the status name on /diagnostics is "<node>: <task>"
    REPORT = staticmethod(diagnostics.loop_report)   # what it says on /diagnostics
    # what the host has (LoopNode)
    node: Any
    log: Any
    params: dict[str, Any]
    n_outputs: int
    n_inputs: int
    stall_timeout: float
    status_pub: Any
    publish_json: Any

    def start_tuning(self) -> None:
        """The parameters against the node's sizes (one line); the dynamic ones held."""
        check_node_section(self.NAME, self.params, self.n_outputs, self.n_inputs)
        self.parameter_events: list[dict[str, Any]] = []
        self.tunables = Tunables(self.node, self.NAME, self.params, self.n_outputs,
                                 self.n_inputs)

    def start_diagnostics(self, every: Any) -> None:
        """Report on /diagnostics every ``diagnostics.PERIOD_S`` (``every``: the schedule's)."""
        self._diag_changes = diagnostics.Changes()
        self.diagnostics_pub = diagnostics.DiagnosticsPublisher(
            self.node, self.DIAGNOSTIC_TASK, self.diagnostic_status)
        every(diagnostics.PERIOD_S, self.diagnostics_pub.publish)

    def retune(self, k: int) -> None:
        """Apply the parameter sets accepted since the last sample, from sample ``k`` on.

        Each is logged and recorded on ``graph/status`` as an event (k, name, old, new):
        the bag keeps it, and ``neuro-mrac report`` lists it.
        """
        changes = self.tunables.take()
        self.on_retune({name: new for name, _, new in changes})
        for name, old, new in changes:
            self.log.info(f"sample {k}: {name} = {new!r} (was {old!r}), set while running")
            ev = event(self.NAME, k, name, old, new)
            self.parameter_events.append(ev)
            self.publish_json(self.status_pub, ev)

    def on_retune(self, changes: dict[str, Any]) -> None:
        """Take new values of dynamic parameters (subclasses hand theirs to the block)."""
        self.params.update({k: v for k, v in changes.items() if k in self.params})
        if "stall_timeout" in changes:
            self.stall_timeout = float(changes["stall_timeout"])

    def diagnostic_status(self) -> diagnostics.Report:
        """The node's /diagnostics status (``REPORT``: the plants report more)."""
        return type(self).REPORT(self, self._diag_changes)
