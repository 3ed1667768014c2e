"""Write a rosbag2 bag (metadata.yaml + one MCAP file) that ROS 2 tools read as their own.

Layout and content follow rosbag2's MCAP storage plugin: profile ``ros2``, one
schema per message type with the complete ``ros2msg`` definition (the ``.msg``
text of the type followed by every dependency behind an 80-``=`` delimiter),
channels in ``cdr`` carrying ``offered_qos_profiles`` and ``topic_type_hash``,
a ``rosbag2`` metadata record with the serialized bag metadata, and a
``metadata.yaml`` of version 9 beside the file.

What differs from rosbag2 is durability: the open chunk is closed and flushed
to the OS every ``flush_period`` (50 ms by default), so a recorder killed with
SIGKILL loses at most that much, and ``metadata.yaml`` is written at open and
rewritten every ``metadata_period``; ``neuro-mrac bag recover`` rebuilds the
summary and the exact counts of a killed bag.
"""

from __future__ import annotations

import json
import os
import re
import sys
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from neuro_mrac import __version__, topics
from neuro_mrac.errors import UsageError

ROSBAG2_VERSION = 9
__all__ = ["BagWriter", "PROVENANCE_RECORD", "RMW_DURATION_INFINITE_NS", "bag_metadata",
           "dump_qos_profiles", "message_definition", "qos_profile_dict",
           "serialized_metadata", "type_description_hash", "write_metadata_yaml"]

STORAGE_ID = "mcap"
# libyaml's emitter: safe_dump's text at 1/5 of its CPU (metadata.yaml, every second)
_DUMP = {"Dumper": getattr(yaml, "CSafeDumper", yaml.SafeDumper), "sort_keys": False,
         "default_flow_style": False}
SERIALIZATION = "cdr"
SCHEMA_ENCODING = "ros2msg"
DELIMITER = "=" * 80 + "\n"
# MCAP metadata record holding this package's provenance (config, parameters, seed).
PROVENANCE_RECORD = "neuro_mrac"
RMW_DURATION_INFINITE_NS = 2**63 - 1

# rosbag2 (LocalMessageDefinitionSource) finds dependencies with this pattern.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string"})

# Verbatim .msg files of std_msgs (ROS 2 kilted), used when no ROS share directory is
# found: the bag must carry the same definitions whether or not ROS is installed.
_EMBEDDED_MSG: dict[str, str] = {
    "std_msgs/Float64MultiArray": (
        "# This was originally provided as an example message.\n"
        "# It is deprecated as of Foxy\n"
        "# It is recommended to create your own semantically meaningful message.\n"
        "# However if you would like to continue using this please use the equivalent in "
        "example_msgs.\n"
        "\n"
        "# Please look at the MultiArrayLayout message definition for\n"
        "# documentation on all multiarrays.\n"
        "\n"
        "MultiArrayLayout  layout        # specification of data layout\n"
        "float64[]         data          # array of data\n"),
    "std_msgs/MultiArrayLayout": (
        "# This was originally provided as an example message.\n"
        "# It is deprecated as of Foxy\n"
        "# It is recommended to create your own semantically meaningful message.\n"
        "# However if you would like to continue using this please use the equivalent in "
        "example_msgs.\n"
        "\n"
        "# The multiarray declares a generic multi-dimensional array of a\n"
        "# particular data type.  Dimensions are ordered from outer most\n"
        "# to inner most.\n"
        "#\n"
        "# Accessors should ALWAYS be written in terms of dimension stride\n"
        "# and specified outer-most dimension first.\n"
        "#\n"
        "# multiarray(i,j,k) = data[data_offset + dim_stride[1]*i + dim_stride[2]*j + k]\n"
        "#\n"
        "# A standard, 3-channel 640x480 image with interleaved color channels\n"
        "# would be specified as:\n"
        "#\n"
        "# dim[0].label  = \"height\"\n"
        "# dim[0].size   = 480\n"
        "# dim[0].stride = 3*640*480 = 921600  (note dim[0] stride is just size of image)\n"
        "# dim[1].label  = \"width\"\n"
        "# dim[1].size   = 640\n"
        "# dim[1].stride = 3*640 = 1920\n"
        "# dim[2].label  = \"channel\"\n"
        "# dim[2].size   = 3\n"
        "# dim[2].stride = 3\n"
        "#\n"
        "# multiarray(i,j,k) refers to the ith row, jth column, and kth channel.\n"
        "\n"
        "MultiArrayDimension[] dim # Array of dimension properties\n"
        "uint32 data_offset        # padding bytes at front of data\n"),
    "std_msgs/MultiArrayDimension": (
        "# This was originally provided as an example message.\n"
        "# It is deprecated as of Foxy\n"
        "# It is recommended to create your own semantically meaningful message.\n"
        "# However if you would like to continue using this please use the equivalent in "
        "example_msgs.\n"
        "\n"
        "string label   # label of given dimension\n"
        "uint32 size    # size of given dimension (in type units)\n"
        "uint32 stride  # stride of given dimension\n"),
    "std_msgs/String": (
        "# This was originally provided as an example message.\n"
        "# It is deprecated as of Foxy\n"
        "# It is recommended to create your own semantically meaningful message.\n"
        "# However if you would like to continue using this please use the equivalent in "
        "example_msgs.\n"
        "\n"
        "string data\n"),
}
_EMBEDDED_HASH: dict[str, str] = {
    "std_msgs/msg/Float64MultiArray":
        "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
    "std_msgs/msg/String":
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
}


