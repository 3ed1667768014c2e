"""Run metrics from trajectories: the one definition shared by `sim`, `run` and `report`."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CHATTER_FRACTION", "RUNAWAY_FACTOR", "SMOOTH_FACTOR", "SMOOTH_FLOOR",
           "SMOOTH_WINDOW", "command_smoothness", "error_shrink_summary", "last_third",
           "settled_tracking", "summarize", "summarize_vector", "total_variation_per_s"]

# |y| beyond this many times the reference's own range (plus margin) is a runaway.
RUNAWAY_FACTOR = 100.0
# An input chatters when its mean |u(k+1) - u(k)| over the last third exceeds this fraction
# of its actuator span (u_max - u_min): bang-bang between the limits on 1 % of the samples.
CHATTER_FRACTION = 0.01
# "smooth": u's total variation per second over the last third is at most SMOOTH_FACTOR
# times that of its own SMOOTH_WINDOW-sample moving average (what the command needs once
# its sample-scale motion is averaged out), or SMOOTH_FLOOR times the actuator span per
# second, whichever is larger (command_smoothness).
SMOOTH_WINDOW = 20
SMOOTH_FACTOR = 5.0
SMOOTH_FLOOR = 0.1


def last_third(x: np.ndarray) -> np.ndarray:
    """The last third of a trajectory, where learning transients are over."""
    n = len(x)
    return x[n - n // 3:] if n >= 3 else x


def total_variation_per_s(x: np.ndarray, sample_time: float, samples: int) -> float:
    """Total variation sum |x(k+1) - x(k)| per second, over ``samples`` of ``sample_time``."""
    if samples < 1 or len(x) < 2:
        return 0.0
    return float(np.sum(np.abs(np.diff(x))) / (samples * sample_time))


def command_smoothness(u: np.ndarray, sample_time: float, u_min: Any, u_max: Any
                       ) -> dict[str, Any]:
    """Whether the command is smooth over the last third, input by input.

    A command that chatters moves back and forth from one sample to the next far more
    than following the reference needs. What it needs is measured on the run itself:
    the total variation of the command's own SMOOTH_WINDOW-sample moving average, in
    which motion on the scale of a few samples (chatter, bursts after a step) cancels
    while a command that follows a reference, a step or a slow disturbance keeps its
    variation. The command is smooth when its total variation per second over the last
    third is within ``max(SMOOTH_FACTOR x that need, SMOOTH_FLOOR x (u_max - u_min))``:
    five times what the averaged command moves, and never below a tenth of the actuator
    span per second, slow beside any chatter at the sample times of ``config/``.

    Parameters
    ----------
    u : array (N,) or (N, r)
        The command of every sample; non-finite samples (not recorded) are left out.
    sample_time : float
        Ts in seconds.
    u_min, u_max : float or array (r,)
        The actuator range of each input.

    Returns
    -------
    dict with ``smooth`` (every input), ``u_tv_bound_per_s_last_third`` (the bound of the
    input closest to or furthest past its bound) and ``u_tv_ratio_last_third`` (that
    input's total variation over its bound; <= 1: smooth), and for r > 1 ``inputs``:
    per input ``u_total_variation_per_s_last_third``, ``u_tv_bound_per_s_last_third``
    and ``smooth``.

    Examples
    --------
    A command alternating by 0.5 every sample around a slow ramp is not smooth; the ramp
    alone is.

    >>> t = np.arange(3000) * 0.01
    >>> command_smoothness(0.1 * t, 0.01, -1.0, 1.0)["smooth"]
    True
    >>> command_smoothness(0.1 * t + 0.25 * (-1.0) ** np.arange(3000), 0.01, -1.0,
    ...                    1.0)["smooth"]
    False
    """
    u = np.asarray(u, dtype=float)
    u = u.reshape(len(u), -1)
    r = u.shape[1]
    lo, hi = np.broadcast_to(np.asarray(u_min, dtype=float), (r,)), np.broadcast_to(
        np.asarray(u_max, dtype=float), (r,))
    inputs = []
    for j in range(r):
        u3 = last_third(u[:, j])
        u3 = u3[np.isfinite(u3)]
        n = len(u3)
        tv = total_variation_per_s(u3, sample_time, n)
        w = max(1, min(SMOOTH_WINDOW, n))
        c = np.cumsum(np.concatenate([[0.0], u3]))
        need = total_variation_per_s((c[w:] - c[:-w]) / w, sample_time, n)
        bound = max(SMOOTH_FACTOR * need, SMOOTH_FLOOR * float(hi[j] - lo[j]))
        inputs.append({"u_total_variation_per_s_last_third": tv,
                       "u_tv_bound_per_s_last_third": bound,
                       "smooth": bool(n > 0 and tv <= bound)})
    worst = max(inputs, key=lambda i: i["u_total_variation_per_s_last_third"]
                / max(i["u_tv_bound_per_s_last_third"], 1e-300))
    out: dict[str, Any] = {
        "smooth": all(i["smooth"] for i in inputs),
        "u_tv_bound_per_s_last_third": worst["u_tv_bound_per_s_last_third"],
        "u_tv_ratio_last_third": (worst["u_total_variation_per_s_last_third"]
                                  / max(worst["u_tv_bound_per_s_last_third"], 1e-300)),
    }
    if r > 1:
        out["inputs"] = inputs
    return out


def summarize(
    y: np.ndarray,
    yd: np.ndarray,
    u: np.ndarray,
    y_hat: np.ndarray | None = None,
    sample_time: float = 1e-3,
    missing: str = "nan",
) -> dict[str, float | int | bool]:
    """Tracking metrics of one run.

    Parameters
    ----------
    y, yd, u : arrays of length N
        Plant output y(k), desired output yd(k), command u(k), k = 0..N-1.
    y_hat : array of length N, optional
        The identifier's prediction of y(k) (NaN where none was made).
    sample_time : float
        Ts in seconds, for the control's total variation per second.
    missing : {"nan", "skip"}
        What a NaN sample means. ``"nan"`` (one process: it was computed): a
        non-finite value, the run diverged. ``"skip"`` (a graph run read back:
        nodes never publish non-finite values, so NaN is a sample that was not
        recorded, e.g. lost or skipped by a resync): the metrics are computed
        over the samples that exist, the last third still by sample index, and
        ``samples_missing`` counts the samples without y and yd.

    Returns
    -------
    dict with ``rmse``, ``rmse_last_third``, ``max_abs_error_last_third``,
    ``identifier_rmse_last_third``, ``u_total_variation_per_s_last_third``,
    ``yd_peak_to_peak``, ``diverged``, ``samples``.
    """
    y = np.asarray(y, dtype=float)
    yd = np.asarray(yd, dtype=float)
    u = np.asarray(u, dtype=float)
    if missing == "skip":
        return _summarize_present(y, yd, u, y_hat, sample_time)
    e = yd - y
    finite = bool(np.isfinite(y).all() and np.isfinite(u).all())
    yd_range = float(np.ptp(yd)) if len(yd) else 0.0
    bound = RUNAWAY_FACTOR * (np.max(np.abs(yd)) + yd_range + 1.0) if len(yd) else np.inf
    runaway = bool(finite and len(y) and np.max(np.abs(y)) > bound)
    e3 = last_third(e)
    u3 = last_third(u)
    out: dict[str, float | int | bool] = {
        "samples": int(len(y)),
        "rmse": _rms(e),
        "rmse_last_third": _rms(e3),
        "max_abs_error_last_third": float(np.max(np.abs(e3))) if len(e3) else float("nan"),
        "identifier_rmse_last_third": float("nan"),
        "u_total_variation_per_s_last_third": (
            float(np.sum(np.abs(np.diff(u3))) / (len(u3) * sample_time)) if len(u3) > 1
            else 0.0),
        "yd_peak_to_peak": yd_range,
        "diverged": (not finite) or runaway,
    }
    if y_hat is not None:
        ei = last_third(y - np.asarray(y_hat, dtype=float))
        ei = ei[np.isfinite(ei)]
        out["identifier_rmse_last_third"] = _rms(ei)
    return out


def summarize_vector(y: np.ndarray, yd: np.ndarray, u: np.ndarray,
                     y_hat: np.ndarray | None = None, sample_time: float = 1e-3,
                     u_range: tuple[np.ndarray, np.ndarray] | None = None,
                     missing: str = "nan") -> dict[str, Any]:
    """:func:`summarize` for n outputs and r inputs: per output, per input and overall.

    Parameters
    ----------
    y, yd, y_hat : arrays (N, n); u : array (N, r)
    u_range : (u_min, u_max) per input, optional
        For ``chattering``: an input whose mean step |u(k+1) - u(k)| over the last third
        exceeds CHATTER_FRACTION of its span.
    missing : {"nan", "skip"}
        As in :func:`summarize`, for every output; with ``"skip"`` a command missing
        (NaN) is a sample not recorded, not a divergence.

    Returns
    -------
    The overall figures of :func:`summarize` (rmse, rmse_last_third,
    identifier_rmse_last_third and yd_peak_to_peak the worst output's, the largest
    max_abs_error_last_third and u total variation, diverged if any output did), plus
    ``outputs``: one :func:`summarize`-like dict per output, and ``inputs``: per input
    ``u_total_variation_per_s_last_third`` and ``chattering``.
    """
    n, r = y.shape[1], u.shape[1]
    outputs = []
    for i in range(n):
        one = summarize(y[:, i], yd[:, i], u[:, 0] if r == 1 else np.zeros(len(y)),
                        None if y_hat is None else y_hat[:, i], sample_time, missing)
        # per output what every run reports alike: the commands (and their count of
        # missing ones, which "skip" adds) are the inputs', below
        outputs.append({k: v for k, v in one.items()
                        if k not in ("u_total_variation_per_s_last_third", "samples",
                                     "samples_missing", "commands_missing")})
    inputs = []
    for j in range(r):
        u3 = last_third(u[:, j])
        du = np.abs(np.diff(u3))
        n_u3 = len(u3)
        if missing == "skip":     # over the commands that exist, as summarize's
            du, n_u3 = du[np.isfinite(du)], int(np.count_nonzero(np.isfinite(u3)))
        tv = float(np.sum(du) / (n_u3 * sample_time)) if n_u3 > 1 else 0.0
        span = float(u_range[1][j] - u_range[0][j]) if u_range is not None else np.inf
        inputs.append({"u_total_variation_per_s_last_third": tv,
                       "chattering": bool(tv * sample_time > CHATTER_FRACTION * span)})
    worst = max(range(n), key=lambda i: (np.nan_to_num(outputs[i]["rmse_last_third"],
                                                       nan=np.inf)))
    # a graph run's missing command is NaN; only an infinite one is a runaway there
    u_bad = np.isinf(u).any() if missing == "skip" else not np.isfinite(u).all()
    out: dict[str, Any] = {
        "samples": int(len(y)),
        "rmse": max(o["rmse"] for o in outputs),
        "rmse_last_third": outputs[worst]["rmse_last_third"],
        "max_abs_error_last_third": max(o["max_abs_error_last_third"] for o in outputs),
        "identifier_rmse_last_third": max(o["identifier_rmse_last_third"] for o in outputs),
        "u_total_variation_per_s_last_third": max(i["u_total_variation_per_s_last_third"]
                                                  for i in inputs),
        "yd_peak_to_peak": outputs[worst]["yd_peak_to_peak"],
        "diverged": bool(any(o["diverged"] for o in outputs) or u_bad),
        "outputs": outputs,
        "inputs": inputs,
    }
    return out


def error_shrink_summary(dv: np.ndarray, switched_in: np.ndarray) -> dict[str, float | int]:
    """How often |e| shrank once NNC drove the plant: Delta V(k) = e(k)^2 - e(k-1)^2 < 0.

    V = e^T e is eq 13's Lyapunov candidate; ``dv`` is its change V(k) - V(k-1), as
    ``controller/status`` publishes it (``lyapunov_dv``). Sample k counts when NNC
    produced u(k-1), the command behind e(k) (``switched_in`` at k-1). NaN rows (not
    produced) are left out.

    This is also what inequality 15 says when it is evaluated with the measured eps:
    ym is built so that e(k) = eps(k) + A e(k-1) + B e(k-2) holds exactly (eq 12), and
    with it eq 15's left side minus its right side is -Delta V term by term
    (``core.augmented.eq15_margin``). So "eq 15 held" on exactly these samples; the
    paper's guarantee needs it on every sample.

    Returns
    -------
    dict with ``error_shrank_samples`` (samples counted), ``error_shrank_fraction`` (of
    them, NaN if none) and ``error_shrank_fraction_last_third`` (of those in the run's
    last third).
    """
    dv = np.asarray(dv, dtype=float)
    switched = np.asarray(switched_in, dtype=float)
    counted = np.zeros(len(dv), dtype=bool)
    counted[1:] = (switched[:-1] == 1.0) & np.isfinite(dv[1:])
    shrank = dv < 0.0
    n = len(dv)
    tail = np.arange(n) >= n - n // 3 if n >= 3 else np.ones(n, dtype=bool)
    return {"error_shrank_samples": int(counted.sum()),
            "error_shrank_fraction": _fraction(shrank, counted),
            "error_shrank_fraction_last_third": _fraction(shrank, counted & tail)}


def _fraction(held: np.ndarray, counted: np.ndarray) -> float:
    return float(np.mean(held[counted])) if counted.any() else float("nan")


def settled_tracking(y: np.ndarray, yd: np.ndarray, sample_time: float, settle_s: float = 1.0,
                     skip_s: float = 3.0) -> dict[str, float]:
    """Tracking error after each step's first transient (step references).

    The error e = yd - y counts from ``skip_s`` on, leaving out ``settle_s`` after each
    change of yd: ``settled_rmse``, ``settled_max_abs_error`` and ``settled_samples``.
    """
    y = np.asarray(y, dtype=float)
    yd = np.asarray(yd, dtype=float)
    keep = np.ones(len(y), dtype=bool)
    n = int(round(settle_s / sample_time))
    keep[:int(round(skip_s / sample_time))] = False
    for c in np.flatnonzero(np.diff(yd) != 0) + 1:
        keep[c:c + n] = False
    e = (yd - y)[keep]
    return {"settled_rmse": _rms(e),
            "settled_max_abs_error": float(np.max(np.abs(e))) if len(e) else float("nan"),
            "settled_samples": int(len(e))}


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else float("nan")


def _summarize_present(y: np.ndarray, yd: np.ndarray, u: np.ndarray,
                       y_hat: np.ndarray | None, sample_time: float
                       ) -> dict[str, float | int | bool]:
    """:func:`summarize` over the samples that exist (NaN = not recorded)."""
    n = len(y)
    e = yd - y
    has_e = np.isfinite(e)
    has_u = np.isfinite(u)
    third = np.arange(n) >= (n - n // 3 if n >= 3 else 0)
    present_y, present_yd = y[np.isfinite(y)], yd[np.isfinite(yd)]
    finite = not (np.isinf(y).any() or np.isinf(u).any())
    yd_range = float(np.ptp(present_yd)) if len(present_yd) else 0.0
    bound = (RUNAWAY_FACTOR * (np.max(np.abs(present_yd)) + yd_range + 1.0)
             if len(present_yd) else np.inf)
    runaway = bool(finite and len(present_y) and np.max(np.abs(present_y)) > bound)
    e3 = e[third & has_e]
    u3 = u[third]
    du = np.abs(np.diff(u3))
    du = du[np.isfinite(du)]
    n_u3 = int(np.count_nonzero(np.isfinite(u3)))
    out: dict[str, float | int | bool] = {
        "samples": int(n),
        "samples_missing": int(n - np.count_nonzero(has_e)),
        "commands_missing": int(n - np.count_nonzero(has_u)),
        "rmse": _rms(e[has_e]),
        "rmse_last_third": _rms(e3),
        "max_abs_error_last_third": float(np.max(np.abs(e3))) if len(e3) else float("nan"),
        "identifier_rmse_last_third": float("nan"),
        "u_total_variation_per_s_last_third": (
            float(np.sum(du) / (n_u3 * sample_time)) if n_u3 > 1 else 0.0),
        "yd_peak_to_peak": yd_range,
        "diverged": (not finite) or runaway,
    }
    if y_hat is not None:
        ei = (y - np.asarray(y_hat, dtype=float))[third]
        out["identifier_rmse_last_third"] = _rms(ei[np.isfinite(ei)])
    return out
