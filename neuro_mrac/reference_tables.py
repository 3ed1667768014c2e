"""Markdown tables of the topic contract and every node's parameters, for the README.

``python -m neuro_mrac.reference_tables`` prints them; a test checks that the
README carries exactly what ``topics.py`` and ``core.config.SCHEMA`` say, so
the documentation cannot drift from the code.
"""

from __future__ import annotations

from neuro_mrac import topics
from neuro_mrac.core.config import SCHEMA, SHARED

BEGIN, END = "<!-- tables:begin -->", "<!-- tables:end -->"


def _fmt(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"`{value}`" if value else '`""`'
    if isinstance(value, list):
        return "`[" + ", ".join(f"{v:g}" for v in value) + "]`"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def topic_table() -> str:
    """The topic table: name, publisher, subscribers, fields, meaning."""
    rows = ["| topic | publisher | subscribers | `data` = | meaning |", "|---|---|---|---|---|"]
    for t in topics.DATA_TOPICS:
        rows.append(f"| `{t.name}` | {t.publisher} | {', '.join(t.subscribers)} | "
                    f"`k, {', '.join(t.fields)}` | {t.meaning} |")
    return "\n".join(rows)


def parameter_tables() -> str:
    """One table per node (shared parameters once, under ``/**``)."""
    out = ["#### `/**` (shared)", "", "| parameter | default | range | meaning |",
           "|---|---|---|---|"]
    out += [_row(name, p) for name, p in SHARED.items()]
    for node, params in SCHEMA.items():
        own = {k: p for k, p in params.items() if k not in SHARED}
        shared = [k for k in params if k in SHARED]
        out += ["", f"#### `{node}`", ""]
        if shared:
            out += [f"Reads from `/**`: {', '.join(f'`{k}`' for k in shared)}.", ""]
        if own:
            out += ["| parameter | default | range | meaning |", "|---|---|---|---|"]
            out += [_row(name, p) for name, p in own.items()]
    return "\n".join(out)


def _row(name: str, p: object) -> str:
    lo, hi, choices = p.minimum, p.maximum, p.choices
    if choices:
        rng = " \\| ".join(choices)
    elif lo is not None or hi is not None:
        rng = f"[{_fmt(lo) if lo is not None else ''}, {_fmt(hi) if hi is not None else ''}]"
    else:
        rng = ""
    return f"| `{name}` | {_fmt(p.default)} | {rng} | {p.description} |"


def tables() -> str:
    """Everything between the README's table markers."""
    return "\n".join([BEGIN, "", "### Topics", "", topic_table(), "", "### Node parameters", "",
                      parameter_tables(), "", END])


if __name__ == "__main__":
    print(tables())
