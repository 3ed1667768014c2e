"""``neuro-mrac sim``: the closed loop in one process, with summary, JSON and plot."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac.core.config import load_config, parse_param
from neuro_mrac.core.loop import Trajectory, run_loop
from neuro_mrac.errors import EXIT_FAILED, EXIT_OK

SUMMARY_ORDER = ("samples", "rmse", "rmse_last_third", "max_abs_error_last_third",
                 "identifier_rmse_last_third", "u_total_variation_per_s_last_third",
                 "diverged", "failure", "wall_s", "samples_per_s")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``sim``."""
    parser.add_argument("config", help="experiment params file (e.g. config/example1.yaml)")
    add_run_overrides(parser)
    parser.add_argument("--json", metavar="FILE",
                        help="write the summary as JSON to FILE ('-': to stdout instead of "
                             "the text summary)")
    parser.add_argument("--plot", metavar="FILE", help="draw y, yd, e and u (PNG, SVG, PDF)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")


def add_run_overrides(parser: argparse.ArgumentParser, seed: bool = True) -> None:
    """The experiment overrides of every command that runs the loop (sim, run, sweep).

    Each is resolved into the loaded ``Config`` (``overrides_from``), so whatever reads
    the experiment (the loop, the orchestrator's sample count, every node) sees one value.
    """
    if seed:
        parser.add_argument("--seed", type=int, help="override the experiment seed")
    parser.add_argument("--duration", type=float, help="override the duration (s)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), help="override the mode")
    parser.add_argument("--pipelined", action="store_true", default=None,
                        help="the controller learns with J(k-2): never waits for the "
                             "sensitivity")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NAME:=VALUE",
                        help="set a parameter in every section that declares it (e.g. "
                             "sample_time:=0.004, rate_a0:=0.5, stall_timeout:=5); "
                             "repeatable")


def overrides_from(args: argparse.Namespace) -> dict[str, Any]:
    """Every override named on the command line; a named option wins over ``-p``."""
    out: dict[str, Any] = dict(parse_param(p) for p in getattr(args, "param", None) or ())
    out.update({k: getattr(args, k) for k in ("seed", "duration", "mode", "pipelined")
                if getattr(args, k, None) is not None})
    return out


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as aligned ``key  value`` lines (per output: ``outputs[i].key``)."""
    lines = []
    for key in SUMMARY_ORDER + tuple(k for k in summary if k not in SUMMARY_ORDER):
        if key not in summary:
            continue
        v = summary[key]
        if isinstance(v, list):
            lines += [_line(f"{key}[{i}].{k}", x) for i, one in enumerate(v)
                      for k, x in one.items()]
        else:
            lines.append(_line(key, v))
    return "\n".join(lines)


def _line(key: str, v: Any) -> str:
    return f"  {key:<36} {v:.6g}" if isinstance(v, float) else f"  {key:<36} {v}"


def plot_trajectory(t: Any, y: Any, yd: Any, u: Any, path: str | Path, title: str = "") -> None:
    """Three stacked axes like the paper's Figs. 9-16: y and yd, e = yd - y, and u."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6.5), constrained_layout=True)
    # One line per output and input for a plant of several (columns of y, yd, u).
    ys, yds, us = (a.reshape(len(t), -1) for a in map(np.asarray, (y, yd, u)))
    one = ys.shape[1] == 1 and us.shape[1] == 1
    for i in range(ys.shape[1]):
        tag = "" if one else f"_{i}"
        axes[0].plot(t, yds[:, i], "--", color="tab:orange" if one else None, lw=1.2,
                     label=f"yd{tag} (reference model)")
        axes[0].plot(t, ys[:, i], color="tab:blue" if one else None, lw=1.0,
                     label=f"y{tag} (plant)")
        axes[1].plot(t, yds[:, i] - ys[:, i], color="tab:red" if one else None, lw=0.8)
    axes[0].set_ylabel("output")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_ylabel("e = yd - y")
    for j in range(us.shape[1]):
        axes[2].plot(t, us[:, j], color="tab:green" if one else None, lw=0.8)
    axes[2].set_ylabel("u")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    if title:
        axes[0].set_title(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def simulate(config_path: str, overrides: dict[str, Any] | None = None) -> Trajectory:
    """Load, validate and run one experiment in process."""
    return run_loop(load_config(config_path, overrides), record_weights=False)


def main(args: argparse.Namespace) -> int:
    """Run ``sim``; exit 1 if the loop diverged."""
    config = load_config(args.config, overrides_from(args))
    traj = run_loop(config, record_weights=False)
    summary = {"config": str(args.config), "seed": config.experiment["seed"],
               **traj.summary()}
    if args.json == "-":
        print(json.dumps(summary, indent=2))
    elif args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2) + "\n")
    if args.plot:
        plot_trajectory(traj.t, traj.y, traj.yd, traj.u, args.plot,
                        f"{config.name}, seed {summary['seed']}: rmse(last third) "
                        f"{summary['rmse_last_third']:.4g}")
    if not args.quiet and args.json != "-":
        print(f"neuro-mrac sim {args.config} (seed {summary['seed']})")
        print(format_summary(summary))
    if summary["diverged"]:
        print(f"neuro-mrac sim: the loop diverged: {traj.failure or 'output ran away'}",
              file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK
