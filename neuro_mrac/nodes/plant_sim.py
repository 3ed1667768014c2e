"""plant_sim: the simulated plant; in realtime mode it is also the loop's clock.

The contract (start, lockstep and realtime sampling, limits, invalid commands,
watchdog, status, safe stop) is :class:`neuro_mrac.nodes.plant.PlantNode`; this
node only steps a ``core.plants`` model once per sample.
"""

from __future__ import annotations

import sys

from neuro_mrac.core import seeds
from neuro_mrac.core.plants import make_plant
from neuro_mrac.nodes.plant import PlantNode
from neuro_mrac.nodes.process import run_node

__all__ = ["PlantSimNode", "main"]


class PlantSimNode(PlantNode):
    """The simulated plant: a core.plants model stepped once per sample."""

    NAME = "plant_sim"

    def open_plant(self) -> None:
        """The model named by ``model``, with the plant's own seeded generator."""
        p = self.params
        self.plant = make_plant(p, seeds.generator(p["seed"], seeds.DISTURBANCE))

    def plant_reset(self) -> float:
        """y(0) of the model."""
        return float(self.plant.reset())

    def plant_step(self, u: float) -> float:
        """One model step."""
        return float(self.plant.step(u))


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run neuro_mrac plant_sim``."""
    sys.exit(run_node(PlantSimNode, PlantSimNode.NAME, args))


if __name__ == "__main__":
    main()
