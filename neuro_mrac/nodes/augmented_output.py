"""augmented_output: ym(k+1) = yd(k+1) - A e(k) - B e(k-1) (eq 4) from y(k) and the reference."""

from __future__ import annotations

import sys

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.augmented import AugmentedOutput
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.process import run_node

__all__ = ["AugmentedOutputNode", "main"]


class AugmentedOutputNode(LoopNode):
    """Adapter over ``core.augmented.AugmentedOutput``."""

    NAME = "augmented_output"

    def setup(self) -> None:
        """Build the block and its links."""
        self.aug = AugmentedOutput.from_params(self.params, self.n_outputs)
        self.add_input(topics.PLANT_OUTPUT, clock=True)
        self.add_input(topics.REFERENCE)
        self.add_output(topics.AUGMENTED_OUTPUT)

    def on_resync(self, k: int, gap: int) -> None:
        """Realtime gap: e(k-1) is not known; eq 4 restarts from e(k)."""
        super().on_resync(k, gap)
        self.aug.resync()

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Publish ym(k+1) and its terms A e(k), B e(k-1) as sample k."""
        r, yd, yd_next = self.fields(topics.REFERENCE, inputs[topics.REFERENCE.name])
        y, _ = self.fields(topics.PLANT_OUTPUT, inputs[topics.PLANT_OUTPUT.name])
        ym_next = self.aug.update(y, yd, yd_next, r)
        self.log_choices(k, self.aug.choices)
        self.publish(topics.AUGMENTED_OUTPUT.name, k, (ym_next, *self.aug.terms))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac augmented_output``."""
    sys.exit(run_node(AugmentedOutputNode, AugmentedOutputNode.NAME, args))


if __name__ == "__main__":
    main()
