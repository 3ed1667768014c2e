"""A node's ROS parameters: declared from ``core.config.SCHEMA``, read once, resolved.

Each ``Param`` of the node's SCHEMA section becomes a declared parameter whose
descriptor carries its meaning, range and choices; every node also has the
plumbing parameters of :data:`PLUMBING_PARAMS`. An override the node does not
know is refused in one line (with the nearest known name).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import yaml

from neuro_mrac.core.config import did_you_mean, resolve
from neuro_mrac.core.schema import SCHEMA, SHARED
from neuro_mrac.errors import UsageError

__all__ = ["MAX_SPEEDUP", "PLUMBING_PARAMS", "SIZE_PARAMS", "declare_parameters",
           "descriptor", "given_value", "known_parameters", "node_sizes", "node_speedup",
           "per_input", "refuse_unknown_arguments"]

# Parameters of the node plumbing itself (not of the experiment), on every node.
PLUMBING_PARAMS: dict[str, tuple[Any, str]] = {
    "stall_timeout": (2.0, "seconds a lockstep sample may wait for its inputs before the "
                           "missing ones are logged"),
    # The orchestrator hands every node the sizes the config's plant declares
    # (core.sizes.plant_sizes); every topic field is sized by them (topics.py).
    "n_outputs": (1, "n, the plant's outputs: y, r, yd, ym, y_hat have n entries"),
    "n_inputs": (1, "r, the plant's inputs: u has r entries, dyhat_du is n x r"),
    # A slow simulated rig rehearsed faster than real time (`neuro-mrac run --speedup N`).
    "speedup": (1.0, "realtime against a simulated plant: N, the wall clock's period is "
                     "sample_time / N while the plant still steps sample_time per sample "
                     "(1: real time; plant_hw drives only a device that says it simulates "
                     "at N)"),
}
SIZE_PARAMS = ("n_outputs", "n_inputs")
MAX_SPEEDUP = 1000.0
# Declared by rclpy itself on every node.
RCLPY_PARAMS = frozenset({"use_sim_time", "start_type_description_service"})


def descriptor(name: str, param: Any):  # -> rcl_interfaces.msg.ParameterDescriptor
    """ParameterDescriptor for a core.config ``Param`` (or a plumbing default)."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    desc = ParameterDescriptor(name=name, dynamic_typing=True)
    default = getattr(param, "default", param)
    desc.description = str(getattr(param, "description", "") or "")
    choices = getattr(param, "choices", None)
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(map(str, choices))
    lo, hi = getattr(param, "minimum", None), getattr(param, "maximum", None)
    if (lo is not None or hi is not None) and not isinstance(default, bool):
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(
                from_value=int(lo) if lo is not None else -(2 ** 63),
                to_value=int(hi) if hi is not None else 2 ** 63 - 1, step=0)]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(
                from_value=float(lo) if lo is not None else -math.inf,
                to_value=float(hi) if hi is not None else math.inf, step=0.0)]
    return desc


def given_value(node: Any, name: str) -> Any:
    """The value handed to ``node`` for ``name`` (``--ros-args -p``, a params file), or None.

    Also for a parameter the node does not declare: ``/**`` hands every shared key to
    every node.
    """
    return getattr(node._parameter_overrides.get(name), "value", None)


def node_sizes(node: Any, name: str) -> tuple[int, int]:
    """``(n, r)`` from the declared plumbing parameters; one line if one is not a size."""
    sizes = []
    for pname in SIZE_PARAMS:
        value = node.get_parameter(pname).value
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise UsageError(f"{name}: '{pname}' must be a positive integer, got {value!r}")
        sizes.append(value)
    return sizes[0], sizes[1]


def node_speedup(node: Any, name: str, mode: str) -> float:
    """The declared ``speedup``: a number in 1..MAX_SPEEDUP, other than 1 only in realtime."""
    value = node.get_parameter("speedup").value
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            1.0 <= value <= MAX_SPEEDUP):
        raise UsageError(f"{name}: 'speedup' must be a number within 1-{MAX_SPEEDUP:g}, got "
                         f"{value!r}")
    if value != 1 and mode != "realtime":
        raise UsageError(f"{name}: 'speedup' {value:g} paces a realtime run; mode is {mode}")
    return float(value)


def per_input(value: float | list[float], r: int, siso: bool) -> float | np.ndarray:
    """A per-input limit: the float for the SISO block, else r entries (a number repeated)."""
    if siso:
        return float(np.ravel(value)[0])
    out = np.asarray(value, dtype=float).reshape(-1)
    return np.full(r, out[0]) if out.size == 1 else out


