"""``neuro-mrac rig-sim``: the config's simulated plant served over a real device protocol.

Rehearse the swap to hardware on one machine: the rig simulator runs the
``plant_sim`` section's model (``two_tank_rig`` for the two-tank rig, ``quadruple_tank``
for Example 6's two levels and two pumps) in real time on its own clock (one model step
every ``sample_time``, applying what its actuators hold; ``--speedup N``: every
``sample_time / N``, ``neuro_mrac.hardware.rig``), and serves it

* over Modbus TCP (``--modbus HOST:PORT``, a pymodbus server) with the register map
  of the config's ``plant_hw`` section (``outputs``: y[index] encoded into its input
  or holding registers; ``inputs``: the holding registers and coils the driver writes,
  read back into u[index] as ``neuro_mrac.hardware.registers.command_of`` says), and
  the device identification that names it the simulator and its speed-up,
* over Modbus RTU (``--modbus-rtu DEVICE``, same map; ``pty``: a null-modem pair), or
* over a serial line (``--serial DEVICE``, or ``--serial pty`` to create a pty pair and
  print the slave's path) with the ASCII line protocol of the ``plant_hw`` section
  (a 1 x 1 plant).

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
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac.core.config import load_config
from neuro_mrac.core.sizes import plant_sizes
from neuro_mrac.errors import EXIT_OK, UsageError
from neuro_mrac.hardware.identity import identity_fields
from neuro_mrac.hardware.pty import Device, Pty, null_modem
from neuro_mrac.hardware.registers import command_of, parse_map
from neuro_mrac.hardware.rig import FAULTS, OUT_OF_RANGE, Rig
from neuro_mrac.hardware.serial_line import request, response_pattern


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
    parser.add_argument("--speedup", type=float, default=1.0, metavar="N",
                        help="step the plant's sample_time every sample_time / N of wall time "
                             "(a slow rig rehearsed N times faster; `neuro-mrac run --speedup "
                             "N` drives it; default 1)")


def parse_fault(text: str) -> tuple[str, float, float | None]:
    """``KIND@T[+D]`` -> (kind, t, duration)."""
    m = re.fullmatch(r"([a-z]+)@([0-9.]+)(?:\+([0-9.]+))?", text)
    if m is None or m.group(1) not in FAULTS:
        raise UsageError(f"--fault {text!r}: expected KIND@T[+D], KIND one of "
                         f"{', '.join(FAULTS)}")
    return m.group(1), float(m.group(2)), float(m.group(3)) if m.group(3) else None


# --------------------------------------------------------------------------- Modbus

def modbus_rig(config: Any, where: tuple[str, int] | str, args: argparse.Namespace) -> None:
    """Serve the rig over Modbus TCP at ``(host, port)``, or RTU on a device, until stopped."""
    from pymodbus import ModbusDeviceIdentification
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
    n, r = plant_sizes(config.params("plant_sim"))
    for what, entries, count in (("outputs", outs, n), ("inputs", ins, r)):
        indices = sorted({e.index for e in entries})
        if indices != list(range(count)):
            raise UsageError(f"plant_hw: the register map's {what} serve indices {indices}; "
                             f"the plant has {count} {what[:-1]}{'s' if count != 1 else ''} "
                             f"(index 0..{count - 1}, each at least once)")
    rig = Rig(config, safe, lambda a: [command_of(ins, a, i) for i in range(r)],
              args.comm_watchdog, args.state, args.speedup)
    identity = ModbusDeviceIdentification(info_name=identity_fields(rig.model, rig.speedup))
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
                    value = rig.output(e.index)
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
            server: Any = ModbusTcpServer(context, address=where, identity=identity,
                                          ignore_missing_devices=True)
        else:
            server = ModbusSerialServer(context, framer=FramerType.RTU, port=where,
                                        baudrate=int(p["serial_baudrate"]), identity=identity,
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
    print(f"rig-sim: {rig.model} over {label}, units {sorted(devices)}, {rig.clock()}",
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
    sizes = plant_sizes(config.params("plant_sim"))
    if sizes != (1, 1):
        raise UsageError(f"rig-sim: the serial line protocol serves a 1 x 1 plant; "
                         f"{config.params('plant_sim')['model']!r} has n = {sizes[0]}, "
                         f"r = {sizes[1]} (serve it over Modbus)")
    safe = {"u": float(p["safe_command"])}
    rig = Rig(config, safe, lambda a: [a["u"]], args.comm_watchdog, args.state, args.speedup)
    port: Device = Pty(args.pty_link) if device == "pty" else Device(device)
    if isinstance(port, Pty):
        rig.drop_hook, rig.replug_hook = port.unplug, port.plug
    print(f"rig-sim: {rig.model} over the serial line protocol on {port.path}, "
          f"{rig.clock()}", flush=True)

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
    if not math.isfinite(args.speedup) or not 1.0 <= args.speedup <= 1000.0:
        raise UsageError(f"--speedup {args.speedup:g}: must be within 1-1000")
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
