"""Parameters that keep their word: the services ``ros2 param`` uses, on real node processes.

A structural parameter is read-only and its ``set`` refused with the reason; a dynamic
one is checked as a config value is, applied from the node's next sample, and recorded
(an event on graph/status, so in the bag, and in the summary); ``neuro-mrac report``
lists it.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, PYTHON, ROOT, Orchestrator, find_config, ros_env

from neuro_mrac.bag.reader import read_bag
from neuro_mrac.core.config import load_config
from neuro_mrac.core.identifier import Identifier

HERE = Path(__file__).resolve().parent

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

# Waits for the plant to pass sample AT, then makes each set in turn (services found
# beforehand, so each call costs only the node's service poll) and prints the results.
SETTER = """
import json, sys, time, rclpy
sys.path.insert(0, sys.argv[1])
from ros2_services import set_parameter
from rcl_interfaces.srv import SetParameters
from std_msgs.msg import Float64MultiArray
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac import topics
at, sets = int(sys.argv[2]), json.loads(sys.argv[3])
rclpy.init()
node = rclpy.create_node("param_setter")
for target in {t for t, _, _ in sets}:
    c = node.create_client(SetParameters, target + "/set_parameters")
    assert c.wait_for_service(timeout_sec=180), target   # the graph starting on a busy host
k = [-1]
node.create_subscription(Float64MultiArray, topics.PLANT_OUTPUT.name,
                         lambda m: k.__setitem__(0, int(m.data[0])),
                         qos_profile(topics.LOOP_QOS))
while k[0] < at:
    rclpy.spin_once(node, timeout_sec=0.05)
out = []
for target, name, value in sets:
    t0 = time.monotonic()
    r = set_parameter(node, target, name, value)
    out.append({"target": target, "name": name, "value": value, "ok": r.successful,
                "reason": r.reason, "took_s": time.monotonic() - t0, "plant_k": k[0]})
