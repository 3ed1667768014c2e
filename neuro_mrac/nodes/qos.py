"""QoS on the ROS side: the topic contract's QoS specs as rclpy profiles, and back.

``topics.LOOP_QOS`` and ``topics.READY_QOS`` are plain dicts (reliability,
durability, history, depth); :func:`qos_profile` is the one place they become
an rclpy ``QoSProfile``. A bag stores QoS in rosbag2's metadata form
(``bag.writer.qos_profile_dict``, written by the recorder from what discovery
shows a topic's publishers offer): :func:`qos_from_metadata` reads a recorded
profile back into a spec the contract knows, for the replay.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from neuro_mrac import topics

__all__ = ["POLICIES", "qos_from_metadata", "qos_profile"]

# The values a contract spec may take, per policy: rclpy's policy names, lower case.
POLICIES = {
    "reliability": ("reliable", "best_effort"),
    "durability": ("volatile", "transient_local"),
    "history": ("keep_last", "keep_all"),
}


def qos_profile(spec: Mapping[str, Any]):  # -> rclpy.qos.QoSProfile (rclpy imported lazily)
    """Build a QoSProfile from one of the ``topics`` QoS dicts."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    enums = {"reliability": ReliabilityPolicy, "durability": DurabilityPolicy,
             "history": HistoryPolicy}
    policies = {}
    for policy, enum in enums.items():
        value = spec[policy]
        if value not in POLICIES[policy]:
            raise KeyError(value)
        policies[policy] = enum[value.upper()]
    return QoSProfile(depth=int(spec["depth"]), **policies)


def qos_from_metadata(profiles: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The spec to republish a recorded topic with: its first profile, in contract terms.

    A policy the contract does not know (``system_default``, a missing key) is the
    loop's; discovery does not carry a remote history depth (recorded as 0, unknown),
    so a missing depth is the loop's too.
    """
    recorded = profiles[0] if profiles else {}
    spec = dict(topics.LOOP_QOS)
    for policy, known in POLICIES.items():
        if recorded.get(policy) in known:
            spec[policy] = recorded[policy]
    spec["depth"] = int(recorded.get("depth") or 0) or topics.LOOP_QOS["depth"]
    return spec
