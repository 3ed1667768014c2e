"""What a tracking command needs: u's total variation per second, over the last third, of
the command that makes a plant affine in u(k) follow yd exactly.

    .venv/bin/python test/tv_need.py config/example3.yaml [--seeds 0-9]

For such a plant (Example 3, eq 25-26: u(k) enters f linearly) the exact command is one
secant step: y(k+1) is evaluated for u = 0 and u = 1 on the plant, its state and its
disturbance generator's restored after each trial (so a trial draws what the plant will
draw), and u(k) = (yd(k+1) - y0) / (y1 - y0), clipped to the actuator range. Example 3's
disturbance D is redrawn from the seed's own generator every 3 s, so what the command
needs to reject differs per seed: doc/results.md's bound for Example 3 is five times
each seed's need.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.config import load_config
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.sweep import parse_seeds

NEED_FACTOR = 5.0   # the bound: five times what the reference's motion (and D) needs


def trial(plant, u: float) -> float:
    """y(k+1) under ``u``, the plant (and its generator) left as it was."""
    saved = {k: copy.copy(v) for k, v in vars(plant).items()}
    rng = getattr(plant, "rng", None)
    state = rng.bit_generator.state if rng is not None else None
    y = float(plant.step(u))
    vars(plant).update(saved)
    if rng is not None:
        rng.bit_generator.state = state
    return y


def exact_command(path: str | Path, seed: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(u, y(k+1), yd(k+1), Ts): the command along yd and what it gives, seed ``seed``."""
    cfg = load_config(path, {"seed": seed})
    plant = make_plant(cfg.params("plant_sim"), seeds.generator(seed, seeds.DISTURBANCE))
    ref = ReferenceModel.from_params(cfg.params("reference_model"))
    ctl = cfg.params("controller")
    lo, hi, ts = float(ctl["u_min"]), float(ctl["u_max"]), float(ctl["sample_time"])
    plant.reset()
    u, y, yd = [], [], []
    for k in range(cfg.samples):
        yd_next = ref.sample(k)[2][0]    # the one output's yd(k+1)
        y0, y1 = trial(plant, 0.0), trial(plant, 1.0)
        uk = min(max((yd_next - y0) / (y1 - y0), lo), hi)
        u.append(uk)
        y.append(float(plant.step(uk)))
        yd.append(yd_next)
    return np.asarray(u), np.asarray(y), np.asarray(yd), ts


def need(path: str | Path, seed: int) -> float:
    """u's total variation per second over the last third of the exact command."""
    u, _, _, ts = exact_command(path, seed)
    u3 = u[len(u) - len(u) // 3:]
    return float(np.sum(np.abs(np.diff(u3))) / (len(u3) * ts))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("--seeds", default="0-9")
    args = parser.parse_args()
    print(f"{'seed':>4} {'need (1/s)':>11} {'bound (1/s)':>12}")
    for s in parse_seeds(args.seeds):
        n = need(args.config, s)
        print(f"{s:>4} {n:>11.3f} {NEED_FACTOR * n:>12.3f}")


if __name__ == "__main__":
    main()