def _share_dirs(package: str) -> list[Path]:
    """Candidate ``share/<package>`` directories: the ament prefixes, then this interpreter's."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" / package for p in prefixes]


def _split_type(msgtype: str) -> tuple[str, str, str]:
    parts = msgtype.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise ValueError(f"invalid message type name {msgtype!r}")


def _load_msg(msgtype: str) -> str:
    package, namespace, name = _split_type(msgtype)
    for share in _share_dirs(package):
        path = share / namespace / f"{name}.msg"
        if path.is_file():
            return path.read_text()
    try:
        return _EMBEDDED_MSG[f"{package}/{name}"]
    except KeyError:
        raise UsageError(f"no .msg definition found for {msgtype}") from None


def message_definition(msgtype: str) -> str:
    """Complete ``ros2msg`` definition of ``msgtype``, byte for byte as rosbag2 embeds it.

    The root ``.msg`` text comes first; each dependency not seen before follows,
    depth first in sorted order, behind a delimiter line of 80 ``=`` and
    ``MSG: <package>/<Type>``.
    """
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise ValueError(f"definition of {msgtype} nests too deep")
        text = _load_msg(name)
        package = name.split("/")[0]
        deps = set()
        for match in _MSG_FIELD_TYPE.finditer(text):
            dep = match.group(1)
            if dep in _PRIMITIVES:
                continue
            deps.add(dep if "/" in dep else f"{package}/{dep}")
        out = text
        for dep in sorted(deps):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"MSG: {dep}\n" + expand(dep, depth - 1)
        return out

    return expand(msgtype, 50)


def type_description_hash(msgtype: str) -> str:
    """RIHS01 hash of ``msgtype`` from the package's type description (``.json``), or ''."""
    package, namespace, name = _split_type(msgtype)
    for share in _share_dirs(package):
        path = share / namespace / f"{name}.json"
        if path.is_file():
            try:
                for entry in json.loads(path.read_text()).get("type_hashes", []):
                    if entry.get("type_name") == msgtype:
                        return str(entry["hash_string"])
            except (ValueError, KeyError, AttributeError):
                break
    return _EMBEDDED_HASH.get(msgtype, "")


def _duration(ns: int) -> dict[str, int]:
    ns = min(int(ns), RMW_DURATION_INFINITE_NS)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profile_dict(
    spec: Mapping[str, Any] = topics.LOOP_QOS,
    *,
    deadline_ns: int = RMW_DURATION_INFINITE_NS,
    lifespan_ns: int = RMW_DURATION_INFINITE_NS,
    liveliness: str = "automatic",
    liveliness_lease_duration_ns: int = RMW_DURATION_INFINITE_NS,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One QoS profile in rosbag2's version-9 metadata form.

    ``spec`` is a QoS dict of the topic contract (``topics.LOOP_QOS`` by default:
    reliability, durability, history, depth); the other policies are rosbag2's.
    """
    return {
        "history": spec["history"], "depth": int(spec["depth"]),
        "reliability": spec["reliability"], "durability": spec["durability"],
        "deadline": _duration(deadline_ns),
        "lifespan": _duration(lifespan_ns), "liveliness": liveliness,
        "liveliness_lease_duration": _duration(liveliness_lease_duration_ns),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def dump_qos_profiles(profiles: Iterable[Mapping[str, Any]]) -> str:
    """Serialize QoS profiles as rosbag2 stores them in MCAP channel metadata (YAML text)."""
    profiles = [dict(p) for p in profiles]
    if not profiles:
        return ""
    return yaml.dump(profiles, **_DUMP).rstrip("\n")


def bag_metadata(
    relative_file: str,
    topics: list[dict[str, Any]],
    counts: Mapping[str, int],
    start_ns: int | None,
    end_ns: int | None,
    custom_data: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping of metadata.yaml (version 9).

    Parameters
    ----------
    relative_file : str
        The MCAP file name, relative to the bag directory.
    topics : list of dict
        ``topic_metadata`` entries (name, type, serialization_format,
        offered_qos_profiles, type_description_hash).
    counts : mapping
        Message count per topic name.
    start_ns, end_ns : int or None
        First and last message log times (None when the bag holds no message).
    """
    start = int(start_ns or 0)
    duration = max(0, int(end_ns or 0) - start) if start_ns is not None else 0
    total = int(sum(counts.get(t["name"], 0) for t in topics))
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": STORAGE_ID,
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": dict(t), "message_count": int(counts.get(t["name"], 0))}
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [relative_file],
        "files": [{
            "path": relative_file,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": duration},
            "message_count": total,
        }],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": os.environ.get("ROS_DISTRO", "kilted"),
    }


