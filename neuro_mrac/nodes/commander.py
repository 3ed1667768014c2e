"""One commander: a hardware plant acts on ``plant/command`` from one publisher only.

Anyone on the same domain and discovery range can publish ``plant/command`` and, without
this, move the pump (the Fast DDS of these wheels has no security plugins: SROS2 is not
available). The plant takes the publisher it finds on the topic when its run starts
(the controller it was started with) as its commander; from then on

* every message is checked against the commander's GID (the middleware's
  ``publisher_gid`` of each message): one from any other writer is dropped before it
  is decoded (cause ``intruder``), so it never reaches the actuators;
* the subscription's matched publishers are counted every ``POLL_S``: a second
  publisher appearing is an intrusion even before it sends anything.

An intrusion, or more than one publisher at the start, puts the rig in its safe state
at once and fails the run, naming the intruder's node (``/namespace/name``) as discovery
shows it: a writer can be matched before its node's name has been discovered, so the
name is looked for on the next polls, for at most ``NAME_WAIT_S``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from neuro_mrac import topics

__all__ = ["NAME_WAIT_S", "POLL_S", "OneCommander", "OneCommanderPlant"]

POLL_S = 0.05       # how often the matched publishers are counted (a few microseconds each)
NAME_WAIT_S = 2.0   # how long an intruder's node name is looked for before failing without it
UNKNOWN = "_NODE_NAME_UNKNOWN_"   # what rmw reports for a node not discovered yet


def _node_of(info: Any) -> str:
    ns = info.node_namespace.rstrip("/")
    return f"{ns}/{info.node_name}"


def _known(info: Any) -> bool:
    return UNKNOWN not in info.node_name


class OneCommander:
    """The commander of one subscription, and what to do when another writer shows up.

    ``on_safe()`` is called at once when an intruder is seen (the actuators go safe and
    commands stop being applied); ``on_intrusion(reason)`` once its node is named (or
    after ``NAME_WAIT_S``), with a one-line reason naming it.
    """

    def __init__(self, node: Any, subscription: Any, topic: str, role: str,
                 on_safe: Callable[[], None], on_intrusion: Callable[[str], None]) -> None:
        self.node, self.sub, self.topic, self.role = node, subscription, topic, role
        self.on_safe, self.on_intrusion = on_safe, on_intrusion
        self.commander: str | None = None       # its node, /namespace/name
        self.gid: bytes | None = None
        self.intruders: list[str] = []
        self.rejected = 0                       # messages dropped as an intruder's
        self._seen: tuple[float, str, set[bytes]] | None = None   # when, what, whose gids
        self._reported = False

    def _writers(self) -> list[Any]:
        return list(self.node.get_publishers_info_by_topic(self.sub.topic_name))

    def _take(self, writer: Any) -> None:
        self.commander, self.gid = _node_of(writer), bytes(writer.endpoint_gid)

    def start(self) -> None:
        """The run starts: the one publisher on the topic is the commander.

        Several: an intrusion. If exactly one of them is the node the topic contract
        names (``role``: controller), it is taken as the commander and the others named;
        otherwise all of them are.
        """
        writers = self._writers()
        if len(writers) == 1:
            self._take(writers[0])
        elif len(writers) > 1:
            role = [w for w in writers if w.node_name == self.role]
            if len(role) == 1:
                self._take(role[0])
            self._intrusion({bytes(w.endpoint_gid) for w in writers} - {self.gid},
                            f"{len(writers)} publishers on {self.topic} at the start")

    def poll(self) -> None:
        """Count the matched publishers: a new one is an intruder (a first one: the commander).

        Also names an intruder already seen, once discovery knows its node.
        """
        if self._seen is not None:
            self._name()
            return
        if self.sub.get_publisher_count() <= (1 if self.gid else 0):
            return
        writers = self._writers()
        if self.gid is None:
            if len(writers) == 1:
                self._take(writers[0])
            else:
                self.start()
            return
        others = {bytes(w.endpoint_gid) for w in writers} - {self.gid}
        if others:
            self._intrusion(others, f"a second publisher on {self.topic}")

    def accepts(self, info: dict[str, Any]) -> bool:
        """Whether a message (its MessageInfo) comes from the commander."""
        if self.gid is None:
            return True    # not running yet: the plant drops it as not_running anyway
        gid = (info.get("publisher_gid") or {}).get("data")
        if gid is None or bytes(gid) == self.gid:
            return True
        self.rejected += 1
        if self._seen is None:
            self._intrusion({bytes(gid)}, f"a command from a second publisher on {self.topic}")
        return False

    def _intrusion(self, gids: set[bytes], what: str) -> None:
        self._seen = (time.monotonic(), what, gids)
        self.on_safe()
        self._name()

    def _name(self) -> None:
        """Report the intrusion once every intruder's node is known (or NAME_WAIT_S passed)."""
        if self._seen is None or self._reported:
            return
        t, what, gids = self._seen
        found = [w for w in self._writers() if bytes(w.endpoint_gid) in gids]
        named = [_node_of(w) for w in found if _known(w)]
        if len(named) < len(gids) and time.monotonic() - t < NAME_WAIT_S:
            return
        self._reported = True
        self.intruders = sorted(named) or ["(a node discovery did not name)"]
        self.on_intrusion(f"{what}: node {', '.join(self.intruders)}; only "
                          f"{self.commander or 'the controller'} may command the plant: "
                          "actuators safe, run failed")

    def stats(self) -> dict[str, Any]:
        """Who commanded, who intruded, how many of their messages were dropped."""
        return {"commander": self.commander, "intruders": self.intruders,
                "rejected": self.rejected}


class OneCommanderPlant:
    """Mixed into a plant node (``PlantHwNode``) before ``PlantNode``: one commander."""

    # what the host has (PlantNode, LoopNode)
    NAME: str
    node: Any
    started: bool
    done: bool
    commanding: bool
    safe_command: Any
    u_held: Any
    _subs: dict[str, Any]
    sender_checks: dict[str, Callable[[dict[str, Any]], bool]]

    def setup(self) -> None:
        """The plant's links, then the commander of plant/command."""
        super().setup()  # type: ignore[misc]
        name = topics.PLANT_COMMAND.name
        self.one_commander = OneCommander(self.node, self._subs[name], name,
                                          topics.PLANT_COMMAND.publisher,
                                          self._intruder_seen, self._intruded)
        self.sender_checks[name] = self._from_commander
        self.every(POLL_S, self._poll_commander)

    def _begin(self) -> None:
        self.started = True
        self.one_commander.start()
        if not self.done:    # more than one publisher named at once: already over
            super()._begin()  # type: ignore[misc]

    def _from_commander(self, info: dict[str, Any]) -> bool:
        if self.one_commander.accepts(info):
            return True
        self.drop(topics.PLANT_COMMAND.name, "intruder", "a command from a second publisher")
        return False

    def _poll_commander(self) -> None:
        if self.started and not self.done:
            self.one_commander.poll()

    def _intruder_seen(self) -> None:
        """A second publisher on plant/command: the safe state now, no command taken."""
        self.commanding = False
        self.u_held = self.safe_command
        self.apply_safe()

    def _intruded(self, reason: str) -> None:
        """... and the run fails, naming it."""
        self._finish(f"{self.NAME}: {reason}")

    def stats(self) -> dict[str, Any]:
        """The plant's stats with who commanded and who intruded."""
        out = super().stats()  # type: ignore[misc]
        out["commander"] = self.one_commander.stats()
        return out
