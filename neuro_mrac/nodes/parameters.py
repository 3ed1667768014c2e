"""A node's ROS parameters: declared from ``core.schema.SCHEMA``, read once, resolved.

Each ``Param`` of the node's SCHEMA section becomes a declared parameter whose
descriptor carries its meaning, range and choices; every node also has the
plumbing parameters of :data:`PLUMBING_PARAMS`. An override the node does not
know is refused in one line (with the nearest known name).

Parameters keep their word. Those that cannot change while the node runs (sizes,
taps, Ts, the plant, the topology: every ``Param`` that is not ``dynamic``) are
read-only: ``ros2 param set`` is refused with the reason and the list of what may be
set. A dynamic one (learning rates, the watchdog timeout, safe_command, ...) is
checked against SCHEMA as a config value is (type, range, one entry per input,
safe_command within [u_min, u_max]) and, once accepted, waits in
:class:`Tunables` until the node's next sample, which applies it and records it.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
import yaml

from neuro_mrac.core.config import check_value, did_you_mean, resolve
from neuro_mrac.core.schema import SCHEMA, SHARED, ConfigError, Param
from neuro_mrac.core.sizes import check_section, entries
from neuro_mrac.errors import UsageError

__all__ = ["MAX_SPEEDUP", "PLUMBING_PARAMS", "SIZE_PARAMS", "Tunables", "check_node_section",
           "declare_parameters", "descriptor", "dynamic_names", "event", "given_value",
           "known_parameters", "node_class", "node_sizes", "node_speedup", "per_input",
           "read_only_reason", "refuse_unknown_arguments"]

# Parameters of the node plumbing itself (not of the experiment), on every node.
PLUMBING_PARAMS: dict[str, Param] = {
    "stall_timeout": Param(2.0, "seconds a lockstep sample may wait for its inputs before "
                                "the missing ones are logged", 0.0, 1e4, dynamic=True),
    # The sizes of the config's plant (`/**`, or handed over by the orchestrator); every
    # topic field is sized by them (topics.py).
    "n_outputs": SHARED["n_outputs"],
    "n_inputs": SHARED["n_inputs"],
    # A slow simulated rig rehearsed faster than real time (`neuro-mrac run --speedup N`);
    # node_speedup checks it (its range and the mode it needs) in one line.
    "speedup": Param(1.0, "realtime against a simulated plant: N, the wall clock's period "
                          "is sample_time / N while the plant still steps sample_time per "
                          "sample (1: real time; plant_hw drives only a device that says "
                          "it simulates at N)"),
}
SIZE_PARAMS = ("n_outputs", "n_inputs")
MAX_SPEEDUP = 1000.0
# Declared by rclpy itself on every node.
RCLPY_PARAMS = frozenset({"use_sim_time", "start_type_description_service"})


def _params_of(name: str) -> dict[str, Param]:
    return {**SCHEMA.get(name, {}), **PLUMBING_PARAMS}


def dynamic_names(name: str) -> list[str]:
    """The parameters of node ``name`` that ``ros2 param set`` may change while it runs."""
    return [k for k, p in _params_of(name).items() if p.dynamic]


def descriptor(name: str, param: Param):  # -> rcl_interfaces.msg.ParameterDescriptor
    """ParameterDescriptor for a ``Param``: meaning, range, choices, read-only unless dynamic."""
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    desc = ParameterDescriptor(name=name, dynamic_typing=True, read_only=not param.dynamic)
    default = param.default
    desc.description = param.description
    constraints = ["dynamic: a set applies from the node's next sample" if param.dynamic
                   else "read-only: fixed when the node starts"]
    if param.choices:
        constraints.append("one of: " + ", ".join(map(str, param.choices)))
    desc.additional_constraints = "; ".join(constraints)
    lo, hi = param.minimum, param.maximum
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


def read_only_reason(node: str, name: str) -> str:
    """Why ``ros2 param set`` of a read-only parameter is refused, in one line."""
    dynamic = ", ".join(dynamic_names(node)) or "none"
    return (f"{node}: '{name}' is read-only: it is fixed when the node starts (the run's "
            "sizes, taps, Ts, plant and topology cannot change mid-run); start the node "
            f"again with the new value. Dynamic on {node}: {dynamic}")


@functools.cache
def node_class(base: type) -> type:
    """``base`` (rclpy's Node or LifecycleNode) whose refusal of a read-only set says why.

    rclpy refuses it before any callback runs, with "Trying to set a read-only
    parameter"; the parameter services call ``set_parameters_atomically``, so the
    reason is replaced there.
    """
    class ParameterNode(base):  # type: ignore[misc, valid-type]
        def set_parameters_atomically(self, parameter_list: list[Any]) -> Any:
            result = super().set_parameters_atomically(parameter_list)
            if not result.successful:
                for p in parameter_list:
                    if self.has_parameter(p.name) and self.describe_parameter(
                            p.name).read_only:
                        result.reason = read_only_reason(self.get_name(), p.name)
                        break
            return result

    ParameterNode.__name__ = ParameterNode.__qualname__ = f"Parameter{base.__name__}"
    return ParameterNode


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

    Reads what is certain to reach the node from its command line: ``-p``/``--param``
    (unscoped, or ``-p NODE:NAME:=VALUE`` scoped to this node; one scoped to another node
    is not this node's), and the ``/**`` and own sections of ``--params-file`` files (a
    remapped name or namespace names its section by the remapped name). What this
    cannot tell (wildcard sections, files it cannot read) is left to
    :func:`declare_parameters`, which checks the overrides rcl resolved once the node
    exists. Refusing here means no DDS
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
    scoped: list[tuple[str, str]] = []
    files: list[str] = []
    node, namespace = name, ""
    for flag, value in zip(tokens, tokens[1:], strict=False):
        if flag in ("-p", "--param") and ":=" in value:
            scope, _, key = value.split(":=", 1)[0].rpartition(":")
            if scope:
                scoped.append((scope, key))
            else:
                given.add(key)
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
    given |= {key for scope, key in scoped if scope in sections}
    for path in files:
        given |= _file_sections(path, sections) or set()
    unknown = sorted(given - known_parameters(name))
    if unknown:
        raise _unknown_error(name, unknown)


def _plain(value: Any) -> Any:
    """A parameter value as Python data (array parameters come back as array.array)."""
    if value is not None and not isinstance(value, str | bool | int | float):
        return list(value)
    return value


def declare_parameters(node: Any, name: str) -> dict[str, Any]:
    """Declare node ``name``'s parameters on the rclpy ``node``; return them resolved.

    Raises
    ------
    UsageError
        A value out of its range, or a parameter the node does not know (one line).
    """
    from rclpy.exceptions import InvalidParameterValueException

    declared = SCHEMA.get(name, {})
    for pname, param in {**declared, **PLUMBING_PARAMS}.items():
        try:
            node.declare_parameter(pname, param.default, descriptor(pname, param))
        except InvalidParameterValueException as exc:
            raise UsageError(f"{name}: '{pname}': {exc}") from None
    unknown = sorted(set(node._parameter_overrides) - known_parameters(name))
    if unknown:
        raise _unknown_error(name, unknown)
    values = {pname: _plain(node.get_parameter(pname).value) for pname in declared}
    return resolve(name, values)


def check_node_section(name: str, params: dict[str, Any], n: int, r: int) -> None:
    """The node's resolved section against its sizes (``core.sizes``), normalised in place.

    A node started with other sizes than its parameters describe (a MIMO config without
    ``n_outputs``/``n_inputs`` in ``/**``, say) stops here with one line.
    """
    if name in SCHEMA:
        check_section(f"n_outputs = {n}, n_inputs = {r}", name, params, n, r)


class Tunables:
    """The node's dynamic parameters: each ``set`` checked, held, applied at the next sample.

    An accepted set waits in ``pending`` (rclpy already answers ``get`` with the new
    value); the node takes it with :meth:`take` before it computes its next sample,
    hands it to its block and records it. ``values`` are the ones in force.
    """

    def __init__(self, node: Any, name: str, params: dict[str, Any], n: int, r: int) -> None:
        self.name, self.n, self.r = name, n, r
        self.specs = {k: p for k, p in _params_of(name).items() if p.dynamic}
        self.values: dict[str, Any] = {k: params[k] if k in params else
                                       _plain(node.get_parameter(k).value)
                                       for k in self.specs}
        self.limits = {k: params[k] for k in ("u_min", "u_max") if k in params}
        self.pending: dict[str, Any] = {}
        node.add_on_set_parameters_callback(self._on_set)

    def check(self, pname: str, value: Any) -> Any:
        """``value`` for ``pname`` as SCHEMA takes it (a config's check), or ConfigError."""
        spec = self.specs[pname]
        value = check_value(self.name, pname, spec, _plain(value))
        if spec.per_entry is not None:
            count = self.n if spec.per_entry == "n" else self.r
            if isinstance(value, list):
                if len(value) != count:
                    raise ConfigError(f"{self.name}: '{pname}' has {len(value)} entries; the "
                                      f"plant has {count} (a number: the same for every one)")
                value = value[0] if count == 1 else value
        if pname == "safe_command" and self.limits:
            lo, hi = (entries(self.limits[k], self.r) for k in ("u_min", "u_max"))
            safe = entries(value, self.r)
            if not np.all((lo <= safe) & (safe <= hi)):
                raise ConfigError(f"{self.name}: 'safe_command' = {value!r} is outside "
                                  f"[u_min, u_max] = [{self.limits['u_min']}, "
                                  f"{self.limits['u_max']}]")
        return value

    def _on_set(self, parameters: list[Any]) -> Any:
        from rcl_interfaces.msg import SetParametersResult

        accepted = {}
        for p in parameters:
            if p.name in RCLPY_PARAMS:
                continue
            if p.name not in self.specs:   # read-only ones are refused before this
                return SetParametersResult(successful=False,
                                           reason=read_only_reason(self.name, p.name))
            try:
                accepted[p.name] = self.check(p.name, p.value)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        self.pending.update(accepted)
        return SetParametersResult(successful=True)

    def take(self) -> list[tuple[str, Any, Any]]:
        """The accepted sets not applied yet, as (name, old, new); they are now in force."""
        out = []
        for pname, new in self.pending.items():
            out.append((pname, self.values[pname], new))
            self.values[pname] = new
        self.pending.clear()
        return out


def event(node: str, k: int, pname: str, old: Any, new: Any) -> dict[str, Any]:
    """The ``graph/status`` event recording a parameter change applied from sample k."""
    return {"node": node, "event": "parameter", "k": int(k), "name": pname,
            "old": _plain(old), "new": _plain(new)}
