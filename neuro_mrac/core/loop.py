"""The whole closed loop in one process: the reference every distributed run must match.

One sample k, in the order the node graph reproduces (every block keeps its own
state, so the order only has to respect data dependencies):

1. ``r(k), yd(k), yd(k+1) = reference.sample(k)``
2. ``identifier.observe(y(k), u(k-1))`` learns from y(k); weights W(k) and x(k)
3. ``ym(k+1) = augmented.update(y(k), yd(k), yd(k+1))`` (eq 4), and its terms
   A e(k), B e(k-1)
4. ``u(k) = controller.step(k, y(k), r(k), yd(k), ym(k), J(k-1))`` (J(k-2) pipelined),
   eq 15 from ym(k)'s terms
5. ``J(k) = sensitivity.jacobian(W(k), x(k), u(k))`` = dy_hat(k+1)/du(k)
6. ``y(k+1) = plant.step(u(k))``

Signals are stored per topic, laid out exactly as the topic's payload, so a
recorded bag compares column by column.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from neuro_mrac import topics
from neuro_mrac.core import seeds
from neuro_mrac.core.augmented import AugmentedOutput
from neuro_mrac.core.config import Config
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.core.metrics import eq15_summary, summarize
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.sensitivity import Sensitivity

__all__ = ["RUNAWAY_LIMIT", "LoopBlocks", "Trajectory", "run_loop"]

# Past this magnitude the plant output is a runaway: stop instead of overflowing.
RUNAWAY_LIMIT = 1e8


@dataclass
class LoopBlocks:
    """Every block of the loop, built from a config exactly as the nodes build theirs."""

    plant: Any
    reference: ReferenceModel
    augmented: AugmentedOutput
    identifier: Identifier
    sensitivity: Sensitivity
    controller: Controller

    @classmethod
    def from_config(cls, config: Config) -> LoopBlocks:
        """Build the blocks, each from its own node section and the shared seed."""
        p = config.params
        seed = config.experiment["seed"]
        return cls(
            plant=make_plant(p("plant_sim"), seeds.generator(seed, seeds.DISTURBANCE)),
            reference=ReferenceModel.from_params(p("reference_model")),
            augmented=AugmentedOutput.from_params(p("augmented_output")),
            identifier=Identifier.from_params(p("identifier"), seed),
            sensitivity=Sensitivity.from_params(p("sensitivity")),
            controller=Controller.from_params(p("controller"), seed),
        )


@dataclass
class Trajectory:
    """A run's signals: ``signals[topic]`` is an (N, payload) array; row k = sample k.

    Rows that were never produced (a prediction of the last sample, a run that
    stopped early) hold NaN.
    """

    sample_time: float
    signals: dict[str, np.ndarray]
    samples: int
    wall_s: float
    failure: str | None = None
    weights_shapes: tuple = field(default_factory=tuple)
    # What the blocks chose from their measurements, and why (block.option -> reason).
    choices: dict[str, str] = field(default_factory=dict)

    def field(self, topic: str, name: str) -> np.ndarray:
        """One payload field of one topic over time."""
        t = topics.TOPICS_BY_NAME[topic]
        return self.signals[topic][:, t.fields.index(name)]

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.samples) * self.sample_time

    @property
    def y(self) -> np.ndarray:
        return self.field("plant/output", "y")

    @property
    def yd(self) -> np.ndarray:
        return self.field("reference", "yd")

    @property
    def u(self) -> np.ndarray:
        return self.field("plant/command", "u")

    @property
    def y_hat(self) -> np.ndarray:
        """The identifier's prediction of y(k) (made at k-1), aligned with y."""
        out = np.full(self.samples, np.nan)
        out[1:] = self.field("identifier/prediction", "y_hat_next")[:-1]
        return out

    def summary(self, missing: str = "nan") -> dict[str, Any]:
        """The metrics of ``core.metrics.summarize`` plus run facts (``missing``: see there)."""
        s = summarize(self.y, self.yd, self.u, self.y_hat, self.sample_time, missing)
        s["diverged"] = bool(s["diverged"] or self.failure is not None)
        if "controller/status" in self.signals:
            s.update(eq15_summary(self.field("controller/status", "eq15_margin"),
                                  self.field("controller/status", "switched_in")))
        s.update(wall_s=self.wall_s,
                 samples_per_s=self.samples / self.wall_s if self.wall_s > 0 else float("inf"),
                 failure=self.failure)
        if self.choices:
            s["choices"] = "; ".join(f"{k} {v}" for k, v in self.choices.items())
        return s


