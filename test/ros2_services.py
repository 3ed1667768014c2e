"""What the ros2 CLI does, through the same standard services and topics (no ros2cli here).

    ros2_services.py param set NODE NAME VALUE      # rcl_interfaces/srv/SetParameters
    ros2_services.py param get NODE NAME            # rcl_interfaces/srv/GetParameters
    ros2_services.py lifecycle set NODE TRANSITION  # lifecycle_msgs/srv/ChangeState
    ros2_services.py lifecycle get NODE             # lifecycle_msgs/srv/GetState
    ros2_services.py echo TOPIC --count N           # /diagnostics or /rosout, N messages
    ros2_services.py shell                          # the commands above, one a line on stdin

``shell`` answers each line with its JSON line (and ``ready`` once up): one process, so a
test pays rclpy's start-up and the service discovery once.

VALUE is read as YAML, as ``ros2 param set`` reads it. Each command prints what ros2cli
prints ("Set parameter successful", "Setting parameter failed: <reason>", "Transitioning
successful", the state label) and, on its last line, one JSON object a test can read.
Exit 0 when the request succeeded, 1 when it was refused, 2 when no answer came.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import yaml

TIMEOUT_S = 20.0


def _value(v: Any) -> Any:
    from rcl_interfaces.msg import ParameterType, ParameterValue
    if isinstance(v, bool):
        return ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=v)
    if isinstance(v, int):
        return ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=v)
    if isinstance(v, float):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=v)
    if isinstance(v, list) and all(isinstance(x, int | float) for x in v):
        return ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                              double_array_value=[float(x) for x in v])
    return ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(v))


def _plain(pv: Any) -> Any:
    kind = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
            7: "integer_array_value", 8: "double_array_value"}.get(pv.type)
    if kind is None:
        return None
    value = getattr(pv, kind)
    return list(value) if kind.endswith("array_value") else value


def call(node: Any, srv: Any, name: str, request: Any) -> Any:
    import rclpy
    client = node.create_client(srv, name)
    if not client.wait_for_service(timeout_sec=TIMEOUT_S):
        print(f"no service {name} within {TIMEOUT_S:g} s", file=sys.stderr)
        sys.exit(2)
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=TIMEOUT_S)
    if not future.done():
        print(f"no answer from {name} within {TIMEOUT_S:g} s", file=sys.stderr)
        sys.exit(2)
    return future.result()


def set_parameter(node: Any, target: str, name: str, value: Any) -> Any:
    """SetParameters on ``target`` (a node's full name): its one SetParametersResult."""
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    return call(node, SetParameters, f"{target.rstrip('/')}/set_parameters",
                SetParameters.Request(parameters=[Parameter(name=name, value=_value(value))])
                ).results[0]


def change_state(node: Any, target: str, transition: str) -> bool:
    """ChangeState on ``target`` by the transition's label (configure, activate, ...)."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    return call(node, ChangeState, f"{target.rstrip('/')}/change_state",
                ChangeState.Request(transition=Transition(label=transition))).success


def get_state(node: Any, target: str) -> str:
    """GetState on ``target``: the label of its lifecycle state."""
    from lifecycle_msgs.srv import GetState
    return call(node, GetState, f"{target.rstrip('/')}/get_state",
                GetState.Request()).current_state.label


def param(node: Any, args: argparse.Namespace) -> int:
    from rcl_interfaces.srv import GetParameters
    target = args.node.rstrip("/")
    if args.op == "set":
        res = set_parameter(node, target, args.name, yaml.safe_load(args.value))
        print("Set parameter successful" if res.successful else
              f"Setting parameter failed: {res.reason}")
        print(json.dumps({"successful": res.successful, "reason": res.reason}))
        return 0 if res.successful else 1
    res = call(node, GetParameters, f"{target}/get_parameters",
               GetParameters.Request(names=[args.name]))
    value = _plain(res.values[0]) if res.values else None
    print(f"Parameter value is: {value}")
    print(json.dumps({"value": value}))
    return 0


def lifecycle(node: Any, args: argparse.Namespace) -> int:
    if args.op == "set":
        ok = change_state(node, args.node, args.transition)
        print("Transitioning successful" if ok else "Transitioning failed")
        print(json.dumps({"success": ok}))
        return 0 if ok else 1
    label = get_state(node, args.node)
    print(label)
    print(json.dumps({"label": label}))
    return 0


def echo(node: Any, args: argparse.Namespace) -> int:
    import rclpy
    got: list[dict[str, Any]] = []
    if args.topic.endswith("diagnostics"):
        from diagnostic_msgs.msg import DiagnosticArray

        def on(msg: Any) -> None:
            for st in msg.status:
                got.append({"name": st.name, "level": st.level[0], "message": st.message,
                            "hardware_id": st.hardware_id,
                            "values": {kv.key: kv.value for kv in st.values}})
        node.create_subscription(DiagnosticArray, args.topic, on, 100)
    else:
        from rcl_interfaces.msg import Log

        def on(msg: Any) -> None:
            got.append({"name": msg.name, "level": msg.level, "msg": msg.msg})
        node.create_subscription(Log, args.topic, on, 1000)
    deadline = time.monotonic() + args.timeout
    while len(got) < args.count and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    for m in got:
        print(json.dumps(m))
    print(json.dumps({"received": len(got)}))
    return 0 if len(got) >= args.count else 1


def shell(node: Any, parser: argparse.ArgumentParser) -> int:
    import contextlib
    import io
    import shlex
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        if not line.strip():
            continue
        args = parser.parse_args(shlex.split(line))
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            COMMANDS[args.command](node, args)
        print(out.getvalue().splitlines()[-1], flush=True)
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    pa = sub.add_parser("param")
    pa.add_argument("op", choices=("set", "get"))
    pa.add_argument("node")
    pa.add_argument("name")
    pa.add_argument("value", nargs="?")
    lc = sub.add_parser("lifecycle")
    lc.add_argument("op", choices=("set", "get"))
    lc.add_argument("node")
    lc.add_argument("transition", nargs="?")
    ec = sub.add_parser("echo")
    ec.add_argument("topic")
    ec.add_argument("--count", type=int, default=1)
    ec.add_argument("--timeout", type=float, default=TIMEOUT_S)
    sub.add_parser("shell")
    args = p.parse_args()
    import rclpy
    rclpy.init()
    node = rclpy.create_node(f"ros2_services_{args.command}")
    try:
        if args.command == "shell":
            return shell(node, p)
        return COMMANDS[args.command](node, args)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


COMMANDS = {"param": param, "lifecycle": lifecycle, "echo": echo}

if __name__ == "__main__":
    sys.exit(main())
