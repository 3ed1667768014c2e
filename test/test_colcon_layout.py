"""`colcon build` produces the layout `ros2 run` expects, and its executables start."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import wait_node_up

from neuro_mrac import registry

ROOT = Path(__file__).resolve().parent.parent
NODES = tuple(registry.EXECUTABLES)


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent))
    if colcon is None:
        pytest.skip("colcon is not installed (pip install '.[test]')")
    ws = tmp_path_factory.mktemp("ws")
    (ws / "src").mkdir()
    # copy, not link: colcon writes build/ next to setup.py
    shutil.copytree(ROOT, ws / "src" / "neuro_mrac",
                    ignore=shutil.ignore_patterns(".venv", ".git", "build", "bags", "*.mcap",
                                                  "__pycache__", ".pytest_cache", "doc"))
    out = subprocess.run([colcon, "build"], cwd=ws, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    return ws / "install" / "neuro_mrac"


def test_layout(install):
    """executables under lib/neuro_mrac, the ament marker, package.xml and configs."""
    for exe in NODES + ("neuro-mrac",):
        path = install / "lib" / "neuro_mrac" / exe
        assert path.is_file() and os.access(path, os.X_OK), exe
    assert (install / "share" / "ament_index" / "resource_index" / "packages"
            / "neuro_mrac").is_file()
    assert (install / "share" / "neuro_mrac" / "package.xml").is_file()
    assert (install / "share" / "neuro_mrac" / "config" / "example1.yaml").is_file() or \
        not list((ROOT / "config").glob("example1.yaml"))


def test_installed_node_starts_and_stops_cleanly(install, tmp_path):
    """the colcon-installed identifier runs from the install tree and exits 0 on SIGINT."""
    site = next((install / "lib").glob("python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), ROS_DOMAIN_ID="231",
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    proc = subprocess.Popen([str(install / "lib" / "neuro_mrac" / "identifier"), "--ros-args",
                             "--params-file", str(ROOT / "config" / "paper" / "example1.yaml")],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_node_up(231, "identifier", proc, env=env)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert str(install) in subprocess.run(
        [sys.executable, "-c", "import neuro_mrac; print(neuro_mrac.__file__)"],
        env=env, capture_output=True, text=True, cwd=tmp_path).stdout
