"""``neuro-mrac rig-sim``: the config's simulated plant served over a real device protocol.

Rehearse the swap to hardware on one machine: the rig simulator runs the
``plant_sim`` section's model (``two_tank_rig`` for the two-tank rig) in real time on
its own clock (one model step every ``sample_time``, applying what its actuators hold),
and serves it

* over Modbus TCP (``--modbus HOST:PORT``, a pymodbus server) with the register map
  of the config's ``plant_hw`` section (``outputs``: y encoded into its input or
  holding registers; ``inputs``: the holding registers and coils the driver writes,
  read back into u as ``neuro_mrac.hardware.registers.command_of`` says),
* over Modbus RTU (``--modbus-rtu DEVICE``, same map; ``pty``: a null-modem pair), or
* over a serial line (``--serial DEVICE``, or ``--serial pty`` to create a pty pair and
  print the slave's path) with the ASCII line protocol of the ``plant_hw`` section.

``--pty-link PATH`` names a pty it made (``neuro_mrac.hardware.pty``), so that ``drop``
can unplug it and plug a new one in under the same name.

Like an I/O module it has a communication watchdog (``--comm-watchdog``): no request
served for that long puts its actuators in their safe state. Faults can be injected,
from stdin (one word a line) or scheduled with ``--fault KIND@T[+D]`` (T seconds after
the first request, for D seconds): ``mute`` (stop answering), ``nan`` and ``range``
(outputs read NaN or far out of range), ``garbage`` (serial: malformed lines), ``drop``
(Modbus TCP: close every client connection; a pty: unplug it, and plug a new one in at
once, or after D s), ``clear``. ``--state FILE`` keeps a JSON
snapshot (what the actuators last received and when, the faults injected, the level),
rewritten every 50 ms and at exit, so a test can prove the pumps are off.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac.core import seeds
from neuro_mrac.core.config import load_config
from neuro_mrac.core.plants import make_plant
from neuro_mrac.core.vector_plants import as_scalar
from neuro_mrac.errors import EXIT_OK, UsageError
from neuro_mrac.hardware.pty import Device, Pty, null_modem
from neuro_mrac.hardware.registers import command_of, parse_map
from neuro_mrac.hardware.serial_line import request, response_pattern

FAULTS = ("mute", "nan", "range", "garbage", "drop", "clear")
STATE_PERIOD_S = 0.05
OUT_OF_RANGE = 1.0e6      # what a `range` fault makes an output read (plant units)
HISTORY = 400             # actuator writes kept in the state file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``neuro-mrac rig-sim``."""
    parser.add_argument("config", metavar="CONFIG", help="experiment config: the plant_sim "
                        "section is the plant, the plant_hw section the protocol")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--modbus", metavar="HOST:PORT", help="serve Modbus TCP here")
    where.add_argument("--modbus-rtu", metavar="DEVICE", help="serve Modbus RTU on DEVICE "
                       "('pty': a null-modem pty pair; prints the device to connect to)")
    where.add_argument("--serial", metavar="DEVICE", help="serve the line protocol on DEVICE "
                       "('pty': create a pty pair and print the device to connect to)")
    parser.add_argument("--pty-link", metavar="PATH", help="with 'pty': also name the "
                        "driver's pty PATH (a symlink, repointed when a drop plugs a new one)")
    parser.add_argument("--comm-watchdog", type=float, default=0.5, metavar="S",
                        help="no request for S seconds -> actuators safe (0: off; default 0.5)")
    parser.add_argument("--fault", action="append", default=[], metavar="KIND@T[+D]",
                        help=f"inject KIND ({', '.join(FAULTS)}) T s after the first request "
                             "(for D s)")
    parser.add_argument("--state", metavar="FILE", help="keep a JSON snapshot of the rig here")
    parser.add_argument("--rt-priority", type=int, default=20, metavar="P",
                        help="SCHED_FIFO priority where permitted, as a device answers on "
                             "time (default 20; 0: normal scheduling)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds (default: until SIGINT/SIGTERM)")