print(json.dumps(out))
"""


@pytest.mark.parametrize("process", [["neuro_mrac.nodes.augmented_output"],
                                     ["neuro_mrac.nodes.container", "augmented_output",
                                      "controller"]], ids=["own", "composed"])
def test_node_answers_parameter_services(process, domain):
    """list_parameters and get_parameters are answered while the node waits for samples,
    in its own process or beside another node in a container (the paper's Example 1,
    which states eq 4's A as a designer's choice)."""
    node = subprocess.Popen([PYTHON, "-m", *process, "--ros-args",
                             "--params-file", str(CONFIGS / "paper" / "example1.yaml")],
                            cwd=ROOT,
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


@pytest.mark.ros
@pytest.mark.parametrize("compose", [[], ["--compose"]], ids=["own", "composed"])
def test_a_set_while_running_is_checked_applied_from_a_sample_and_recorded(compose, domain,
                                                                           tmp_path):
    """read-only refused with its reason, a bad value refused, a rate applied at a recorded k,
    with every node in its own process or the loop nodes composed in one container.

    rate_a0 = 0 makes the controller's rate a_c(k) (controller/status) exactly 0 from the
    sample it applies at, and only from there; after switch-in it is > 0 at every sample
    (Example 1, seed 0, in process: 0 only at the switch-in sample itself).
    """
    at = 600   # past the controller's switch-in (sample 334 of Example 1, seed 0)
    sets = [["/controller", "hidden", 9], ["/controller", "sample_time", 0.002],
            ["/controller", "safe_command", 20.0], ["/controller", "rate_a0", "fast"],
            ["/controller", "rate_a0", 0.0],
            ["/neuro_mrac_run", "deadline_miss_budget", 0.2]]
    o = Orchestrator([find_config("example1"), "--duration", 5, *compose], domain, tmp_path)
    setter = subprocess.run([PYTHON, "-c", SETTER, str(HERE), str(at), json.dumps(sets)],
                            env=ros_env(domain), capture_output=True, text=True, timeout=300)
    rc = o.wait(300)
    assert setter.returncode == 0, setter.stderr[-3000:]
    results = json.loads(setter.stdout.splitlines()[-1])
    print("set took " + ", ".join(f"{r['name']} {r['took_s']:.3f} s" for r in results))
    hidden, ts, safe, word, rate, budget = results
    for r in (hidden, ts):
        assert not r["ok"] and f"'{r['name']}' is read-only" in r["reason"], r
        assert "Dynamic on controller: rate_a0" in r["reason"], r
    assert not safe["ok"] and "outside [u_min, u_max]" in safe["reason"], safe
    assert not word["ok"] and "must be a number" in word["reason"], word
    assert rate["ok"] and budget["ok"], (rate, budget)
    # served within the node's service poll (0.2 s) and scheduling on a loaded host
    assert all(r["took_s"] < 2.0 for r in results), results
    assert rc == 0, o.stderr
    s = o.summary()
    changes = s["parameter_changes"]
    ctrl = [c for c in changes if c["node"] == "controller"]
    assert len(ctrl) == 1 and ctrl[0]["name"] == "rate_a0", changes
    assert ctrl[0]["old"] == 0.3 and ctrl[0]["new"] == 0.0, ctrl
    k = ctrl[0]["k"]
    assert rate["plant_k"] <= k < s["samples"], (rate, k)
    assert s["deadline_miss_budget"] == 0.2
    assert any(c["node"] == "neuro_mrac_run" and c["name"] == "deadline_miss_budget"
               for c in changes), changes
    # the controller took it from sample k on, and not before
    st = read_bag(s["bag"]).topic("controller/status")
    order = np.argsort(st.k)
    ks, lr = np.asarray(st.k)[order], np.asarray(st.column("learning_rate"))[order]
    assert np.array_equal(ks, np.arange(s["samples"]))
    assert np.all(lr[k:] == 0.0) and np.flatnonzero(lr)[-1] == k - 1, lr[k - 3:k + 3]
    # the bag holds the event on graph/status, read with rosbags (not the project's reader)
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    with AnyReader([Path(s["bag"])],
                   default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        conns = [c for c in reader.connections if c.topic == "/graph/status"]
        events = [json.loads(reader.deserialize(raw, c.msgtype).data)
                  for c, _, raw in reader.messages(connections=conns)]
    recorded = [e for e in events if e.get("event") == "parameter" and
                e.get("node") == "controller"]
    assert recorded == [{"node": "controller", "event": "parameter", "k": k,
                         "name": "rate_a0", "old": 0.3, "new": 0.0}], recorded
    # and neuro-mrac report, from the bag alone, shows it
    rep = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "report", s["bag"], "--json",
                          str(tmp_path / "report.json")], env=ros_env(domain),
                         capture_output=True, text=True, timeout=120)
    assert rep.returncode == 0, rep.stderr
    assert (f"parameter set while running: controller rate_a0 = 0.0 (was 0.3) from sample "
            f"{k}") in rep.stdout, rep.stdout
    shown = json.loads((tmp_path / "report.json").read_text())["parameter_changes"]
    assert {"node": "controller", "k": k, "name": "rate_a0", "old": 0.3, "new": 0.0} in shown


@pytest.mark.ros
def test_a_run_override_reaches_a_node_whose_section_sets_it(domain, tmp_path):
    """`neuro-mrac run -p hidden:=7`: Example 1 with an identifier section saying 5 (a
    designer's size; the shipped config leaves it at the default), the node runs 7.

    rcl lets a params file's section for the node win over an unscoped `-p`; the
    orchestrator scopes each override to the node, so the node runs with the value the
    orchestrator counts with (the weights on the wire carry the hidden layer's size).
    """
    config = tmp_path / "example1.yaml"
    config.write_text(find_config("example1").read_text()
                      + "identifier:\n  ros__parameters:\n    hidden: 5\n")
    o = Orchestrator([config, "--duration", 0.3, "-p", "hidden:=7"], domain, tmp_path)
    assert o.wait(120) == 0, o.stderr
    weights = read_bag(o.summary()["bag"]).topic("identifier/weights")
    want = Identifier.from_params(load_config(CONFIGS / "example1.yaml", {"hidden": 7}).params(
        "identifier"), 0).weights_shapes[0]            # the hidden units and a skip unit
    assert weights.shapes["W1"] == want and want[0] == 8, (weights.shapes, want)
