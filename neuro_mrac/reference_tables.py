"""Markdown tables of the topic contract and every node's parameters, for the README.

``python -m neuro_mrac.reference_tables`` rewrites the README's generated block; a
test checks that the README carries exactly what ``topics.py``,
``core.schema.SCHEMA`` and the node plumbing say, so the documentation cannot
drift from the code.
"""

from __future__ import annotations

from pathlib import Path

from neuro_mrac import topics
from neuro_mrac.core import schema
from neuro_mrac.nodes.parameters import PLUMBING_PARAMS

BEGIN, END = "<!-- generated: tables -->", "<!-- end generated -->"
README = Path(__file__).resolve().parent.parent / "README.md"


def _fmt(value: object) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(repr(v) if isinstance(v, str) else f"{v:g}" for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value).lower() if isinstance(value, bool) else str(value)


def render_tables() -> str:
    """The topic tables and one parameter table per node, in Markdown."""
    out = ["## Topics", "",
           "Every data topic is `std_msgs/msg/Float64MultiArray`, `data[0]` = k, then each "
           "field's entries (a matrix row-major); a field's size for a plant of n outputs "
           "and r inputs in brackets (`topics.columns`: `y.0`, `y.1`, ..., one column each; "
           "n = r = 1: one column of the field's name). The layout has one dimension per "
           "array dimension of each field (ROS's size/stride: `(y, n, n)`, "
           "`(dyhat_du, n, n*r), (dyhat_du[1], r, r)`; a (1, h) `W2` is `(W2, 1, h), "
           "(W2[1], h, h)`, an (h,) field `(name, h, h)`; `neuro_mrac/wire.py`); the older "
           "layout of one dimension per field still decodes. QoS: reliable, volatile, "
           "keep-last "
           f"{topics.LOOP_QOS['depth']} (writers keep {topics.WRITER_DEPTH}).", "",
           "| topic | publisher | subscribers | fields after k | meaning |",
           "|---|---|---|---|---|"]
    for t in topics.DATA_TOPICS:
        fields = ", ".join(f if size in ("1", "var") else f"{f} [{size}]"
                           for f, size in zip(t.fields, t.sizes, strict=True))
        out.append(f"| `{t.name}` | {t.publisher} | {', '.join(t.subscribers)} | "
                   f"{fields} | {t.meaning.replace('|', '/')} |")
    out += ["", "Supervisory topics (`std_msgs/msg/String`, one JSON object, reliable, "
            f"transient_local, depth {topics.READY_QOS['depth']}):", "",
            "| topic | publisher | subscribers | content |", "|---|---|---|---|",
            f"| `{topics.GRAPH_READY}` | every node, the recorder | orchestrator | "
            "`{node, ready, pid, pubs: {topic: matched subscribers}, subs: {topic: matched "
            "publishers}}`, re-sent when a count changes |",
            f"| `{topics.GRAPH_START}` | orchestrator | plant_sim | `{{start: true, samples}}` |",
            f"| `{topics.GRAPH_STATUS}` | plant_sim (progress); every node, the orchestrator "
            "(events) | orchestrator, recorder | 5 Hz `{k, samples, done, mode, "
            "deadline_misses, wall_s, samples_per_s}`; the last has `done: true`, "
            "`produced`, `jitter`, `failure`; an event has `event`: `parameter` (`k, name, "
            "old, new`: a dynamic parameter set, applied from sample k), `lifecycle` "
            "(`transition, ok, state, k`: plant_hw), `safe_stop` |", "",
            "Where ROS tools look (absolute names, as every ROS node publishes them):", "",
            "| topic | type | publisher | content |", "|---|---|---|---|",
            f"| `{topics.DIAGNOSTICS}` | `{topics.DIAGNOSTICS_TYPE}` | every loop node | "
            "~1 Hz, one status `<node>: loop` (plant_hw: `plant_hw: device`, its device as "
            "`hardware_id`): level OK / WARN / ERROR, a one-line message, key-values |",
            f"| `{topics.ROSOUT}` | `rcl_interfaces/msg/Log` | every node | its log lines, "
            "rate-limited (off with `--disable-rosout-logs`) |", ""]
    out += ["## Node parameters", "",
            "Declared by each node from `core.schema.SCHEMA` (dynamic typing: an integer "
            "is accepted for a float; ranges in the descriptor). Shared keys may sit in "
            "`/**`. A parameter marked **dynamic** may be set while the node runs (`ros2 "
            "param set`): checked as a config value is, applied from the node's next "
            "sample, recorded in the bag; every other one is read-only (fixed when the "
            "node starts). Every node also has the plumbing parameter(s): "
            + ", ".join(f"`{k}` (default {_fmt(v.default)}: {v.description}"
                        + ("; dynamic" if v.dynamic else "") + ")"
                        for k, v in PLUMBING_PARAMS.items()) + ".", ""]
    for node in schema.NODE_NAMES:
        out += [f"### `{node}`", "", "| parameter | default | range / choices | meaning |",
                "|---|---|---|---|"]
        for name, p in schema.SCHEMA[node].items():
            rng = ", ".join(p.choices) if p.choices else (
                f"{_fmt(p.minimum)} .. {_fmt(p.maximum)}"
                if p.minimum is not None or p.maximum is not None else "")
            shared = " (shared, `/**`)" if p.shared else ""
            dynamic = " **dynamic**" if p.dynamic else ""
            out.append(f"| `{name}` | {_fmt(p.default)} | {rng} | "
                       f"{p.description.replace('|', '/')}{shared}{dynamic} |")
        out.append("")
    return "\n".join(out)


def tables() -> str:
    """Everything between the README's markers, markers included."""
    return f"{BEGIN}\n{render_tables().strip()}\n{END}"


def rewrite(path: Path = README) -> None:
    """Replace the generated block of ``path`` with the current tables."""
    text = path.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    path.write_text(head + tables() + tail)


if __name__ == "__main__":
    rewrite()
    print(f"rewrote {README}")
