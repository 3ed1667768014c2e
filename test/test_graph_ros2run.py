"""The `ros2 run` lookup on the installed tree: prefix, launcher, module."""

import json
import os
import signal
import subprocess
import sys

import pytest
from conftest import CONFIGS, ros_env, wait_node_up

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


def test_installed_container_runs_the_loop_under_ros2_run(domain, tmp_path):
    """`ros2 run neuro_mrac container` hosts every loop node in one process: the run
    completes on autostart, and each node, then the container, prints its stats on SIGINT."""
    from conftest import PlantWatch

    exe = os.path.join(prefix(), "lib", "neuro_mrac", "container")
    config = os.path.join(os.path.dirname(__file__), "..", "config", "example1.yaml")
    watch = PlantWatch(domain)
    proc = subprocess.Popen([exe, "--ros-args", "--params-file", config,
                             "-p", "plant_sim:autostart:=true", "-p", "duration:=0.5"],
                            cwd=tmp_path, env=installed_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        done = watch.wait_status(lambda s: s.get("done"), timeout=60, what="the run's end")
    finally:
        watch.close()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert done["produced"] == 500 and done["failure"] is None, done
    stats = {s["node"]: s for s in (json.loads(ln[len(STATS_PREFIX):])
                                    for ln in out.splitlines() if ln.startswith(STATS_PREFIX))}
    assert set(stats) == {*LOOP, "container"}, sorted(stats)
    assert stats["container"]["hosts"] and set(stats["container"]["hosts"]) == set(LOOP)
    assert all(stats[n]["next_sample"] == 500 and stats[n]["failure"] is None
               for n in LOOP if n != "plant_sim"), stats
    assert stats["plant_sim"]["samples"] == 500 and stats["plant_sim"]["safe_stop"]


@pytest.mark.parametrize("args, what", [
    (["controller", "no_such_node"], "no_such_node"),
    (["controller", "--ros-args", "-p", "controller:no_such_knob:=1"], "no_such_knob"),
])
def test_installed_container_refuses_bad_input_in_one_line(args, what, domain, tmp_path):
    """an unknown node, or a parameter its node does not know: one line, exit 2."""
    exe = os.path.join(prefix(), "lib", "neuro_mrac", "container")
    proc = subprocess.run([exe, *args], cwd=tmp_path, env=installed_env(domain),
                          capture_output=True, text=True, timeout=60)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and what in lines[0] and "container" in lines[0], proc.stderr


def test_a_mimo_params_file_alone_sizes_every_node_or_it_refuses_in_one_line(domain, tmp_path):
    """Example 6 without `n_outputs`/`n_inputs` in `/**`: the nodes whose parameters carry
    the sizes refuse them in one line (exit 2). (With them, the README runs the whole
    graph from the file: test_readme_commands.)"""
    text = (CONFIGS / "example6.yaml").read_text()
    assert "    n_outputs: 2" in text and "    n_inputs: 2" in text
    unsized = tmp_path / "example6_unsized.yaml"
    # with a designer's A for both outputs (the config leaves it to the block)
    unsized.write_text("\n".join(ln for ln in text.splitlines()
                                 if not ln.lstrip().startswith(("n_outputs:", "n_inputs:")))
                       + "\naugmented_output:\n  ros__parameters:\n"
                         "    A: [0.98, 0.0, 0.0, 0.98]\n")
    p = prefix()
    cases = {  # node, config, extra arguments -> what its one line must say
        ("plant_sim", unsized, ()): "has n = 2 outputs and r = 2 inputs; the node was "
                                    "started with n_outputs = 1",
        ("reference_model", unsized, ()): "'yd0' has 2 entries; the plant has 1 output",
        ("augmented_output", unsized, ()): "'A' is 2 x 2; eq 4 needs it n x n = 1 x 1",
    }
    procs = {case: subprocess.Popen(
        [os.path.join(p, "lib", "neuro_mrac", case[0]), "--ros-args", "--params-file",
         str(case[1]), *case[2]], cwd=tmp_path, env=installed_env(domain),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for case in cases}
    for case, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert proc.returncode == 2 and len(lines) == 1, (case[0], out, err)
        assert lines[0].startswith(f"{case[0]}: error: ") and cases[case] in lines[0], lines


def test_the_sensitivity_node_refuses_a_horizon_in_one_line(domain, tmp_path):
    """horizon > 1 runs in process only: the sensitivity node says so in one line, exit 2,
    rather than publishing a payload its topic's layout does not describe."""
    exe = os.path.join(prefix(), "lib", "neuro_mrac", "sensitivity")
    proc = subprocess.run([exe, "--ros-args", "-p", "horizon:=30"], cwd=tmp_path,
                          env=installed_env(domain), capture_output=True, text=True,
                          timeout=120)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith("sensitivity: error: horizon 30: a horizon > 1 runs in "
                               "process only"), lines