def write_metadata_yaml(bag_dir: Path, info: Mapping[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (a reader never sees half a file)."""
    text = yaml.dump({"rosbag2_bagfile_information": dict(info)}, **_DUMP)
    tmp = bag_dir / "metadata.yaml.tmp"
    tmp.write_text(text)
    os.replace(tmp, bag_dir / "metadata.yaml")


def serialized_metadata(info: Mapping[str, Any]) -> str:
    """The YAML text rosbag2 stores in the MCAP ``rosbag2`` metadata record."""
    return yaml.dump(dict(info), **_DUMP)


class BagWriter:
    """Streams serialized messages into ``<bag_dir>/<name>_0.mcap`` + ``metadata.yaml``.

    Parameters
    ----------
    bag_dir : path
        Directory to create (must not exist, or be empty); its name names the file.
    flush_period : float
        Seconds between chunk flushes: the most a SIGKILL can lose.
    metadata_period : float
        Seconds between rewrites of metadata.yaml while recording.
    config_text, config_path : str, optional
        The run's config file (text and where it came from), stored in the bag.
    node_parameters : mapping, optional
        The resolved parameters of every node, stored as JSON.
    seed : int, optional
        The run's seed.
    extra : mapping of str to str, optional
        More provenance entries for the ``neuro_mrac`` metadata record.

    Examples
    --------
    >>> w = BagWriter("bags/run1", config_text=text, seed=3)      # doctest: +SKIP
    >>> cid = w.add_topic("/plant/output", "std_msgs/msg/Float64MultiArray")  # doctest: +SKIP
    >>> w.write(cid, time.time_ns(), raw)                           # doctest: +SKIP
    >>> w.close()                                                   # doctest: +SKIP
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike[str],
        *,
        flush_period: float = 0.05,
        metadata_period: float = 1.0,
        config_text: str | None = None,
        config_path: str | None = None,
        node_parameters: Mapping[str, Any] | None = None,
        seed: int | None = None,
        extra: Mapping[str, str] | None = None,
        compression: CompressionType = CompressionType.NONE,
    ) -> None:
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and (not self.bag_dir.is_dir() or any(self.bag_dir.iterdir())):
            raise UsageError(f"bag directory {self.bag_dir} already exists and is not empty")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.file_name = f"{self.bag_dir.name}_0.mcap"
        self.path = self.bag_dir / self.file_name
        self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._mcap = Writer(self._stream, chunk_size=4 * 1024 * 1024, compression=compression)
        self._mcap.start(profile="ros2", library=f"neuro_mrac {__version__}")
        self._schemas: dict[str, int] = {}
        self._topics: list[dict[str, Any]] = []
        self._channel_topic: dict[int, str] = {}
        self._channel_ids: dict[str, int] = {}
        self._counts: dict[int, int] = {}
        self._last_log: dict[int, int] = {}
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._flush_ns = int(flush_period * 1e9)
        self._meta_ns = int(metadata_period * 1e9)
        now = time.monotonic_ns()
        self._next_flush = now + self._flush_ns
        self._next_meta = now + self._meta_ns
        self._dirty = False
        self._closed = False
        self.custom_data: dict[str, str] = {"neuro_mrac.version": __version__}
        if seed is not None:
            self.custom_data["neuro_mrac.seed"] = str(int(seed))
        if config_path:
            self.custom_data["neuro_mrac.config_path"] = str(config_path)
        self._write_provenance(config_text, config_path, node_parameters, seed, extra)
        self._write_metadata_yaml()

    # -- provenance -------------------------------------------------------------------
    def _write_provenance(
        self, config_text: str | None, config_path: str | None,
        node_parameters: Mapping[str, Any] | None, seed: int | None,
        extra: Mapping[str, str] | None,
    ) -> None:
        record = {"version": __version__, "seed": "" if seed is None else str(int(seed)),
                  "config_path": config_path or "", "config": config_text or "",
                  "node_parameters": json.dumps(dict(node_parameters or {}), sort_keys=True)}
        record.update({str(k): str(v) for k, v in (extra or {}).items()})
        self._mcap.add_metadata(PROVENANCE_RECORD, record)
        now = time.time_ns()
        # Attachments too: Foxglove and `mcap get attachment` show them as files.
        if config_text:
            name = Path(config_path).name if config_path else "config.yaml"
            self._mcap.add_attachment(now, now, name, "application/yaml", config_text.encode())
        if node_parameters:
            self._mcap.add_attachment(now, now, "node_parameters.json", "application/json",
                                      record["node_parameters"].encode())
        self._stream.flush()

    # -- topics and messages -------------------------------------------------------------
    def add_topic(
        self,
        name: str,
        msgtype: str,
        qos_profiles: Iterable[Mapping[str, Any]] | None = None,
    ) -> int:
        """Register a topic (once per name) and return its channel id for :meth:`write`."""
        if name in self._channel_ids:
            return self._channel_ids[name]
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._mcap.register_schema(
                msgtype, SCHEMA_ENCODING, message_definition(msgtype).encode())
        profiles = [dict(p) for p in (qos_profiles if qos_profiles is not None
                                      else [qos_profile_dict()])]
        type_hash = type_description_hash(msgtype)
        cid = self._mcap.register_channel(
            name, SERIALIZATION, self._schemas[msgtype],
            {"offered_qos_profiles": dump_qos_profiles(profiles), "topic_type_hash": type_hash})
        self._topics.append({"name": name, "type": msgtype,
                             "serialization_format": SERIALIZATION,
                             "offered_qos_profiles": profiles,
                             "type_description_hash": type_hash})
        self._channel_ids[name] = cid
        self._channel_topic[cid] = name
        self._counts[cid] = 0
        return cid

    def write(self, channel_id: int, log_time: int, data: bytes,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message (``log_time`` = receive time, ns since the epoch).

        Within a channel, ``log_time`` is made strictly increasing in write order: a reliable
        reader delivers in sequence, so a sample repaired after its successors arrived
        carries a later receive time than they do. Each successor is stamped 1 ns after it,
        the moment it could be taken, so players that order by time (``ros2 bag play``,
        rosbags) keep the order it was delivered and written in.
        """
        last = self._last_log.get(channel_id)
        if last is not None and log_time <= last:
            log_time = last + 1
        self._last_log[channel_id] = log_time
        self._mcap.add_message(channel_id, log_time, data,
                               log_time if publish_time is None else publish_time, sequence)
        self._counts[channel_id] += 1
        if self.start_ns is None or log_time < self.start_ns:
            self.start_ns = log_time
        if self.end_ns is None or log_time > self.end_ns:
            self.end_ns = log_time
        self._dirty = True

    def tick(self) -> None:
        """Flush the open chunk if ``flush_period`` passed; call often (it is cheap)."""
        now = time.monotonic_ns()
        if now < self._next_flush:
            return
        self.flush()
        if now >= self._next_meta:
            self._next_meta = now + self._meta_ns
            self._write_metadata_yaml()

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        self._next_flush = time.monotonic_ns() + self._flush_ns
        if self._dirty:
            self._mcap.flush()
            self._dirty = False

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic name."""
        return {self._channel_topic[c]: n for c, n in self._counts.items()}

    @property
    def message_count(self) -> int:
        """Messages written in all."""
        return sum(self._counts.values())

    def metadata(self) -> dict[str, Any]:
        """The current ``rosbag2_bagfile_information`` mapping."""
        return bag_metadata(self.file_name, self._topics, self.counts, self.start_ns,
                            self.end_ns, self.custom_data)

    def _write_metadata_yaml(self) -> None:
        write_metadata_yaml(self.bag_dir, self.metadata())

    def close(self) -> None:
        """Write the summary, the footer and the final metadata.yaml (idempotent)."""
        if self._closed:
            return
        self._closed = True
        info = self.metadata()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata(info)})
        self._mcap.finish()
        self._stream.close()
        write_metadata_yaml(self.bag_dir, info)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
