"""A finished run as one JSON-able dict, the reasons it is not ok, and its text form.

The tracking metrics come from a :class:`~neuro_mrac.orchestrator.capture.TrajectorySource`:
the bag when one is recorded, else the orchestrator's live capture (first when
``--trajectory`` asked for it); the metric keys of ``neuro-mrac sim`` are repeated at
the top level so both commands print one summary shape.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from neuro_mrac import registry, topics
from neuro_mrac.core.loop import Trajectory
from neuro_mrac.core.sizes import entries
from neuro_mrac.errors import UsageError
from neuro_mrac.orchestrator.capture import (
    CAPTURE_TOPICS,
    BagSource,
    LiveCapture,
    TrajectorySource,
)
from neuro_mrac.orchestrator.children import Child
from neuro_mrac.orchestrator.plan import PLANT, GraphPlan
from neuro_mrac.simulate import format_summary

__all__ = ["NODE_FAILURE_KEYS", "RunRecord", "clean_json", "format_run_summary",
           "parameter_changes", "reasons", "signal_gaps", "summarize", "watchdog_summary"]

# Learner failures a node reports in its stats (the divergence guards of core/).
NODE_FAILURE_KEYS = (("controller", "controller_failure"), ("identifier", "identifier_failure"))


@dataclass
class RunRecord:
    """What a stopped run leaves for its summary."""

    plan: GraphPlan
    domain: int
    children: list[Child]
    status: dict[str, Any] | None       # the plant's last graph/status
    failure: str | None                 # why the run ended early (the orchestrator's view)
    interrupted: str | None             # the signal that stopped it (SIGINT, SIGTERM)
    stopped_with: dict[str, str]        # node -> the signal it ended on
    stop_s: float                       # from the first stop signal to every process ended
    wall_total: float
    logs: Path
    cpu: dict[str, float | None] | None  # CPU seconds each process used in the run
    capture: LiveCapture | None
    restarts: list[dict[str, Any]] = field(default_factory=list)   # in their start-up
    events: list[dict[str, Any]] = field(default_factory=list)   # graph/status events seen
    params: dict[str, Any] | None = None   # the orchestrator section as it ended (ros2 param)


def summarize(rec: RunRecord) -> dict[str, Any]:
    """Everything the run measured, as one JSON-able dict."""
    plan, exp = rec.plan, rec.plan.exp
    stats = {n: one for c in rec.children for n, one in c.stats().items()}
    container = stats.pop(registry.CONTAINER, None) or {}
    st = rec.status or {}
    node_failure = next((f"{name}: {(stats.get(name) or {})[key]}"
                         for name, key in NODE_FAILURE_KEYS
                         if (stats.get(name) or {}).get(key)), None)
    samples = int(st.get("produced", st.get("k", -1) + 1)) if st else 0
    plant_wall = float(st.get("wall_s", 0.0)) if st else 0.0
    out: dict[str, Any] = {
        "config": str(plan.config.path), "name": plan.config.name,
        "domain_id": rec.domain, "mode": exp["mode"], "speedup": plan.speedup,
        "pipelined": bool(exp["pipelined"]), "seed": int(exp["seed"]),
        "samples": samples, "samples_expected": plan.samples,
        "wall_s": plant_wall,
        "samples_per_s": samples / plant_wall if plant_wall > 0 else 0.0,
        "run_wall_s": rec.wall_total,
        "deadline_misses": int(st.get("deadline_misses", 0)),
        "jitter": st.get("jitter"),
        "failure": rec.failure or st.get("failure") or node_failure,
        "interrupted": rec.interrupted is not None,
        "bag": str(plan.bag_path) if plan.bag_path else None,
        "logs": str(rec.logs),
        "stopped_with": rec.stopped_with,
        "stop_s": rec.stop_s,
        "pids": {n: c.pid for c in rec.children for n in c.hosts},
        "processes": {c.name: list(c.hosts) for c in rec.children},
        "restarts": rec.restarts,
        "cpu_s": rec.cpu,
        # composed: the CPU of each hosted node's own work on the container's thread
        "cpu_s_by_node": container.get("cpu_s"),
        "rt_priority": {n: plan.rt_priority for n in plan.rt_nodes
                        if n in plan.graph} if plan.rt_priority else None,
    }
    # device transactions of plant_hw: latency per read/write, faults, reconnects
    out["plant_io"] = (stats.get(registry.HARDWARE_PLANT) or {}).get("io")
    out["dropped_messages"] = {n: s["dropped"] for n, s in stats.items()
                               if s and s.get("dropped")}
    recorded = (stats.get(registry.RECORDER) or {}).get("recorded", {}) if plan.record else {}
    recorded = {k.lstrip("/"): v for k, v in recorded.items()}
    per_topic = {}
    for t in topics.DATA_TOPICS:
        pub_stats = stats.get(plan.node_of(t.publisher)) or {}
        per_topic[t.name] = {"published": (pub_stats.get("published") or {}).get(t.name),
                             "recorded": recorded.get(t.name) if plan.record else None}
        if rec.capture is not None and t in CAPTURE_TOPICS:
            per_topic[t.name]["captured"] = rec.capture.received[t.name]
    out["topics"] = per_topic
    out["node_stats"] = stats
    lost = [t for t, c in per_topic.items() if plan.record and c["published"] is not None
            and (c["recorded"] or 0) < c["published"]]
    out["data_lost"] = lost
    # metrics from the recorded (or captured) trajectory
    metrics: dict[str, Any] | None = None
    source_name = None
    signals = None
    if samples > 0 and rec.failure is None and rec.interrupted is None:
        sources: list[tuple[str, TrajectorySource]] = []
        if plan.record and plan.bag_path is not None:
            sources.append(("bag", BagSource(plan.bag_path, plan.sizes)))
        if rec.capture is not None:
            sources.insert(0 if plan.args.trajectory else len(sources),
                           ("live", rec.capture))
        for name, src in sources:
            try:
                signals = src.signals(samples)
                source_name = name
                break
            except (UsageError, OSError, ValueError) as exc:
                out.setdefault("metrics_errors", []).append(f"{name}: {exc}")
    if signals is not None:
        n, r = plan.sizes
        # MIMO: per output and overall, with each input's range (as `neuro-mrac sim`)
        c = plan.config.params("controller")
        u_range = None if (n, r) == (1, 1) else (entries(c["u_min"], r),
                                                 entries(c["u_max"], r))
        traj = Trajectory(float(exp["sample_time"]), signals, samples, plant_wall,
                          out["failure"], n_outputs=n, n_inputs=r, u_range=u_range)
        # nodes never publish NaN: a NaN row is a sample that is not there
        metrics = traj.summary(missing="skip")
        out["gaps"] = signal_gaps(signals, samples)
        for key in ("wall_s", "samples_per_s", "failure", "samples"):
            metrics.pop(key, None)
        if plan.args.trajectory:
            np.savez(plan.args.trajectory, sample_time=float(exp["sample_time"]),
                     **{t.replace("/", "."): v for t, v in signals.items()})
    out["metrics"] = metrics
    out["metrics_source"] = source_name
    # The metric keys of `neuro-mrac sim` at the top level too: one summary shape.
    for key, value in (metrics or {}).items():
        out.setdefault(key, value)
    out["diverged"] = bool(node_failure or (metrics or {}).get("diverged"))
    out["resyncs"] = {n: s_["resynced"] for n, s_ in stats.items()
                      if s_ and (s_.get("resynced") or {}).get("count")}
    plant_stats = stats.get(PLANT) or stats.get(registry.HARDWARE_PLANT) or {}
    out["watchdog"] = watchdog_summary(plant_stats.get("watchdog"))
    out["deadline_miss_budget"] = float((rec.params or exp)["deadline_miss_budget"])
    out["parameter_changes"] = parameter_changes(rec.events, stats)
    out["reasons"] = reasons(rec, out, node_failure, lost, metrics)
    out["ok"] = not out["reasons"]
    return out


def reasons(rec: RunRecord, out: dict[str, Any], node_failure: str | None, lost: list[str],
            metrics: dict[str, Any] | None) -> list[str]:
    """Why the run is not ok, one sentence each (empty: it is)."""
    st = rec.status or {}
    expected = rec.plan.samples
    why: list[str] = []
    if rec.failure:
        why.append(rec.failure.split("\n", 1)[0])
    if st.get("failure"):
        why.append(f"{PLANT}: {st['failure']}")
    if node_failure:
        why.append(f"diverged: {node_failure}")
    if rec.interrupted is not None:
        why.append(f"interrupted ({rec.interrupted})")
    if out["samples"] != expected:
        why.append(f"{out['samples']} of {expected} samples produced")
    for t in lost:
        c = out["topics"][t]
        why.append(f"data lost: {t} recorded {c['recorded'] or 0} of {c['published']} "
                   "published")
    misses, budget = out["deadline_misses"], out["deadline_miss_budget"]
    realtime = rec.plan.exp["mode"] == "realtime"
    if realtime and misses > budget * max(out["samples"], 1):
        why.append(f"deadline misses: {misses} of {out['samples']} samples "
                   f"({100.0 * misses / max(out['samples'], 1):.2f} %), over the budget "
                   f"of {100.0 * budget:g} %")
    for node, r in out["resyncs"].items():
        largest = max((g["skipped"] for g in r.get("gaps", [])), default=0)
        why.append(f"{node} resynchronised {r['count']} time(s), skipping {r['skipped']} "
                   f"samples (largest gap {largest})")
    lc = (out["node_stats"].get(registry.HARDWARE_PLANT) or {}).get("lifecycle") or {}
    if lc.get("deactivations"):
        why.append(f"{registry.HARDWARE_PLANT} deactivated {lc['deactivations']} time(s) "
                   f"during the run: safe_command held, commands ignored for "
                   f"{lc['inactive_s']:.2f} s")
    wd = out["watchdog"]
    # Lockstep: the plant steps only on a command, so a pause of the loop longer than
    # the watchdog (a loaded machine) changes no sample; it is reported, not a failure.
    if wd and wd["engagements"] and realtime:
        why.append(f"watchdog engaged {wd['engagements']} time(s), safe_command applied "
                   f"for {wd['engaged_s']:.2f} s"
                   + (", still engaged at the end" if wd["engaged_at_end"] else ""))
    if metrics is None and not why:
        why.append("no metrics: " + ("; ".join(out.get("metrics_errors", []))
                                     or "no trajectory"))
    elif metrics is not None and metrics.get("diverged") and not node_failure:
        why.append("diverged: the plant output ran away")
    return why


def parameter_changes(events: list[dict[str, Any]], stats: dict[str, Any]
                      ) -> list[dict[str, Any]]:
    """Every parameter set while the run went on, by sample, once each.

    From each node's own record (its stats) and the events the orchestrator saw.
    """
    seen = [e for e in events if e.get("event") == "parameter"]
    for s in stats.values():
        seen += (s or {}).get("parameters") or []
    out = {json.dumps(e, sort_keys=True): e for e in seen}
    return sorted(out.values(), key=lambda e: (e.get("k", 0), e.get("node", ""),
                                               e.get("name", "")))


def signal_gaps(signals: dict[str, np.ndarray], n: int, keep: int = 10
                ) -> dict[str, dict[str, Any]]:
    """Per topic, the samples with no message: how many, and the first ranges [from, to)."""
    out = {}
    for name, rows in signals.items():
        have = np.isfinite(rows).all(axis=1) if rows.ndim == 2 else np.isfinite(rows)
        if name == topics.IDENTIFIER_PREDICTION.name and len(have):
            have = have.copy()
            have[-1] = True     # the last sample's prediction is never made
        missing = np.flatnonzero(~have[:n])
        if not len(missing):
            continue
        breaks = np.flatnonzero(np.diff(missing) > 1)
        starts = np.concatenate(([missing[0]], missing[breaks + 1]))
        ends = np.concatenate((missing[breaks], [missing[-1]])) + 1
        out[name] = {"missing": int(len(missing)), "ranges": [
            [int(a), int(b)] for a, b in list(zip(starts, ends, strict=True))[:keep]]}
    return out


def watchdog_summary(wd: dict[str, Any] | None) -> dict[str, Any] | None:
    """The plant's watchdog: engagements, releases, seconds engaged, engaged at the end."""
    if not wd:
        return None
    events = wd.get("events") or []
    end_t = time.monotonic()   # an engagement still on counts until now (the run is over)
    engaged_s = sum((e["released_t"] if e.get("released_t") is not None else end_t)
                    - e["engaged_t"] for e in events if e.get("engaged_t") is not None)
    return {"engagements": int(wd.get("engagements", 0)),
            "released": sum(1 for e in events if e.get("released_t") is not None),
            "engaged_s": float(engaged_s),
            "engaged_at_end": bool(wd.get("engaged")), "events": events}