def parse_fault(text: str) -> tuple[str, float, float | None]:
    """``KIND@T[+D]`` -> (kind, t, duration)."""
    m = re.fullmatch(r"([a-z]+)@([0-9.]+)(?:\+([0-9.]+))?", text)
    if m is None or m.group(1) not in FAULTS:
        raise UsageError(f"--fault {text!r}: expected KIND@T[+D], KIND one of "
                         f"{', '.join(FAULTS)}")
    return m.group(1), float(m.group(2)), float(m.group(3)) if m.group(3) else None


class Rig:
    """The plant on its own clock, its actuators, faults and the state snapshot."""

    def __init__(self, config: Any, actuators: dict[str, float], safe: dict[str, float],
                 to_u: Any, comm_watchdog: float, state_path: str | None) -> None:
        p = config.params("plant_sim")
        self.model = p["model"]
        self.plant = as_scalar(make_plant(p, seeds.generator(p["seed"], seeds.DISTURBANCE)))
        self.ts = float(p["sample_time"])
        self.y = float(self.plant.reset())
        self.lock = threading.Lock()
        self.actuators = dict(safe)
        self.initial = dict(actuators)
        self.safe = dict(safe)
        self.to_u = to_u
        self.u = float(to_u(self.actuators))
        self.comm_watchdog = comm_watchdog
        self.state_path = state_path
        self.faults: set[str] = set()
        self.events: list[dict[str, Any]] = []
        self.history: list[dict[str, Any]] = []
        self.last_write: dict[str, dict[str, Any]] = {}
        self.requests = 0
        self.writes = 0
        self.first_request_t: float | None = None
        self.last_request_t = time.monotonic()
        self.comm_lost = False
        self.safe_since: float | None = None   # when the actuators last entered the safe state
        self.steps = 0
        self.stop = threading.Event()
        self.drop_hook: Any = None     # the drop fault: close the link
        self.replug_hook: Any = None   # a pty's: a new one under the same name

    # ------------------------------------------------------------ protocol side
    def served(self) -> None:
        """A request was answered (feeds the comm watchdog)."""
        now = time.monotonic()
        self.requests += 1
        self.last_request_t = now
        if self.first_request_t is None:
            self.first_request_t = now
        if self.comm_lost:
            self.comm_lost = False
            self.event("comm_restored")

    def output(self) -> float:
        """The measured output as the faults make it read."""
        if "nan" in self.faults:
            return math.nan
        if "range" in self.faults:
            return OUT_OF_RANGE
        return self.y

    def set_actuator(self, name: str, value: float) -> None:
        """An actuator received a value."""
        now = time.monotonic()
        with self.lock:
            self.writes += 1
            self.last_write[name] = {"value": value, "t": now}
            self.history.append({"t": now, "name": name, "value": value})
            del self.history[:-HISTORY]
            self.actuators[name] = value
            self.u = float(self.to_u(self.actuators))
            if all(self.actuators.get(k) == v for k, v in self.safe.items()):
                if self.safe_since is None:
                    self.safe_since = now
            else:
                self.safe_since = None

    # ------------------------------------------------------------ faults
    def event(self, kind: str, **extra: Any) -> None:
        """Remember a fault or watchdog event with its time."""
        self.events.append({"t": time.monotonic(), "event": kind, **extra})
        print(f"rig-sim: {kind}", flush=True)

    def inject(self, kind: str, replug: bool = True) -> None:
        """Apply one fault (or clear them); a pty's ``drop`` plugs a new one in if ``replug``."""
        if kind == "clear":
            self.faults.clear()
        elif kind in ("drop", "replug"):
            if kind == "drop" and self.drop_hook is not None:
                self.drop_hook()
            if replug and self.replug_hook is not None:
                self.replug_hook()
        else:
            self.faults.add(kind)
        self.event(kind)

    def schedule(self, faults: list[tuple[str, float, float | None]]) -> None:
        """Run the --fault schedule (times from the first request)."""
        def run() -> None:
            while self.first_request_t is None and not self.stop.is_set():
                time.sleep(0.005)
            plan = []
            for kind, t, dur in faults:
                # a timed drop of a pty stays unplugged for D s
                plan.append((t, kind, dur is None))
                if dur is not None:
                    plan.append((t + dur, "clear" if kind != "drop" else "replug", True))
            for t, kind, replug in sorted(plan):
                while not self.stop.is_set() and time.monotonic() < self.first_request_t + t:
                    time.sleep(0.001)
                if self.stop.is_set():
                    break
                self.inject(kind, replug=replug)
        threading.Thread(target=run, daemon=True, name="faults").start()

    # ------------------------------------------------------------ physics
    def run_physics(self) -> None:
        """One model step per sample_time on an absolute schedule; snapshots every 50 ms."""
        t0 = time.monotonic()
        next_state = t0
        while not self.stop.is_set():
            now = time.monotonic()
            while t0 + (self.steps + 1) * self.ts <= now:
                self._check_comm(now)
                with self.lock:
                    u = self.u
                y = float(self.plant.step(u))
                self.y = y
                self.steps += 1
            if now >= next_state:
                self.write_state()
                next_state += STATE_PERIOD_S
            wake = min(t0 + (self.steps + 1) * self.ts, next_state)
            self.stop.wait(max(0.0, wake - time.monotonic()))
        self.write_state()

    def _check_comm(self, now: float) -> None:
        if (self.comm_watchdog > 0 and not self.comm_lost and self.first_request_t is not None
                and now - self.last_request_t > self.comm_watchdog):
            self.comm_lost = True
            for name, value in self.safe.items():
                self.set_actuator(name, value)
            self.event("comm_watchdog", silent_s=now - self.last_request_t)

    def snapshot(self) -> dict[str, Any]:
        """What a test reads: level, u, actuators (and when each last received a value)."""
        with self.lock:
            return {"t": time.monotonic(), "model": self.model, "y": self.y, "u": self.u,
                    "steps": self.steps, "actuators": dict(self.actuators),
                    "safe_state": dict(self.safe),
                    "safe": all(self.actuators.get(k) == v for k, v in self.safe.items()),
                    "safe_since": self.safe_since,
                    "last_write": dict(self.last_write), "writes": self.writes,
                    "requests": self.requests, "first_request_t": self.first_request_t,
                    "last_request_t": self.last_request_t, "faults": sorted(self.faults),
                    "events": list(self.events), "history": list(self.history)}

    def write_state(self) -> None:
        """Rewrite the state file atomically."""
        if not self.state_path:
            return
        tmp = f"{self.state_path}.tmp"
        with open(tmp, "w") as f:
            json.dump(self.snapshot(), f)
        os.replace(tmp, self.state_path)


