"""``neuro-mrac report BAG``: the run's metrics and plots from the bag alone (no ROS).

Arrays are aligned by sample index k, never by arrival time:
y(k) from ``plant/output`` (field ``y``), yd(k) from ``reference`` (``yd``),
u(k) from ``plant/command`` (``u``), and y_hat(k) from ``identifier/prediction``
message k-1 (field ``y_hat_next``: the prediction of y(k) made at k-1). The
metrics are :func:`neuro_mrac.core.metrics.summarize` of these arrays, so a
report equals the summary of the run that recorded the bag. A parameter set while
the run went on (``ros2 param set``) is an event on ``graph/status``; the report lists
each one (node, k, name, old and new value), so the figures are read knowing it.
A plant of n outputs and r inputs gives y, yd, y_hat of (N, n) and u of (N, r) (the
layout says so): the metrics are then ``summarize_vector``'s (per output in
``outputs``, per input in ``inputs``, and overall), with the actuator range of the
stored controller parameters, and the plot has one panel per output and one per input.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac.bag.reader import Bag, TopicData, read_bag, resolve_topic
from neuro_mrac.core.metrics import error_shrink_summary, summarize, summarize_vector
from neuro_mrac.core.sizes import entries
from neuro_mrac.errors import EXIT_OK, UsageError
from neuro_mrac.topics import (
    CONTROLLER_STATUS,
    GRAPH_STATUS,
    IDENTIFIER_PREDICTION,
    PLANT_COMMAND,
    PLANT_OUTPUT,
    REFERENCE,
    STATUS_EVENT_KEY,
)

DEFAULT_SAMPLE_TIME = 1e-3
_TOPICS = (PLANT_OUTPUT.name, REFERENCE.name, PLANT_COMMAND.name, IDENTIFIER_PREDICTION.name,
           CONTROLLER_STATUS.name, GRAPH_STATUS)


def _by_k(data: TopicData, field: str) -> tuple[np.ndarray, np.ndarray]:
    """(k, value) with one value per k, the first recorded (as the run summary counts it).

    A later message with the same k is a stray (a resent or replayed sample).
    """
    v = data.column(field)
    if v.ndim not in (1, 2):
        raise UsageError(f"field {field!r} of {data.name} is neither a scalar nor a vector")
    ku, idx = np.unique(data.k, return_index=True)
    return ku, v[idx]


def bag_sample_time(bag: Bag) -> float:
    """Ts from the stored config (or node parameters), else 1e-3 s."""
    return bag.sample_time or DEFAULT_SAMPLE_TIME


def trajectories(
    bag: str | Path | Bag,
    sample_time: float | None = None,
) -> dict[str, np.ndarray]:
    """Aligned run arrays from a bag, as the run summary and the report use them.

    Parameters
    ----------
    bag : path or Bag
        A bag directory/.mcap file, or a bag already read with ``read_bag``.
    sample_time : float, optional
        Ts in seconds; by default the stored config's ``sample_time`` (else 1e-3).

    Returns
    -------
    dict with arrays of equal length N over the samples k that have y, yd and u:
    ``k`` (int64), ``t`` = k * Ts, ``y``, ``yd``, ``u``, ``y_hat`` (NaN where no
    prediction of y(k) was recorded, always at the first sample); (N,) for one
    output or input, (N, n) and (N, r) for more.
    """
    if not isinstance(bag, Bag):
        bag = read_bag(bag, topics=_TOPICS)
    ts = float(sample_time) if sample_time else bag_sample_time(bag)
    ky, y = _by_k(bag.topic(PLANT_OUTPUT.name), "y")
    kd, yd = _by_k(bag.topic(REFERENCE.name), "yd")
    ku, u = _by_k(bag.topic(PLANT_COMMAND.name), "u")
    k = np.intersect1d(np.intersect1d(ky, kd), ku)
    y_hat = np.full((len(k),) + y.shape[1:], np.nan)
    if bag.has_topic(IDENTIFIER_PREDICTION.name):
        kp, p = _by_k(bag.topic(IDENTIFIER_PREDICTION.name), "y_hat_next")
        # Prediction message j carries y_hat(j+1).
        pos = np.searchsorted(kp, k - 1)
        ok = (pos < len(kp)) & (kp[np.minimum(pos, len(kp) - 1)] == k - 1) if len(kp) else \
            np.zeros(len(k), dtype=bool)
        y_hat[ok] = p[pos[ok]]
    return {
        "k": k.astype(np.int64),
        "t": k * ts,
        "y": y[np.searchsorted(ky, k)],
        "yd": yd[np.searchsorted(kd, k)],
        "u": u[np.searchsorted(ku, k)],
        "y_hat": y_hat,
    }


def parameter_changes(bag: Bag) -> list[dict[str, Any]]:
    """The parameter sets recorded on ``graph/status`` (node, k, name, old, new), by k."""
    name = resolve_topic(GRAPH_STATUS, bag.strings)
    out = []
    for _, text in bag.strings.get(name, []) if name else []:
        try:
            data = json.loads(text)
        except ValueError:
            continue
        if isinstance(data, dict) and data.get(STATUS_EVENT_KEY) == "parameter":
            out.append({key: data.get(key) for key in ("node", "k", "name", "old", "new")})
    return sorted(out, key=lambda e: (e["k"] if isinstance(e["k"], int) else -1,
                                      str(e["node"])))


def report(bag: str | Path | Bag, sample_time: float | None = None) -> dict[str, Any]:
    """Metrics of the run in ``bag`` (``summarize``) plus where they came from."""
    if not isinstance(bag, Bag):
        bag = read_bag(bag, topics=_TOPICS)
    ts = float(sample_time) if sample_time else bag_sample_time(bag)
    arr = trajectories(bag, ts)
    if arr["y"].ndim == 1 and arr["u"].ndim == 1:
        out: dict[str, Any] = dict(summarize(arr["y"], arr["yd"], arr["u"], arr["y_hat"], ts))
    else:
        n, r = (len(arr["k"]), -1), (len(arr["k"]), -1)
        out = summarize_vector(arr["y"].reshape(n), arr["yd"].reshape(n), arr["u"].reshape(r),
                               arr["y_hat"].reshape(n), ts,
                               _u_range(bag, arr["u"].reshape(r).shape[1]))
    k = arr["k"]
    status = bag.topic(CONTROLLER_STATUS.name) if bag.has_topic(CONTROLLER_STATUS.name) \
        else None
    if status is not None and {"lyapunov_dv", "switched_in"} <= set(status.fields):
        # how often |e| shrank, as the run summary counts it, on the samples the metrics cover
        ks, dv = _by_k(status, "lyapunov_dv")
        _, switched = _by_k(status, "switched_in")
        rows = np.full((len(k), 2), np.nan)
        pos = np.searchsorted(ks, k)
        hit = (pos < len(ks)) & (ks[np.minimum(pos, len(ks) - 1)] == k)
        rows[hit, 0], rows[hit, 1] = dv[pos[hit]], switched[pos[hit]]
        out.update(error_shrink_summary(rows[:, 0], rows[:, 1]))
    out.update({
        "bag": str(bag.path),
        "sample_time": ts,
        "sample_time_from": "config" if (sample_time is None and bag.sample_time) else
        ("argument" if sample_time else "default"),
        "first_k": int(k[0]) if len(k) else None,
        "last_k": int(k[-1]) if len(k) else None,
        "missing_samples": int(k[-1] - k[0] + 1 - len(k)) if len(k) else 0,
        "bag_complete": bag.complete,
        "seed": bag.provenance.get("seed"),
        "version": bag.provenance.get("version"),
        "parameter_changes": parameter_changes(bag),
    })
    return out


def _u_range(bag: Bag, r: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(u_min, u_max) per input from the stored controller parameters, if any."""
    ctrl = (bag.provenance.get("node_parameters") or {}).get("controller") or {}
    if "u_min" not in ctrl or "u_max" not in ctrl:
        return None
    try:
        return entries(ctrl["u_min"], r), entries(ctrl["u_max"], r)
    except (ValueError, TypeError):
        return None


