import numpy as np
import pytest

from neuro_mrac.wire import Codec, DropCounter, WireError, parse

rclpy_serialization = pytest.importorskip("rclpy.serialization")
std_msgs = pytest.importorskip("std_msgs.msg")


def ros_message(data, dims=()):
    msg = std_msgs.Float64MultiArray()
    msg.data = [float(v) for v in data]
    msg.layout.dim = [std_msgs.MultiArrayDimension(label=lab, size=s, stride=st)
                      for lab, s, st in dims]
    return rclpy_serialization.serialize_message(msg)


CODEC = Codec.of(("W1", "b1"), ((2, 3), (2,)))


def test_encoded_bytes_are_a_standard_message():
    """what the codec writes, rclpy deserialises with the same layout and data."""
    raw = CODEC.encode(5, np.arange(8.0))
    msg = rclpy_serialization.deserialize_message(raw, std_msgs.Float64MultiArray)
    assert list(msg.data) == [5.0] + list(np.arange(8.0))
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == [
        ("k", 1, 1), ("W1", 6, 3), ("b1", 2, 2)]


def test_decodes_what_rclpy_serialises():
    """a message built by rclpy (its own padding bytes) decodes through the slow path."""
    raw = ros_message([3.0, *range(8)], CODEC.dims)
    k, payload = CODEC.decode(raw)
    assert k == 3 and payload.tolist() == list(map(float, range(8)))
    assert CODEC.split(payload)["W1"].shape == (2, 3)


def test_bare_array_of_the_right_length_is_accepted():
    """`ros2 topic pub` style messages without a layout still work."""
    assert CODEC.decode(ros_message([1.0] + [0.0] * 8))[0] == 1


@pytest.mark.parametrize("raw, cause", [
    (ros_message([1.0, 2.0]), "length"),
    (ros_message([1.0, np.nan] + [0.0] * 7), "non_finite"),
    (ros_message([1.5] + [0.0] * 8), "index"),
    (ros_message([-1.0] + [0.0] * 8), "index"),
    (ros_message([1.0] + [0.0] * 8, [("k", 1, 1), ("W2", 6, 3), ("b1", 2, 2)]), "layout"),
    (ros_message([1.0] + [0.0] * 8, [("k", 1, 1), ("W1", 6, 2), ("b1", 2, 2)]), "shape"),
    (b"\x00\x01\x00\x00\xff", "malformed"),
    (b"garbage", "malformed"),
])
def test_bad_messages_raise_with_a_cause(raw, cause):
    """every validation failure names a stable cause for the drop counters."""
    with pytest.raises(WireError) as info:
        CODEC.decode(raw)
    assert info.value.cause == cause


def test_parse_reads_any_layout():
    """parse returns the dims and the data of any Float64MultiArray."""
    dims, data = parse(ros_message([1.0, 2.0], [("k", 1, 1), ("y", 1, 1)]))
    assert dims == [("k", 1, 1), ("y", 1, 1)] and data.tolist() == [1.0, 2.0]


def test_drop_counter_says_first_time_only():
    """the first drop of a cause is reported, later ones only counted."""
    c = DropCounter()
    assert c.add("plant/command", "length") is True
    assert c.add("plant/command", "length") is False
    assert c.add("plant/command", "non_finite") is True
    assert c.counts == {"plant/command": {"length": 2, "non_finite": 1}} and c.total == 3
