"""sensitivity: J(k) = dy_hat(k+1)/du(k) from the identifier's W(k), x(k) and u(k).

Both inputs exist before y(k+1) does, so this runs beside the plant step
instead of after it. J is n x r (row-major on the wire); the weights message's
u_slot block is (r u slots, r u offsets, r u scales, n y scales).
"""

from __future__ import annotations

import sys
from functools import partial

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.sensitivity import Sensitivity, u_slot_error, weights_shapes_error
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.codec import LayoutCodec
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.process import run_node
from neuro_mrac.wire import Codec

__all__ = ["SensitivityNode", "check_u_slot", "main"]


class SensitivityNode(LoopNode):
    """Adapter over ``core.sensitivity.Sensitivity``."""

    NAME = "sensitivity"

    def setup(self) -> None:
        """Build the block; the weight shapes are taken from the first weights message."""
        n, r = self.n_outputs, self.n_inputs
        if self.params["horizon"] > 1:
            # The sensitivity topic's layout carries J(k) alone (n x r).
            raise UsageError(f"horizon {self.params['horizon']}: a horizon > 1 runs in "
                             "process only (neuro-mrac sim, sweep); the sensitivity topic "
                             "carries J(k) alone")
        self.sens = Sensitivity.from_params(self.params, n, r)
        self.weights_codec = LayoutCodec(topics.IDENTIFIER_WEIGHTS.fields, matrices=("W1", "W2"),
                                         check_shapes=partial(weights_shapes_error, n=n, r=r),
                                         check_payload=partial(check_u_slot, n=n, r=r))
        self.add_input(topics.IDENTIFIER_WEIGHTS, self.weights_codec, clock=True)
        self.add_input(topics.PLANT_COMMAND)
        self.add_output(topics.SENSITIVITY)

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Publish J(k)."""
        shapes = self.weights_codec.codec.shapes
        # A view into the received bytes may be misaligned, and numpy then sums the dot
        # products in another order (last-bit differences from the in-process loop).
        weights = np.array(inputs[topics.IDENTIFIER_WEIGHTS.name], dtype=float)
        (u,) = self.fields(topics.PLANT_COMMAND, inputs[topics.PLANT_COMMAND.name])
        jac = self.sens.jacobian(weights, u, shapes)
        self.publish(topics.SENSITIVITY.name, k, (jac,))


def check_u_slot(codec: Codec, payload: np.ndarray, n: int = 1, r: int = 1) -> str | None:
    """The weights message's u_slot checked against its own regressor's length."""
    return u_slot_error(codec.split(payload)["u_slot"], codec.shapes[4][0], n, r)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac sensitivity``."""
    sys.exit(run_node(SensitivityNode, SensitivityNode.NAME, args))


if __name__ == "__main__":
    main()
