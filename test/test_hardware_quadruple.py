"""Example 6 (the quadruple tank, n = r = 2) in realtime over Modbus TCP against rig-sim.

config/example6_modbus.yaml: plant_hw reads the two levels and writes the two pumps over
a real Modbus TCP link to ``rig-sim``, both at a speed-up of 5: a sample every 20 ms of
wall time (the margin sample time on a loaded 2-core host, README Test), the plant
stepping Ts = 0.1 s per sample. 600 s of plant time (2 minutes of wall time) hold both
single-level steps (h1 at 200 s, h2 at 400 s), so each output has its 3 cm yd range, and
the last third (400-600 s) holds h2's step. The in-process loop there, seeds 0-2: rmse
h1 0.028-0.082, h2 0.100-0.105 cm; the full 1200 s over this link is doc/hardware.md's.
"""

from __future__ import annotations

import numpy as np
import pytest
import rig
from conftest import Orchestrator, assert_timing_only

pytestmark = [pytest.mark.ros, pytest.mark.realtime]   # hardware has no lockstep

SPEEDUP = 5
DURATION = 600.0          # s of plant time
TRACKS = 0.05             # each output's rmse over the last third, of its yd range
# A loaded host can stall rig-sim or plant_hw longer than the config's io_timeout (0.2 s,
# a device fault on a real link): here such a stall is a late sample (as
# test_hardware_graph.py's tracking runs).
IO_TIMEOUT = 1.0


def rosbags_columns(bag, topic: str, first: int, count: int) -> dict[int, np.ndarray]:
    """k -> data[first:first + count] of ``topic``'s messages, read with rosbags."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    rows = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, _, raw in reader.messages(connections=conns):
            data = reader.deserialize(raw, conn.msgtype).data
            rows[int(data[0])] = np.asarray(data[1 + first:1 + first + count], float)
    return rows


def test_example6_over_modbus_at_a_speedup_tracks_and_records_a_bag(domain, tmp_path):
    """both levels within 5 % of their yd range over the last third, the bag read by both."""
    port = rig.free_port()
    cfg = rig.rig_config(tmp_path, rig.QUADRUPLE, "quadruple", plant_hw__modbus_port=port,
                     plant_hw__io_timeout=IO_TIMEOUT, glob__duration=DURATION)
    sim = rig.RigSim(cfg, tmp_path, modbus_port=port, speedup=SPEEDUP)
    try:
        o = Orchestrator([cfg, "--speedup", SPEEDUP], domain, tmp_path)
        rc = o.wait(DURATION / SPEEDUP + 120)
    finally:
        state = sim.stop()
    s = o.summary()
    n = round(DURATION / 0.1)
    io = s["plant_io"]
    per_output = [(o_["rmse_last_third"], o_["yd_peak_to_peak"]) for o_ in s["outputs"]]
    print(f"speedup {s['speedup']}: rmse_last_third, yd range per level {per_output}; misses "
          f"{s['deadline_misses']} of {s['samples']}, read {io['read']}, write "
          f"{io['write']}; reasons {s['reasons']}")
    assert s["failure"] is None and not s["data_lost"] and not s["diverged"], (
        s["failure"], o.stderr)
    assert_timing_only(rc, s)
    assert s["samples"] == n and s["speedup"] == SPEEDUP
    assert io["driver"] == "modbus" and io["faults"] == 0 and io["read"]["count"] >= n
    assert state["safe"], state["actuators"]      # the run's end left both pumps off
    # the bag: rosbags reads every plant/output but those plant_hw's resyncs stepped
    # unpublished, mcap counts every command published
    bag = tmp_path / s["bag"]
    ks = rig.plant_output_ks(bag)
    assert np.array_equal(ks, np.setdiff1d(np.arange(n), rig.unpublished_samples(s))), s["resyncs"]
    assert rig.mcap_count(bag, "/plant/command") == s["topics"]["plant/command"]["published"]
    # tracking, from the bag as rosbags reads it (y.0, y.1 of plant/output; yd.0, yd.1 of
    # reference after r.0, r.1), by sample index over the last third, as the summary's
    y = rosbags_columns(bag, "/plant/output", 0, 2)
    yd = rosbags_columns(bag, "/reference", 2, 2)
    third = [k for k in range(n - n // 3, n) if k in y and k in yd]
    # a sample missing there is one the summary counts as missing (a resync's skip), and
    # the figure is over most of the window, not a few samples a loaded host left
    counted = sum(s["gaps"].get(t, {}).get("missing", 0) for t in ("plant/output", "reference"))
    assert n // 3 - len(third) <= counted, (len(third), s["gaps"])
    assert len(third) >= n // 6, len(third)
    e = np.array([y[k] - yd[k] for k in third])
    rmse = np.sqrt((e ** 2).mean(axis=0))
    ranges = np.array([r for _, r in per_output])
    print(f"rosbags: rmse over the last third {rmse.round(4)} cm of {len(third)} samples; "
          f"bound {(TRACKS * ranges).round(3)}")
    assert rmse == pytest.approx([r for r, _ in per_output], rel=1e-6)
    assert np.all(ranges >= 2.9), ranges          # each level's step is in the run
    assert np.all(rmse <= TRACKS * ranges), (rmse, ranges)
