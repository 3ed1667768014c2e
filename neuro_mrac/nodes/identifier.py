"""identifier: the NNI block; learns from each y(k) and publishes W(k) with x(k)."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.process import run_node
from neuro_mrac.wire import Codec

__all__ = ["IdentifierNode", "main"]


class IdentifierNode(LoopNode):
    """Adapter over ``core.identifier.Identifier``."""

    NAME = "identifier"
    def setup(self) -> None:
        """Build the identifier block and its links."""
        p = self.params
        self.ident = Identifier.from_params(p, p["seed"], self.n_outputs, self.n_inputs)
        self.add_input(topics.PLANT_OUTPUT, clock=True)
        self.add_output(topics.IDENTIFIER_WEIGHTS,
                        Codec.of(topics.IDENTIFIER_WEIGHTS.fields, self.ident.weights_shapes))
        self.add_output(topics.IDENTIFIER_PREDICTION)
        self._reported_failure = False

    def on_retune(self, changes: dict[str, Any]) -> None:
        """The learning rate and momentum to the block, from this sample on."""
        super().on_retune(changes)
        block = {k: v for k, v in changes.items() if k in self.params}
        if block:
            self.ident.retune(block)

    def on_resync(self, k: int, gap: int) -> None:
        """Realtime gap: the next sample neither scores nor learns (``Identifier.resync``)."""
        super().on_resync(k, gap)
        self.ident.resync()

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Score and learn from y(k); publish W(k) (first: the sensitivity waits) and y_hat(k)."""
        y, u_applied = self.fields(topics.PLANT_OUTPUT, inputs[topics.PLANT_OUTPUT.name])
        y_hat = self.ident.observe(y, u_applied)
        self.log_choices(k, self.ident.choices)
        if self.ident.failure and not self._reported_failure:
            self._reported_failure = True
            self.log.error(f"sample {k}: {self.ident.failure}; learning stopped at the last "
                           "healthy weights")
        self.publish(topics.IDENTIFIER_WEIGHTS.name, k, self.ident.weights_payload())
        if y_hat is not None:  # the prediction of y(k), made at k-1, travels as sample k-1
            self.publish(topics.IDENTIFIER_PREDICTION.name, k - 1, (y_hat,))

    def stats(self) -> dict:
        """Counters plus the identifier's divergence-guard failure, if any."""
        out = super().stats()
        out["identifier_failure"] = self.ident.failure
        return out


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac identifier``."""
    sys.exit(run_node(IdentifierNode, IdentifierNode.NAME, args))


if __name__ == "__main__":
    main()