def format_run_summary(summary: dict[str, Any]) -> str:
    """The run's headline figures as text (the JSON holds everything)."""
    dropped = sum(n for per_node in (summary.get("dropped_messages") or {}).values()
                  for per_topic in per_node.values() for n in per_topic.values())
    topics_ = summary.get("topics") or {}
    recorded = sum((c.get("recorded") or 0) for c in topics_.values())
    published = sum((c.get("published") or 0) for c in topics_.values())
    head = {"ok": summary.get("ok"), "samples": summary.get("samples"),
            "samples_per_s": summary.get("samples_per_s")}
    for key in ("rmse", "rmse_last_third", "max_abs_error_last_third",
                "identifier_rmse_last_third", "u_total_variation_per_s_last_third",
                "error_shrank_fraction"):
        if key in summary:
            head[key] = summary[key]
    if summary.get("outputs"):   # MIMO: the overall rmse_last_third is the worst of these
        head["rmse_last_third_per_output"] = ", ".join(
            f"{o['rmse_last_third']:.6g}" for o in summary["outputs"])
    io = summary.get("plant_io") or {}
    if io.get("read"):
        head["device_read_ms"] = f"p50 {io['read']['p50_ms']:.2f}, p99 {io['read']['p99_ms']:.2f}"
        head["device_write_ms"] = (f"p50 {io['write']['p50_ms']:.2f}, p99 "
                                   f"{io['write']['p99_ms']:.2f}")
    head.update(deadline_misses=summary.get("deadline_misses"), dropped_messages=dropped,
                messages_recorded=f"{recorded} of {published}" if summary.get("bag") else
                "not recorded", data_lost=", ".join(summary.get("data_lost") or []) or "none",
                failure=summary.get("failure"), bag=summary.get("bag"))
    gaps = summary.get("gaps") or {}
    if gaps:
        head["samples_missing"] = ", ".join(f"{t} {g['missing']}" for t, g in gaps.items())
    if summary.get("restarts"):
        head["restarted"] = "; ".join(f"{r['node']} after {r['after_s']} s ({r['reason']})"
                                      for r in summary["restarts"])
    if summary.get("parameter_changes"):
        head["parameters_set"] = "; ".join(
            f"{e['node']} {e['name']} {e['old']!r} -> {e['new']!r} at k {e['k']}"
            for e in summary["parameter_changes"])
    if summary.get("resyncs"):
        head["resyncs"] = ", ".join(f"{n} {r['count']} ({r['skipped']} samples skipped)"
                                    for n, r in summary["resyncs"].items())
    if not summary.get("ok"):
        head["reasons"] = "; ".join(summary.get("reasons") or []) or "unknown"
    return (f"neuro-mrac run {summary.get('config')} (seed {summary.get('seed')}, "
            f"{summary.get('mode')}{', pipelined' if summary.get('pipelined') else ''})\n"
            + format_summary(head))


def clean_json(obj: Any) -> Any:
    """JSON-safe copy: numpy scalars to Python, NaN/Inf to null."""
    if isinstance(obj, dict):
        return {str(k): clean_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [clean_json(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
