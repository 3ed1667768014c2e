"""The length of a run in samples, from its duration and sample time."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["samples_in_run"]


def samples_in_run(params: Mapping[str, Any]) -> int:
    """Samples in a run, y(0) .. y(N-1): ``duration / sample_time`` rounded, at least 1.

    ``params`` is any resolved parameter set holding ``duration`` and
    ``sample_time`` (a node's, or the orchestrator's section of a config).

    Examples
    --------
    >>> samples_in_run({"duration": 3.0, "sample_time": 1e-3})
    3000
    """
    return max(1, int(round(float(params["duration"]) / float(params["sample_time"]))))
