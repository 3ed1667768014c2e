import numpy as np
import pytest
from conftest import ROOT

from neuro_mrac import topics
from neuro_mrac.nodes.codec import LayoutCodec
from neuro_mrac.wire import (
    Codec,
    DropCounter,
    WireError,
    field_shapes,
    parse,
    topic_codec,
)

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
        ("k", 1, 1), ("W1", 2, 6), ("W1[1]", 3, 3), ("b1", 2, 2)]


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


SAMPLE_BAG = ROOT / "test" / "data" / "sample_example1.bag"


def test_a_row_matrix_and_a_vector_have_different_layouts():
    """a (1, h) field and an (h,) field of the same entries are told apart by the layout."""
    row, vec = Codec.of(("W2",), ((1, 4),)), Codec.of(("W2",), ((4,),))
    assert row.dims == [("k", 1, 1), ("W2", 1, 4), ("W2[1]", 4, 4)]
    assert vec.dims == [("k", 1, 1), ("W2", 4, 4)]
    assert field_shapes(row.dims) == [("k", (1,)), ("W2", (1, 4))]
    assert field_shapes(vec.dims) == [("k", (1,)), ("W2", (4,))]
    with pytest.raises(WireError) as info:
        vec.decode(row.encode(0, np.zeros(4)))
    assert info.value.cause == "shape"


@pytest.mark.parametrize("n, r", [(1, 1), (2, 2), (2, 3), (3, 1)])
def test_every_topic_is_sized_by_n_and_r(n, r):
    """y, r, yd, ym, y_hat have n entries, u r, dyhat_du n x r with both dims in the layout."""
    out = topic_codec(topics.PLANT_OUTPUT, n, r)
    assert out.dims == [("k", 1, 1), ("y", n, n), ("u_applied", r, r)]
    assert topic_codec(topics.PLANT_COMMAND, n, r).dims[1:] == [("u", r, r)]
    for t in (topics.REFERENCE, topics.AUGMENTED_OUTPUT, topics.IDENTIFIER_PREDICTION):
        assert topic_codec(t, n, r).dims[1:] == [(f, n, n) for f in t.fields]
    assert topic_codec(topics.SENSITIVITY, n, r).dims[1:] == [
        ("dyhat_du", n, n * r), ("dyhat_du[1]", r, r)]
    assert topic_codec(topics.CONTROLLER_STATUS, n, r).payload_size == 5
    y, u = np.arange(n) + 0.5, -np.arange(r) - 1.0
    k, payload = out.decode(out.encode(3, (y, u)))     # fields of their own sizes
    parts = out.split(payload)
    assert k == 3 and parts["y"].tolist() == y.tolist()
    assert parts["u_applied"].tolist() == u.tolist()


def test_siso_topics_keep_their_bytes():
    """for n = r = 1 every scalar topic's message is byte for byte the one of old."""
    for t in topics.DATA_TOPICS:
        if t is topics.IDENTIFIER_WEIGHTS:
            continue
        codec = topic_codec(t, 1, 1)
        if t is not topics.SENSITIVITY:   # dyhat_du is 1 x 1: its second dim is new
            assert codec.dims == codec.legacy_dims
        raw = ros_message([4.0] + [0.25] * codec.payload_size, codec.legacy_dims)
        assert codec.decode(raw)[0] == 4   # an old message (a bag, an old node) still decodes


def test_old_layout_messages_still_decode():
    """a message in the layout of one dim per field (a matrix as size/stride) is accepted."""
    raw = ros_message([2.0, *range(8)], [("k", 1, 1), ("W1", 6, 3), ("b1", 2, 2)])
    k, payload = CODEC.decode(raw)
    assert k == 2 and CODEC.split(payload)["W1"].tolist() == [[0, 1, 2], [3, 4, 5]]


def test_layout_codec_reads_both_layouts_to_the_same_shapes():
    """the weights' reader takes its shapes from either layout (W2 a 1 x h row in both)."""
    shapes = ((3, 4), (3,), (1, 3), (1,), (4,), (4,))
    new = Codec.of(topics.IDENTIFIER_WEIGHTS.fields, shapes)
    payload = np.arange(new.payload_size, dtype=float)
    old = ros_message([1.0, *payload], new.legacy_dims)
    for raw in (new.encode(1, payload), old):
        reader = LayoutCodec(topics.IDENTIFIER_WEIGHTS.fields, matrices=("W1", "W2"))
        k, got = reader.decode(raw)
        reader.accept()
        assert k == 1 and reader.codec.shapes == shapes and got.tolist() == payload.tolist()


def test_inconsistent_strides_are_a_shape_error():
    """a multi-dim field whose strides are not the products of the later sizes is refused."""
    with pytest.raises(WireError) as info:
        field_shapes([("k", 1, 1), ("J", 2, 5), ("J[1]", 3, 3)])
    assert info.value.cause == "shape"


def test_an_old_bag_reads_with_its_shapes():
    """the sample bag (recorded before the vector layouts) reads with its fields' shapes."""
    from neuro_mrac.bag.reader import read_bag
    bag = read_bag(SAMPLE_BAG)
    weights = bag.topic("identifier/weights")
    assert weights.shapes["W1"] == (5, 5) and weights.shapes["b1"] == (5,)
    assert bag.topic("plant/output").shapes == {"y": (1,), "u_applied": (1,)}
    assert bag.topic("sensitivity").column("dyhat_du").ndim == 1