# --------------------------------------------------------------------------- Modbus

def modbus_rig(config: Any, where: tuple[str, int] | str, args: argparse.Namespace) -> None:
    """Serve the rig over Modbus TCP at ``(host, port)``, or RTU on a device, until stopped."""
    from pymodbus.constants import ExcCodes
    from pymodbus.datastore import ModbusServerContext
    from pymodbus.datastore.context import ModbusBaseDeviceContext
    from pymodbus.exceptions import NoSuchIdException
    from pymodbus.framer import FramerType
    from pymodbus.server import ModbusSerialServer, ModbusTcpServer

    p = config.params("plant_hw")
    outs, ins = parse_map(p["outputs"], p["inputs"], (p["u_min"], p["u_max"]))
    unit = int(p["modbus_unit"])
    safe = {e.name: float(e.safe) for e in ins}
    rig = Rig(config, safe, safe, lambda a: command_of(ins, a), args.comm_watchdog, args.state)
    by_table: dict[tuple[int, str], list[Any]] = {}
    for e in outs + ins:
        by_table.setdefault((unit if e.unit is None else e.unit, e.table), []).append(e)

    class Device(ModbusBaseDeviceContext):
        """One unit: registers computed from the rig, writes routed to its actuators."""

        def __init__(self, dev: int) -> None:
            self.dev = dev

        def _entries(self, table: str, address: int, count: int) -> list[Any] | None:
            entries = [e for e in by_table.get((self.dev, table), [])
                       if address <= e.address and e.address + e.count <= address + count]
            covered = sum(e.count for e in entries)
            return entries if covered == count else None

        def getValues(self, func_code: int, address: int, count: int = 1) -> Any:  # noqa: N802
            table = {"i": "input", "h": "holding", "c": "coil"}.get(self.decode(func_code))
            entries = self._entries(table, address, count) if table else None
            if not entries:
                return ExcCodes.ILLEGAL_ADDRESS
            rig.served()
            words: list[Any] = []
            for e in sorted(entries, key=lambda e: e.address):
                if e in outs:
                    value = rig.output()
                    # as read, faults included (an integer register cannot hold NaN)
                    words += e.encode(value if math.isfinite(value) or e.kind == "float32"
                                      else OUT_OF_RANGE, clamp=False)
                elif e.table == "coil":
                    words.append(bool(rig.actuators[e.name]))
                else:
                    words += e.encode(rig.actuators[e.name])
            return words

        def setValues(self, func_code: int, address: int, values: list[Any]) -> Any:  # noqa: N802
            table = {"h": "holding", "c": "coil"}.get(self.decode(func_code))
            entries = self._entries(table, address, len(values)) if table else None
            if not entries or any(e in outs for e in entries):
                return ExcCodes.ILLEGAL_ADDRESS
            rig.served()
            for e in entries:
                off = e.address - address
                value = (1.0 if values[off] else 0.0) if e.table == "coil" else \
                    e.decode(list(values[off:off + e.count]))
                rig.set_actuator(e.name, value)
            return None

    devices = {d: Device(d) for d in {k[0] for k in by_table}}

    class Context(ModbusServerContext):
        """The units; none while muted (the server then does not answer at all)."""

        def __getitem__(self, device_id: int) -> Any:
            if "mute" in rig.faults or device_id not in devices:
                raise NoSuchIdException(f"unit {device_id} not answering")
            return devices[device_id]

    context = Context(devices=devices, single=False)
    loop = asyncio.new_event_loop()
    holder: dict[str, Any] = {}
    up = threading.Event()

    if isinstance(where, tuple):
        label = f"Modbus TCP at {where[0]}:{where[1]}"
    else:
        cable: Pty | None = None
        if where == "pty":
            server_end, cable = Pty(), Pty(args.pty_link)
            null_modem(server_end, cable, rig.stop)
            where = os.ttyname(server_end.slave)
            rig.drop_hook, rig.replug_hook = cable.unplug, cable.plug
        label = f"Modbus RTU on {cable.path if cable else where}"

    async def start() -> None:
        if isinstance(where, tuple):
            server: Any = ModbusTcpServer(context, address=where, ignore_missing_devices=True)
        else:
            server = ModbusSerialServer(context, framer=FramerType.RTU, port=where,
                                        baudrate=int(p["serial_baudrate"]),
                                        ignore_missing_devices=True)
        holder["server"] = server
        try:
            await server.serve_forever(background=True)
        except (OSError, RuntimeError) as exc:
            holder["error"] = exc
            up.set()
            return
        up.set()
        with contextlib.suppress(asyncio.CancelledError):
            await server.serving

    def drop() -> None:
        def close_all() -> None:
            for conn in list(holder["server"].active_connections.values()):
                conn.close()
        loop.call_soon_threadsafe(close_all)
    if isinstance(where, tuple):
        rig.drop_hook = drop

    def serve() -> None:
        asyncio.set_event_loop(loop)
        loop.run_until_complete(start())
    threading.Thread(target=serve, daemon=True, name="modbus").start()
    up.wait(10.0)
    if "error" in holder or "server" not in holder:
        exc = holder.get("error")
        raise UsageError(f"{label}: cannot serve: {getattr(exc, 'strerror', None) or exc}")
    print(f"rig-sim: {rig.model} over {label}, units {sorted(devices)}, Ts {rig.ts:g} s",
          flush=True)
    run_rig(rig, args)
    with contextlib.suppress(Exception):
        asyncio.run_coroutine_threadsafe(holder["server"].shutdown(), loop).result(2.0)


