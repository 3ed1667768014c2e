"""sensitivity: J(k) = dy_hat(k+1)/du(k) from the identifier's W(k), x(k) and u(k).

Both inputs exist before y(k+1) does, so this runs beside the plant step
instead of after it. n = r = 1: ``core.sensitivity.Sensitivity`` (J a float);
otherwise ``VectorSensitivity`` (J n x r) over the vector identifier's weights,
whose meta block is (r u slots, r u offsets, r u scales, n y scales).
"""

from __future__ import annotations

import sys

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core.sensitivity import (
    Sensitivity,
    Shapes,
    VectorSensitivity,
    u_slot_error,
    weights_shapes_error,
)
from neuro_mrac.nodes.codec import LayoutCodec
from neuro_mrac.nodes.loop_node import LoopNode
from neuro_mrac.nodes.process import run_node
from neuro_mrac.wire import Codec

__all__ = ["SensitivityNode", "check_u_slot", "main", "vector_meta_error"]


class SensitivityNode(LoopNode):
    """Adapter over ``core.sensitivity.Sensitivity``."""

    NAME = "sensitivity"

    def setup(self) -> None:
        """Build the block; the weight shapes are taken from the first weights message."""
        n, r = self.n_outputs, self.n_inputs
        if self.siso:
            self.sens = Sensitivity.from_params(self.params)
            shapes_error, payload_error = weights_shapes_error, check_u_slot
        else:
            self.sens = VectorSensitivity.from_params(self.params)

            def shapes_error(shapes: Shapes) -> str | None:
                return weights_shapes_error(shapes, n, r)

            def payload_error(codec: Codec, payload: np.ndarray) -> str | None:
                return vector_meta_error(codec.split(payload)["u_slot"],
                                         codec.shapes[4][0], n, r)
        self.weights_codec = LayoutCodec(topics.IDENTIFIER_WEIGHTS.fields, matrices=("W1", "W2"),
                                         check_shapes=shapes_error,
                                         check_payload=payload_error)
        self.add_input(topics.IDENTIFIER_WEIGHTS, self.weights_codec, clock=True)
        self.add_input(topics.PLANT_COMMAND)
        self.add_output(topics.SENSITIVITY)

    def on_sample(self, k: int, inputs: dict[str, np.ndarray | None]) -> None:
        """Publish J(k)."""
        shapes = self.weights_codec.codec.shapes
        # A view into the received bytes may be misaligned, and numpy then sums the dot
        # products in another order (last-bit differences from the in-process loop).
        weights = np.array(inputs[topics.IDENTIFIER_WEIGHTS.name], dtype=float)
        (u,) = self.values(topics.PLANT_COMMAND, inputs[topics.PLANT_COMMAND.name])
        jac = self.sens.jacobian(weights, u, shapes)
        self.publish(topics.SENSITIVITY.name, k, (jac,))


def check_u_slot(codec: Codec, payload: np.ndarray) -> str | None:
    """The weights message's u_slot checked against its own regressor's length."""
    return u_slot_error(codec.split(payload)["u_slot"], codec.shapes[4][0])


def vector_meta_error(meta: np.ndarray, nx: int, n: int, r: int) -> str | None:
    """The vector meta block checked: r integer slots of the nx-entry regressor, scales > 0."""
    if not np.isfinite(meta).all():
        return f"u_slot {meta.tolist()} is not finite"
    slots, u_scale, y_scale = meta[:r], meta[2 * r:3 * r], meta[3 * r:]
    if not (np.all(slots == np.round(slots)) and np.all((slots >= 0) & (slots < nx))):
        return f"u_slot indices {slots.tolist()} are not indices into the {nx}-entry regressor"
    if not (np.all(u_scale > 0.0) and np.all(y_scale > 0.0)):
        return f"u_slot scales (u {u_scale.tolist()}, y {y_scale.tolist()}) must be positive"
    return None


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac sensitivity``."""
    sys.exit(run_node(SensitivityNode, SensitivityNode.NAME, args))


if __name__ == "__main__":
    main()
