"""``neuro-mrac replay BAG``: republish a recorded bag on its topics (in this process).

Timed by the recorded receive times scaled by ``--rate``, or with ``--lockstep``
sample by sample, each sample waiting for ``--await-topic`` to answer it. The
node itself lives in :mod:`neuro_mrac.nodes.replay` (also ``ros2 run neuro_mrac
replay``); rclpy is imported only when a replay starts.
"""

from __future__ import annotations

import argparse

from neuro_mrac.nodes.replay import add_replay_arguments


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac replay``."""
    add_replay_arguments(parser)


def main(args: argparse.Namespace) -> int:
    """Run the replay; 0 done, 1 an answer or a subscriber never came, 130 interrupted."""
    from neuro_mrac.nodes.replay import run

    return run(args)
