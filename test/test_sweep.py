"""``neuro-mrac sweep``: several configs in one sweep, and the same runs on a dask cluster."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from neuro_mrac.core.metrics import SMOOTH_WINDOW, command_smoothness
from neuro_mrac.errors import UsageError
from neuro_mrac.sweep import sweep, sweep_many

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "config"
TWO = [CONFIGS / "example1.yaml", CONFIGS / "example2.yaml"]
# What differs between two runs of the same job: how long it took, not what it computed.
TIMING = {"wall_s", "samples_per_s"}


def cli(*args):
    return subprocess.run([sys.executable, "-m", "neuro_mrac.cli", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)


def numbers(result: dict) -> list[dict]:
    """Every run's summary without its timings, NaN as a string so it compares equal."""
    configs = result["configs"] if "configs" in result else [result]
    return [{"config": c["config"], "seed": r["seed"],
             **{k: ("nan" if isinstance(v, float) and math.isnan(v) else v)
                for k, v in r.items() if k not in TIMING}}
            for c in configs for r in c["runs"]]


def test_several_configs_give_one_json_entry_and_one_row_each(tmp_path):
    """two configs: {"configs": [{config, runs, median}, ...]} in the order given, one text
    row per config with its tracked, smooth and both counts, median and worst rmse, median
    and largest u TV."""
    js = tmp_path / "s.json"
    out = cli("sweep", *TWO, "--seeds", "0-1", "--duration", "1", "--jobs", "2", "--json", js)
    result = json.loads(js.read_text())
    assert [c["config"] for c in result["configs"]] == [str(p) for p in TWO]
    for c in result["configs"]:
        assert set(c) == {"config", "runs", "median"}
        assert [r["seed"] for r in c["runs"]] == [0, 1]
        assert c["median"]["seeds"] == 2
    both = sum(c["median"]["tracks_and_smooth"] for c in result["configs"])
    assert out.returncode == (0 if both == 4 else 1), out.stderr
    rows = out.stdout.strip().splitlines()[2:]
    assert len(rows) == 2
    for row, c in zip(rows, result["configs"], strict=True):
        runs, m = c["runs"], c["median"]
        fields = row.split()
        assert fields[0] == c["config"]
        assert fields[1:4] == [f"{m['tracks']}/2", f"{m['smooth']}/2",
                               f"{m['tracks_and_smooth']}/2"]
        assert m["tracks_and_smooth"] == sum(r["tracks"] and r["smooth"] for r in runs)
        assert float(fields[4]) == pytest.approx(m["rmse_last_third"], rel=1e-4)
        assert float(fields[5]) == pytest.approx(max(r["rmse_last_third"] for r in runs),
                                                 rel=1e-4)
        assert float(fields[6]) == pytest.approx(m["u_total_variation_per_s_last_third"],
                                                 rel=1e-4)
        assert float(fields[7]) == pytest.approx(
            max(r["u_total_variation_per_s_last_third"] for r in runs), rel=1e-4)


def test_one_config_keeps_the_single_config_json(tmp_path):
    """one config: the JSON is {config, runs, median} as before, with the per-seed table."""
    js = tmp_path / "s.json"
    out = cli("sweep", TWO[0], "--seeds", "3", "--duration", "0.5", "--json", js)
    result = json.loads(js.read_text())
    assert set(result) == {"config", "runs", "median"}
    assert [r["seed"] for r in result["runs"]] == [3]
    assert "median" in out.stdout


