"""The horizon controller fed parts of the plant's own block: which part limits it.

A run of an LTI plant (e.g. ``config/suite/evidence/oscillator_10ms.yaml``) in process
with ``horizon`` h > 1, whose sensitivity block (``core.rollout.horizon_block``: the
step sensitivities S_j and the free response with u(k) held) is replaced, once the
gate opened, in part or in whole by the plant's own, rolled from its true state with
its ZOH model:

- ``plant``: S_j and the free response both the plant's;
- ``free``: the identifier's S_j, the plant's free response;
- ``sens``: the plant's S_j, the identifier's free response;
- ``none``: the identifier's block as the loop computes it.

The controller takes the block's free response (``horizon_free: identifier``) unless
``-p horizon_free:=linear`` is given (then only the S_j replaced matter).

    .venv/bin/python bench/horizon_oracle.py CONFIG H [MODE ...] [-p NAME:=VALUE ...]

Prints, per mode, the summary's rmse over the last third, the identifier's, the mean
|u(k) - u(k-1)| over the last third, and the identifier's step response at the last
sample (u held, rolled to ``STEP_POINTS[-1]``) beside the plant's.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from neuro_mrac.core import loop, plants, sensitivity
from neuro_mrac.core.config import load_config, parse_param
from neuro_mrac.core.horizon import split_block
from neuro_mrac.core.rollout import HORIZON_POINTS, PayloadNetwork, horizon_points, rollout

MODES = ("plant", "free", "sens", "none")
STEP_POINTS = (1, 10, 30, 100, 157, 300, 600)


def plant_block(plant: plants.LTI, u: float, h: int) -> tuple[np.ndarray, np.ndarray]:
    """(S_j, y(k+j) - y(k+1)) at the horizon points, u(k) held, from the plant's state."""
    x, t = plant.x.copy(), np.zeros_like(plant.x)
    ys, S = np.empty(h), np.empty(h)
    for j in range(h):
        x = plant.Ad @ x + plant.Bd * u
        t = plant.Ad @ t + plant.Bd
        ys[j], S[j] = float(plant.C @ x), float(plant.C @ t)
    pick = horizon_points(h, HORIZON_POINTS) - 1
    return S[pick], ys[pick] - ys[0]


def run(config: str, h: int, mode: str, params: dict[str, Any]) -> dict[str, float]:
    """One run with the block's parts replaced as ``mode`` says."""
    held: dict[str, plants.LTI] = {}
    reset, jacobian = plants.LTI.reset, sensitivity.Sensitivity.jacobian

    def keep(self: plants.LTI) -> float:
        held["plant"] = self
        return reset(self)

    def replaced(self: sensitivity.Sensitivity, w: np.ndarray, u: list[float],
                 shapes: tuple) -> list[float]:
        out = jacobian(self, w, u, shapes)
        held["last"] = (w.copy(), shapes, float(u[0]))
        if mode == "none" or not any(out):
            return out
        S, free, steps = split_block(out, 1, 1)
        S_p, free_p = plant_block(held["plant"], float(u[0]), h)
        S_use = S[:, 0, 0] if mode == "free" else S_p
        free_use = free[:, 0] if mode == "sens" else free_p
        return [*S_use.tolist(), *free_use[1:].tolist(), *map(float, steps[1:])]

    plants.LTI.reset, sensitivity.Sensitivity.jacobian = keep, replaced
    try:
        # the block's free response is the one replaced: the controller must use it
        tr = loop.run_loop(load_config(config, {"horizon_free": "identifier", **params,
                                                "horizon": h}),
                           record_weights=False)
    finally:
        plants.LTI.reset, sensitivity.Sensitivity.jacobian = reset, jacobian
    s = tr.summary()
    u = tr.u.ravel()
    last = u[2 * len(u) // 3:]
    w, shapes, u_k = held["last"]
    steps = np.array(STEP_POINTS)
    ident = rollout(PayloadNetwork.of(w, shapes), np.array([u_k]), steps).S[:, 0, 0]
    plant = held["plant"]
    t, true = np.zeros_like(plant.x), []
    for _ in range(steps[-1]):
        t = plant.Ad @ t + plant.Bd
        true.append(float(plant.C @ t))
    return {"rmse_last_third": s["rmse_last_third"],
            "identifier_rmse_last_third": s["identifier_rmse_last_third"],
            "mean_du_last_third": float(np.abs(np.diff(last)).mean()),
            "step": (ident, np.array(true)[steps - 1])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("h", type=int)
    parser.add_argument("modes", nargs="*", choices=(*MODES, []), help=f"of {MODES} (all)")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NAME:=VALUE")
    args = parser.parse_args()
    if args.h < 2:
        parser.error("h must be > 1 (h = 1 has no horizon block)")
    params = dict(parse_param(p) for p in args.param)
    modes = args.modes or MODES
    print(f"{args.config}, h = {args.h}, {params or 'no overrides'}")
    print(f"{'mode':<6} {'rmse_last3':>11} {'ident_rmse':>11} {'mean |du|':>10}")
    for mode in modes:
        r = run(args.config, args.h, mode, params)
        print(f"{mode:<6} {r['rmse_last_third']:>11.4g} {r['identifier_rmse_last_third']:>11.4g}"
              f" {r['mean_du_last_third']:>10.4g}", flush=True)
        ident, true = r["step"]
        print("  the identifier's step response at the last sample / the plant's, at j:")
        print("  " + ", ".join(f"{j}: {a:.3g} / {b:.3g}"
                               for j, a, b in zip(STEP_POINTS, ident, true, strict=True)))


if __name__ == "__main__":
    main()
