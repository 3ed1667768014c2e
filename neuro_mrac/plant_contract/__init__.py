"""``neuro-mrac check-plant``: the plant contract (doc/plant_contract.md) as a test.

Starts the given plant command (its own session, its own ROS domain, discovery
limited to this host), stands in for the rest of the graph (subscribes to
``plant/output`` as the loop nodes do, sends ``graph/start`` and the commands),
and checks each clause of the contract, printing PASS/FAIL per clause. Exit 0
only if every clause passes.

The check drives the actuator: short commands between ``safe_command`` and 10%
of the way to ``u_max``, one sample outside each limit (lockstep; ~20 ms in
realtime), then silence long enough for the watchdog. On real hardware run it
with the process in a state where that is harmless (e.g. a half-full tank).

Modules: ``spec`` (what the contract expects, a clause's result), ``probe`` (the
rest of the graph as one rclpy node), ``plant`` (the command under test),
``clauses`` (the checks), ``check`` (``ContractCheck`` runs them), ``cli``. The
probe and its bad commands are re-exported here: tests watch graphs with it.
"""

from neuro_mrac.plant_contract.probe import Probe, nan_command

__all__ = ["Probe", "nan_command"]
