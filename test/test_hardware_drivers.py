"""Drivers against the real protocol stacks: the rig simulator's pymodbus servers (TCP on
loopback, RTU over a null-modem pair of ptys), and a pty pair for the serial line. No
ROS here."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rig import MODBUS, QUADRUPLE, SERIAL, RigSim, free_port, rig_config

from neuro_mrac.core.config import load_config
from neuro_mrac.errors import UsageError
from neuro_mrac.hardware.driver import DeviceError, load_driver
from neuro_mrac.hardware.registers import TYPES, from_registers, parse_entry, to_registers


@pytest.mark.parametrize("kind", list(TYPES))
@pytest.mark.parametrize("order", ["big", "little"])
def test_register_types_round_trip_in_both_word_orders(kind, order):
    values = [3.217, -7.5, 123456.0] if kind == "float32" else [0, 1, 1234, 65535, -3]
    for v in values:
        words = to_registers(v, kind, order)
        assert len(words) == TYPES[kind][1] and all(0 <= w <= 0xFFFF for w in words)
        got = from_registers(words, kind, order)
        if kind == "float32":
            assert got == pytest.approx(v, rel=1e-6)
        else:   # integers saturate at their type's range
            lo, hi = {"int16": (-32768, 32767), "uint16": (0, 65535),
                      "int32": (-2**31, 2**31 - 1), "uint32": (0, 2**32 - 1)}[kind]
            assert got == min(hi, max(lo, v))
    if TYPES[kind][1] == 2:   # the word order really swaps the words
        assert to_registers(70000.0, kind, "big") == to_registers(70000.0, kind, "little")[::-1]


def test_scale_offset_and_clamp_of_an_actuator():
    e = parse_entry("name=dc table=holding address=3 type=int16 scale=0.01 offset=-1 min=0 "
                    "max=10 safe=0", "t", False, (-10, 10))
    assert e.encode(4.5) == [550] and e.decode([550]) == pytest.approx(4.5)
    assert e.encode(-3.0) == e.encode(0.0) and e.encode(99.0) == e.encode(10.0)
    coil = parse_entry("name=ac table=coil address=0 on_below=0 safe=off", "t", False, (-10, 10))
    assert coil.coil_on(-0.1) and not coil.coil_on(0.0) and coil.on_value == -10


@pytest.mark.parametrize("entry, says", [
    ("table=input address=0 type=float64", "'type' must be one of"),
    ("table=coil address=0 safe=off", "'table' must be one of input, holding"),
    ("table=input address=x", "'address' must be an integer"),
    ("table=input address=0 scale=0", "'scale' must be finite and non-zero"),
    ("table=input address=0 colour=red", "unknown field 'colour'"),
    ("table=input address0", "is not key=value"),
])
def test_a_bad_output_entry_is_one_line_naming_it(entry, says):
    with pytest.raises(UsageError) as exc:
        parse_entry(entry, "plant_hw: outputs", True, (-1, 1))
    assert says in str(exc.value) and "\n" not in str(exc.value)


def test_an_input_needs_its_safe_state():
    with pytest.raises(UsageError, match="needs 'safe'"):
        parse_entry("table=holding address=0", "plant_hw: inputs", False, (-1, 1))


def test_driver_names_resolve_and_a_bad_one_is_refused():
    assert type(load_driver("modbus")).__name__ == "ModbusDriver"
    assert type(load_driver("serial")).__name__ == "SerialDriver"
    assert type(load_driver("example_driver:ModelDriver")).__name__ == "ModelDriver"
    for bad, says in (("canbus", "neither a built-in"), ("nosuch_mod:X", "cannot import"),
                      ("example_driver:Nope", "has no class"), ("math:pi", "lacks")):
        with pytest.raises(UsageError, match=says):
            load_driver(bad)


def _modbus_params(port: int, **extra) -> dict:
    p = load_config(MODBUS).params("plant_hw")
    p.update({"modbus_port": port, "io_timeout": 0.1, **extra})
    return p


def _actuators(rig, want: dict) -> None:
    """Until the rig's actuators hold ``want`` (what the driver just wrote)."""
    rig.wait_state(lambda s: s["actuators"] == want, f"actuators {want}")


def _drive_the_register_map(d, rig) -> None:
    """Read y, drive each actuator through the map, then the safe state; as the rig saw it."""
    assert d.read()[0] == pytest.approx(2.0, abs=0.05)             # y0 of the rig, gallons
    d.write(np.array([-2.0]))                                       # drain: AC pump coil
    _actuators(rig, {"dc_pump": 0.0, "ac_pump": 1.0})
    d.write(np.array([3.0]))                                        # fill: DC pump volts
    _actuators(rig, {"dc_pump": 3.0, "ac_pump": 0.0})
    level = d.read()[0]
    deadline = time.monotonic() + 10
    while d.read()[0] <= level:                                     # the pump fills the tank
        assert time.monotonic() < deadline, f"the level stayed at {level} for 10 s"
        time.sleep(0.05)
    d.write_safe()
    rig.wait_state(lambda s: s["safe"] and s["actuators"] == s["safe_state"], "the safe state")


