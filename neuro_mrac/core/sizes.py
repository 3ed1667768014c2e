"""The loop's sizes: n plant outputs and r inputs, derived from the plant, checked at load.

A plant declares its sizes (``n_outputs``, ``n_inputs`` class attributes, or a
``sizes(params)`` class method where they depend on its parameters, as
``decoupled``'s N does); a plant without them is a 1 x 1 plant. Every parameter
marked ``per_entry`` in ``core.schema`` is a number (the same for every output or
input) or a list of one number per entry; ``check_sizes`` checks every such list,
eq 4's A and B (n x n; one number a is a I) and the reference's levels against (n, r),
each mistake one line naming the key. For n = r = 1 a one-entry list becomes its
number. The blocks read a per-entry parameter with ``per_entry``: one float per output
or input.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from neuro_mrac.core.plants import load_plant_class
from neuro_mrac.core.schema import SCHEMA, ConfigError

__all__ = ["check_section", "check_sizes", "entries", "per_entry", "plant_sizes"]


def entries(value: float | tuple[float, ...] | list[float], count: int) -> np.ndarray:
    """A per-entry parameter as ``count`` floats: a number repeated, or the list as given.

    Examples
    --------
    >>> entries(2.0, 3).tolist(), entries((1.0, 2.0), 2).tolist()
    ([2.0, 2.0, 2.0], [1.0, 2.0])
    """
    if isinstance(value, int | float):
        return np.full(count, float(value))
    out = np.asarray(value, dtype=float)
    if out.shape != (count,):
        raise ConfigError(f"{len(out)} entries given where {count} are needed")
    return out


def per_entry(value: float | tuple[float, ...] | list[float], count: int
              ) -> tuple[float, ...]:
    """A per-entry parameter as a tuple of ``count`` floats (``entries`` without numpy).

    Examples
    --------
    >>> per_entry(2, 3), per_entry((1.0, 2.0), 2)
    ((2.0, 2.0, 2.0), (1.0, 2.0))
    """
    if isinstance(value, int | float):
        return (float(value),) * count
    if len(value) != count:
        raise ConfigError(f"{len(value)} entries given where {count} are needed")
    return tuple(float(v) for v in value)


def plant_sizes(params: Mapping[str, Any]) -> tuple[int, int]:
    """``(n, r)`` of the ``plant_sim`` section's model (a plant without sizes: 1 x 1)."""
    cls = load_plant_class(params["model"])
    sizes = getattr(cls, "sizes", None)
    n, r = (sizes(params) if callable(sizes)
            else (getattr(cls, "n_outputs", 1), getattr(cls, "n_inputs", 1)))
    for name, v in (("n_outputs", n), ("n_inputs", r)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
            raise ConfigError(f"plant_sim: {params['model']!r} declares {name} = {v!r}; "
                              "expected a positive integer")
    return int(n), int(r)


def _count(kind: str, n: int, r: int) -> tuple[int, str]:
    return (n, "output") if kind == "n" else (r, "input")


def _sized(where: str, node: str, p: dict[str, Any], n: int, r: int) -> None:
    """Every per-entry value of one section: one per entry, or a number; SISO: a number."""
    for key, spec in SCHEMA[node].items():
        if spec.per_entry is None or isinstance(p[key], int | float):
            continue
        count, what = _count(spec.per_entry, n, r)
        if len(p[key]) != count:
            raise ConfigError(f"{where}: {node}: '{key}' has {len(p[key])} entries; the plant "
                              f"has {count} {what}{'s' if count != 1 else ''} (a number: the "
                              f"same for every {what})")
        p[key] = p[key][0] if count == 1 else list(p[key])


def _check_ranges(where: str, node: str, p: dict[str, Any], n: int, r: int) -> None:
    """u_min < u_max and safe_command within them, input by input; y_min <= y_max."""
    if "y_min" in p and not np.all(entries(p["y_min"], n) <= entries(p["y_max"], n)):
        raise ConfigError(f"{where}: {node}: 'y_min' = {p['y_min']} must not be above "
                          f"'y_max' = {p['y_max']} for any output")
    if "u_min" not in p:
        return
    lo, hi = entries(p["u_min"], r), entries(p["u_max"], r)
    if not np.all(lo < hi):
        raise ConfigError(f"{where}: {node}: 'u_min' = {p['u_min']} must be below 'u_max' = "
                          f"{p['u_max']} for every input")
    if "safe_command" in p:
        safe = entries(p["safe_command"], r)
        if not np.all((lo <= safe) & (safe <= hi)):
            raise ConfigError(f"{where}: {node}: 'safe_command' = {p['safe_command']} is "
                              "outside [u_min, u_max]")


def check_section(where: str, node: str, p: dict[str, Any], n: int, r: int) -> None:
    """One resolved section against (n, r), normalised in place (what a node checks at start).

    Raises
    ------
    ConfigError
        A list of the wrong length, limits out of order, an A or B that is not n x n,
        levels that are not n-vectors.
    """
    _sized(where, node, p, n, r)
    _check_ranges(where, node, p, n, r)
    if node == "augmented_output":
        for key in ("A", "B"):
            if not p[key]:
                continue        # not given: the block's choice (A), 0 (B)
            if len(p[key]) == 1 and n > 1:
                # One number a for eq 4's A or B is a I, as a number is the same for
                # every entry of a per-entry parameter.
                p[key] = [p[key][0] if i == j else 0.0 for i in range(n) for j in range(n)]
            side = int(round(len(p[key]) ** 0.5))
            # Not a square at all: AugmentedOutput says so ("must hold n*n numbers").
            if side * side == len(p[key]) and side != n:
                raise ConfigError(f"{where}: augmented_output: '{key}' is {side} x {side}; "
                                  f"eq 4 needs it n x n = {n} x {n} ({n * n} number"
                                  f"{'s' if n != 1 else ''}, row-major) for a plant of n = "
                                  f"{n} output{'s' if n != 1 else ''}")
    if node == "reference_model" and n > 1:
        if p["signal"] == "steps" and len(p["levels"]) % n:
            raise ConfigError(f"{where}: reference_model: 'levels' has {len(p['levels'])} "
                              f"entries, not a whole number of {n}-vectors (one level per "
                              "output after another)")
        if p["model"] == "state_space":
            raise ConfigError(f"{where}: reference_model: model 'state_space' is "
                              f"single-output (ss_C is 1 x n); n = {n}: use difference, "
                              "static_sin or identity, applied to every output")


def check_sizes(where: str, sections: dict[str, dict[str, Any]],
                stated: tuple[int | None, int | None] = (None, None)) -> tuple[int, int]:
    """``(n, r)`` of a resolved experiment, every size checked (sections normalised in place).

    ``stated``: ``n_outputs`` and ``n_inputs`` as the config's ``/**`` gives them (None:
    not given). A modelled plant's own sizes (a simulated one, or the rig model of a
    hardware run) must equal them; an external plant has the sizes stated, 1 x 1 when
    none are.

    Raises
    ------
    ConfigError
        Stated sizes the simulated plant does not have, or a section that does not fit
        them (``check_section``): one line naming the key.
    """
    plant = sections["plant_sim"]
    # hardware: the plant_sim section is the rig's model (what rig-sim serves), whose
    # sizes plant_hw's register map must match; an external plant: the sizes stated
    modelled = sections["orchestrator"]["plant"] in ("sim", "hardware")
    try:
        n, r = plant_sizes(plant) if modelled else (stated[0] or 1, stated[1] or 1)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    for key, have, want in (("n_outputs", n, stated[0]), ("n_inputs", r, stated[1])):
        if want is not None and want != have:
            raise ConfigError(f"{where}: /**: '{key}' = {want}, but the plant "
                              f"{plant['model']!r} has {have}")
    for node, p in sections.items():
        check_section(where, node, p, n, r)
    return n, r
