"""plant_hw as a managed (lifecycle) node, with the states ros2_control's hardware has.

``rclpy.lifecycle`` with lifecycle_msgs: ``ros2 lifecycle set /plant_hw <transition>``
(or lifecycle_msgs/srv/ChangeState) drives it, the orchestrator and check-plant too.

=================  ==========================================================
unconfigured       started: parameters declared and checked, the driver loaded,
                   no device open
``configure``      opens the device (a failure is one line, and the node stays
                   unconfigured: it may be configured again)
inactive           the device is open; nothing is written to it
``activate``       commands are taken: the run starts on ``graph/start`` (or
                   ``autostart``), mid-run commands are applied again from the next
                   sample
active             the plant contract (``nodes.plant``): sample, write, watchdog
``deactivate``     the safe command is written; mid-run the device is still read
                   and y published with ``u_applied = safe_command``, commands are
                   dropped (cause ``inactive``), no deadline miss or watchdog counts
``cleanup``        ends a run (safe command) and closes the device: unconfigured
``shutdown``       the safe command, the device closed, the node exits
error processing   any transition that raised: the safe command, the device closed,
                   back to unconfigured
=================  ==========================================================

Every transition is logged, recorded on ``graph/status`` as an event (``lifecycle``:
transition, state, k) and carried in the node's ``graph/ready`` report (``lifecycle``,
and ``error`` when a configure failed) and on /diagnostics. The callbacks run in the
node's own thread (its executor serves the lifecycle services between samples), so a
transition never races a sample.
"""

from __future__ import annotations

import time
from typing import Any

__all__ = ["ManagedPlant", "transitions_entity"]


def transitions_entity(owner: ManagedPlant) -> Any:
    """An ``rclpy.lifecycle.ManagedEntity`` whose ``on_<t>`` runs ``owner.lifecycle_<t>``."""
    from rclpy.lifecycle import ManagedEntity, TransitionCallbackReturn

    def callback(name: str) -> Any:
        def on(self: Any, state: Any) -> Any:
            ok = owner.transition(name, getattr(owner, f"lifecycle_{name}"))
            return TransitionCallbackReturn.SUCCESS if ok else TransitionCallbackReturn.FAILURE
        return on

    return type("Transitions", (ManagedEntity,), {f"on_{name}": callback(name)
                                                  for name in GOAL})()


# the state each transition leads to when it succeeds (lifecycle_msgs' labels)
GOAL = {"configure": "inactive", "activate": "active", "deactivate": "inactive",
        "cleanup": "unconfigured", "shutdown": "finalized", "error": "unconfigured"}