def run_loop(config: Config, *, record_weights: bool = True) -> Trajectory:
    """Run the closed loop for ``config.samples`` samples, deterministically.

    Parameters
    ----------
    config : Config
        A loaded config; seed and duration come from its shared section.
    record_weights : bool
        Also keep the identifier's weights message of every sample.

    Returns
    -------
    Trajectory
    """
    b = LoopBlocks.from_config(config)
    exp = config.experiment
    n = config.samples
    pipelined = b.controller.params.pipelined   # the block that uses it
    ident, ctrl, sens, aug, ref, plant = (b.identifier, b.controller, b.sensitivity,
                                          b.augmented, b.reference, b.plant)
    shapes = ident.weights_shapes
    # Rows are appended as tuples and stacked once at the end: cheaper per
    # sample than writing into numpy rows.
    rows: dict[str, list] = {t.name: [] for t in topics.DATA_TOPICS}
    out_y, cmd, refs, augm, pred, weights, sens_s, status = (
        rows[t.name] for t in topics.DATA_TOPICS)
    failure = None
    y = float(plant.reset())
    u_prev = 0.0
    ym_k = terms_k = None
    j_prev = j_prev2 = None
    start = time.perf_counter()
    for k in range(n):
        out_y.append((y, u_prev))
        r, yd, yd_next = ref.sample(k)
        refs.append((r, yd, yd_next))
        y_hat = ident.observe(y, u_prev)
        if y_hat is not None:
            pred.append((y_hat,))
        w = ident.weights_payload()
        if record_weights:
            weights.append(w.copy())
        ym_next = aug.update(y, yd, yd_next)
        terms = aug.terms
        augm.append((ym_next, *terms))
        u = ctrl.step(k, y, r, yd, ym_k, j_prev2 if pipelined else j_prev, terms_k)
        cmd.append((u,))
        status.append(ctrl.status)
        j = sens.jacobian(w, u, shapes)
        sens_s.append((j,))
        if failure is None and (ctrl.failure or ident.failure):
            failure = (f"controller: {ctrl.failure}" if ctrl.failure
                       else f"identifier: {ident.failure}")
        if k == n - 1:
            break
        y = float(plant.step(u))
        if not math.isfinite(y) or abs(y) > RUNAWAY_LIMIT:
            failure = failure or f"plant output ran away at sample {k + 1} (y = {y!r})"
            out_y.append((y, u))
            break
        u_prev, ym_k, terms_k, j_prev2, j_prev = u, ym_next, terms, j_prev, j
    wall = time.perf_counter() - start
    width = {t.name: len(t.fields) for t in topics.DATA_TOPICS}
    width["identifier/weights"] = sum(int(np.prod(s)) for s in shapes)
    sig = {}
    for name, rs in rows.items():
        if name == "identifier/weights" and not record_weights:
            continue
        a = np.full((n, width[name]), np.nan)
        if rs:
            a[:len(rs)] = rs
        sig[name] = a
    choices = {f"identifier.{k}": v for k, v in ident.choices.items()}
    choices.update({f"controller.{k}": v for k, v in ctrl.choices.items()})
    return Trajectory(float(exp["sample_time"]), sig, n, wall, failure, shapes, choices)
