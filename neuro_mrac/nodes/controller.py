"""controller: the NNC block; publishes u(k) from y(k), r(k), ym(k) and J(k-1).

Its ``updates_per_sample`` learning steps per plant sample run inside the core's
``Controller.step``; eq 15's margin goes out in ``controller/status``. The plant's
``u_applied`` goes in too: no step learns from a command the plant did not apply.

The Jacobian J(k-1) = dy_hat(k)/du(k-1) arrives from the sensitivity node, off
the critical path; ``pipelined`` uses J(k-2) so sample k never waits for it.

Realtime, after a gap (this process stalled, or its inputs were lost) it serves
the newest sample with its current weights and learns again from eps(k+1), the
error of the first command it computed after the gap
(``core.controller.Controller.resync``).
"""

from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.actuator import saturate
from neuro_mrac.core.controller import Controller
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.process import run_node

__all__ = ["ControllerNode", "main"]

Floats = list[float]


class ControllerNode(LoopNode):
    """Adapter over ``core.controller.Controller``."""

    NAME = "controller"
    def setup(self) -> None:
        """Build the controller block and its links."""
        p = self.params
        self.ctrl = Controller.from_params(p, p["seed"], self.n_outputs, self.n_inputs)
        self.add_input(topics.PLANT_OUTPUT, clock=True)
        self.add_input(topics.REFERENCE)
        self.add_input(topics.AUGMENTED_OUTPUT, lag=1)           # ym(k), sent at k-1
        self.jacobian_lag = 2 if p["pipelined"] else 1
        self.add_input(topics.SENSITIVITY, lag=self.jacobian_lag)
        self.add_output(topics.PLANT_COMMAND)
        self.add_output(topics.CONTROLLER_STATUS)
        self._reported_failure = False
        self._resynced = False

    def on_retune(self, changes: dict[str, Any]) -> None:
        """Rates, momentum and safe_command to the block, from this sample on."""
        super().on_retune(changes)
        block = {k: v for k, v in changes.items() if k in self.params}
        if block:
            self.ctrl.retune(block)

    def on_resync(self, k: int, gap: int) -> None:
        """The next sample continues after a gap: see the module docstring."""
        super().on_resync(k, gap)
        self._resynced = True

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Learn from eps(k), publish u(k) and the controller status."""
        y, u_applied = self.fields(topics.PLANT_OUTPUT, inputs[topics.PLANT_OUTPUT.name])
        if self._resynced:
            self._resynced = False
            self.ctrl.resync(k, u_applied, k + self.jacobian_lag)
        r, yd, _ = self.fields(topics.REFERENCE, inputs[topics.REFERENCE.name])
        aug = inputs[topics.AUGMENTED_OUTPUT.name]   # ym(k) and its terms A e(k-1), B e(k-2)
        ym, terms = None, None
        if aug is not None:
            ym, a_e, b_e = self.fields(topics.AUGMENTED_OUTPUT, aug)
            terms = (a_e, b_e)
        sens = inputs[topics.SENSITIVITY.name]
        jac = None if sens is None else self.fields(topics.SENSITIVITY, sens)[0]
        u = self.command(k, y, r, yd, ym, jac, terms, u_applied)
        self.log_choices(k, self.ctrl.choices)
        self.publish(topics.PLANT_COMMAND.name, k, (u,))
        self.publish(topics.CONTROLLER_STATUS.name, k, self.ctrl.status)
        if self.ctrl.failure and not self._reported_failure:
            self._reported_failure = True
            self.log.error(f"sample {k}: {self.ctrl.failure}; holding safe_command")

    def command(self, k: int, y: Floats, r: Floats, yd: Floats, ym: Floats | None,
                jac: Floats | None, terms: tuple[Floats, Floats] | None,
                u_applied: Floats) -> Floats:
        """u(k) from the block, input by input finite (else safe_command) and within limits."""
        c = self.ctrl
        u = c.step(k, y, r, yd, ym, jac, terms, u_applied)
        # the actuator only ever sees a finite, bounded command
        return [saturate(v if math.isfinite(v) else safe, lo, hi)
                for v, safe, lo, hi in zip(u, c.safe_command, c.u_min, c.u_max, strict=True)]

    def stats(self) -> dict:
        """Counters plus the controller's own failure, if any."""
        out = super().stats()
        out["controller_failure"] = self.ctrl.failure
        return out


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac controller``."""
    sys.exit(run_node(ControllerNode, ControllerNode.NAME, args))


if __name__ == "__main__":
    main()