def _mute_then_drop(d, rig, io_timeout: float) -> None:
    """A mute unit times out after io_timeout; a dropped link fails, then connect() works."""
    rig.apply("mute")
    t0 = time.monotonic()
    with pytest.raises(DeviceError, match="input register 0 .level."):
        d.read()
    assert io_timeout - 0.01 <= time.monotonic() - t0 < 3 * io_timeout + 0.2
    rig.apply("clear")
    rig.apply("drop")
    with pytest.raises(DeviceError):
        d.read()
    d.connect()
    assert math.isfinite(d.read()[0])


def test_modbus_driver_reads_writes_and_raises_on_each_fault(tmp_path):
    port = free_port()
    rig = RigSim(MODBUS, tmp_path, modbus_port=port, comm_watchdog=0)
    d = load_driver("modbus")
    try:
        d.open(_modbus_params(port))
        _drive_the_register_map(d, rig)
        for fault, says in (("nan", "reads nan"), ("range", "outside [-0.5, 10.5]")):
            rig.apply(fault)
            with pytest.raises(DeviceError, match=says.replace("[", r"\[")):
                d.read()
            rig.apply("clear")
            assert math.isfinite(d.read()[0])
        _mute_then_drop(d, rig, io_timeout=0.1)        # TCP: the server listens on
    finally:
        d.close()
        rig.stop()


def test_modbus_rtu_driver_over_a_null_modem_pty_pair(tmp_path):
    """the driver in rtu mode reads and writes the map through pymodbus's serial server."""
    link = tmp_path / "ttyRIG"
    rig = RigSim(MODBUS, tmp_path, rtu=True, pty_link=link, comm_watchdog=0)
    assert rig.device == str(link)
    d = load_driver("modbus")
    try:
        # io_timeout with slack: the relay between the ptys is two threads of rig-sim
        d.open(_modbus_params(0, modbus_transport="rtu", serial_device=str(link),
                              io_timeout=1.0))
        _drive_the_register_map(d, rig)
        rig.apply("nan")
        with pytest.raises(DeviceError, match="reads nan"):
            d.read()
        rig.apply("clear")
        _mute_then_drop(d, rig, io_timeout=1.0)        # RTU: a new pty, same name
    finally:
        d.close()
        rig.stop()


def test_modbus_driver_drives_the_quadruple_tank_at_a_speedup(tmp_path):
    """Example 6 over Modbus: two levels read, two pumps written, the plant 10x faster."""
    port = free_port()
    rig = RigSim(QUADRUPLE, tmp_path, modbus_port=port, comm_watchdog=0, speedup=10)
    d = load_driver("modbus")
    try:
        p = load_config(QUADRUPLE).params("plant_hw")
        d.open(dict(p, modbus_port=port))
        assert d.simulator_speedup() == 10.0       # the device says what it is
        # the rig waits at its operating point until it is first driven
        time.sleep(0.3)
        assert d.read() == pytest.approx([12.4, 12.7], abs=1e-5)
        assert rig.state()["steps"] == 0
        d.write(np.array([6.0, 1.0]))               # pump 1 up, pump 2 down
        t0 = time.monotonic()
        time.sleep(1.0)
        h = d.read()
        s = rig.state()
        elapsed = s["t"] - s["driven_t"]
        assert s["actuators"] == {"pump1": 6.0, "pump2": 1.0} and s["u"] == [6.0, 1.0]
        # a step of Ts = 0.1 s of plant time every 10 ms of wall time
        assert abs(s["steps"] - elapsed / 0.01) <= 5, (s["steps"], elapsed)
        assert h[0] > 12.5 and h[1] < 12.6, h       # h1 fills, h2 drains
        assert time.monotonic() - t0 < 1.5
        d.write_safe()
        time.sleep(0.12)
        s = rig.state()
        assert s["safe"] and s["actuators"] == {"pump1": 0.0, "pump2": 0.0}
    finally:
        d.close()
        rig.stop()


