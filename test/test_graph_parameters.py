"""A spinning loop node serves its ROS parameter services (``ros2 param`` works on it)."""

import json
import subprocess
import sys

import pytest
from conftest import CONFIGS, PYTHON, ROOT, ros_env

QUERY = """
import json, sys, rclpy
from rcl_interfaces.srv import GetParameters, ListParameters
rclpy.init()
node = rclpy.create_node("param_query")
out = []
for srv, req in ((ListParameters, ListParameters.Request()),
                 (GetParameters, GetParameters.Request(names=["A", "mode"]))):
    name = "/augmented_output/" + ("list_parameters" if srv is ListParameters
                                   else "get_parameters")
    client = node.create_client(srv, name)
    assert client.wait_for_service(timeout_sec=20), name
    future = client.call_async(req)
    rclpy.spin_until_future_complete(node, future, timeout_sec=5)
    assert future.done(), "no answer from " + name
    out.append(future.result())
names = out[0].result.names
a, mode = out[1].values
print(json.dumps([list(names), list(a.double_array_value), mode.string_value]))
"""


@pytest.mark.parametrize("process", [["neuro_mrac.nodes.augmented_output"],
                                     ["neuro_mrac.nodes.container", "augmented_output",
                                      "controller"]], ids=["own", "composed"])
def test_node_answers_parameter_services(process, domain):
    """list_parameters and get_parameters are answered while the node waits for samples,
    in its own process or beside another node in a container."""
    node = subprocess.Popen([PYTHON, "-m", *process, "--ros-args",
                             "--params-file", str(CONFIGS / "example1.yaml")], cwd=ROOT,
                            env=ros_env(domain), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        res = subprocess.run([sys.executable, "-c", QUERY], cwd=ROOT, env=ros_env(domain),
                             capture_output=True, text=True, timeout=60)
    finally:
        node.send_signal(2)
        node.communicate(timeout=10)
    assert res.returncode == 0, res.stderr
    names, a, mode = json.loads(res.stdout)
    assert {"A", "B", "mode", "stall_timeout"} <= set(names)
    assert a == [0.01] and mode == "lockstep"
