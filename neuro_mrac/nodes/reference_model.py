"""reference_model: r(k), yd(k), yd(k+1), a little ahead of the plant.

The reference does not depend on y, so it stays at least LOOKAHEAD samples
ahead of the plant: the controller has r(k) when y(k) reaches it, and the
reference is not a hop on the critical path.
"""

from __future__ import annotations

import sys

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.run_length import samples_in_run
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.process import run_node

__all__ = ["ReferenceModelNode", "main"]

LOOKAHEAD = 2
# Samples published back to back (each its own message): the subscribers then take
# them in one wake-up instead of one wake-up per sample, which is what CPU is spent on.
BURST = 32
# Lockstep: this node wakes at most this often and refills once fewer than
# LOOKAHEAD + BURST / 2 samples are ahead (~16 samples of margin at 1000 samples/s).
WAKE_PERIOD_S = 0.004
# Realtime: this far ahead (at most REALTIME_LEAD_MAX samples, half the readers' depth),
# still one message per sample once there; a reference process starved by other load
# for tens of ms then does not hold the controller up.
REALTIME_LEAD_S = 0.05
REALTIME_LEAD_MAX = 50


class ReferenceModelNode(LoopNode):
    """Adapter over ``core.reference.ReferenceModel``, paced by plant/output."""

    NAME = "reference_model"

    def setup(self) -> None:
        """Build the block and its links."""
        self.ref = ReferenceModel.from_params(self.params, self.n_outputs)
        self.n = samples_in_run(self.params)
        self.next_k = 0
        # realtime is paced by the clock, not by CPU: a steady one message per sample
        # keeps the bursts off the cores the next deadline needs
        self.burst = BURST if self.mode == "lockstep" else 0
        self.wake_period = WAKE_PERIOD_S if self.burst else 0.0
        self.lead = LOOKAHEAD if self.burst else max(LOOKAHEAD, min(
            REALTIME_LEAD_MAX, round(REALTIME_LEAD_S / self.wall_period())))
        self.add_input(topics.PLANT_OUTPUT, clock=True)
        self.add_output(topics.REFERENCE)
        # On the start signal, the first samples go out beside y(0): sample 0 is then
        # not one hop longer than the others.
        self.add_control(topics.GRAPH_START, lambda data: self._publish_to(self.lead))

    def _publish_to(self, last: int) -> None:
        last = min(last, self.n - 1)
        while self.next_k <= last:
            self.publish(topics.REFERENCE.name, self.next_k, self.ref.sample(self.next_k))
            self.next_k += 1

    def on_resync(self, k: int, gap: int) -> None:
        """Realtime gap: step the model through the skipped samples without publishing them."""
        super().on_resync(k, gap)
        while self.next_k < min(k, self.n):
            self.ref.sample(self.next_k)
            self.next_k += 1

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Keep at least ``lead`` samples published ahead of k (BURST more at a time)."""
        if self.next_k <= k + self.lead + self.burst // 2:
            self._publish_to(k + self.lead + self.burst)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac reference_model``."""
    sys.exit(run_node(ReferenceModelNode, ReferenceModelNode.NAME, args))


if __name__ == "__main__":
    main()
