"""``neuro-mrac bag info BAG`` and ``neuro-mrac bag recover BAG``."""

from __future__ import annotations

import argparse
import json

from neuro_mrac.bag.reader import read_bag
from neuro_mrac.bag.recover import recover
from neuro_mrac.errors import EXIT_OK, UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``info`` and ``recover`` sub-subcommands."""
    sub = parser.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    info = sub.add_parser("info", help="topics, types, counts, duration and stored provenance",
                          description="Show what a bag holds (like `ros2 bag info`).")
    info.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    info.add_argument("--json", action="store_true", help="print one JSON object instead")
    info.set_defaults(_bag_main=_info)
    rec = sub.add_parser("recover", help="rebuild a bag left incomplete by a killed recorder",
                         description="Rewrite the MCAP file up to its last complete record "
                                     "and regenerate metadata.yaml.")
    rec.add_argument("bag", metavar="BAG", help="bag directory or .mcap file")
    rec.add_argument("--force", action="store_true",
                     help="rewrite even a bag that looks complete")
    rec.set_defaults(_bag_main=_recover)


def main(args: argparse.Namespace) -> int:
    """Run the chosen action; returns the exit code."""
    return int(args._bag_main(args))


def _fmt_duration(ns: int) -> str:
    return f"{ns / 1e9:.3f} s"


def info_dict(path: str) -> dict:
    """What ``bag info`` shows, as a dict."""
    bag = read_bag(path)
    prov = dict(bag.provenance)
    duration = (bag.end_ns - bag.start_ns) if bag.start_ns is not None else 0
    return {
        "path": str(bag.path),
        "file": str(bag.mcap_path),
        "size_bytes": bag.mcap_path.stat().st_size,
        "complete": bag.complete,
        "metadata_yaml": bag.metadata is not None,
        "messages": sum(bag.counts.values()),
        "start_ns": bag.start_ns,
        "duration_s": duration / 1e9,
        "topics": [{"name": t, "type": bag.types.get(t, ""), "count": n}
                   for t, n in sorted(bag.counts.items())],
        "samples": {t: ([int(d.k.min()), int(d.k.max())] if len(d) else None)
                    for t, d in sorted(bag.topics.items())},
        # each field's shape per message, from the layout (y (n,), dyhat_du (n, r), ...)
        "fields": {t: {f: list(s) for f, s in d.shapes.items()}
                   for t, d in sorted(bag.topics.items())},
        "version": prov.get("version"),
        "seed": prov.get("seed"),
        "config_path": prov.get("config_path") or None,
        "config": prov.get("config") or None,
        "node_parameters": prov.get("node_parameters") or None,
        "sample_time": bag.sample_time,
    }


def _info(args: argparse.Namespace) -> int:
    d = info_dict(args.bag)
    if args.json:
        print(json.dumps(d, indent=2, sort_keys=True))
        return EXIT_OK
    state = "complete" if d["complete"] else "INCOMPLETE (run `neuro-mrac bag recover`)"
    if d["complete"] and not d["metadata_yaml"] and d["path"] != d["file"]:
        state = "no metadata.yaml (run `neuro-mrac bag recover`)"
    print(f"Bag:          {d['path']}")
    print(f"File:         {d['file']} ({d['size_bytes'] / 1e6:.2f} MB, {state})")
    print(f"Duration:     {d['duration_s']:.3f} s")
    print(f"Messages:     {d['messages']}")
    print(f"Version:      neuro_mrac {d['version'] or '?'}   seed: "
          f"{'?' if d['seed'] is None else d['seed']}")
    print(f"Config:       {d['config_path'] or ('(stored)' if d['config'] else '(none)')}")
    if d["sample_time"]:
        print(f"Sample time:  {d['sample_time']:g} s")
    if d["node_parameters"]:
        print(f"Parameters:   {', '.join(sorted(d['node_parameters']))}")
    print("Topics:")
    width = max((len(t["name"]) for t in d["topics"]), default=0)
    for t in d["topics"]:
        ks = d["samples"].get(t["name"])
        span = f"  k {ks[0]}..{ks[1]}" if ks else ""
        print(f"  {t['name']:<{width}}  {t['type']:<32} {t['count']:>8}{span}")
        fields = d["fields"].get(t["name"])
        if fields:
            print(f"  {'':<{width}}  " + " ".join(
                name + ("" if shape == [1] else "(" + "x".join(map(str, shape)) + ")")
                for name, shape in fields.items()))
    return EXIT_OK


def _recover(args: argparse.Namespace) -> int:
    try:
        result = recover(args.bag, force=args.force)
    except OSError as exc:
        raise UsageError(f"cannot rewrite {args.bag}: {exc.strerror or exc}") from None
    print(result.summary())
    return EXIT_OK
