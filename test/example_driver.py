"""The driver example of doc/hardware.md: a plant model in the driver's own process.

Named in a config as ``driver: "example_driver:ModelDriver"`` (with this directory on
PYTHONPATH); ``driver_args: ["model=two_tank_rig"]`` picks the model.
"""

from __future__ import annotations

import numpy as np

from neuro_mrac.core.plants import make_plant
from neuro_mrac.hardware.driver import DeviceError, parse_fields


class ModelDriver:
    """Each read steps the model once with the command written last."""

    def open(self, params: dict) -> None:
        args = parse_fields(" ".join(params["driver_args"]), "plant_hw: driver_args")
        model = dict(params, model=args.get("model", "two_tank_rig"), y0=2.0)
        self.plant = make_plant(model, np.random.default_rng(params["seed"]))
        self.y = self.plant.reset()
        self.safe = float(params["safe_command"])
        self.u = self.safe

    def read(self) -> np.ndarray:
        self.y = self.plant.step(self.u)
        if not np.isfinite(self.y):
            raise DeviceError(f"model output {self.y!r}")
        return np.array([self.y])

    def write(self, u: np.ndarray) -> None:
        self.u = float(u[0])

    def write_safe(self) -> None:
        self.u = self.safe

    def close(self) -> None:
        self.plant = None
