"""The horizon controller with other free responses than the two it ships: what each gives.

The held move over a horizon (``core.horizon``) is taken against a free response, y
with u(k-1) held. The package has two (``horizon_free``): ``linear``, an ARX(2, 2)
fitted online (``core.free_response``), and ``identifier``, NNI rolled on its own
predictions and shifted by its one-step error (a constant, DMC's bias). This script
runs a config in process with the controller's ``HorizonTarget`` replaced by one whose
free response is one of the candidates below, and the sensitivity block's ``S_j``
left as they are:

- ``linear`` / ``identifier``: the package's own (no replacement; for the table);
- ``ramp``: the identifier's, plus ``(j - 1) d_f``, ``d_f`` the one-step error
  ``y(k) - y(k-1) - (y_hat(k) - y(k-1))`` low-passed with ``--beta`` (1: not
  filtered): the error taken as a bias of NNI's increment, which accumulates;
- ``dmc``: dynamic matrix control's, ``sum_i (S_{j+i} - S_{1+i}) du(k-1-i)`` over
  the past ``--dmc`` moves, S the identifier's step response rolled to that length;
- ``hold``: none (y held at y(k));
- ``linear_s``: the package's ``linear`` free response, and the S_j the linear model's
  own step response too (``LinearFreeResponse.step_response``) in place of NNI's (whose
  rollout is skipped; NNI's J(k) still gates and starts the loop); n, r of any size;

each with an optional move suppression ``--lam`` (the held move is
``(R^2 + lam)^-1 R Q^T eps`` for one input).

    .venv/bin/python bench/horizon_free.py CONFIG H MODE [--seeds 0,1] [--beta B]
        [--lam L] [--dmc N] [--duration S] [-p NAME:=VALUE ...]

Prints one line per seed: tracks, smooth (``sweep``'s rules), rmse over the last third,
the identifier's, u's total variation per second and its bound, mean |du|.
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from neuro_mrac.core import controller as controller_module
from neuro_mrac.core import loop, rollout, sensitivity
from neuro_mrac.core.config import load_config, parse_param
from neuro_mrac.core.horizon import (
    HorizonTarget,
    extrapolate_reference,
    horizon_errors,
    split_block,
)
from neuro_mrac.core.metrics import command_smoothness
from neuro_mrac.sweep import tracks

MODES = ("linear", "identifier", "ramp", "dmc", "hold", "linear_s")
# What the block computed at the last sample, beside its floats (one loop, one process).
SIDE: dict[str, Any] = {}


def horizon_block(net: rollout.PayloadNetwork, u: np.ndarray, h: int) -> list[float]:
    """``rollout.horizon_block``, keeping NNI's increment y_hat(k+1) - y(k) and, for
    ``dmc``, its step response at every j up to ``SIDE['dmc']``."""
    x = net.x.copy()
    x[net.u_slots] = (np.asarray(u, dtype=float) - net.u_offset) / net.u_scale
    out = net.W2 @ np.tanh(net.W1 @ x + net.b1) + net.b2
    SIDE["inc"] = float((net.y_scale * (out - net.x[net.y_heads]))[0])
    if SIDE.get("dmc"):
        steps = np.arange(1, SIDE["dmc"] + 1)
        SIDE["S_all"] = rollout.rollout(net, u, steps).S[:, 0, 0].copy()
    return ORIGINAL_BLOCK(net, u, h)


ORIGINAL_BLOCK = rollout.horizon_block


class Candidate(HorizonTarget):
    """``HorizonTarget`` (SISO) whose free response is ``mode``'s."""

    mode, beta, lam = "ramp", 1.0, 0.0

    def __init__(self, n: int, r: int, delay: int = 0, free_model: Any = None) -> None:
        super().__init__(n, r, delay)
        self.d_f = 0.0
        self.y_last: float | None = None
        self.u_hist: list[float] = []

    def observe(self, yd, y=None, u_prev=None) -> None:
        super().observe(yd)
        if u_prev is not None:
            self.u_hist.append(float(u_prev[0]))
            del self.u_hist[:-(SIDE.get("dmc", 0) + 2)]

    def reduce(self, block):
        J = super().reduce(block)
        self._pending[-1] = (*self._pending[-1], SIDE.get("inc"), J[0], SIDE.get("S_all"))
        return J

    def target(self, y, ym):
        if len(self._pending) <= self.delay:
            return None
        Q, free, steps, inc, R, S_all = self._pending[0]
        yv, ymv = np.asarray(y, dtype=float), np.asarray(ym, dtype=float)
        free = free.copy()
        if inc is not None and self.y_last is not None:
            self.d_f += self.beta * (float(yv[0] - self.y_last - inc) - self.d_f)
        self.y_last = float(yv[0])
        if self.mode == "ramp":
            free[:, 0] += (steps - 1) * self.d_f
        elif self.mode == "hold":
            free[:] = 0.0
        elif self.mode == "dmc":
            free[:, 0] = self._dmc(steps, S_all)
        yd2, yd1, yd0 = self._yd
        eps = horizon_errors(yv, ymv, extrapolate_reference(yd2, yd1, yd0, steps + 1), free)
        q = Q.T @ eps.ravel()
        if self.lam > 0.0:
            q = q * R * R / (R * R + self.lam)
        out = yv.copy()
        out[:self.r] += q
        return out.tolist()

    def _dmc(self, steps: np.ndarray, S_all: np.ndarray | None) -> np.ndarray:
        """The past moves' effect still to come at k-1+j, beyond what y(k) shows."""
        if S_all is None or len(self.u_hist) < 2:
            return np.zeros(len(steps))
        du = np.diff(np.asarray(self.u_hist))[::-1]     # du(k-1), du(k-2), ..
        S = np.concatenate([[0.0], S_all])               # S[i] = S_i, held past the end
        a, last = np.arange(len(du)), len(S) - 1
        return np.array([(S[np.minimum(j + a, last)] - S[np.minimum(1 + a, last)]) @ du
                         for j in steps])