# --------------------------------------------------------------------------- serial

def serial_rig(config: Any, device: str, args: argparse.Namespace) -> None:
    """Serve the rig over the ASCII line protocol until stopped."""
    p = config.params("plant_hw")
    term = str(p["line_terminator"]).encode().decode("unicode_escape").encode()
    read_req = request(str(p["read_request"]), np.zeros(1)).encode()
    # the write request as the device parses it: {u} / {u0} are numbers
    write_pat, write_idx = response_pattern(str(p["write_request"]), "u")
    read_fmt = re.sub(r"\{y(\d*)(:[^}]*)?\}", lambda m: "{y" + (m.group(2) or "") + "}",
                      str(p["read_response"]))
    ack = str(p["write_response"])
    safe = {"u": float(p["safe_command"])}
    rig = Rig(config, safe, safe, lambda a: a["u"], args.comm_watchdog, args.state)
    port: Device = Pty(args.pty_link) if device == "pty" else Device(device)
    if isinstance(port, Pty):
        rig.drop_hook, rig.replug_hook = port.unplug, port.plug
    print(f"rig-sim: {rig.model} over the serial line protocol on {port.path}, "
          f"Ts {rig.ts:g} s", flush=True)

    def answer(line: bytes) -> bytes | None:
        if "mute" in rig.faults:
            return None
        text = line.decode(errors="replace").strip()
        if "garbage" in rig.faults:
            rig.served()
            return b"#?garbled" + term
        if text.encode() == read_req.strip():
            rig.served()
            y = rig.output()
            return read_fmt.format(y=y).encode() + term
        m = write_pat.match(text)
        if m is not None:
            rig.served()
            try:
                value = float(m.group(1 + write_idx.index(0)))
            except ValueError:
                return b"ERR" + term
            rig.set_actuator("u", value)
            return ack.encode() + term
        return b"ERR" + term

    def serve() -> None:
        buf = b""
        while not rig.stop.is_set():
            chunk = port.read(0.05)
            if chunk is None:
                buf = b""        # unplugged: what was half sent is gone
                continue
            buf += chunk
            while term in buf:
                line, buf = buf.split(term, 1)
                out = answer(line)
                if out:
                    port.write(out)
    threading.Thread(target=serve, daemon=True, name="serial").start()
    run_rig(rig, args)


