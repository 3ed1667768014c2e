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
recorded bag compares column by column: for a plant of n outputs and r inputs
each field at its size (``topics.columns``). n = r = 1 runs the SISO blocks
(``Identifier``, ``Controller``, float signals: the numbers the trajectory
hashes pin); otherwise the vector blocks (``VectorIdentifier``,
``VectorSensitivity``, ``VectorController``) in the same order.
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
from neuro_mrac.core.metrics import eq15_summary, summarize, summarize_vector
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.sensitivity import Sensitivity, VectorSensitivity
from neuro_mrac.core.sizes import entries
from neuro_mrac.core.vector_controller import VectorController
from neuro_mrac.core.vector_identifier import VectorIdentifier
from neuro_mrac.core.vector_plants import as_scalar, as_vector

__all__ = ["RUNAWAY_LIMIT", "LoopBlocks", "Trajectory", "run_loop", "run_vector_loop"]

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
            plant=as_scalar(make_plant(p("plant_sim"),
                                       seeds.generator(seed, seeds.DISTURBANCE))),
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
                                 self.u_range)
        else:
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


def run_loop(config: Config, *, record_weights: bool = True,
             vector: bool = False) -> Trajectory:
    """Run the closed loop for ``config.samples`` samples, deterministically.

    Parameters
    ----------
    config : Config
        A loaded config; seed and duration come from its shared section.
    record_weights : bool
        Also keep the identifier's weights message of every sample.
    vector : bool
        Run the vector blocks even for n = r = 1 (they run whenever n or r > 1).

    Returns
    -------
    Trajectory
    """
    if vector or config.n_outputs > 1 or config.n_inputs > 1:
        return run_vector_loop(config, record_weights=record_weights)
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


def run_vector_loop(config: Config, *, record_weights: bool = True) -> Trajectory:
    """``run_loop`` with the vector blocks: y, r, yd, ym of size n, u of size r, J n x r."""
    p, seed = config.params, config.experiment["seed"]
    n, r = config.n_outputs, config.n_inputs
    plant = as_vector(make_plant(p("plant_sim"), seeds.generator(seed, seeds.DISTURBANCE)))
    ref = ReferenceModel.from_params(p("reference_model"), n)
    aug = AugmentedOutput.from_params(p("augmented_output"))
    ident = VectorIdentifier.from_params(p("identifier"), seed, n, r)
    sens = VectorSensitivity.from_params(p("sensitivity"))
    ctrl = VectorController.from_params(p("controller"), seed, n, r)
    pipelined = ctrl.params.pipelined
    shapes = ident.weights_shapes
    samples = config.samples
    rows: dict[str, list] = {t.name: [] for t in topics.DATA_TOPICS}
    out_y, cmd, refs, augm, pred, weights, sens_s, status = (
        rows[t.name] for t in topics.DATA_TOPICS)
    failure = None
    y = np.asarray(plant.reset(), dtype=float).reshape(n)
    u_prev = np.zeros(r)
    ym_k = terms_k = j_prev = j_prev2 = None
    start = time.perf_counter()
    for k in range(samples):
        out_y.append(np.concatenate([y, u_prev]))
        r_k, yd, yd_next = (np.atleast_1d(v).astype(float) for v in ref.sample(k))
        refs.append(np.concatenate([r_k, yd, yd_next]))
        y_hat = ident.observe(y, u_prev)
        if y_hat is not None:
            pred.append(y_hat)
        w = ident.weights_payload()
        if record_weights:
            weights.append(w)
        ym_next = np.atleast_1d(aug.update(y, yd, yd_next))
        terms = tuple(np.atleast_1d(t) for t in aug.terms)
        augm.append(np.concatenate([ym_next, *terms]))
        u = ctrl.step(k, y, r_k, yd, ym_k, j_prev2 if pipelined else j_prev, terms_k)
        cmd.append(u)
        status.append(ctrl.status)
        j = sens.jacobian(w, u, shapes)
        sens_s.append(j.ravel())
        if failure is None and (ctrl.failure or ident.failure):
            failure = (f"controller: {ctrl.failure}" if ctrl.failure
                       else f"identifier: {ident.failure}")
        if k == samples - 1:
            break
        y = np.asarray(plant.step(u), dtype=float).reshape(n)
        if not np.all(np.isfinite(y)) or np.max(np.abs(y)) > RUNAWAY_LIMIT:
            failure = failure or f"plant output ran away at sample {k + 1} (y = {y.tolist()})"
            out_y.append(np.concatenate([y, u]))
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
            a[:len(rows[t.name])] = np.asarray(rows[t.name])
        sig[t.name] = a
    choices = {f"identifier.{k}": v for k, v in ident.choices.items()}
    choices.update({f"controller.{k}": v for k, v in ctrl.choices.items()})
    c = p("controller")
    u_range = (entries(c["u_min"], r), entries(c["u_max"], r))
    return Trajectory(float(config.experiment["sample_time"]), sig, samples, wall, failure,
                      shapes, choices, n, r, u_range)
