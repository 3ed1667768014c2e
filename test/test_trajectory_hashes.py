"""The trajectory hashes a refactor is checked with are deterministic and see one bit."""

import json
import subprocess

import numpy as np
import pytest
from conftest import PYTHON, ROOT
from trajectory_hashes import FORMAT, signals_hash

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

SCRIPT = ROOT / "test" / "trajectory_hashes.py"
CONFIGS = ["config/example1.yaml", "config/example5.yaml"]


def hashes(*args):
    proc = subprocess.run([PYTHON, str(SCRIPT), "--no-graph", "--max-duration", "1", *CONFIGS,
                           *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    return proc


def test_same_code_same_hashes_and_a_parameter_changes_them(tmp_path):
    """two runs hash alike (--check passes); a changed seed makes every hash differ."""
    written = tmp_path / "hashes.json"
    first = hashes("--write", written)
    assert first.returncode == 0, first.stderr
    doc = json.loads(written.read_text())
    assert doc["format"] == FORMAT and doc["environment"]["kernel"] in ("c", "numpy")
    assert sorted(doc["hashes"]) == CONFIGS
    assert len(set(doc["hashes"].values())) == 2
    again = hashes("--check", written)
    assert again.returncode == 0, again.stderr
    assert "2 same, 0 differ" in again.stderr
    changed = hashes("--check", written, "-p", "seed:=1")
    assert changed.returncode == 1, changed.stderr
    assert "0 same, 2 differ" in changed.stderr
    assert all(f"DIFFERS  {c}" in changed.stderr for c in CONFIGS)


def test_a_file_of_another_duration_is_refused(tmp_path):
    """hashes of another --max-duration are not compared: a one-line error, exit 2."""
    written = tmp_path / "hashes.json"
    assert hashes("--write", written).returncode == 0
    doc = json.loads(written.read_text())
    doc["max_duration_s"] = 2.0
    written.write_text(json.dumps(doc))
    proc = hashes("--check", written)
    assert proc.returncode == 2
    assert "written with --max-duration 2.0" in proc.stderr.strip().splitlines()[-1]


SIGNALS = {"plant/output": np.linspace(-1.0, 1.0, 12).reshape(6, 2),
           "reference": np.full((6, 3), np.nan)}


@pytest.mark.parametrize("change", ["last_bit", "shape", "name", "sample_time"])
def test_the_hash_sees_one_bit(change):
    """one ulp of a signal or of the sample time, one row more, a renamed topic: a new hash."""
    other = {k: v.copy() for k, v in SIGNALS.items()}
    dt = 0.01
    if change == "last_bit":
        other["plant/output"][3, 1] = np.nextafter(other["plant/output"][3, 1], np.inf)
    elif change == "shape":
        other["plant/output"] = np.vstack([other["plant/output"], other["plant/output"][:1]])
    elif change == "name":
        other["plant/input"] = other.pop("plant/output")
    else:
        dt = np.nextafter(0.01, 1.0)
    assert signals_hash(other, dt) != signals_hash(SIGNALS, 0.01)


def test_the_hash_ignores_a_nans_payload():
    """a NaN is a row never produced: its bit pattern does not change the hash."""
    other_nan = np.frombuffer(np.uint64(0x7FF8000000000001).tobytes(), dtype=np.float64)[0]
    assert np.isnan(other_nan)
    other = {k: v.copy() for k, v in SIGNALS.items()}
    other["reference"][2, 0] = other_nan
    assert other["reference"].tobytes() != SIGNALS["reference"].tobytes()
    assert signals_hash(other, 0.01) == signals_hash(SIGNALS, 0.01)
