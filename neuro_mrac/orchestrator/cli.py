"""``neuro-mrac run``: its arguments, and the entry point that checks them and runs the graph.

Exit codes (``neuro_mrac.errors``): 0 the run is ok, 1 it is not (a node died,
diverged, data lost, too many deadline misses), 2 bad input (raised as UsageError
before anything starts), 130 SIGINT, 143 SIGTERM.
"""

from __future__ import annotations

import argparse
import faulthandler
import os
import sys

from neuro_mrac.core.config import Config, load_config
from neuro_mrac.errors import UsageError
from neuro_mrac.hardware.driver import check_simulated, load_driver
from neuro_mrac.nodes.parameters import MAX_SPEEDUP, PLUMBING_PARAMS
from neuro_mrac.orchestrator.calibration import check_sustainable
from neuro_mrac.orchestrator.domains import DOMAIN_RANGE
from neuro_mrac.orchestrator.plan import COMPOSE_DEFAULT, DEFAULT_RT_PRIORITY, GraphPlan
from neuro_mrac.orchestrator.run import GraphRun
from neuro_mrac.simulate import add_run_overrides, overrides_from

__all__ = ["TEARDOWN_GUARD_S", "add_arguments", "check_speedup", "main"]

TEARDOWN_GUARD_S = 20.0         # the interpreter's teardown after the summary


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac run``."""
    parser.add_argument("config", metavar="CONFIG", help="experiment config (ROS 2 params file)")
    add_run_overrides(parser)
    parser.add_argument("--json", metavar="FILE",
                        help="write the full summary as JSON to FILE ('-': to stdout instead "
                             "of the short text summary)")
    parser.add_argument("--no-bag", action="store_true", help="do not start the recorder")
    parser.add_argument("--domain-id", type=int, metavar="N",
                        help="ROS_DOMAIN_ID to run on (default: $ROS_DOMAIN_ID, else a free "
                             f"one in {DOMAIN_RANGE.start}-{DOMAIN_RANGE.stop - 1})")
    parser.add_argument("--trajectory", metavar="FILE.npz",
                        help="capture every loop signal live and save it (one array per "
                             "topic, row k = sample k)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--force", action="store_true",
                        help="realtime: run even at a sample time below what this machine "
                             "was measured to sustain for this graph")
    parser.add_argument("--recalibrate", action="store_true",
                        help="realtime: measure the sustainable sample time again instead "
                             "of using the figure cached for this machine and config")
    parser.add_argument("--speedup", type=float, metavar="N",
                        help="realtime against a simulated plant (plant_sim, or rig-sim "
                             "--speedup N behind plant_hw): a sample every sample_time / N "
                             "of wall time, the plant still stepping sample_time per sample "
                             f"(1-{MAX_SPEEDUP:g}; refused for a device that does not say "
                             "it simulates at N)")
    parser.add_argument("--bag-dir", metavar="DIR",
                        help="write the bag under DIR instead of the config's bag_dir")
    parser.add_argument("--compose", nargs="?", const=COMPOSE_DEFAULT, metavar="NODE,...",
                        help="run these nodes in one process (`ros2 run neuro_mrac container "
                             "NODE ...`), the rest one process each; alone: every node but "
                             "plant_hw (and then the recorder, which stops after it). About "
                             "a third of the CPU per sample of one process per node")
    parser.add_argument("--rt-priority", type=int, metavar="P",
                        help="SCHED_FIFO priority for the processes a sample waits for "
                             "(plant, controller, augmented_output, and unless pipelined "
                             "identifier and sensitivity); "
                             f"default {DEFAULT_RT_PRIORITY} in realtime mode where "
                             "permitted, 0 = normal scheduling")


def check_speedup(value: object, config: Config, path: str) -> None:
    """A speed-up is a number in 1..MAX_SPEEDUP; other than 1 only in realtime, not external.

    On hardware the device is asked whether it simulates the plant at that speed-up
    (rig-sim says so; a real device runs at 1x), before anything starts.
    """
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            1.0 <= value <= MAX_SPEEDUP):
        raise UsageError(f"--speedup {value!r}: must be a number within 1-{MAX_SPEEDUP:g}")
    if value == 1:
        return
    if config.experiment["mode"] != "realtime":
        raise UsageError(f"{path}: --speedup {value:g} paces a realtime run; mode is "
                         f"{config.experiment['mode']} (--mode realtime)")
    if config.experiment["plant"] == "external":
        raise UsageError(f"{path}: --speedup {value:g} needs a plant this run can hold to it "
                         "(plant: sim, or plant: hardware against rig-sim --speedup N); "
                         "an external plant keeps its own clock")
    if config.experiment["plant"] == "hardware":
        # asked before anything starts (plant_hw asks again: ros2 run has no orchestrator)
        p = config.params("plant_hw")
        name = str(p["driver"])
        driver = load_driver(name)
        try:
            driver.open(dict(p))
        except UsageError:
            raise
        except Exception as exc:  # noqa: BLE001 - any driver error, reported in one line
            raise UsageError(f"plant_hw: driver {name}: open failed: "
                             f"{' '.join(str(exc).split()) or type(exc).__name__}") from None
        check_simulated(driver, name, float(value))
        driver.close()


def main(args: argparse.Namespace) -> int:
    """Run one experiment as a node graph; return the run's exit code.

    Raises UsageError (before anything starts) for bad arguments.
    """
    overrides = overrides_from(args)
    if getattr(args, "speedup", None) is not None:
        overrides["speedup"] = args.speedup      # the nodes' plumbing parameter
    # A node plumbing parameter (stall_timeout: how long a node waits before it logs the
    # missing inputs) is the nodes' own, not the experiment's: the orchestrator's
    # parameter of the same name stays as its section says.
    config = load_config(args.config, {k: v for k, v in overrides.items()
                                       if k not in PLUMBING_PARAMS})
    check_speedup(overrides.get("speedup", 1.0), config, args.config)
    if config.experiment["plant"] == "hardware" and config.experiment["mode"] != "realtime":
        raise UsageError(f"{args.config}: plant: hardware runs in realtime mode only "
                         f"(mode is {config.experiment['mode']})")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise UsageError(f"--domain-id {args.domain_id}: must be within 0-232")
    # a plant of its own (external, hardware) is measured against its clock by check-plant;
    # the calibration's lockstep run needs the simulated plant
    plan = GraphPlan(config, args, overrides)
    if config.experiment["mode"] == "realtime" and not args.force \
            and config.experiment["plant"] == "sim":
        check_sustainable(config, args, float(overrides.get("speedup", 1.0)))
    run = GraphRun(plan)
    code = run.execute()
    sys.stdout.flush()
    sys.stderr.flush()
    if run.shutdown_stuck:
        # The middleware is still shutting down in its thread: the interpreter's teardown
        # would wait on it. Everything else is done and reported.
        print("neuro-mrac run: leaving without interpreter teardown", file=sys.stderr,
              flush=True)
        os._exit(code)
    # Guard: should the interpreter's own teardown ever hang, every thread's stack is
    # dumped to stderr and the process ends (exit 1) after TEARDOWN_GUARD_S.
    faulthandler.dump_traceback_later(TEARDOWN_GUARD_S, exit=True)
    return code