def plot(arr: dict[str, np.ndarray], path: str | Path, title: str = "") -> None:
    """Three stacked axes like the paper's figures: y and yd, e = yd - y, and u, over t.

    For n outputs or r inputs > 1: one axis per output (y_i and yd_i), then one per
    input (u_j).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = arr["t"]
    if arr["y"].ndim == 2 or arr["u"].ndim == 2:
        _plot_vector(plt, arr, path, title)
        return
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7), constrained_layout=True)
    axes[0].plot(t, arr["yd"], "--", color="tab:red", lw=1.2, label="$y_d$ (reference model)")
    axes[0].plot(t, arr["y"], color="tab:blue", lw=1.0, label="$y$ (plant)")
    axes[0].set_ylabel("output")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(t, arr["yd"] - arr["y"], color="tab:purple", lw=1.0)
    axes[1].axhline(0.0, color="0.6", lw=0.6)
    axes[1].set_ylabel("$e = y_d - y$")
    axes[2].plot(t, arr["u"], color="tab:green", lw=1.0)
    axes[2].set_ylabel("$u$")
    axes[2].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
    if title:
        axes[0].set_title(title)
    _save(plt, fig, path)


def _plot_vector(plt: Any, arr: dict[str, np.ndarray], path: str | Path, title: str) -> None:
    """One axis per output (y_i against yd_i) and one per input (u_j)."""
    t = arr["t"]
    y, yd = arr["y"].reshape(len(t), -1), arr["yd"].reshape(len(t), -1)
    u = arr["u"].reshape(len(t), -1)
    n, r = y.shape[1], u.shape[1]
    fig, axes = plt.subplots(n + r, 1, sharex=True, figsize=(8, 2.2 * (n + r) + 0.6),
                             constrained_layout=True)
    for i in range(n):
        axes[i].plot(t, yd[:, i], "--", color="tab:red", lw=1.2, label=f"$y_{{d,{i + 1}}}$")
        axes[i].plot(t, y[:, i], color="tab:blue", lw=1.0, label=f"$y_{i + 1}$")
        axes[i].set_ylabel(f"output {i + 1}")
        axes[i].legend(loc="upper right", fontsize=8)
    for j in range(r):
        axes[n + j].plot(t, u[:, j], color="tab:green", lw=1.0)
        axes[n + j].set_ylabel(f"$u_{j + 1}$")
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(True, lw=0.4, alpha=0.5)
    if title:
        axes[0].set_title(title)
    _save(plt, fig, path)


def _save(plt: Any, fig: Any, path: str | Path) -> None:
    try:
        fig.savefig(path, dpi=120)
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot write plot {path}: {exc}") from None
    finally:
        plt.close(fig)


def _clean(v: Any) -> Any:
    """NaN/Inf to None, through the per-output lists."""
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.6g}"
    return str(v)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac report``."""
    parser.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    parser.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    parser.add_argument("--plot", metavar="FILE", help="write y/yd, e and u plots (png, pdf, "
                                                       "svg by extension)")
    parser.add_argument("--sample-time", type=float, default=None, metavar="TS",
                        help="Ts in seconds (default: from the stored config, else 1e-3)")


def main(args: argparse.Namespace) -> int:
    """Print a short summary; write JSON and a plot if asked."""
    if args.sample_time is not None and not args.sample_time > 0:
        raise UsageError("--sample-time must be positive")
    bag = read_bag(args.bag, topics=_TOPICS)
    res = report(bag, args.sample_time)
    print(f"bag {res['bag']}: {res['samples']} samples (k {res['first_k']}..{res['last_k']}, "
          f"{res['missing_samples']} missing), Ts {res['sample_time']:g} s "
          f"({res['sample_time_from']})")
    for key in ("rmse", "rmse_last_third", "max_abs_error_last_third",
                "identifier_rmse_last_third", "u_total_variation_per_s_last_third",
                "yd_peak_to_peak", "diverged", "error_shrank_fraction"):
        if key in res:
            print(f"  {key:<36} {_fmt(res[key])}")
    for i, one in enumerate(res.get("outputs") or []):
        print(f"  output {i + 1}: rmse_last_third {_fmt(one['rmse_last_third'])}, "
              f"yd_peak_to_peak {_fmt(one['yd_peak_to_peak'])}, diverged {one['diverged']}")
    for ev in res["parameter_changes"]:
        print(f"  parameter set while running: {ev['node']} {ev['name']} = {ev['new']!r} "
              f"(was {ev['old']!r}) from sample {ev['k']}")
    if args.json:
        try:
            # NaN is not JSON: an undefined metric is written as null.
            clean = _clean(res)
            Path(args.json).write_text(json.dumps(clean, indent=2, sort_keys=True) + "\n")
        except OSError as exc:
            raise UsageError(f"cannot write {args.json}: {exc.strerror}") from None
    if args.plot:
        plot(trajectories(bag, res["sample_time"]), args.plot,
             title=f"{Path(res['bag']).name}  (rmse {_fmt(res['rmse'])})")
    return EXIT_OK
