"""Run metrics from trajectories: the one definition shared by `sim`, `run` and `report`."""

from __future__ import annotations

import numpy as np

# |y| beyond this many times the reference's own range (plus margin) is a runaway.
RUNAWAY_FACTOR = 100.0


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

    Returns
    -------
    dict with ``rmse``, ``rmse_last_third``, ``max_abs_error_last_third``,
    ``identifier_rmse_last_third``, ``u_total_variation_per_s_last_third``,
    ``yd_peak_to_peak``, ``diverged``, ``samples``.
    """
    y = np.asarray(y, dtype=float)
    yd = np.asarray(yd, dtype=float)
    u = np.asarray(u, dtype=float)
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
