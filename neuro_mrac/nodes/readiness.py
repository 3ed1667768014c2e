"""Readiness: the ``graph/ready`` report of a node, re-sent when a match count changes.

A node is ready once every subscription matched a publisher and every publisher
matched the subscribers the topic contract names (the recorder excepted); the report
carries the match counts, so a supervisor confirms each link from both ends
(``orchestrator.handshake``). :class:`Readiness` is mixed into ``LoopNode``.
"""

from __future__ import annotations

import json
import os
from typing import Any

from neuro_mrac import topics
from neuro_mrac.nodes.discovery import expected_subscribers

__all__ = ["READY_POLL_RUNNING_S", "Readiness"]

# Once ready and running, links are re-checked this seldom: a report costs graph
# queries and a JSON dump, ~5 % of a loop node's CPU at 10 Hz.
READY_POLL_RUNNING_S = 2.0


class Readiness:
    """The readiness report of a node with ``_pubs``, ``_subs`` and ``_ready_pub``."""

    NAME: str
    _pubs: dict[str, tuple[Any, Any]]
    _subs: dict[str, Any]
    _ready_pub: Any
    _ready_poll: Any
    _ready_sent: str | None
    _string: Any
    received: dict[str, int]

    def ready_extra(self) -> dict[str, Any]:
        """More fields of the report (plant_hw: its lifecycle state)."""
        return {}

    def expected_matches(self) -> dict[str, int]:
        """Minimum subscriber count per output before this node is ready."""
        return {name: expected_subscribers(topics.TOPICS_BY_NAME[name])
                for name in self._pubs if name in topics.TOPICS_BY_NAME}

    def match_counts(self) -> tuple[dict[str, int], dict[str, int]]:
        """(publisher name -> matched subscribers, subscription name -> matched publishers)."""
        pubs = {name: pub.get_subscription_count() for name, (pub, _) in self._pubs.items()}
        subs = {name: sub.get_publisher_count() for name, sub in self._subs.items()}
        return pubs, subs

    def is_ready(self, pubs: dict[str, int], subs: dict[str, int]) -> bool:
        """All links matched from this end."""
        want = self.expected_matches()
        return (all(n >= 1 for n in subs.values())
                and all(pubs[name] >= n for name, n in want.items()))

    def _poll_ready(self) -> None:
        pubs, subs = self.match_counts()
        ready = self.is_ready(pubs, subs)
        if ready and any(self.received.values()):
            self._ready_poll.period = READY_POLL_RUNNING_S
        report = {"node": self.NAME, "ready": ready, "pid": os.getpid(),
                  "pubs": pubs, "subs": subs, **self.ready_extra()}
        text = json.dumps(report, sort_keys=True)
        if text != self._ready_sent:
            self._ready_sent = text
            msg = self._string()
            msg.data = text
            self._ready_pub.publish(msg)
