"""Rebuild a bag left incomplete by a killed recorder.

A recorder killed with SIGKILL leaves an MCAP file without its summary and
footer (and possibly cut inside a record) and a metadata.yaml with stale counts,
or none. Recovery reads the file linearly up to its last complete record,
rewrites every schema, channel, provenance record, attachment and message into
a fresh, properly closed MCAP file, and regenerates metadata.yaml from it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from neuro_mrac import __version__
from neuro_mrac.bag.reader import RawScan, channel_qos, load_metadata_yaml, locate, scan
from neuro_mrac.bag.writer import (
    bag_metadata,
    serialized_metadata,
    write_metadata_yaml,
)


@dataclass
class RecoverResult:
    """What :func:`recover` did."""

    bag: Path
    mcap_path: Path
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    was_complete: bool = False
    had_metadata: bool = False
    rewritten: bool = False
    tail_error: str | None = None

    def summary(self) -> str:
        """One line for the user."""
        topics = ", ".join(f"{t} {n}" for t, n in sorted(self.per_topic.items()))
        if not self.rewritten:
            return (f"{self.bag}: complete, nothing to recover ({self.messages} messages: "
                    f"{topics})")
        what = [] if self.was_complete else ["rebuilt the MCAP summary and footer"]
        what.append("rewrote metadata.yaml" if self.had_metadata else "wrote metadata.yaml")
        tail = f"; dropped the damaged tail ({self.tail_error})" if self.tail_error else ""
        return (f"recovered {self.messages} messages from {self.bag} ({topics}); "
                f"{' and '.join(what)}{tail}")


def _metadata_matches(meta: dict | None, counts: dict[str, int]) -> bool:
    if not meta:
        return False
    listed = {t["topic_metadata"]["name"]: int(t.get("message_count", -1))
              for t in meta.get("topics_with_message_count", [])}
    return listed == counts and int(meta.get("message_count", -1)) == sum(counts.values())


def _copy_records(raw: RawScan, writer: Writer, copied: list[int]) -> None:
    """Copy the metadata records and attachments scanned since the last call."""
    for rec in raw.metadata[copied[0]:]:
        if rec.name != "rosbag2":          # rewritten from the recovered counts instead
            writer.add_metadata(rec.name, dict(rec.metadata))
    for att in raw.attachments[copied[1]:]:
        writer.add_attachment(att.create_time, att.log_time, att.name, att.media_type,
                              att.data)
    copied[:] = [len(raw.metadata), len(raw.attachments)]


def _copy_channel(raw: RawScan, writer: Writer, channel: Any, schema_ids: dict[int, int],
                  channel_ids: dict[int, int]) -> None:
    """Register ``channel`` (and its schema, once) in the rewritten file."""
    sid = 0
    if channel.schema_id in raw.schemas:
        if channel.schema_id not in schema_ids:
            sch = raw.schemas[channel.schema_id]
            schema_ids[channel.schema_id] = writer.register_schema(sch.name, sch.encoding,
                                                                   sch.data)
        sid = schema_ids[channel.schema_id]
    channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                      sid, dict(channel.metadata))


def recover(
    path: str | os.PathLike[str],
    force: bool = False,
    compression: CompressionType = CompressionType.NONE,
) -> RecoverResult:
    """Make the bag at ``path`` complete and readable by every rosbag2/MCAP tool.

    Parameters
    ----------
    path : path
        A bag directory (or a bare .mcap file, then only the file is rebuilt).
    force : bool
        Rewrite even a bag that looks complete.
    compression : CompressionType
        Chunk compression of the rewritten file (rosbag2's default: none).

    Returns
    -------
    RecoverResult
        Messages kept per topic and what was repaired.
    """
    bag_path, mcap_file = locate(path)
    is_dir = bag_path.is_dir()
    meta = load_metadata_yaml(bag_path) if is_dir else None
    result = RecoverResult(bag_path, mcap_file, had_metadata=meta is not None)

    # First pass: count, to decide whether anything needs repair.
    probe = RawScan()
    counts: dict[int, int] = {}
    for channel, _ in scan(mcap_file, probe):
        counts[channel.id] = counts.get(channel.id, 0) + 1
    per_topic = {c.topic: counts.get(c.id, 0) for c in probe.channels.values()}
    result.per_topic = per_topic
    result.messages = sum(per_topic.values())
    result.was_complete = probe.complete
    result.tail_error = None if probe.complete else probe.error
    if probe.complete and (not is_dir or _metadata_matches(meta, per_topic)) and not force:
        return result

    tmp = mcap_file.with_name(mcap_file.name + ".recovering")
    raw = RawScan()
    start = end = None
    with open(tmp, "wb") as out:
        writer = Writer(out, compression=compression)
        writer.start(profile="ros2", library=f"neuro_mrac {__version__} (recovered)")
        schema_ids: dict[int, int] = {}
        channel_ids: dict[int, int] = {}
        copied = [0, 0]   # metadata records, attachments already copied
        for channel, msg in scan(mcap_file, raw):
            # Records before this message, in file order: provenance first, as written.
            _copy_records(raw, writer, copied)
            if channel.id not in channel_ids:
                _copy_channel(raw, writer, channel, schema_ids, channel_ids)
            writer.add_message(channel_ids[channel.id], msg.log_time, msg.data,
                               msg.publish_time, msg.sequence)
            start = msg.log_time if start is None else min(start, msg.log_time)
            end = msg.log_time if end is None else max(end, msg.log_time)
        _copy_records(raw, writer, copied)
        # Topics that never got a message still belong in the bag.
        for channel in raw.channels.values():
            if channel.id not in channel_ids:
                _copy_channel(raw, writer, channel, schema_ids, channel_ids)

        topics = [{
            "name": c.topic,
            "type": raw.schemas[c.schema_id].name if c.schema_id in raw.schemas else "",
            "serialization_format": c.message_encoding,
            "offered_qos_profiles": channel_qos(c),
            "type_description_hash": c.metadata.get("topic_type_hash", ""),
        } for c in raw.channels.values()]
        custom = (meta or {}).get("custom_data") or _custom_from(raw)
        info = bag_metadata(mcap_file.name, topics, per_topic, start, end, custom)
        writer.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata(info)})
        writer.finish()
    os.replace(tmp, mcap_file)
    if is_dir:
        write_metadata_yaml(bag_path, info)
    result.rewritten = True
    return result


def _custom_from(raw: RawScan) -> dict[str, str]:
    """custom_data for metadata.yaml from the provenance record, as the writer sets it."""
    out: dict[str, str] = {}
    for rec in raw.metadata:
        if rec.name == "neuro_mrac":
            if rec.metadata.get("version"):
                out["neuro_mrac.version"] = rec.metadata["version"]
            if rec.metadata.get("seed"):
                out["neuro_mrac.seed"] = rec.metadata["seed"]
            if rec.metadata.get("config_path"):
                out["neuro_mrac.config_path"] = rec.metadata["config_path"]
    return out
