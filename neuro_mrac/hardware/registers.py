"""The Modbus register map, shared by the driver and the rig simulator.

One entry per output and per actuator, so both ends read the same map the same way.

An entry is a string of ``key=value`` fields (a ROS string-array parameter), e.g.::

    outputs: ["name=level table=input address=0 type=float32 word_order=big min=-1 max=11"]
    inputs:  ["name=dc_pump table=holding address=0 type=uint16 scale=0.01 min=0 max=10 safe=0",
              "name=ac_pump table=coil address=0 on_below=0 safe=off"]

Registers: ``table`` input or holding (outputs), holding (inputs); ``address`` (0-based);
``type`` int16, uint16, int32, uint32 or float32; ``word_order`` big (high word first)
or little, for the 32-bit types; plant value = raw * ``scale`` + ``offset``; ``unit``
(device id, default the driver's ``modbus_unit``); ``index`` which y / u (default 0).
An output reading outside [``min``, ``max``] (or not finite) is a device fault; an
input's value is clamped to [``min``, ``max``] before it is encoded. Coils (inputs
only): on when u < ``on_below`` (or u > ``on_above``); ``on_value``, the u the rig
simulator reads back for an active coil (default: u_min for on_below, u_max for
on_above). Every input needs ``safe`` (plant units, or on/off for a coil).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from neuro_mrac.errors import UsageError
from neuro_mrac.hardware.driver import parse_fields

TYPES = {"int16": (">h", 1), "uint16": (">H", 1), "int32": (">i", 2), "uint32": (">I", 2),
         "float32": (">f", 2)}
_LIMITS = {"int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1),
           "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1)}


def to_registers(raw: float, kind: str, word_order: str = "big") -> list[int]:
    """``raw`` (already in register units) as 16-bit words, high word first for big."""
    fmt, n = TYPES[kind]
    if kind != "float32":
        lo, hi = _LIMITS[kind]
        raw = int(min(hi, max(lo, round(raw))))
    words = list(struct.unpack(f">{n}H", struct.pack(fmt, raw)))
    return words[::-1] if word_order == "little" else words


def from_registers(words: list[int], kind: str, word_order: str = "big") -> float:
    """The value of 16-bit ``words`` (inverse of :func:`to_registers`)."""
    fmt, n = TYPES[kind]
    words = list(words)[:n]
    if word_order == "little":
        words = words[::-1]
    return float(struct.unpack(fmt, struct.pack(f">{n}H", *words))[0])


@dataclass(frozen=True)
class Entry:
    """One output or actuator of the map."""

    name: str
    table: str          # input | holding | coil
    address: int
    kind: str = "uint16"
    word_order: str = "big"
    scale: float = 1.0
    offset: float = 0.0
    unit: int | None = None
    index: int = 0
    lo: float = -math.inf
    hi: float = math.inf
    safe: float | None = None
    on_below: float | None = None
    on_above: float | None = None
    on_value: float | None = None

    @property
    def count(self) -> int:
        """Registers the entry spans (coils: 1)."""
        return 1 if self.table == "coil" else TYPES[self.kind][1]

    def decode(self, words: list[int]) -> float:
        """Plant units from the registers read."""
        return from_registers(words, self.kind, self.word_order) * self.scale + self.offset

    def encode(self, value: float, clamp: bool = True) -> list[int]:
        """Registers for a plant value (clamped to [min, max] first, unless not ``clamp``)."""
        if clamp:
            value = min(self.hi, max(self.lo, value))
        return to_registers((value - self.offset) / self.scale, self.kind, self.word_order)

    def coil_on(self, u: float) -> bool:
        """Coil state for command u."""
        if self.on_below is not None:
            return u < self.on_below
        return self.on_above is not None and u > self.on_above


def _num(fields: dict[str, str], key: str, where: str, default: float | None) -> float | None:
    if key not in fields:
        return default
    try:
        value = float(fields[key])
    except ValueError:
        raise UsageError(f"{where}: '{key}={fields[key]}' is not a number") from None
    if math.isnan(value):
        raise UsageError(f"{where}: '{key}' is NaN")
    return value


def parse_entry(text: str, where: str, output: bool, u_range: tuple[float, float]) -> Entry:
    """One map entry, every field checked (a bad one is a one-line UsageError)."""
    f = parse_fields(text, where)
    known = {"name", "table", "address", "type", "word_order", "scale", "offset", "unit",
             "index", "min", "max", "safe", "on_below", "on_above", "on_value"}
    unknown = sorted(set(f) - known)
    if unknown:
        raise UsageError(f"{where}: unknown field {unknown[0]!r} in {text!r} "
                         f"(known: {', '.join(sorted(known))})")
    tables = ("input", "holding") if output else ("holding", "coil")
    table = f.get("table", "")
    if table not in tables:
        raise UsageError(f"{where}: 'table' must be one of {', '.join(tables)} in {text!r}")
    if "address" not in f or not f["address"].isdigit() or int(f["address"]) > 65535:
        raise UsageError(f"{where}: 'address' must be an integer 0-65535 in {text!r}")
    kind = f.get("type", "uint16")
    if kind not in TYPES:
        raise UsageError(f"{where}: 'type' must be one of {', '.join(TYPES)} in {text!r}")
    order = f.get("word_order", "big")
    if order not in ("big", "little"):
        raise UsageError(f"{where}: 'word_order' must be big or little in {text!r}")
    scale = _num(f, "scale", where, 1.0)
    if scale == 0 or not math.isfinite(scale):
        raise UsageError(f"{where}: 'scale' must be finite and non-zero in {text!r}")
    for key in ("unit", "index"):
        if key in f and not f[key].isdigit():
            raise UsageError(f"{where}: '{key}' must be a non-negative integer in {text!r}")
    e = dict(name=f.get("name", f"{table}{f['address']}"), table=table,
             address=int(f["address"]), kind=kind, word_order=order, scale=scale,
             offset=_num(f, "offset", where, 0.0),
             unit=int(f["unit"]) if "unit" in f else None, index=int(f.get("index", 0)),
             lo=_num(f, "min", where, -math.inf), hi=_num(f, "max", where, math.inf))
    if output:
        return Entry(**e)
    if "safe" not in f:
        raise UsageError(f"{where}: every input needs 'safe' (its safe state) in {text!r}")
    if table == "coil":
        if ("on_below" in f) == ("on_above" in f):
            raise UsageError(f"{where}: a coil needs exactly one of on_below, on_above in "
                             f"{text!r}")
        if f["safe"] not in ("on", "off"):
            raise UsageError(f"{where}: a coil's 'safe' is on or off in {text!r}")
        below = _num(f, "on_below", where, None)
        return Entry(**e, safe=1.0 if f["safe"] == "on" else 0.0, on_below=below,
                     on_above=_num(f, "on_above", where, None),
                     on_value=_num(f, "on_value", where,
                                   u_range[0] if below is not None else u_range[1]))
    return Entry(**e, safe=_num(f, "safe", where, None))


def parse_map(outputs: list[str], inputs: list[str], u_range: tuple[float, float]
              ) -> tuple[list[Entry], list[Entry]]:
    """The whole map of a ``plant_hw`` section; at least one output and one input."""
    outs = [parse_entry(t, "plant_hw: outputs", True, u_range) for t in outputs if t.strip()]
    ins = [parse_entry(t, "plant_hw: inputs", False, u_range) for t in inputs if t.strip()]
    if not outs or not ins:
        raise UsageError("plant_hw: the modbus driver needs at least one entry in 'outputs' "
                         "and one in 'inputs'")
    return outs, ins


def command_of(inputs: list[Entry], values: dict[str, float], index: int = 0) -> float:
    """The command u[index] an actuator state stands for (the rig simulator's view).

    An active coil stands for its ``on_value``; otherwise the first holding register
    of that input gives u (0 when there is none).
    """
    mine = [e for e in inputs if e.index == index]
    for e in mine:
        if e.table == "coil" and values.get(e.name, 0.0) >= 0.5:
            return float(e.on_value)
    regs = [e for e in mine if e.table == "holding"]
    return float(values.get(regs[0].name, 0.0)) if regs else 0.0
