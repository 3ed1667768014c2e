"""``ContractCheck``: run the plant command against the clauses of the plant contract."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from neuro_mrac.plant_contract.clauses import Clauses
from neuro_mrac.plant_contract.plant import PlantProcess
from neuro_mrac.plant_contract.probe import Probe
from neuro_mrac.plant_contract.spec import Result, Spec

__all__ = ["ContractCheck"]


class ContractCheck:
    """Starts the plant on its own domain (discovery on this host only), checks, stops it."""

    def __init__(self, spec: Spec, cmd: list[str], domain: int, ready_timeout: float) -> None:
        self.spec, self.cmd, self.domain, self.ready_timeout = spec, cmd, domain, ready_timeout

    def run(self) -> tuple[list[Result], dict[str, Any]]:
        """Start the plant, check every clause, stop the plant: (results, measured)."""
        logs = Path(tempfile.mkdtemp(prefix="neuro_mrac-check-plant-"))
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
        env.pop("ROS_STATIC_PEERS", None)
        os.environ.update(ROS_DOMAIN_ID=str(self.domain),
                          ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        plant = PlantProcess(self.cmd, env, logs)
        probe = Probe(self.domain, realtime_ts=(self.spec.sample_time
                                                if self.spec.mode == "realtime" else 0.0),
                      sizes=(self.spec.n_outputs, self.spec.n_inputs))
        clauses = Clauses(self.spec, probe, plant, self.ready_timeout)
        try:
            clauses.run_all()
        finally:
            probe.close()
            plant.stop()
            plant.close_logs()
        if any(not r.ok for r in clauses.results):
            clauses.measured["plant_stderr_tail"] = plant.stderr_tail()
            print(f"check-plant: plant logs in {logs}", file=sys.stderr)
        return clauses.results, clauses.measured
