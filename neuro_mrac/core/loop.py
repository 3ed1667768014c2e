"""The whole closed loop in one process: the reference every distributed run must match.

One sample k, in the order the node graph reproduces (every block keeps its own
state, so the order only has to respect data dependencies):

1. ``r(k), yd(k), yd(k+1) = reference.sample(k)``
2. ``identifier.observe(y(k), u(k-1))`` learns from y(k); weights W(k) and x(k)
3. ``ym(k+1) = augmented.update(y(k), yd(k), yd(k+1), r(k))`` (eq 4), and its terms
   A e(k), B e(k-1)
4. ``u(k) = controller.step(k, y(k), r(k), yd(k), ym(k), J(k-1))`` (J(k-2) pipelined),
   eq 15 from ym(k)'s terms
5. ``J(k) = sensitivity.jacobian(W(k), x(k), u(k))`` = dy_hat(k+1)/du(k)
6. ``y(k+1) = plant.step(u(k))``

Every block is written for n outputs and r inputs, and the loop hands them lists of
floats (a SISO plant is n = r = 1; a plant of the float form is stepped with floats).
Signals are stored per topic, laid out exactly as the topic's payload, so a recorded
bag compares column by column: each field at its size (``topics.columns``).
"""

from __future__ import annotations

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
from neuro_mrac.core.metrics import error_shrink_summary, summarize, summarize_vector
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.sensitivity import Sensitivity
from neuro_mrac.core.sizes import entries
from neuro_mrac.core.vector_plants import EntryPlant, as_entries

__all__ = ["RUNAWAY_LIMIT", "LoopBlocks", "Trajectory", "run_loop"]

# Past this magnitude the plant output is a runaway: stop instead of overflowing.
RUNAWAY_LIMIT = 1e8


