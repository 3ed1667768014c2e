"""The `ros2 run` lookup on the installed tree: prefix, launcher, module."""

import os
import signal
import subprocess
import sys

import pytest
from conftest import ros_env, wait_node_up

from neuro_mrac import registry
from neuro_mrac.nodes.process import STATS_PREFIX

EXES = tuple(registry.EXECUTABLES)
LOOP = registry.LOOP_NODES

pytestmark = pytest.mark.ros


def prefix():
    from ament_index_python.packages import get_package_prefix
    old = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = sys.prefix
    try:
        return get_package_prefix("neuro_mrac")
    finally:
        if old is None:
            del os.environ["AMENT_PREFIX_PATH"]
        else:
            os.environ["AMENT_PREFIX_PATH"] = old


def installed_env(domain):
    """No PYTHONPATH: the launcher must find the installed package on its own."""
    env = ros_env(domain)
    env.pop("PYTHONPATH", None)
    return env


def test_every_executable_is_where_ros2_run_looks():
    p = prefix()
    assert os.path.realpath(p) == os.path.realpath(sys.prefix)
    for exe in EXES:
        path = os.path.join(p, "lib", "neuro_mrac", exe)
        assert os.path.isfile(path) and os.access(path, os.X_OK), path


def test_installed_loop_nodes_run_and_reject_unknown_parameters(domain, tmp_path):
    """Each launcher starts its node from the installed tree (it validates its parameters)."""
    p = prefix()
    procs = {exe: subprocess.Popen(
        [os.path.join(p, "lib", "neuro_mrac", exe), "--ros-args", "-p", "no_such_knob:=1"],
        cwd=tmp_path, env=installed_env(domain), stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True) for exe in LOOP}
    for exe, proc in procs.items():
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 2, (exe, out, err)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "no_such_knob" in lines[0] and exe in lines[0], (exe, err)


def test_installed_node_spins_and_reports_on_sigint(domain, tmp_path):
    """A node started exactly as `ros2 run` would runs until SIGINT, then prints its stats."""
    exe = os.path.join(prefix(), "lib", "neuro_mrac", "identifier")
    config = os.path.join(os.path.dirname(__file__), "..", "config", "paper", "example1.yaml")
    proc = subprocess.Popen([exe, "--ros-args", "--params-file", config], cwd=tmp_path,
                            env=installed_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_node_up(domain, "identifier", proc, env=installed_env(domain))
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    stats = [ln for ln in out.splitlines() if ln.startswith(STATS_PREFIX)]
    assert len(stats) == 1 and '"node": "identifier"' in stats[0]
