"""Run metrics from trajectories: the one definition shared by `sim`, `run` and `report`."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CHATTER_FRACTION", "RUNAWAY_FACTOR", "eq15_summary", "last_third",
           "settled_tracking", "summarize", "summarize_vector"]

# |y| beyond this many times the reference's own range (plus margin) is a runaway.
RUNAWAY_FACTOR = 100.0
# An input chatters when its mean |u(k+1) - u(k)| over the last third exceeds this fraction
# of its actuator span (u_max - u_min): bang-bang between the limits on 1 % of the samples.
CHATTER_FRACTION = 0.01


def last_third(x: np.ndarray) -> np.ndarray:
    """The last third of a trajectory, where learning transients are over."""
    n = len(x)
    return x[n - n // 3:] if n >= 3 else x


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
                     u_range: tuple[np.ndarray, np.ndarray] | None = None
                     ) -> dict[str, Any]:
    """:func:`summarize` for n outputs and r inputs: per output, per input and overall.

    Parameters
    ----------
    y, yd, y_hat : arrays (N, n); u : array (N, r)
    u_range : (u_min, u_max) per input, optional
        For ``chattering``: an input whose mean step |u(k+1) - u(k)| over the last third
        exceeds CHATTER_FRACTION of its span.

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
                        None if y_hat is None else y_hat[:, i], sample_time)
        outputs.append({k: v for k, v in one.items()
                        if k not in ("u_total_variation_per_s_last_third", "samples")})
    inputs = []
    for j in range(r):
        u3 = last_third(u[:, j])
        tv = float(np.sum(np.abs(np.diff(u3))) / (len(u3) * sample_time)) if len(u3) > 1 \
            else 0.0
        span = float(u_range[1][j] - u_range[0][j]) if u_range is not None else np.inf
        inputs.append({"u_total_variation_per_s_last_third": tv,
                       "chattering": bool(tv * sample_time > CHATTER_FRACTION * span)})
    worst = max(range(n), key=lambda i: (np.nan_to_num(outputs[i]["rmse_last_third"],
                                                       nan=np.inf)))
    out: dict[str, Any] = {
        "samples": int(len(y)),
        "rmse": max(o["rmse"] for o in outputs),
        "rmse_last_third": outputs[worst]["rmse_last_third"],
        "max_abs_error_last_third": max(o["max_abs_error_last_third"] for o in outputs),
        "identifier_rmse_last_third": max(o["identifier_rmse_last_third"] for o in outputs),
        "u_total_variation_per_s_last_third": max(i["u_total_variation_per_s_last_third"]
                                                  for i in inputs),
        "yd_peak_to_peak": outputs[worst]["yd_peak_to_peak"],
        "diverged": bool(any(o["diverged"] for o in outputs) or not np.isfinite(u).all()),
        "outputs": outputs,
        "inputs": inputs,
    }
    return out


def eq15_summary(margin: np.ndarray, switched_in: np.ndarray) -> dict[str, float | int]:
    """How often eq 15 held once NNC drove the plant (the ``controller/status`` fields).

    Sample k counts when NNC produced u(k-1), the command behind e(k) (``switched_in``
    at k-1); eq 15 held when its ``margin`` > 0. NaN rows (not produced) are left out.

    Returns
    -------
    dict with ``eq15_samples`` (samples counted), ``eq15_held_fraction`` (of them,
    NaN if none) and ``eq15_held_fraction_last_third`` (of those in the run's last third).
    """
    margin = np.asarray(margin, dtype=float)
    switched = np.asarray(switched_in, dtype=float)
    counted = np.zeros(len(margin), dtype=bool)
    counted[1:] = (switched[:-1] == 1.0) & np.isfinite(margin[1:])
    held = margin > 0.0
    n = len(margin)
    tail = np.arange(n) >= n - n // 3 if n >= 3 else np.ones(n, dtype=bool)
    return {"eq15_samples": int(counted.sum()),
            "eq15_held_fraction": _fraction(held, counted),
            "eq15_held_fraction_last_third": _fraction(held, counted & tail)}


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
