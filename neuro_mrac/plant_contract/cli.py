"""``neuro-mrac check-plant``: its arguments, and the entry point that runs the check.

Exit 0 only if every clause passes, 1 if one fails, 2 for bad input. The config's
plant gives the sizes checked (n outputs, r inputs); a plant command with
``--ros-args`` is started with them (``-p n_outputs:=N -p n_inputs:=R``) when they
are not 1.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from neuro_mrac import registry, topics
from neuro_mrac.core.config import load_config
from neuro_mrac.errors import EXIT_FAILED, EXIT_OK, UsageError
from neuro_mrac.orchestrator.domains import DomainLock
from neuro_mrac.plant_contract.check import ContractCheck
from neuro_mrac.plant_contract.spec import Spec

__all__ = ["add_arguments", "main"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac check-plant``."""
    parser.add_argument("--config", required=True, metavar="CONFIG",
                        help="experiment config: limits, safe_command, watchdog_timeout and "
                             "sample time are taken from its plant_sim section (plant_hw's "
                             "with plant: hardware)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"),
                        help="the mode to check (default: the config's); when the plant "
                             "command has --ros-args, '-p mode:=MODE' is appended to it")
    parser.add_argument("--domain-id", type=int, metavar="N",
                        help="ROS_DOMAIN_ID for the check (default: a free one, as "
                             "`neuro-mrac run` picks)")
    parser.add_argument("--ready-timeout", type=float, default=20.0, metavar="S",
                        help="seconds the plant may take to report ready (default 20)")
    parser.add_argument("--json", metavar="FILE", help="also write the results to FILE")
    parser.add_argument("plant", nargs=argparse.REMAINDER, metavar="-- PLANT COMMAND",
                        help="the plant node's command line, after --")


def main(args: argparse.Namespace) -> int:
    """Run the contract check; 0 if every clause passed, 1 otherwise."""
    cmd = list(args.plant)
    if cmd and cmd[0] == "--":
        cmd = cmd[1:]
    if not cmd:
        raise UsageError("no plant command given (put it after --)")
    config = load_config(args.config, {"mode": args.mode} if args.mode else None)
    # the plant node's own section: plant_hw's for `plant: hardware`
    p = config.params(registry.HARDWARE_PLANT if config.experiment["plant"] == "hardware"
                      else topics.PLANT_OUTPUT.publisher)
    if args.mode and "--ros-args" in cmd:
        cmd += ["-p", f"mode:={args.mode}"]
    sizes = (config.n_outputs, config.n_inputs)
    if sizes != (1, 1) and "--ros-args" in cmd:   # as `neuro-mrac run` starts its nodes
        cmd += ["-p", f"n_outputs:={sizes[0]}", "-p", f"n_inputs:={sizes[1]}"]
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise UsageError(f"--domain-id {args.domain_id}: must be within 0-232")
    spec = Spec.of(p, *sizes)
    need = spec.samples_needed()
    if spec.samples < need:
        raise UsageError(f"{args.config}: the run is {spec.samples} samples, the check needs "
                         f"{need} (raise duration)")
    lock = DomainLock(args.domain_id)
    try:
        results, measured = ContractCheck(spec, cmd, lock.domain, args.ready_timeout).run()
    finally:
        lock.release()
    failed = [r for r in results if not r.ok]
    for r in results:
        print(f"{'PASS' if r.ok else 'FAIL'} {r.name}: {r.detail}", flush=True)
    print(f"check-plant: {len(results) - len(failed)}/{len(results)} clauses passed "
          f"({spec.mode})", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(
            {"mode": spec.mode, "ok": not failed, "measured": measured,
             "clauses": [r.__dict__ for r in results]}, indent=2, default=str) + "\n")
    return EXIT_FAILED if failed else EXIT_OK