class ManagedPlant:
    """Mixed into ``PlantHwNode`` before ``PlantNode``: the lifecycle around the contract.

    The host supplies ``open_device()`` (raises on failure) and ``close_device()``.
    """

    # what the host has (PlantNode, LoopNode)
    node: Any
    log: Any
    k: int
    started: bool
    done: bool
    commanding: bool
    safe_command: Any
    u_held: Any
    last_command_t: float
    t_end: float

    def node_base(self) -> type:
        """A lifecycle node (rclpy.lifecycle)."""
        from rclpy.lifecycle import LifecycleNode
        return LifecycleNode

    def setup_lifecycle(self) -> None:
        """Unconfigured: register the transitions (called from ``open_plant``)."""
        self.lifecycle_state = "unconfigured"
        self.transitions: list[dict[str, Any]] = []
        self.configure_error: str | None = None
        self.opened = False
        self.commanding = False        # not active: no command is taken
        self._start_asked = False
        self._inactive_since: float | None = None
        self.inactive_s = 0.0          # mid-run time spent deactivated
        self.deactivations = 0         # mid-run
        self.node.add_managed_entity(transitions_entity(self))

    # ------------------------------------------------------------ transitions
    def transition(self, name: str, fn: Any) -> bool:
        """Run one transition's work; record it; any exception is a failed transition."""
        t = time.monotonic()
        try:
            ok = fn()
        except Exception as exc:  # noqa: BLE001 - rclpy would turn it into an error anyway
            self.log.error(f"lifecycle {name} failed: {type(exc).__name__}: {exc}")
            self._to_safe()
            ok = False
        if ok:
            self.lifecycle_state = GOAL[name]
        self.transitions.append({"transition": name, "ok": ok, "state": self.lifecycle_state,
                                 "k": self.k if self.started else None, "t": t,
                                 "took_s": time.monotonic() - t})
        self.log.info(f"lifecycle {name}: {'now ' + self.lifecycle_state if ok else 'failed'}"
                      + (f" at sample {self.k}" if self.started else ""))
        self.publish_json(self.status_pub, {"node": self.NAME, "event": "lifecycle",
                                            "transition": name, "ok": ok,
                                            "state": self.lifecycle_state,
                                            "k": self.k if self.started else None})
        self._poll_ready()     # the ready report carries the state: re-sent now
        return ok

    def lifecycle_configure(self) -> bool:
        """Open the device; a failure leaves the node unconfigured, said in one line."""
        try:
            self.open_device()
        except Exception as exc:  # noqa: BLE001 - any driver error, reported in one line
            self.configure_error = str(exc)
            self.log.error(f"configure: {self.configure_error}")
            return False
        self.configure_error = None
        self.opened = True
        return True

    def lifecycle_activate(self) -> bool:
        """Take commands; start the run if it was asked for while inactive."""
        self.commanding = True
        self.last_command_t = time.monotonic()    # the watchdog counts from now
        if self._inactive_since is not None:
            self.inactive_s += time.monotonic() - self._inactive_since
            self._inactive_since = None
        if self._start_asked and not self.started:
            self._begin()
        return True

    def lifecycle_deactivate(self) -> bool:
        """The safe command now; commands ignored until activate."""
        self.commanding = False
        self._to_safe()
        if self.started and not self.done:
            self.deactivations += 1
            self._inactive_since = time.monotonic()
            self.log.warning(f"deactivated at sample {self.k}: safe_command written, "
                             "commands ignored until activate")
        return True

    def lifecycle_cleanup(self) -> bool:
        """End the run (if any) and close the device."""
        return self._end(safe=False)

    def lifecycle_shutdown(self) -> bool:
        """The safe command, the device closed; the node stops."""
        self._end(safe=True)
        self.request_stop()
        return True

    def lifecycle_error(self) -> bool:
        """A transition raised: the safe command, the device closed, unconfigured."""
        return self._end(safe=True, failure="plant_hw: a lifecycle transition failed; "
                                            "actuators safe")

    def _end(self, safe: bool, failure: str | None = None) -> bool:
        """End a run that goes on (``_finish`` writes the safe state), close the device."""
        if safe:
            self.commanding = False
            self._to_safe()
        if self.started and not self.done:
            self._finish(failure)
        self._close()
        return True

    def _to_safe(self) -> None:
        self.u_held = self.safe_command
        self.apply_safe()

    def _close(self) -> None:
        if self.opened:
            self.close_device()
        self.opened = False

    # ------------------------------------------------------------ the contract, gated
    def _begin(self) -> None:
        if not self.commanding:      # graph/start (or autostart) before activate
            if not self._start_asked:
                self.log.info("start asked for while not active: starting at activate")
            self._start_asked = True
            return
        super()._begin()  # type: ignore[misc]

    def on_message(self, name: str, k: int, payload: Any) -> None:
        """A command: applied only while active (and running)."""
        if not self.commanding and self.started and not self.done:
            self.drop(name, "inactive", f"command for sample {k} while {self.lifecycle_state}")
            return
        super().on_message(name, k, payload)  # type: ignore[misc]

    def ready_extra(self) -> dict[str, Any]:
        """The lifecycle state (and a failed configure's reason) in the ready report."""
        out: dict[str, Any] = {"lifecycle": self.lifecycle_state}
        if self.configure_error:
            out["error"] = self.configure_error
        return out

    def lifecycle_stats(self) -> dict[str, Any]:
        """State, transitions, mid-run deactivations and the time they lasted."""
        end = self.t_end if self.done else time.monotonic()   # deactivated until the end
        inactive = self.inactive_s + (max(0.0, end - self._inactive_since)
                                      if self._inactive_since is not None else 0.0)
        return {"state": self.lifecycle_state, "transitions": self.transitions,
                "deactivations": self.deactivations, "inactive_s": inactive,
                "configure_error": self.configure_error}