@dataclass
class LoopBlocks:
    """Every block of the loop, built from a config exactly as the nodes build theirs."""

    plant: EntryPlant
    reference: ReferenceModel
    augmented: AugmentedOutput
    identifier: Identifier
    sensitivity: Sensitivity
    controller: Controller

    @classmethod
    def from_config(cls, config: Config) -> LoopBlocks:
        """Build the blocks, each from its own node section, the shared seed and (n, r)."""
        p = config.params
        seed = config.experiment["seed"]
        n, r = config.n_outputs, config.n_inputs
        return cls(
            plant=as_entries(make_plant(p("plant_sim"),
                                        seeds.generator(seed, seeds.DISTURBANCE)), n),
            reference=ReferenceModel.from_params(p("reference_model"), n),
            augmented=AugmentedOutput.from_params(p("augmented_output"), n),
            identifier=Identifier.from_params(p("identifier"), seed, n, r),
            sensitivity=Sensitivity.from_params(p("sensitivity"), n, r),
            controller=Controller.from_params(p("controller"), seed, n, r),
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
    n_outputs: int = 1
    n_inputs: int = 1
    u_range: tuple[np.ndarray, np.ndarray] | None = None    # (u_min, u_max) per input

    def field(self, topic: str, name: str) -> np.ndarray:
        """One payload field of one topic over time: (N,) if of one column, else (N, m)."""
        cols = topics.TOPICS_BY_NAME[topic].columns(self.n_outputs, self.n_inputs)
        if name in cols:
            return self.signals[topic][:, cols.index(name)]
        idx = [i for i, c in enumerate(cols) if c.startswith(name + ".")]
        if not idx:
            raise KeyError(f"{topic} has no field {name!r}")
        return self.signals[topic][:, idx]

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
        pred = self.field("identifier/prediction", "y_hat_next")
        out = np.full(pred.shape, np.nan)
        out[1:] = pred[:-1]
        return out

    def summary(self, missing: str = "nan") -> dict[str, Any]:
        """The metrics of ``core.metrics.summarize`` plus run facts (``missing``: see there).

        For n outputs or r inputs > 1: ``summarize_vector``'s (per output and overall).
        """
        if self.n_outputs > 1 or self.n_inputs > 1:
            s = summarize_vector(self.y.reshape(self.samples, -1),
                                 self.yd.reshape(self.samples, -1),
                                 self.u.reshape(self.samples, -1),
                                 self.y_hat.reshape(self.samples, -1), self.sample_time,
                                 self.u_range, missing)
        else:
            s = summarize(self.y, self.yd, self.u, self.y_hat, self.sample_time, missing)
        s["diverged"] = bool(s["diverged"] or self.failure is not None)
        if "controller/status" in self.signals:
            s.update(error_shrink_summary(self.field("controller/status", "lyapunov_dv"),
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
        A loaded config; seed and duration come from its shared section, n and r from
        its plant.
    record_weights : bool
        Also keep the identifier's weights message of every sample.

    Returns
    -------
    Trajectory
    """
    b = LoopBlocks.from_config(config)
    n, r = config.n_outputs, config.n_inputs
    nr = n * r      # J(k) recorded; a horizon block (h > 1) follows it to the controller
    samples = config.samples
    pipelined = b.controller.params.pipelined   # the block that uses it
    ident, ctrl, sens, aug, ref, plant = (b.identifier, b.controller, b.sensitivity,
                                          b.augmented, b.reference, b.plant)
    shapes = ident.weights_shapes
    # Rows are appended as tuples of floats and stacked once at the end: cheaper per
    # sample than writing into numpy rows (and, unlike lists, tuples of floats leave the
    # garbage collector's sight, which would otherwise walk every row kept).
    rows: dict[str, list] = {t.name: [] for t in topics.DATA_TOPICS}
    out_y, cmd, refs, augm, pred, weights, sens_s, status = (
        rows[t.name] for t in topics.DATA_TOPICS)
    failure = None
    y = plant.reset()
    u_prev = [0.0] * r
    ym_k = terms_k = None
    j_prev = j_prev2 = None
    start = time.perf_counter()
    for k in range(samples):
        out_y.append((*y, *u_prev))
        r_k, yd, yd_next = ref.sample(k)
        refs.append((*r_k, *yd, *yd_next))
        y_hat = ident.observe(y, u_prev)
        if y_hat is not None:
            pred.append((*y_hat,))
        w = ident.weights_payload()
        if record_weights:
            weights.append(w.copy())
        ym_next = aug.update(y, yd, yd_next, r_k)
        terms = aug.terms
        augm.append((*ym_next, *terms[0], *terms[1]))
        u = ctrl.step(k, y, r_k, yd, ym_k, j_prev2 if pipelined else j_prev, terms_k)
        cmd.append((*u,))
        status.append(ctrl.status)
        j = sens.jacobian(w, u, shapes)
        sens_s.append((*j,) if len(j) == nr else tuple(j[:nr]))
        if failure is None and (ctrl.failure or ident.failure):
            failure = (f"controller: {ctrl.failure}" if ctrl.failure
                       else f"identifier: {ident.failure}")
        if k == samples - 1:
            break
        y = plant.step(u)
        ran_away = False
        for v in y:
            ran_away = ran_away or not abs(v) <= RUNAWAY_LIMIT    # NaN included
        if ran_away:
            shown = y[0] if n == 1 else y
            failure = failure or f"plant output ran away at sample {k + 1} (y = {shown!r})"
            out_y.append((*y, *u))
            break
        u_prev, ym_k, terms_k, j_prev2, j_prev = u, ym_next, terms, j_prev, j
    wall = time.perf_counter() - start
    sig = {}
    for t in topics.DATA_TOPICS:
        if t.name == "identifier/weights":
            if not record_weights:
                continue
            width = sum(int(np.prod(s)) for s in shapes)
        else:
            width = len(t.columns(n, r))
        a = np.full((samples, width), np.nan)
        if rows[t.name]:
            a[:len(rows[t.name])] = rows[t.name]
        sig[t.name] = a
    choices = {f"augmented_output.{k}": v for k, v in aug.choices.items()}
    choices.update({f"identifier.{k}": v for k, v in ident.choices.items()})
    choices.update({f"controller.{k}": v for k, v in ctrl.choices.items()})
    c = config.params("controller")
    u_range = (entries(c["u_min"], r), entries(c["u_max"], r))
    return Trajectory(float(config.experiment["sample_time"]), sig, samples, wall, failure,
                      shapes, choices, n, r, u_range)
