"""plant_sim: the simulated plant; in realtime mode it is also the loop's clock.

The contract (start, lockstep and realtime sampling, limits, invalid commands,
watchdog, status, safe stop) is :class:`neuro_mrac.nodes.plant.PlantNode`; this
node only steps a ``core.plants`` model once per sample, as ``core.loop.run_loop``
does (``core.vector_plants.EntryPlant``: a plant of the float form with floats, one
of the vector form with arrays of its n outputs and r inputs, which must be the
sizes the node was started with).
"""

from __future__ import annotations

import sys

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.schema import ConfigError
from neuro_mrac.core.sizes import plant_sizes
from neuro_mrac.core.vector_plants import as_entries
from neuro_mrac.errors import UsageError
from neuro_mrac.nodes.plant import PlantNode, Signal
from neuro_mrac.nodes.process import run_node

__all__ = ["PlantSimNode", "main"]


class PlantSimNode(PlantNode):
    """The simulated plant: a core.plants model stepped once per sample."""

    NAME = "plant_sim"

    def open_plant(self) -> None:
        """The model named by ``model``, with the plant's own seeded generator."""
        p = self.params
        try:
            declared = plant_sizes(p)
        except ConfigError as exc:
            raise UsageError(f"plant_sim: {exc}") from None
        if declared != (self.n_outputs, self.n_inputs):
            raise UsageError(f"plant_sim: model {p['model']!r} has n = {declared[0]} outputs "
                             f"and r = {declared[1]} inputs; the node was started with "
                             f"n_outputs = {self.n_outputs}, n_inputs = {self.n_inputs}")
        self.plant = as_entries(make_plant(p, seeds.generator(p["seed"], seeds.DISTURBANCE)),
                                self.n_outputs)

    def _signal(self, y: list[float]) -> Signal:
        """Y as the plant contract carries it: a float for one output, else an array."""
        return y[0] if self.siso else np.asarray(y)

    def plant_reset(self) -> Signal:
        """y(0) of the model."""
        return self._signal(self.plant.reset())

    def plant_step(self, u: Signal) -> Signal:
        """One model step."""
        return self._signal(self.plant.step([u] if isinstance(u, float) else u))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac plant_sim``."""
    sys.exit(run_node(PlantSimNode, PlantSimNode.NAME, args))


if __name__ == "__main__":
    main()