def test_an_unreachable_scheduler_is_one_line_exit_2():
    """--scheduler with an address nothing serves: one error line, exit 2, no traceback."""
    out = cli("sweep", TWO[0], "--seeds", "0", "--duration", "0.1",
              "--scheduler", "nonsense://127.0.0.1:1")
    assert out.returncode == 2
    assert "--scheduler nonsense://127.0.0.1:1: cannot connect" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_a_two_worker_local_cluster_gives_the_local_numbers():
    """runs sent to a LocalCluster of two worker processes on loopback equal local runs
    bit for bit (every summary number but the timings), and both workers ran some."""
    distributed = pytest.importorskip("distributed")
    seeds, duration = [0, 1], 1.0
    local = sweep_many(TWO, seeds, duration, jobs=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client, \
            distributed.get_task_stream(client) as stream:
        remote = sweep_many(TWO, seeds, duration, scheduler=cluster.scheduler_address)
        single = sweep(TWO[0], seeds, duration, scheduler=cluster.scheduler_address)
    assert numbers(remote) == numbers(local)
    assert numbers(single) == numbers({"configs": local["configs"][:1]})
    assert remote["configs"][0]["median"] == local["configs"][0]["median"]
    workers = {t["worker"] for t in stream.data if str(t["key"]).startswith("run_seed")}
    assert len(workers) == 2


def test_a_cluster_whose_workers_run_another_kernel_is_refused():
    """a worker on the other kernel (compiled vs numpy reference) would differ in the last
    bits: --scheduler refuses it in one line naming the worker, before any run."""
    distributed = pytest.importorskip("distributed")
    from neuro_mrac.core import kernel
    try:
        from neuro_mrac.core import _mlp_kernel  # noqa: F401  (is it built at all?)
    except ImportError:
        pytest.skip("the compiled kernel is not built: every worker runs the numpy reference")
    other, env = ("numpy", "numpy") if kernel.NAME == "c" else ("c", "")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  host="127.0.0.1", dashboard_address=None,
                                  env={"NEURO_MRAC_KERNEL": env}) as cluster:
        with pytest.raises(UsageError) as err:
            sweep(TWO[0], [0], 0.05, scheduler=cluster.scheduler_address)
    msg = str(err.value)
    assert f"runs kernel {other}" in msg and f"this process {kernel.NAME}" in msg
    assert "\n" not in msg


TS = 0.01
T = np.arange(3000) * TS


@pytest.mark.parametrize("name, u, smooth", [
    ("a slow sine", np.sin(0.5 * T), True),
    ("two steps across the range", np.where((T > 12) & (T < 25), 0.9, -0.9), True),
    ("the sine, alternating by 0.05 every sample", np.sin(0.5 * T)
     + 0.025 * (-1.0) ** np.arange(len(T)), False),
    ("a burst of 6-sample chatter in the last third", np.sin(0.5 * T)
     + np.where((T > 22) & (T < 24), 0.3 * np.sign(np.sin(2 * np.pi * T / (6 * TS))), 0.0),
     False),
    ("chatter smaller than a tenth of the span per second",
     0.001 * (-1.0) ** np.arange(len(T)), True),
])
def test_smooth_is_judged_from_the_command_itself(name, u, smooth):
    """smooth: u's total variation per second over the last third within max(5 x that of
    its SMOOTH_WINDOW-sample moving average, 0.1 x the actuator span per second); motion on
    the scale of a few samples counts, a reference's or a step's does not."""
    got = command_smoothness(u, TS, -1.0, 1.0)
    assert got["smooth"] == smooth, (name, got)
    u3 = u[len(u) - len(u) // 3:]
    tv = np.sum(np.abs(np.diff(u3))) / (len(u3) * TS)
    ma = np.convolve(u3, np.ones(SMOOTH_WINDOW) / SMOOTH_WINDOW, mode="valid")
    bound = max(5.0 * np.sum(np.abs(np.diff(ma))) / (len(u3) * TS), 0.1 * 2.0)
    assert got["u_tv_bound_per_s_last_third"] == pytest.approx(bound, rel=1e-9)
    assert got["u_tv_ratio_last_third"] == pytest.approx(tv / bound, rel=1e-9)


def test_smooth_for_several_inputs_is_every_input_smooth():
    """r = 2: the smooth input and the chattering one are judged apart; smooth is both."""
    u = np.column_stack([np.sin(0.5 * T), np.sin(0.5 * T) + 0.025 * (-1.0) ** np.arange(len(T))])
    got = command_smoothness(u, TS, [-1.0, -1.0], [1.0, 1.0])
    assert [i["smooth"] for i in got["inputs"]] == [True, False]
    assert not got["smooth"]
