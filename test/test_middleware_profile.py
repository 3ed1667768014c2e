"""Every participant of the package runs with its Fast DDS profile: no type propagation."""

import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from conftest import CONFIGS, ros_env

from neuro_mrac.nodes.middleware import FASTDDS_PROFILE, PROFILE_VARS, use_middleware_profile

NS = {"f": "http://www.eprosima.com"}


def _participant_properties(path: str) -> dict[str, str]:
    root = ET.parse(path).getroot()
    (default,) = [p for p in root.iterfind(".//f:participant", NS)
                  if p.get("is_default_profile") == "true"]
    return {p.findtext("f:name", namespaces=NS): p.findtext("f:value", namespaces=NS)
            for p in default.iterfind(".//f:property", NS)}


def test_the_profile_turns_type_propagation_off(tmp_path):
    """the file Fast DDS is pointed at: the default participant propagates no type info."""
    env: dict[str, str] = {}
    use_middleware_profile(env)
    path = env[PROFILE_VARS[0]]
    assert _participant_properties(path) == {"fastdds.type_propagation": "disabled"}
    mine = {PROFILE_VARS[0]: str(tmp_path / "users.xml")}
    use_middleware_profile(mine)                      # a file the user chose is kept
    assert mine == {PROFILE_VARS[0]: str(tmp_path / "users.xml")}


@pytest.mark.ros
def test_the_profiles_participant_settings_reach_the_participant(tmp_path, domain):
    """rmw_fastrtps builds the node's participant from the profile's default participant:
    with the property set to a value Fast DDS refuses, the node cannot create it, and
    says so in one line (exit 1)."""
    bad = tmp_path / "bad.xml"
    bad.write_text(FASTDDS_PROFILE.replace("<value>disabled</value>", "<value>bogus</value>"))
    exe = os.path.join(sys.prefix, "lib", "neuro_mrac", "identifier")
    r = subprocess.run([exe, "--ros-args", "--params-file", str(CONFIGS / "example1.yaml")],
                       env=ros_env(domain, **{PROFILE_VARS[0]: str(bad)}), cwd=tmp_path,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    ours = [ln for ln in r.stderr.splitlines() if ln.startswith("identifier: ")]
    assert len(ours) == 1 and "the middleware could not create the node" in ours[0], r.stderr
    assert "failed to create participant" in ours[0] and "Traceback" not in r.stderr
