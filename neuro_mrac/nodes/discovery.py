"""Who is matched with whom: the subscribers a publisher waits for, and those discovery shows.

Used by every loop node for its readiness report, by the plant's autostart and
by the orchestrator before it starts a run.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from neuro_mrac.topics import Topic

__all__ = ["discovered_subscribers", "expected_subscribers"]


def expected_subscribers(topic: Topic, graph: Sequence[str] | None = None) -> int:
    """How many subscribers a publisher of ``topic`` waits for.

    Without ``graph`` (the node names started), the contract's subscribers
    except the optional recorder.
    """
    if graph is None:
        return sum(1 for s in topic.subscribers if s != "recorder")
    return sum(1 for s in topic.subscribers if s in graph)


def discovered_subscribers(node: Any, topic: str) -> tuple[int, set[str]]:
    """Subscriptions discovery shows on ``topic`` (relative to ``node``): count, node names.

    A publisher has reached every reader only when its matched count covers all of
    them: a count compared with the contract alone can be made up by a foreign
    subscriber (a probe, a capture, ``ros2 topic echo``) while a graph node is not
    matched yet from the publisher's side, and that node never gets what is sent now.
    """
    infos = node.get_subscriptions_info_by_topic(topic)
    return len(infos), {i.node_name for i in infos}

