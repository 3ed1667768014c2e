"""doc/graph.md's topic and parameter tables are generated from the code; keep them in sync.

`python test/test_graph_doc.py` rewrites the generated part of the document.
"""

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DOC = ROOT / "doc" / "graph.md"
BEGIN, END = "<!-- generated: tables -->", "<!-- end generated -->"

from neuro_mrac import topics  # noqa: E402
from neuro_mrac.core import config  # noqa: E402
from neuro_mrac.nodes import common  # noqa: E402


def _fmt(value):
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:g}" for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value).lower() if isinstance(value, bool) else str(value)


def render_tables() -> str:
    out = ["### Topics", "",
           "Every data topic is `std_msgs/msg/Float64MultiArray`, `data[0]` = k, one layout "
           "dimension per field. QoS: reliable, volatile, keep-last "
           f"{topics.LOOP_QOS['depth']} (writers keep {common.PUB_DEPTH}).", "",
           "| topic | publisher | subscribers | fields after k | meaning |",
           "|---|---|---|---|---|"]
    for t in topics.DATA_TOPICS:
        out.append(f"| `{t.name}` | {t.publisher} | {', '.join(t.subscribers)} | "
                   f"{', '.join(t.fields)} | {t.meaning.replace('|', '/')} |")
    out += ["", "Supervisory topics (`std_msgs/msg/String`, one JSON object, reliable, "
            f"transient_local, depth {topics.READY_QOS['depth']}):", "",
            "| topic | publisher | subscribers | content |", "|---|---|---|---|",
            f"| `{topics.GRAPH_READY}` | every node, the recorder | orchestrator | "
            "`{node, ready, pid, pubs: {topic: matched subscribers}, subs: {topic: matched "
            "publishers}}`, re-sent when a count changes |",
            f"| `{common.GRAPH_START}` | orchestrator | plant_sim | `{{start: true, samples}}` |",
            f"| `{topics.GRAPH_STATUS}` | plant_sim | orchestrator, recorder | 5 Hz `{{k, "
            "samples, done, mode, deadline_misses, wall_s, samples_per_s}`; the last has "
            "`done: true`, `produced`, `jitter`, `failure` |", ""]
    out += ["### Node parameters", "",
            "Declared by each node from `core.config.SCHEMA` (dynamic typing: an integer "
            "is accepted for a float; ranges in the descriptor). Shared keys may sit in "
            "`/**`. Every node also has the plumbing parameter(s): "
            + ", ".join(f"`{k}` (default {_fmt(v[0])}: {v[1]})"
                        for k, v in common.PLUMBING_PARAMS.items()) + ".", ""]
    for node in config.NODE_NAMES:
        out += [f"#### {node}", "", "| parameter | default | range / choices | meaning |",
                "|---|---|---|---|"]
        for name, p in config.SCHEMA[node].items():
            rng = ", ".join(p.choices) if p.choices else (
                f"{_fmt(p.minimum)} .. {_fmt(p.maximum)}"
                if p.minimum is not None or p.maximum is not None else "")
            shared = " (shared, `/**`)" if p.shared else ""
            out.append(f"| `{name}` | {_fmt(p.default)} | {rng} | "
                       f"{p.description.replace('|', '/')}{shared} |")
        out.append("")
    return "\n".join(out)


def test_doc_tables_match_the_code():
    text = DOC.read_text()
    assert BEGIN in text and END in text
    current = text[text.index(BEGIN) + len(BEGIN):text.index(END)].strip()
    assert current == render_tables().strip(), \
        "doc/graph.md is out of date: run `python test/test_graph_doc.py`"


def test_doc_names_every_executable():
    text = DOC.read_text()
    for exe in ("plant_sim", "reference_model", "identifier", "controller",
                "augmented_output", "sensitivity"):
        assert re.search(rf"ros2 run neuro_mrac {exe}\b", text), exe


if __name__ == "__main__":
    text = DOC.read_text()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    DOC.write_text(head + BEGIN + "\n" + render_tables().strip() + "\n" + END + tail)
    print(f"rewrote {DOC}")
