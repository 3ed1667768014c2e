"""The readiness handshake: whether every link of the graph matched, from both ends.

Every started node reports on ``graph/ready`` once all its links matched; the
orchestrator also checks each publisher's match count against the subscribers
actually started (and any discovery shows), so every link is confirmed from both
ends before ``graph/start``.
"""

from __future__ import annotations

from typing import Any

from neuro_mrac import topics
from neuro_mrac.orchestrator.capture import CAPTURE_TOPICS
from neuro_mrac.orchestrator.plan import PLANT, GraphPlan
from neuro_mrac.orchestrator.supervisor import Supervisor

__all__ = ["expected_links", "unready"]


def expected_links(plan: GraphPlan, supervisor: Supervisor) -> dict[str, tuple[int, set[str]]]:
    """Per loop topic: subscribers its publisher must match, started nodes not seen.

    The count is at least those that were started, and every subscription discovery shows
    on the topic (``nodes.discovery.discovered_subscribers``: a foreign subscriber
    must not stand in for a graph node, or sample 0 never reaches that node).
    """
    subs = set(plan.graph)
    out = {}
    for t in topics.DATA_TOPICS:
        names = {plan.node_of(s) for s in t.subscribers if plan.node_of(s) in subs}
        n = len(names)
        if plan.external_plant and PLANT in t.subscribers:
            n += 1
        if supervisor.capture is not None and t in CAPTURE_TOPICS:
            n += 1
        unseen: set[str] = set()
        found = supervisor.discovered(t.name)
        if found is not None:
            count, seen = found
            n, unseen = max(n, count), names - seen
        out[t.name] = (n, unseen)
    return out


def unready(plan: GraphPlan, supervisor: Supervisor) -> list[str]:
    """What the graph still lacks; empty when every link matched from both ends."""
    reports: dict[str, dict[str, Any]] = supervisor.reports
    problems = []
    for name in plan.graph:
        rep = reports.get(name)
        if rep is None:
            problems.append(f"{name}: no report on {topics.GRAPH_READY}")
        elif not rep.get("ready"):
            subs = [t for t, n in rep.get("subs", {}).items() if n < 1]
            pubs = rep.get("pubs", {})
            detail = (f"no publisher on {', '.join(subs)}" if subs else
                      "publishers short of subscribers: " + ", ".join(
                          f"{t} ({n})" for t, n in pubs.items()))
            problems.append(f"{name}: not ready ({detail})")
    for t, (want, unseen) in expected_links(plan, supervisor).items():
        if unseen:
            problems.append(f"{t}: no subscription of {', '.join(sorted(unseen))} "
                            "discovered yet")
        pub = plan.node_of(topics.TOPICS_BY_NAME[t].publisher)
        rep = reports.get(pub)
        if rep is None or "pubs" not in rep:
            continue
        have = rep["pubs"].get(t, 0)
        if have < want:
            problems.append(f"{pub}: {t} matched {have} of {want} subscribers")
    return problems
