"""Read a bag into per-topic numpy arrays, with no ROS installed.

One linear pass over the MCAP file (``StreamReader``): it reads a complete
file and a file truncated by a killed recorder alike, up to its last complete
record. Every Float64MultiArray becomes a row: ``k`` (``data[0]``) and one
column block per field named by the message layout.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from neuro_mrac.errors import UsageError
from neuro_mrac.topics import MSG_TYPE, STATUS_TYPE
from neuro_mrac.wire import WireError, field_shapes, parse

__all__ = ["Bag", "MCAP_MAGIC", "RawScan", "TopicData", "channel_qos", "decode_string", "iter_raw",
           "load_metadata_yaml", "locate", "provenance_of", "read_bag", "resolve_topic",
           "sample_time_of", "scan"]

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass
class TopicData:
    """All messages of one Float64MultiArray topic, as arrays (one row per message).

    Attributes
    ----------
    name, type : str
        Topic name as recorded (absolute) and message type.
    log_time, publish_time : int64 arrays
        Receive and source timestamps, ns since the epoch.
    k : int64 array
        Sample index of each message (``data[0]``).
    fields : dict of str to array
        One entry per payload field: shape (N,) for a scalar, (N, size) otherwise.
    shapes : dict of str to tuple
        The per-message shape of each field from its layout (``wire.field_shapes``:
        one dim per array dimension, or an older bag's one dim per field).
    qos : list of dict
        The offered QoS profiles recorded for the topic.
    malformed : int
        Messages that could not be parsed (skipped).
    """

    name: str
    type: str
    log_time: np.ndarray
    publish_time: np.ndarray
    k: np.ndarray
    fields: dict[str, np.ndarray]
    shapes: dict[str, tuple[int, ...]]
    qos: list[dict[str, Any]] = field(default_factory=list)
    malformed: int = 0

    def __len__(self) -> int:
        return len(self.k)

    def column(self, name: str) -> np.ndarray:
        """One field's values; a clear error names the fields that exist."""
        try:
            return self.fields[name]
        except KeyError:
            raise UsageError(f"topic {self.name} has no field {name!r} "
                             f"(fields: {', '.join(self.fields) or 'none'})") from None


@dataclass
class Bag:
    """A bag read into memory.

    Attributes
    ----------
    path : Path
        The bag directory (or the .mcap file when given a bare file).
    mcap_path : Path
    topics : dict of str to TopicData
        Float64MultiArray topics by recorded name.
    strings : dict of str to list of (log_time, text)
        std_msgs/String topics (``graph/status``).
    counts : dict of str to int
        Messages per recorded topic (every type).
    types : dict of str to str
        Message type per recorded topic.
    provenance : dict
        The ``neuro_mrac`` metadata record: version, seed, config, config_path,
        node_parameters (decoded to a dict), ...
    metadata : dict or None
        ``rosbag2_bagfile_information`` from metadata.yaml, if present.
    complete : bool
        True if the MCAP file ends with its footer (closed properly).
    attachments : dict of str to bytes
    """

    path: Path
    mcap_path: Path
    topics: dict[str, TopicData]
    strings: dict[str, list[tuple[int, str]]]
    counts: dict[str, int]
    types: dict[str, str]
    provenance: dict[str, Any]
    metadata: dict[str, Any] | None
    complete: bool
    attachments: dict[str, bytes]
    start_ns: int | None = None
    end_ns: int | None = None

    def topic(self, name: str) -> TopicData:
        """Find a Float64MultiArray topic by exact, absolute or namespace-relative name.

        ``"plant/output"`` matches ``/plant/output`` or, if that is absent, the one
        topic ending in ``/plant/output`` (a run recorded under a namespace).
        """
        resolved = resolve_topic(name, self.topics)
        if resolved is None:
            raise UsageError(f"bag {self.path} has no topic {name!r} "
                             f"(topics: {', '.join(sorted(self.topics)) or 'none'})")
        return self.topics[resolved]

    def has_topic(self, name: str) -> bool:
        """True if :meth:`topic` would find ``name``."""
        return resolve_topic(name, self.topics) is not None

    @property
    def sample_time(self) -> float | None:
        """Ts from the stored config or node parameters, if any names it."""
        return sample_time_of(self.provenance)


def resolve_topic(name: str, names: Iterable[str]) -> str | None:
    """The recorded name that ``name`` designates, or None (ambiguity counts as absent)."""
    names = list(names)
    if name in names:
        return name
    absolute = name if name.startswith("/") else "/" + name
    if absolute in names:
        return absolute
    suffix = "/" + name.lstrip("/")
    hits = [n for n in names if n.endswith(suffix)]
    return hits[0] if len(hits) == 1 else None


_SAMPLE_TIME_KEYS = ("sample_time", "sample_period", "Ts", "ts", "dt")


def _find_key(obj: Any, keys: tuple[str, ...]) -> float | None:
    """First numeric value under one of ``keys``, shared (``/**``) sections first."""
    if isinstance(obj, dict):
        for key in keys:
            value = obj.get(key)
            if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
                return float(value)
        items = sorted(obj.items(), key=lambda kv: kv[0] != "/**")
        for _, value in items:
            found = _find_key(value, keys)
            if found is not None:
                return found
    return None


def sample_time_of(provenance: dict[str, Any]) -> float | None:
    """Sample time named by the stored config text or node parameters, if any."""
    config = provenance.get("config") or ""
    if config:
        try:
            found = _find_key(yaml.safe_load(config), _SAMPLE_TIME_KEYS)
        except yaml.YAMLError:
            found = None
        if found is not None:
            return found
    return _find_key(provenance.get("node_parameters") or {}, _SAMPLE_TIME_KEYS)


def locate(path: str | Path) -> tuple[Path, Path]:
    """Resolve a bag argument to ``(bag_path, mcap_file)``.

    Accepts a rosbag2 directory (``metadata.yaml`` + ``*.mcap``) or a bare ``.mcap``.

    Raises
    ------
    UsageError
        If nothing is there, the directory holds no MCAP file, or the file is not MCAP.
    """
    p = Path(path)
    if not p.exists():
        raise UsageError(f"no bag at {p}")
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        meta = load_metadata_yaml(p)
        if meta:
            listed = [p / f for f in meta.get("relative_file_paths", [])]
            files = [f for f in listed if f.is_file()] or files
        if not files:
            raise UsageError(f"{p} is not a bag: no .mcap file in it")
        if len(files) > 1:
            raise UsageError(f"{p} holds {len(files)} .mcap files; split bags are not "
                             "supported, give one file")
        mcap_file = files[0]
    else:
        mcap_file = p
    try:
        with open(mcap_file, "rb") as f:
            magic = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise UsageError(f"cannot read {mcap_file}: {exc.strerror or exc}") from None
    if magic != MCAP_MAGIC:
        raise UsageError(f"{mcap_file} is not an MCAP file")
    return p, mcap_file


def load_metadata_yaml(bag_dir: Path) -> dict[str, Any] | None:
    """The ``rosbag2_bagfile_information`` of ``bag_dir/metadata.yaml``; None if absent."""
    path = bag_dir / "metadata.yaml"
    if not path.is_file():
        return None
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise UsageError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise UsageError(f"{path}: no rosbag2_bagfile_information")
    return info


@dataclass
class RawScan:
    """Everything one linear pass over an MCAP file found (used by reader and recover)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    complete: bool = False
    error: str | None = None


def scan(mcap_file: Path, scan_out: RawScan) -> Iterator[tuple[Channel, Message]]:
    """Yield ``(channel, message)`` in file order; fill ``scan_out`` on the way.

    Stops quietly at the first incomplete or damaged record (a killed writer's
    tail) and says so in ``scan_out.error``.
    """
    with open(mcap_file, "rb") as f:
        records = StreamReader(f, record_size_limit=1 << 30).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except (McapError, struct.error, ValueError, EOFError) as exc:
                scan_out.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(
                    exc).__name__
                break
            if isinstance(record, Message):
                channel = scan_out.channels.get(record.channel_id)
                if channel is not None:
                    yield channel, record
            elif isinstance(record, Schema):
                scan_out.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan_out.channels[record.id] = record
            elif isinstance(record, Metadata):
                scan_out.metadata.append(record)
            elif isinstance(record, Attachment):
                scan_out.attachments.append(record)
            elif isinstance(record, Footer):
                scan_out.complete = True


def provenance_of(records: Iterable[Metadata]) -> dict[str, Any]:
    """Decode the ``neuro_mrac`` metadata record (node_parameters JSON -> dict, seed -> int)."""
    out: dict[str, Any] = {}
    for rec in records:
        if rec.name == "neuro_mrac":
            out.update(rec.metadata)
    if "node_parameters" in out:
        try:
            out["node_parameters"] = json.loads(out["node_parameters"] or "{}")
        except ValueError:
            pass
    if out.get("seed", "") != "":
        try:
            out["seed"] = int(out["seed"])
        except ValueError:
            pass
    elif "seed" in out:
        out["seed"] = None
    return out


def channel_qos(channel: Channel) -> list[dict[str, Any]]:
    """The offered QoS profiles stored in a channel's metadata (rosbag2 form)."""
    text = channel.metadata.get("offered_qos_profiles", "")
    if not text:
        return []
    try:
        profiles = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    return [p for p in profiles if isinstance(p, dict)] if isinstance(profiles, list) else []


def decode_string(raw: bytes) -> str:
    """Decode a serialized std_msgs/String (CDR, little endian)."""
    (n,) = struct.unpack_from("<I", raw, 4)
    return bytes(raw[8:8 + max(0, n - 1)]).decode("utf-8", errors="replace")


class _Columns:
    """Accumulates one topic's messages; decodes a fixed layout with one slice per message."""

    def __init__(self) -> None:
        self.log_time: list[int] = []
        self.publish_time: list[int] = []
        self.rows: list[np.ndarray] = []
        self.dims: list[tuple[str, int, int]] | None = None
        self.prefix: bytes | None = None
        self.malformed = 0

    def add(self, msg: Message) -> None:
        raw = msg.data
        if self.prefix is not None and raw.startswith(self.prefix) and \
                len(raw) == self.size_bytes:
            data = np.frombuffer(raw, dtype="<f8", offset=len(self.prefix))
        else:
            try:
                dims, data = parse(raw)
            except WireError:
                self.malformed += 1
                return
            if self.dims is None:
                self.dims = dims
                self.prefix = bytes(raw[:len(raw) - 8 * len(data)])
                self.size_bytes = len(raw)
            elif dims != self.dims and [d[0] for d in dims] != [d[0] for d in self.dims]:
                self.malformed += 1
                return
            if self.rows and len(data) != len(self.rows[0]):
                self.malformed += 1
                return
        self.rows.append(data)
        self.log_time.append(msg.log_time)
        self.publish_time.append(msg.publish_time)

    def build(self, name: str, msgtype: str, qos: list[dict[str, Any]]) -> TopicData:
        width = len(self.rows[0]) if self.rows else 0
        table = np.vstack(self.rows) if self.rows else np.empty((0, width))
        fields: dict[str, np.ndarray] = {}
        shapes: dict[str, tuple[int, ...]] = {}
        dims = self.dims or []
        try:
            named = field_shapes(dims) if dims and dims[0][0] == "k" else []
        except WireError:
            named = []      # a layout of no known convention: read as a bare array
        if named and 1 + sum(math.prod(s) for _, s in named[1:]) == width:
            col = 1
            for label, shape in named[1:]:
                size = math.prod(shape)
                block = table[:, col:col + size]
                fields[label] = block[:, 0].copy() if size == 1 else block.copy()
                shapes[label] = shape
                col += size
        elif width > 1:
            fields["data"] = table[:, 1:].copy()  # a bare array: no field names recorded
            shapes["data"] = (width - 1,)
        k = table[:, 0].astype(np.int64) if width else np.empty(0, dtype=np.int64)
        return TopicData(name, msgtype, np.asarray(self.log_time, dtype=np.int64),
                         np.asarray(self.publish_time, dtype=np.int64), k, fields, shapes,
                         qos, self.malformed)


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Bag:
    """Read a bag (directory or .mcap file) into per-topic arrays.

    Parameters
    ----------
    path : str or Path
        A rosbag2 directory or an MCAP file; a truncated file (killed recorder)
        is read up to its last complete record.
    topics : iterable of str, optional
        Only decode these topics (names as :func:`resolve_topic` accepts).

    Raises
    ------
    UsageError
        If ``path`` is not a readable bag.
    """
    bag_path, mcap_file = locate(path)
    meta = load_metadata_yaml(bag_path) if bag_path.is_dir() else None
    raw = RawScan()
    columns: dict[int, _Columns] = {}
    strings: dict[str, list[tuple[int, str]]] = {}
    counts: dict[int, int] = {}
    selected: dict[int, bool] = {}
    want_names = list(topics) if topics is not None else None
    start = end = None
    for channel, msg in scan(mcap_file, raw):
        cid = channel.id
        counts[cid] = counts.get(cid, 0) + 1
        start = msg.log_time if start is None else min(start, msg.log_time)
        end = msg.log_time if end is None else max(end, msg.log_time)
        if want_names is not None:
            if cid not in selected:
                selected[cid] = any(resolve_topic(n, [channel.topic]) for n in want_names)
            if not selected[cid]:
                continue
        schema = raw.schemas.get(channel.schema_id)
        msgtype = schema.name if schema else ""
        if msgtype == MSG_TYPE:
            col = columns.get(cid)
            if col is None:
                col = columns[cid] = _Columns()
            col.add(msg)
        elif msgtype == STATUS_TYPE:
            try:
                strings.setdefault(channel.topic, []).append(
                    (msg.log_time, decode_string(msg.data)))
            except struct.error:
                pass
    if not raw.channels and raw.error and not raw.schemas:
        raise UsageError(f"{mcap_file}: unreadable MCAP ({raw.error})")
    types = {c.topic: (raw.schemas[c.schema_id].name if c.schema_id in raw.schemas else "")
             for c in raw.channels.values()}
    topic_data = {
        raw.channels[cid].topic: col.build(raw.channels[cid].topic, MSG_TYPE,
                                           channel_qos(raw.channels[cid]))
        for cid, col in columns.items()
    }
    return Bag(
        path=bag_path, mcap_path=mcap_file, topics=topic_data, strings=strings,
        counts={c.topic: counts.get(c.id, 0) for c in raw.channels.values()},
        types=types, provenance=provenance_of(raw.metadata), metadata=meta,
        complete=raw.complete, attachments={a.name: a.data for a in raw.attachments},
        start_ns=start, end_ns=end)


def iter_raw(path: str | Path) -> Iterator[tuple[Channel, Schema | None, Message]]:
    """Yield every message of a bag in file order with its channel and schema (for replay)."""
    _, mcap_file = locate(path)
    raw = RawScan()
    for channel, msg in scan(mcap_file, raw):
        yield channel, raw.schemas.get(channel.schema_id), msg
