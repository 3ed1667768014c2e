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


def test_version_is_one_truth():
    """the package version in package.xml, setup.py and the module agree."""
    import neuro_mrac

    xml_version = ET.parse(ROOT / "package.xml").getroot().findtext("version")
    assert f"version='{xml_version}'" in (ROOT / "setup.py").read_text()
    assert neuro_mrac.__version__ == xml_version
