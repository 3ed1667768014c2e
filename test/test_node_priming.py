"""What a node pays before sample 0, so that no sample pays it mid-run (realtime)."""

from __future__ import annotations

import subprocess
import sys

# numpy's np.median and np.percentile import numpy.ma on their first call (8-16 ms); the
# controller's dead-zone choice and /diagnostics' latency percentiles call them mid-run.
CHECK = """
import sys
import numpy as np
from neuro_mrac.nodes.priming import prime_numpy
before_prime = 'numpy.ma' in sys.modules
prime_numpy()
loaded = set(sys.modules)
np.median(np.ones((5, 2)), axis=0)
np.percentile(np.ones(7), 99)
np.linalg.lstsq(np.ones((9, 5)), np.ones(9), rcond=None)
print(before_prime, sorted(set(sys.modules) - loaded))
"""


def test_after_priming_no_median_percentile_or_lstsq_imports_a_module() -> None:
    out = subprocess.run([sys.executable, "-P", "-c", CHECK], capture_output=True,
                         text=True, check=True).stdout.split(maxsplit=1)
    # numpy.ma is not already imported by the node module itself (else the check says
    # nothing), and nothing is imported by the calls a realtime node makes mid-run
    assert out == ["False", "[]\n"] or out == ["False", "[]"], out