def test_a_device_that_does_not_say_it_simulates_reports_no_speedup(tmp_path):
    """a Modbus server without the simulator's identification, and rig-sim at 1x."""
    import asyncio
    import threading

    from pymodbus.datastore import (
        ModbusDeviceContext,
        ModbusSequentialDataBlock,
        ModbusServerContext,
    )
    from pymodbus.server import ModbusTcpServer

    port = free_port()
    blocks = {t: ModbusSequentialDataBlock(0, [0] * 8) for t in ("ir", "hr", "co")}
    context = ModbusServerContext(devices=ModbusDeviceContext(**blocks), single=True)
    loop = asyncio.new_event_loop()
    up = threading.Event()
    servers = []

    async def serve() -> None:
        servers.append(ModbusTcpServer(context, address=("127.0.0.1", port)))
        up.set()
        await servers[0].serve_forever()
    threading.Thread(target=lambda: loop.run_until_complete(serve()), daemon=True).start()
    assert up.wait(5)
    rig = RigSim(MODBUS, tmp_path, modbus_port=(rig_port := free_port()), comm_watchdog=0)
    devices = [load_driver("modbus"), load_driver("modbus")]
    try:
        entries = {"outputs": ["name=y table=input address=0 type=uint16"],
                   "inputs": ["name=u table=holding address=0 safe=0"]}
        deadline = time.monotonic() + 5
        while True:     # the plain server may take a moment to listen
            try:
                devices[0].open(_modbus_params(port, **entries))
                break
            except DeviceError:
                if time.monotonic() > deadline:
                    raise
        assert devices[0].simulator_speedup() is None
        devices[1].open(_modbus_params(rig_port))
        assert devices[1].simulator_speedup() == 1.0
    finally:
        for d in devices:
            d.close()
        rig.stop()
        asyncio.run_coroutine_threadsafe(servers[0].shutdown(), loop).result(5)


def test_serial_driver_over_a_pty_counts_timeouts_and_malformed_lines(tmp_path):
    rig = RigSim(SERIAL, tmp_path, comm_watchdog=0)
    d = load_driver("serial")
    p = load_config(SERIAL).params("plant_hw")
    p.update(serial_device=rig.device, io_timeout=0.1)
    try:
        d.open(p)
        assert d.read()[0] == pytest.approx(2.0, abs=0.05)
        d.write(np.array([4.5]))
        _actuators(rig, {"u": 4.5})
        d.write_safe()
        rig.wait_state(lambda s: s["safe"], "the safe state")
        rig.apply("garbage")
        with pytest.raises(DeviceError, match="malformed answer"):
            d.read()
        rig.apply("clear")
        rig.apply("nan")
        with pytest.raises(DeviceError, match="non-finite"):
            d.read()
        rig.apply("clear")
        rig.apply("mute")
        with pytest.raises(DeviceError, match="no answer to 'R' within 0.1 s"):
            d.read()
        rig.apply("clear")
        assert math.isfinite(d.read()[0])
        assert d.stats() == {"malformed_lines": 2, "timeouts": 1}
    finally:
        d.close()
        rig.stop()


def test_serial_driver_fails_on_an_unplugged_pty_and_reopens_the_new_one(tmp_path):
    """the drop fault closes the pty: one DeviceError, then connect() opens its successor."""
    link = tmp_path / "ttyRIG"
    rig = RigSim(SERIAL, tmp_path, comm_watchdog=0, pty_link=link)
    d = load_driver("serial")
    p = load_config(SERIAL).params("plant_hw")
    # a long io_timeout, so "no wait" stands out from it on a loaded machine too
    p.update(serial_device=str(link), io_timeout=1.0)
    try:
        d.open(p)
        before = link.resolve()
        assert math.isfinite(d.read()[0])
        rig.apply("drop")
        t0 = time.monotonic()
        with pytest.raises(DeviceError, match="ttyRIG"):
            d.read()
        assert time.monotonic() - t0 < 0.5                          # no io_timeout wait
        assert link.resolve() != before                             # a new pty, same name
        d.connect()
        assert d.read()[0] == pytest.approx(2.0, abs=0.5)
        d.write(np.array([4.5]))
        _actuators(rig, {"u": 4.5})
    finally:
        d.close()
        rig.stop()


def test_serial_formats_are_configurable(tmp_path):
    cfg = rig_config(tmp_path, SERIAL, plant_hw__read_request="MEAS?",
                     plant_hw__read_response="LEVEL={y} gal",
                     plant_hw__write_request="SET {u:.2f}",
                     plant_hw__write_response="ACK", plant_hw__line_terminator="\\r\\n")
    rig = RigSim(cfg, tmp_path, comm_watchdog=0)
    d = load_driver("serial")
    p = load_config(cfg).params("plant_hw")
    p.update(serial_device=rig.device)
    try:
        d.open(p)
        assert d.read()[0] == pytest.approx(2.0, abs=0.05)
        d.write(np.array([-1.25]))
        _actuators(rig, {"u": -1.25})
    finally:
        d.close()
        rig.stop()


def test_the_documented_example_driver_runs_the_rig_model():
    d = load_driver("example_driver:ModelDriver")
    p = load_config(MODBUS).params("plant_hw")
    p["driver_args"] = ["model=two_tank_rig"]
    d.open(p)
    y0 = d.read()
    assert y0.shape == (1,) and y0[0] == pytest.approx(2.0, abs=0.05)
    d.write(np.array([8.0]))                     # DC pump well above its dead band
    for _ in range(50):
        y = d.read()
    assert y[0] > y0[0] + 0.5
    d.write_safe()
    held = d.read()[0]
    assert d.read()[0] == pytest.approx(held, abs=0.02)   # pumps off: the level holds
    d.close()
