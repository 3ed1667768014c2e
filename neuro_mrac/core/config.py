"""Experiment configuration: loading a params file, validating it, applying overrides.

A config file is a ROS 2 params file: one section per node name
(``identifier: ros__parameters: {...}``) plus ``/**`` for values every node
shares, so ``ros2 run neuro_mrac identifier --ros-args --params-file FILE``
reads the same file the in-process loop and the orchestrator read. The
``orchestrator`` section holds what only the orchestrator uses.

Every parameter's default, range and meaning is in ``core.schema.SCHEMA``;
``load_config`` rejects unknown keys and out-of-range values with one line
naming the key, and ``resolve`` fills one section's defaults.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from neuro_mrac.core.error_dynamics import error_matrices
from neuro_mrac.core.params import AugmentedParams
from neuro_mrac.core.plants import BUILT_IN, check_lti, make_plant
from neuro_mrac.core.reference import ReferenceModel
from neuro_mrac.core.run_length import samples_in_run
from neuro_mrac.core.schema import CONFIG_FACTS, SCHEMA, SHARED, ConfigError, Param
from neuro_mrac.core.sizes import check_sizes

__all__ = [
    "Config", "check_value", "did_you_mean", "from_dict", "load_config", "non_fact_keys",
    "parse_param", "resolve",
]


def non_fact_keys(raw: dict[str, Any]) -> list[str]:
    """``section.key`` of every key of a parsed params file outside ``CONFIG_FACTS``."""
    bad = []
    for section, body in (raw or {}).items():
        name = section if section == "/**" else section.lstrip("/")
        allowed = CONFIG_FACTS.get(name, frozenset())
        values = (body or {}).get("ros__parameters", {}) if isinstance(body, dict) else {}
        if allowed is None:
            continue
        bad += [f"{name}.{k}" for k in values if k not in allowed]
    return bad


def check_value(where: str, name: str, spec: Param, value: Any) -> Any:
    """Validate one value against its spec; return it coerced to the spec's type.

    A ``per_entry`` parameter also takes a list, each entry checked as the number
    would be (its length is checked against the plant's sizes by ``core.sizes``).
    """
    if spec.per_entry is not None and isinstance(value, list | tuple):
        if not value:
            raise ConfigError(f"{where}: '{name}' must be a number or a non-empty list of "
                              "numbers, got []")
        one = dataclasses.replace(spec, per_entry=None)
        return [check_value(where, f"{name}[{i}]", one, v) for i, v in enumerate(value)]
    kind = spec.kind
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: '{name}' must be true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: '{name}' must be an integer, got {value!r}")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: '{name}' must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{where}: '{name}' must be finite, got {value!r}")
    elif kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: '{name}' must be a string, got {value!r}")
        if spec.choices and value not in spec.choices:
            raise ConfigError(f"{where}: '{name}' must be one of {', '.join(spec.choices)}; "
                              f"got {value!r}")
        return value
    elif kind is list and spec.default and isinstance(spec.default[0], str):
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where}: '{name}' must be a list of strings, got {value!r}")
        return list(value)
    elif kind is list:
        if not isinstance(value, list | tuple) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value):
            raise ConfigError(f"{where}: '{name}' must be a list of numbers, got {value!r}")
        value = [float(v) for v in value]
        if not all(math.isfinite(v) for v in value):
            raise ConfigError(f"{where}: '{name}' must hold finite numbers, got {value!r}")
        return value
    if spec.minimum is not None and value < spec.minimum:
        raise ConfigError(f"{where}: '{name}' = {value!r} is below its minimum {spec.minimum}")
    if spec.maximum is not None and value > spec.maximum:
        raise ConfigError(f"{where}: '{name}' = {value!r} is above its maximum {spec.maximum}")
    return value


def resolve(node: str, given: dict[str, Any], where: str | None = None) -> dict[str, Any]:
    """Defaults of ``node`` overlaid with ``given``, every key checked.

    Raises
    ------
    ConfigError
        An unknown key or a bad value, naming it.
    """
    if node not in SCHEMA:
        raise ConfigError(f"unknown node section '{node}' (known: {', '.join(SCHEMA)})")
    where = where or node
    schema = SCHEMA[node]
    out = {k: (list(p.default) if isinstance(p.default, list) else p.default)
           for k, p in schema.items()}
    for key, value in given.items():
        if key not in schema:
            raise ConfigError(f"{where}: unknown parameter '{key}'{did_you_mean(key, schema)}")
        out[key] = check_value(where, key, schema[key], value)
    _check_cross(where, out)
    return out


def did_you_mean(name: str, known: Any) -> str:
    """`` (did you mean 'x'?)`` for the nearest of ``known`` (all equally near), else all."""
    score = {k: difflib.SequenceMatcher(None, name, k).ratio() for k in known}
    best = max(score.values(), default=0.0)
    if best >= 0.6:
        close = sorted(k for k, v in score.items() if v == best)
        return " (did you mean " + " or ".join(f"'{k}'" for k in close) + "?)"
    return f" (known: {', '.join(sorted(known))})"


def parse_param(text: str) -> tuple[str, Any]:
    """``NAME:=VALUE`` as ``ros2 run ... -p`` reads it: the value parsed as YAML.

    Raises
    ------
    ConfigError
        No ``:=``, an empty name, or a value that is not YAML.
    """
    name, sep, value = text.partition(":=")
    if not sep or not name.strip():
        raise ConfigError(f"-p {text!r}: expected NAME:=VALUE")
    try:
        return name.strip(), yaml.safe_load(value)
    except yaml.YAMLError:
        raise ConfigError(f"-p {text!r}: the value is not valid YAML") from None


def _check_cross(where: str, p: dict[str, Any]) -> None:
    """The constraints between one node's own parameters (a node checks them too).

    Per-entry lists are checked entry by entry once the sizes are known (``core.sizes``).
    """
    listed = any(isinstance(p.get(k), list) for k in ("u_min", "u_max", "safe_command",
                                                       "y_min", "y_max"))
    if not listed:
        _check_limits(where, p)
    if "lti_num" in p and p["model"] == "lti":
        try:
            check_lti(p["lti_num"], p["lti_den"], p["y0"])
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None
    if p.get("signal") == "steps" and not p["levels"]:
        raise ConfigError(f"{where}: signal 'steps' needs at least one entry in 'levels'")
    if p.get("horizon", 1) > 1 and p.get("horizon_free") == "linear" and p["input_delay"]:
        # core.free_response's model regresses on u(k-1), u(k-2): no dead time yet
        raise ConfigError(f"{where}: 'horizon_free' linear needs 'input_delay' 0 with a "
                          f"horizon > 1 (input_delay = {p['input_delay']}; horizon_free: "
                          "identifier takes a dead time)")


def _check_limits(where: str, p: dict[str, Any]) -> None:
    """u_min < u_max, y_min <= y_max and safe_command within [u_min, u_max] (numbers)."""
    if "u_min" in p and p["u_min"] >= p["u_max"]:
        raise ConfigError(f"{where}: 'u_min' = {p['u_min']} must be below 'u_max' = {p['u_max']}")
    if "y_min" in p and p["y_min"] > p["y_max"]:
        raise ConfigError(f"{where}: 'y_min' = {p['y_min']} must not be above 'y_max' = "
                          f"{p['y_max']}")
    if "safe_command" in p and not p["u_min"] <= p["safe_command"] <= p["u_max"]:
        raise ConfigError(f"{where}: 'safe_command' = {p['safe_command']} is outside "
                          f"[u_min, u_max]")


def _check_experiment(where: str, sections: dict[str, dict[str, Any]], n: int) -> None:
    """The constraints between sections, and each block's own, before anything runs."""
    sens, ctrl = sections["sensitivity"], sections["controller"]
    if sens["gate_error_ratio"] > 0.0 and sens["gate_timeout"] != ctrl["warmup_max"]:
        # Until the gate opens J = 0, and the controller's warm-up waits for a non-zero J
        # as long as warmup_max: the two bound the same wait, seen from both ends.
        raise ConfigError(f"{where}: sensitivity 'gate_timeout' = {sens['gate_timeout']:g} "
                          f"must equal controller 'warmup_max' = {ctrl['warmup_max']:g} "
                          "(or turn the gate off: gate_error_ratio 0)")
    try:
        if sections["plant_sim"]["model"] in BUILT_IN:
            # A built-in plant checks its own parameters when it is built (cheap, no I/O).
            make_plant(sections["plant_sim"], np.random.default_rng(0))
        ReferenceModel.from_params(sections["reference_model"], n)
        error_matrices(AugmentedParams.of(sections["augmented_output"]), n)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


@dataclass
class Config:
    """A loaded, validated experiment: every node's resolved parameters."""

    path: Path | None
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    text: str = ""
    n_outputs: int = 1      # n, the plant's outputs (core.sizes)
    n_inputs: int = 1       # r, its inputs

    @property
    def name(self) -> str:
        """The experiment name: the config file's stem."""
        return self.path.stem if self.path else "config"

    def params(self, node: str) -> dict[str, Any]:
        """Resolved parameters of ``node`` (a copy)."""
        return dict(self.sections[node])

    @property
    def experiment(self) -> dict[str, Any]:
        """The orchestrator's parameters (shared values included)."""
        return self.params("orchestrator")

    @property
    def samples(self) -> int:
        """Number of plant samples in the run: y(0) .. y(N-1)."""
        e = self.experiment
        return samples_in_run(e)


def from_dict(raw: dict[str, Any], path: Path | None = None, text: str = "",
              overrides: dict[str, Any] | None = None) -> Config:
    """Validate a params-file dictionary (already parsed) into a ``Config``."""
    where_file = str(path) if path else "config"
    if not isinstance(raw, dict):
        raise ConfigError(f"{where_file}: expected a mapping of node sections")
    shared: dict[str, Any] = {}
    sections: dict[str, dict[str, Any]] = {}
    for section, body in raw.items():
        if section != "/**" and section.lstrip("/") not in SCHEMA:
            raise ConfigError(f"{where_file}: unknown section '{section}'"
                              f"{did_you_mean(section.lstrip('/'), ('/**', *SCHEMA))}")
        if not isinstance(body, dict) or set(body) != {"ros__parameters"} or not isinstance(
                body["ros__parameters"], dict):
            raise ConfigError(f"{where_file}: section '{section}' must hold exactly "
                              f"'ros__parameters:' with a mapping under it")
        values = body["ros__parameters"]
        if section == "/**":
            for key, value in values.items():
                if key not in SHARED:
                    owners = [n for n, sch in SCHEMA.items() if key in sch]
                    hint = (f"put it in the {' or '.join(owners)} section" if owners else
                            f"unknown{did_you_mean(key, SHARED)}")
                    raise ConfigError(f"{where_file}: /**: '{key}' is not a shared parameter; "
                                      f"{hint}")
                shared[key] = check_value(f"{where_file}: /**", key, SHARED[key], value)
        else:
            sections[section.lstrip("/")] = dict(values)
    for node, values in sections.items():
        for key in set(values) & set(SHARED):
            # Each node reads /** and its own section only (`ros2 run --params-file`):
            # a shared value set in one section would reach that node alone.
            value = check_value(f"{where_file}: {node}", key, SHARED[key], values[key])
            common = shared.get(key, SHARED[key].default)
            if value != common:
                raise ConfigError(f"{where_file}: {node}: '{key}' = {value!r} differs from "
                                  f"the experiment's {common!r}: a shared parameter has one "
                                  "value for every node; set it in /**")
    overrides = dict(overrides or {})
    for key, value in overrides.items():
        if key in SHARED:
            shared[key] = check_value("command line", key, SHARED[key], value)
        elif not any(key in schema for schema in SCHEMA.values()):
            raise ConfigError(f"command line: unknown parameter '{key}'"
                              f"{did_you_mean(key, {k for sch in SCHEMA.values() for k in sch})}")
    resolved = {}
    for node, schema in SCHEMA.items():
        given = {k: v for k, v in shared.items() if k in schema}
        given.update(sections.get(node, {}))
        for key, value in overrides.items():
            if key in schema:
                given[key] = value  # the command line wins over a node section too
        resolved[node] = resolve(node, given, where=f"{where_file}: {node}")
    n, r = check_sizes(where_file, resolved, (shared.get("n_outputs"), shared.get("n_inputs")))
    _check_experiment(where_file, resolved, n)
    return Config(path, resolved, text, n, r)


def load_config(path: str | Path, overrides: dict[str, Any] | None = None) -> Config:
    """Read and validate a ROS 2 params file.

    Parameters
    ----------
    path : str or Path
        The params file.
    overrides : dict, optional
        Values that win over the file: a shared one (``seed``, ``duration``, ``mode``,
        ...) everywhere, any other in every section that declares it.

    Raises
    ------
    ConfigError
        Missing file, bad YAML, unknown section or key, bad value: one line naming it.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror}") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark else ""
        raise ConfigError(f"{path}: not valid YAML{at}") from None
    return from_dict(raw or {}, path, text, overrides)
