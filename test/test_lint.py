"""The standard package checks of a ROS 2 Python package: style, docstrings, package.xml."""

import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def ruff() -> list[str]:
    exe = shutil.which("ruff", path=str(Path(sys.executable).parent)) or shutil.which("ruff")
    if exe is None:
        pytest.skip("ruff is not installed (pip install '.[test]')")
    return [exe]


def test_style_and_docstrings():
    """ruff (pycodestyle, pyflakes, pep257 docstrings, import order) finds nothing."""
    out = subprocess.run([*ruff(), "check", "--no-cache", "neuro_mrac", "test", "bench",
                          "setup.py"], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_package_xml_format3_and_dependencies():
    """package.xml is well-formed format 3, ament_python, and names what setup.py imports."""
    root = ET.parse(ROOT / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == "neuro_mrac"
    assert root.findtext("export/build_type") == "ament_python"
    deps = {e.text for e in root if e.tag.endswith("depend")}
    assert {"rclpy", "std_msgs", "python3-numpy"} <= deps
    assert (ROOT / "resource" / "neuro_mrac").exists()


# Import name -> its rosdep key; None: no key exists, package.xml names the pip package.
ROSDEP_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml",
               "matplotlib": "python3-matplotlib", "rclpy": "rclpy", "std_msgs": "std_msgs",
               "rcl_interfaces": "rcl_interfaces", "ament_index_python": "ament_index_python",
               "lifecycle_msgs": "lifecycle_msgs", "diagnostic_msgs": "diagnostic_msgs",
               "mcap": None, "distributed": None,
               "pymodbus": "python3-pymodbus", "serial": "python3-serial"}


def test_package_xml_names_every_runtime_import():
    """each third-party module the package imports is a dependency in package.xml."""
    import ast

    imported: set[str] = set()
    for path in (ROOT / "neuro_mrac").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                imported.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imported.add(node.module.split(".")[0])
    third_party = imported - set(sys.stdlib_module_names) - {"neuro_mrac", "__future__"}
    assert third_party <= set(ROSDEP_KEYS), third_party - set(ROSDEP_KEYS)
    text = (ROOT / "package.xml").read_text()
    root = ET.parse(ROOT / "package.xml").getroot()
    exec_deps = {e.text for e in root if e.tag in ("exec_depend", "depend")}
    for module in third_party:
        key = ROSDEP_KEYS[module]
        assert (key in exec_deps) if key else (f"pip package {module}" in text), module
    test_deps = {e.text for e in root if e.tag == "test_depend"}
    assert not {"ament_copyright", "ament_flake8", "ament_pep257"} & test_deps  # none used


def test_version_is_one_truth():
    """the package version in package.xml, setup.py and the module agree."""
    import neuro_mrac

    xml_version = ET.parse(ROOT / "package.xml").getroot().findtext("version")
    assert f"version='{xml_version}'" in (ROOT / "setup.py").read_text()
    assert neuro_mrac.__version__ == xml_version
