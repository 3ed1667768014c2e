"""Driving a managed node from another process: lifecycle_msgs' ChangeState and GetState.

What ``ros2 lifecycle set`` and ``ros2 lifecycle get`` call, for the orchestrator (it
configures and activates ``plant_hw`` before ``graph/start`` and deactivates it at the
end) and for ``check-plant`` (a plant under test that is a lifecycle node). The client
lives on the caller's node and waits on the caller's executor; rclpy is imported here
only when a client is made.
"""

from __future__ import annotations

from typing import Any

__all__ = ["LifecycleClient"]


class LifecycleClient:
    """ChangeState / GetState of ``target`` (a node's name, ``/plant_hw``), from ``node``."""

    def __init__(self, node: Any, executor: Any, target: str) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState

        self._change_type, self._get_type = ChangeState, GetState
        target = "/" + target.strip("/")
        self.target, self.executor = target, executor
        self.change_client = node.create_client(ChangeState, f"{target}/change_state")
        self.get_client = node.create_client(GetState, f"{target}/get_state")

    def available(self, timeout_s: float) -> bool:
        """Whether the node's lifecycle services answer within ``timeout_s``."""
        return self.change_client.wait_for_service(timeout_sec=timeout_s)

    def _call(self, client: Any, request: Any, timeout_s: float) -> Any:
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        if not future.done():
            client.remove_pending_request(future)
            return None
        return future.result()

    def change(self, transition: str, timeout_s: float) -> bool | None:
        """Ask for ``transition`` (configure, activate, ...).

        True: done; False: refused (or it failed); None: no answer within ``timeout_s``.
        """
        from lifecycle_msgs.msg import Transition

        res = self._call(self.change_client, self._change_type.Request(
            transition=Transition(label=transition)), timeout_s)
        return None if res is None else bool(res.success)

    def state(self, timeout_s: float) -> str | None:
        """The node's state label (unconfigured, inactive, active, ...), or None."""
        res = self._call(self.get_client, self._get_type.Request(), timeout_s)
        return None if res is None else str(res.current_state.label)
