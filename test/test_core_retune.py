"""A dynamic parameter set while running (``retune``) is the value the block was built with.

``ros2 param set`` of a learning rate or momentum reaches the controller and the
identifier through ``retune`` (nodes.tuning). Retuned before sample 0, a loop must equal,
value for value, the loop whose blocks were built with those values: every sample of
every signal, for the single-output plant and the quadruple tank (n = r = 2), on
whichever kernel runs (the numpy pass runs this too).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from neuro_mrac.core import loop
from neuro_mrac.core.config import load_config

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

RATES = {"rate_a0": 0.05, "learning_rate": 0.04, "momentum": 0.2}


def _retuned_blocks(monkeypatch) -> None:
    built = loop.LoopBlocks.from_config

    def from_config(config):
        b = built(config)
        b.controller.retune({"rate_a0": RATES["rate_a0"], "momentum": RATES["momentum"]})
        b.identifier.retune({"learning_rate": RATES["learning_rate"],
                             "momentum": RATES["momentum"]})
        return b
    monkeypatch.setattr(loop.LoopBlocks, "from_config", staticmethod(from_config))


@pytest.mark.parametrize("stem, duration", [("example1", 1.0), ("example6", 60.0)])
def test_a_retune_equals_the_blocks_built_with_its_values(stem, duration, monkeypatch):
    path = CONFIGS / f"{stem}.yaml"
    default = loop.run_loop(load_config(path, {"duration": duration}))
    built = loop.run_loop(load_config(path, {"duration": duration, **RATES}))
    _retuned_blocks(monkeypatch)
    retuned = loop.run_loop(load_config(path, {"duration": duration}))
    assert retuned.failure is None and built.failure is None
    for topic, want in built.signals.items():
        assert np.array_equal(retuned.signals[topic], want, equal_nan=True), topic
    # and the values change the run (the blocks learn past their warm-up with them)
    assert not np.array_equal(default.signals["plant/command"], built.signals["plant/command"],
                              equal_nan=True)
