"""Every process of a run imports the installed package, whatever the working directory.

A copy of the source tree with a marker edit stands where a user runs from (the
repository root, as the README says): importing the copy would leave a marker
file. Started from there, ``neuro-mrac run`` and every node it starts still run
the installed code; ``python`` started there without ``-P`` would import the copy.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import CONFIGS, SOURCE, installed_differs, ros_env

import neuro_mrac

MARKER = '''
import os as _os
open(_os.path.join(_os.path.dirname(__file__), "..", f"imported-by-{_os.getpid()}"), "w").close()
'''


@pytest.fixture
def shadow_tree(tmp_path):
    """tmp_path/repo: a config dir and a neuro_mrac/ whose import drops a marker file."""
    repo = tmp_path / "repo"
    shutil.copytree(SOURCE, repo / "neuro_mrac", ignore=shutil.ignore_patterns("__pycache__"))
    init = repo / "neuro_mrac" / "__init__.py"
    init.write_text(init.read_text() + MARKER)
    shutil.copytree(CONFIGS, repo / "config")
    return repo


def markers(repo: Path) -> list[str]:
    return sorted(p.name for p in repo.glob("imported-by-*"))


def test_the_tests_import_the_installed_package():
    """the test process itself is not on the source tree (unless the install is editable)."""
    where = Path(neuro_mrac.__file__).resolve().parent
    editable = installed_differs() is None and where == SOURCE.resolve()
    assert editable or where.is_relative_to(Path(sys.prefix).resolve()), where
    from neuro_mrac.core import mlp  # every module, the kernel's too (no source-tree .so)
    assert editable or Path(mlp.__file__).resolve().is_relative_to(where)


def test_a_copy_in_the_working_directory_is_imported_without_safe_path(shadow_tree):
    """the control: a plain ``python -c`` started there does import the copy."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONSAFEPATH", "PYTHONPATH")}
    subprocess.run([sys.executable, "-c", "import neuro_mrac"], cwd=shadow_tree, env=env,
                   check=True, timeout=60)
    assert len(markers(shadow_tree)) == 1


@pytest.mark.ros
def test_run_from_a_shadowing_source_tree_runs_the_installed_code(shadow_tree, domain):
    env = {k: v for k, v in ros_env(domain).items() if k != "PYTHONSAFEPATH"}
    exe = Path(sys.prefix) / "bin" / "neuro-mrac"
    run = subprocess.run([str(exe), "run", "config/example1.yaml", "--duration", "0.2",
                          "--no-bag", "--domain-id", str(domain), "--quiet", "--json", "-"],
                         cwd=shadow_tree, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr + run.stdout[-3000:]
    assert '"ok": true' in run.stdout
    assert markers(shadow_tree) == [], "a process of the run imported the source copy"
    # and each node, started by hand from there as ros2 run would, too
    launcher = Path(sys.prefix) / "lib" / "neuro_mrac" / "identifier"
    probe = subprocess.run([str(launcher), "--ros-args", "-p", "hidden:=0"], cwd=shadow_tree,
                           env=env, capture_output=True, text=True, timeout=60)
    assert probe.returncode == 2 and "hidden" in probe.stderr, probe.stderr
    assert markers(shadow_tree) == []
