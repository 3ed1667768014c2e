"""doc/graph.md shows how to run every node; its tables live in the README (test_readme)."""

import re
from pathlib import Path

from neuro_mrac import registry

DOC = Path(__file__).resolve().parent.parent / "doc" / "graph.md"


def test_doc_names_every_executable():
    """doc/graph.md shows `ros2 run` for each loop node."""
    text = DOC.read_text()
    for exe in registry.LOOP_NODES:
        assert re.search(rf"ros2 run neuro_mrac {exe}\b", text), exe