def known_parameters(name: str) -> frozenset[str]:
    """Every parameter name node ``name`` accepts (its SCHEMA section, plumbing, shared)."""
    # `/**` hands every shared key to every node; a node ignores those it does not use.
    return frozenset(SCHEMA.get(name, {})) | frozenset(PLUMBING_PARAMS) | RCLPY_PARAMS | \
        frozenset(SHARED)


def _unknown_error(name: str, unknown: list[str]) -> UsageError:
    return UsageError(f"{name}: unknown parameter {unknown[0]!r}"
                      f"{did_you_mean(unknown[0], SCHEMA.get(name, {}))}")


def _ros_arguments(args: list[str]) -> list[str]:
    """The tokens of every ``--ros-args`` block (each up to ``--`` or the end)."""
    out, inside = [], False
    for token in args:
        if token == "--ros-args":
            inside = True
        elif token == "--":
            inside = False
        elif inside:
            out.append(token)
    return out


def _file_sections(path: str, sections: set[str]) -> set[str] | None:
    """Parameter names in the ``sections`` of a params file; None if it cannot be read."""
    try:
        with open(path) as f:
            doc = yaml.safe_load(f)
    except (OSError, yaml.YAMLError):
        return None    # rcl reports it, in its own words
    if not isinstance(doc, dict):
        return None
    names: set[str] = set()
    for key, body in doc.items():
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        if key in sections and isinstance(params, dict):
            names |= set(params)
    return names


def refuse_unknown_arguments(name: str, args: list[str]) -> None:
    """Refuse, before the node joins the ROS graph, a parameter node ``name`` does not know.

    Reads what is certain to reach the node from its command line: ``-p``/``--param``,
    and the ``/**`` and own sections of ``--params-file`` files (a remapped name or
    namespace names its section by the remapped name). What this cannot tell (wildcard
    sections, files it cannot read) is left to :func:`declare_parameters`, which checks
    the overrides rcl resolved once the node exists. Refusing here means no DDS
    participant is created just to be torn down again: its peers, starting at the same
    moment, would discover it and then see its endpoints go, which is where Fast DDS
    deadlocks (eProsima/Fast-DDS#6502).

    Raises
    ------
    UsageError
        A parameter the node does not know (one line, with the nearest known name).
    """
    if name not in SCHEMA:
        return    # a node of its own parameters (the recorder): declare_parameters is not used
    tokens = _ros_arguments(args)
    given: set[str] = set()
    files: list[str] = []
    node, namespace = name, ""
    for flag, value in zip(tokens, tokens[1:], strict=False):
        if flag in ("-p", "--param") and ":=" in value:
            given.add(value.split(":=", 1)[0])
        elif flag == "--params-file":
            files.append(value)
        elif flag in ("-r", "--remap") and ":=" in value:
            src, dst = value.split(":=", 1)
            if src == "__node" or src.endswith(":__node"):
                node = dst
            elif src == "__ns" or src.endswith(":__ns"):
                namespace = dst.rstrip("/")
    fqn = f"{namespace}/{node}" if namespace.startswith("/") else f"/{node}"
    sections = {"/**", fqn, "/**/" + node} | ({node} if not namespace else set())
    for path in files:
        given |= _file_sections(path, sections) or set()
    unknown = sorted(given - known_parameters(name))
    if unknown:
        raise _unknown_error(name, unknown)


def declare_parameters(node: Any, name: str) -> dict[str, Any]:
    """Declare node ``name``'s parameters on the rclpy ``node``; return them resolved.

    Raises
    ------
    UsageError
        A value out of its range, or a parameter the node does not know (one line).
    """
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import InvalidParameterValueException

    declared = SCHEMA.get(name, {})
    for pname, param in declared.items():
        try:
            node.declare_parameter(pname, param.default, descriptor(pname, param))
        except InvalidParameterValueException as exc:
            raise UsageError(f"{name}: '{pname}': {exc}") from None
    for pname, (default, doc) in PLUMBING_PARAMS.items():
        node.declare_parameter(pname, default,
                               ParameterDescriptor(description=doc, dynamic_typing=True))
    unknown = sorted(set(node._parameter_overrides) - known_parameters(name))
    if unknown:
        raise _unknown_error(name, unknown)
    values = {}
    for pname in declared:
        value = node.get_parameter(pname).value
        if value is not None and not isinstance(value, str | bool | int | float):
            value = list(value)  # array parameters come back as array.array
        values[pname] = value
    return resolve(name, values)
