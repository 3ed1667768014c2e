"""``neuro-mrac check-plant`` against the simulated plant (both modes) and broken plants."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import CONFIGS, ROOT, ros_env

pytestmark = pytest.mark.ros

RIG = CONFIGS / "example5_rig.yaml"
PLANT = [str(ROOT / ".venv" / "lib" / "neuro_mrac" / "plant_sim"), "--ros-args",
         "--params-file", str(RIG)]
BROKEN = [sys.executable, str(ROOT / "test" / "broken_plant.py")]


def check(domain: int, plant: list[str], tmp_path, mode: str | None = None, config=RIG
          ) -> tuple[int, dict, str]:
    """Run check-plant; (exit code, its JSON, its stdout)."""
    out = tmp_path / "check.json"
    cmd = [sys.executable, "-m", "neuro_mrac.cli", "check-plant", "--config", str(config),
           "--domain-id", str(domain), "--json", str(out)]
    if mode:
        cmd += ["--mode", mode]
    r = subprocess.run(cmd + ["--", *plant], cwd=tmp_path, env=ros_env(domain),
                       capture_output=True, text=True, timeout=60)
    return r.returncode, json.loads(out.read_text()), r.stdout + r.stderr


def verdicts(result: dict) -> dict[str, bool]:
    return {c["name"]: c["ok"] for c in result["clauses"]}


@pytest.mark.parametrize("mode", [
    "lockstep", pytest.param("realtime", marks=pytest.mark.realtime)])
def test_simulated_plant_honours_the_contract(safety_domain, tmp_path, mode):
    config, plant = RIG, PLANT
    if mode == "realtime":   # Ts = 20 ms: a sample time with margin on a loaded host
        config = tmp_path / "rig_20ms.yaml"
        config.write_text(RIG.read_text().replace("sample_time: 0.001", "sample_time: 0.02"))
        assert "sample_time: 0.02" in config.read_text()
        plant = [*PLANT[:-1], str(config)]
    rc, res, text = check(safety_domain, plant, tmp_path, mode, config)
    assert rc == 0, text
    v = verdicts(res)
    assert all(v.values()) and res["mode"] == mode, text
    common = {"process", "ready", "quiet_before_start", "start", "limits", "rejects_invalid",
              "watchdog", "resume", "status", "safe_stop"}
    assert common <= set(v), v
    assert ({"lockstep_steps", "waits_for_command"} if mode == "lockstep"
            else {"realtime_rate", "realtime_applies"}) <= set(v)
    wd = res["measured"]["watchdog"]
    # the rig config's watchdog is 0.2 s: engaged no earlier, and promptly after it
    assert 0.2 <= wd["applied_s"] <= 0.3 and 0.2 <= wd["report_s"] <= 0.3, wd
    assert text.count("PASS ") == len(v)


MIMO = """\
/**:
  ros__parameters:
    sample_time: 0.01
    duration: 5.0
    mode: lockstep
    u_min: [-5.0, -4.0]
    u_max: [5.0, 3.0]
    safe_command: [0.0, 1.0]
plant_sim:
  ros__parameters:
    model: decoupled
    channels: 2
    watchdog_timeout: 0.2
augmented_output:
  ros__parameters:
    A: [0.01, 0.0, 0.0, 0.01]
    B: [0.001, 0.0, 0.0, 0.001]
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, 0.5]
"""


def test_vector_plant_honours_the_contract_input_by_input(safety_domain, tmp_path):
    """a 2 x 2 plant (its sizes handed to it by check-plant): limits and safe_command per input."""
    config = tmp_path / "decoupled2.yaml"
    config.write_text(MIMO)
    plant = [PLANT[0], "--ros-args", "--params-file", str(config)]
    rc, res, text = check(safety_domain, plant, tmp_path, config=config)
    assert rc == 0, text
    assert all(verdicts(res).values()), text
    assert "applied as [5, 3] and [-5, -4]" in text, text
    assert "safe_command [0, 1]" in text, text


def test_plant_without_watchdog_or_safe_stop_fails(safety_domain, tmp_path):
    rc, res, text = check(safety_domain, BROKEN, tmp_path)
    assert rc == 1, text
    v = verdicts(res)
    # what it does right passes; what it lacks fails
    assert v["ready"] and v["start"] and v["lockstep_steps"] and v["limits"], text
    assert not v["watchdog"] and not v["safe_stop"], text
    assert "FAIL watchdog" in text and "FAIL safe_stop" in text


def test_plant_publishing_nan_fails(safety_domain, tmp_path):
    rc, res, text = check(safety_domain, BROKEN + ["--nan"], tmp_path)
    assert rc == 1
    v = verdicts(res)
    assert v["start"] and not v["lockstep_steps"], text
    assert "non_finite" in text


def test_no_plant_command_is_a_usage_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "check-plant", "--config",
                        str(RIG), "--"], cwd=tmp_path, env=ros_env(0), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "no plant command" in r.stderr


def test_the_realtime_rate_accepts_only_the_gaps_the_plant_reports():
    """A sample missing from plant/output is a deadline miss if the plant's own resync
    reports it, and a lost message otherwise; a repeat is never accepted."""
    from neuro_mrac.plant_contract.clauses import rate_verdict
    ts = np.full(29, 0.02)
    ks = list(range(30))
    assert rate_verdict(ks, ts, 0.02, set())[:1] == (True,)
    gap = ks[:10] + ks[12:]
    ok, text, lost = rate_verdict(gap, ts[:27], 0.02, set())
    assert not ok and lost == {10, 11} and "2 samples missing" in text
    ok, text, lost = rate_verdict(gap, ts[:27], 0.02, {10, 11})
    assert ok and not lost and "2 samples the plant resynchronised over" in text
    assert not rate_verdict(gap, ts[:27], 0.02, {10})[0]
    assert not rate_verdict(ks[:5] + [4] + ks[5:], ts, 0.02, set())[0]
    assert not rate_verdict(ks, np.full(29, 0.03), 0.02, set())[0]