# --------------------------------------------------------------------------- main loop

def run_rig(rig: Rig, args: argparse.Namespace) -> None:
    """Physics, scheduled faults, stdin commands, until SIGINT/SIGTERM or --duration."""
    rig.schedule([parse_fault(f) for f in args.fault])

    def on_signal(signum: int, frame: Any) -> None:
        rig.stop.set()
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    def commands() -> None:
        for line in sys.stdin:
            word = line.strip()
            if word == "state":
                print(json.dumps(rig.snapshot()), flush=True)
            elif word in FAULTS:
                rig.inject(word)
            elif word:
                print(f"rig-sim: unknown command {word!r} (state, {', '.join(FAULTS)})",
                      flush=True)
    threading.Thread(target=commands, daemon=True, name="stdin").start()
    if args.duration:
        threading.Timer(args.duration, rig.stop.set).start()
    rig.run_physics()
    print(f"rig-sim: stopped after {rig.steps} steps, {rig.requests} requests; actuators "
          f"{rig.actuators}", flush=True)


def main(args: argparse.Namespace) -> int:
    """Run the rig simulator."""
    config = load_config(args.config)
    if args.rt_priority > 0:
        with contextlib.suppress(OSError):   # not permitted: normal scheduling
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt_priority))
    for f in args.fault:
        parse_fault(f)
    if args.state:
        Path(args.state).parent.mkdir(parents=True, exist_ok=True)
    if args.pty_link and "pty" not in (args.modbus_rtu, args.serial):
        raise UsageError("--pty-link names a pty rig-sim makes: --serial or --modbus-rtu pty")
    if args.modbus:
        host, sep, port = args.modbus.rpartition(":")
        if not sep or not port.isdigit() or not 0 < int(port) < 65536:
            raise UsageError(f"--modbus {args.modbus!r}: expected HOST:PORT")
        where: tuple[str, int] | str = (host or "127.0.0.1", int(port))
        what = f"--modbus {args.modbus}"
    else:
        where = args.modbus_rtu or args.serial
        what = f"--modbus-rtu {where}" if args.modbus_rtu else f"--serial {where}"
    try:
        (serial_rig if args.serial else modbus_rig)(config, where, args)
    except OSError as exc:
        raise UsageError(f"{what}: {exc.strerror or exc}") from None
    return EXIT_OK
