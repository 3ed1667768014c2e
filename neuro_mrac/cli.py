"""The ``neuro-mrac`` command.

Each subcommand lives in its own module exposing ``add_arguments(parser)`` and
``main(args) -> int`` (or the function named after a colon, ``module:function``,
where the module's ``main`` is a node's ``ros2 run`` entry point); this file
only wires them up. Exit codes (``neuro_mrac.errors``): 0 success, 1 the run
failed (diverged, a node died, data lost), 2 bad input (config, bag, arguments),
130 interrupted (``neuro-mrac run``: 143 on SIGTERM).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from neuro_mrac import __version__
from neuro_mrac.errors import EXIT_INTERRUPTED, EXIT_USAGE, UsageError

# name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("neuro_mrac.simulate", "run the closed loop in one process (no ROS)"),
    "sweep": ("neuro_mrac.sweep", "run `sim` over several seeds on all cores"),
    "run": ("neuro_mrac.orchestrator.cli", "start the ROS 2 node graph, run, record a bag, stop"),
    "bag": ("neuro_mrac.bag.cli", "inspect or recover a recorded bag"),
    "replay": ("neuro_mrac.nodes.replay:run", "republish a recorded bag on its topics"),
    "report": ("neuro_mrac.bag.report", "metrics and plots from a bag alone"),
    "check-plant": ("neuro_mrac.plant_contract.cli", "run the plant contract test against a node"),
    "rig-sim": ("neuro_mrac.hardware.rig_sim", "serve a simulated plant over Modbus or a "
                "serial line (rehearse the hardware swap)"),
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(
        prog="neuro-mrac",
        description="Online neuro-adaptive model-reference control "
                    "(Mehrabian & Menhaj, 2008) as a ROS 2 node graph.")
    parser.add_argument("--version", action="version", version=f"neuro-mrac {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (target, help_text) in COMMANDS.items():
        module_name, _, main_name = target.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name is None or not (module_name + ".").startswith(exc.name + "."):
                raise   # not the subcommand's own module (or its package) that is missing
            continue  # a subcommand not shipped in this build
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_main=getattr(module, main_name or "main"))
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``neuro-mrac``; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except UsageError as exc:
        print(f"neuro-mrac {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"neuro-mrac {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