def cheap_block(net: rollout.PayloadNetwork, u: np.ndarray, h: int) -> list[float]:
    """A horizon block of zeros at the points (``linear_s``: no NNI rollout)."""
    steps = rollout.horizon_points(h, rollout.HORIZON_POINTS)
    m, n, r = len(steps), net.n, net.r
    return [0.0] * ((m - 1) * (n * r + n)) + [float(j) for j in steps[1:]]


class LinearSensitivity(HorizonTarget):
    """``HorizonTarget`` whose S_j are its linear model's step response (``linear_s``)."""

    def reduce(self, block):
        if not any(block):
            return super().reduce(block)
        _, _, steps = split_block(block, self.n, self.r)
        S = self.free_model.step_response(steps)
        m, n = len(steps), self.n
        return super().reduce([*S.ravel().tolist(), *([0.0] * ((m - 1) * n)),
                               *(float(j) for j in steps[1:])])


def run(config: str, h: int, mode: str, seed: int, params: dict[str, Any]) -> dict[str, Any]:
    """One run of ``config`` with ``mode``'s free response."""
    patched = mode not in ("linear", "identifier", "linear_s")
    over = {**params, "horizon": h, "seed": seed,
            "horizon_free": "identifier" if patched else mode.removesuffix("_s")}
    saved = (controller_module.HorizonTarget, sensitivity.horizon_block)
    if mode == "linear_s":
        controller_module.HorizonTarget = LinearSensitivity
        sensitivity.horizon_block = cheap_block
    elif patched:
        Candidate.mode = mode
        controller_module.HorizonTarget = Candidate
        sensitivity.horizon_block = horizon_block
    try:
        cfg = load_config(config, over)
        tr = loop.run_loop(cfg, record_weights=False)
    finally:
        controller_module.HorizonTarget, sensitivity.horizon_block = saved
    s = tr.summary()
    c = cfg.params("controller")
    s.update(command_smoothness(tr.u, tr.sample_time, c["u_min"], c["u_max"]))
    u = tr.u.reshape(tr.samples, -1)
    nan = float("nan")
    return {"tracks": tracks(s), "smooth": s["smooth"], "rmse3": s["rmse_last_third"],
            "ident3": s.get("identifier_rmse_last_third", nan),
            "tv": s.get("u_total_variation_per_s_last_third", nan),
            "tv_bound": s.get("u_tv_bound_per_s_last_third", nan),
            "mean_du": float(np.abs(np.diff(u[2 * len(u) // 3:], axis=0)).mean())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config")
    parser.add_argument("h", type=int)
    parser.add_argument("mode", choices=MODES)
    parser.add_argument("--seeds", default="0", help="comma-separated (0)")
    parser.add_argument("--beta", type=float, default=1.0, help="ramp: d's filter (1)")
    parser.add_argument("--lam", type=float, default=0.0, help="move suppression (0)")
    parser.add_argument("--dmc", type=int, default=300, help="dmc: past moves (300)")
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NAME:=VALUE")
    args = parser.parse_args()
    if args.h < 2:
        parser.error("h must be > 1")
    Candidate.beta, Candidate.lam = args.beta, args.lam
    SIDE["dmc"] = args.dmc if args.mode == "dmc" else 0
    params = dict(parse_param(p) for p in args.param)
    if args.duration is not None:
        params["duration"] = args.duration
    print(f"{args.config}, h = {args.h}, {args.mode}, beta {args.beta}, lam {args.lam}, "
          f"{params or 'no overrides'}")
    print(f"{'seed':>4} {'tracks':>6} {'smooth':>6} {'rmse_last3':>11} {'ident_rmse':>11}"
          f" {'u_tv/s':>8} {'bound':>8} {'mean|du|':>9}")
    for seed in (int(s) for s in args.seeds.split(",")):
        r = run(args.config, args.h, args.mode, seed, params)
        print(f"{seed:>4} {'yes' if r['tracks'] else 'no':>6} {'yes' if r['smooth'] else 'no':>6}"
              f" {r['rmse3']:>11.4g} {r['ident3']:>11.4g} {r['tv']:>8.4g}"
              f" {r['tv_bound']:>8.4g} {r['mean_du']:>9.4g}", flush=True)


if __name__ == "__main__":
    main()
