"""The CI's numpy pass runs every test module whose results the kernel choice changes.

``.ci/run`` runs the whole suite on the compiled kernel, then again, with
``NEURO_MRAC_KERNEL=numpy``, only the tests marked ``kernel``: the numbers of the MLP
steps differ between the two in the last bits, so what computes with the networks in
process (core, sim, sweep, the trajectory hashes) runs on both, and one graph
equivalence test shows the node processes compute on the reference exactly as sim does.
Everything else (the graph's plumbing, bags, the hardware links, discovery) does not
depend on the kernel and runs once.

A test module computes with the networks when it imports, itself or through a test
helper (conftest excepted: what it imports, it imports inside the helpers), a module
of the package whose imports reach ``core.kernel``, outside the node and orchestrator
layers (processes the graph tests start), or the CLI (``sim`` and ``sweep`` run
through it). Such a module has a test marked ``kernel``, or ``NOT_IN_NUMPY_PASS``
says why its results do not depend on the kernel.
"""

from __future__ import annotations

import ast
import shlex
from pathlib import Path

from conftest import ROOT
from test_architecture import EDGES, MODULES, unit

TEST_DIR = ROOT / "test"
KERNEL = "neuro_mrac.core.kernel"
PROCESS_LAYERS = ("nodes", "orchestrator", "plant_contract")
NUMPY_PASS = "NEURO_MRAC_KERNEL=numpy .venv/bin/python -m pytest -m kernel"

# Test modules that import code computing with the networks but whose results the kernel
# choice does not change, and why.
GRAPH = "the node graph over DDS: test_graph_lockstep's equivalence test runs it on the reference"
NOT_IN_NUMPY_PASS = {
    "test_core_kernel.py": "holds the compiled kernel to the numpy reference, both in one "
                           "process; without the kernel it skips",
    "test_bag_report.py": "the report's metrics against summarize on the same sample bag",
    "test_installed_code.py": "which copy of the package is imported, not what it computes",
    "test_readme.py": "the CLI's subcommands and help, not a run",
    "test_compose_plan.py": "the --compose process layout and commands, from the CLI's "
                            "arguments, not a run",
    "test_graph_external.py": GRAPH,
    "test_graph_fuzz.py": GRAPH,
    "test_graph_malformed.py": GRAPH,
    "test_graph_mimo.py": GRAPH,
    "test_graph_realtime.py": GRAPH,
    "test_graph_parameters.py": "the node graph's parameter services; the identifier only "
                                "sizes the weights an override asks for",
}


def _closure(module: str) -> set[str]:
    seen, stack = set(), [module]
    while stack:
        m = stack.pop()
        if m not in seen:
            seen.add(m)
            stack += [t for t, _ in EDGES.get(m, [])]
    return seen


KERNEL_USERS = {m for m in MODULES if KERNEL in _closure(m)
                and unit(m) not in PROCESS_LAYERS} | {"neuro_mrac.cli"}
HELPERS = {p.stem: p for p in TEST_DIR.glob("*.py") if p.stem != "conftest"}


def _imports(path: Path) -> set[str]:
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            out |= {node.module} | {f"{node.module}.{a.name}" for a in node.names}
    return out


def kernel_imports(path: Path, seen: set[str] | None = None) -> set[str]:
    """The modules computing with the networks that ``path`` imports, or its helpers do."""
    seen = seen if seen is not None else {path.stem}
    found: set[str] = set()
    for name in _imports(path):
        if name in HELPERS and name not in seen:
            seen.add(name)
            found |= kernel_imports(HELPERS[name], seen)
        elif name in KERNEL_USERS:
            found.add(name)
    return found


def marked(path: Path) -> bool:
    """A test of ``path`` (or the whole module) carries ``pytest.mark.kernel``."""
    return any(isinstance(n, ast.Attribute) and n.attr == "kernel" and
               isinstance(n.value, ast.Attribute) and n.value.attr == "mark"
               for n in ast.walk(ast.parse(path.read_text(), str(path))))


TEST_MODULES = sorted(TEST_DIR.glob("test_*.py"))


def test_what_computes_with_the_networks_is_in_the_numpy_pass():
    """a test module importing the network code has a test marked kernel, or says why not."""
    missing = [f"{p.name} imports {sorted(kernel_imports(p))[0]}" for p in TEST_MODULES
               if kernel_imports(p) and not marked(p) and p.name not in NOT_IN_NUMPY_PASS]
    assert not missing, ("not in the numpy pass (mark a test `pytest.mark.kernel`, or say "
                         "why not in NOT_IN_NUMPY_PASS): " + "; ".join(missing))


def test_the_exceptions_are_current():
    """every NOT_IN_NUMPY_PASS entry exists, imports the network code and is not marked."""
    names = {p.name: p for p in TEST_MODULES}
    stale = [n for n, p in ((n, names.get(n)) for n in NOT_IN_NUMPY_PASS)
             if p is None or not kernel_imports(p) or marked(p)]
    assert not stale, f"drop from NOT_IN_NUMPY_PASS: {stale}"


def test_the_numpy_pass_has_one_graph_test():
    """of the modules starting the graph, only test_graph_lockstep is in, for one run."""
    graph = [p.name for p in TEST_MODULES if p.name.startswith("test_graph_") and marked(p)]
    assert graph == ["test_graph_lockstep.py"], graph
    text = (TEST_DIR / "test_graph_lockstep.py").read_text()
    assert text.count("pytest.mark.kernel") == 1


def test_ci_and_the_readme_run_the_numpy_pass_as_marked():
    """.ci/run runs the marked tests on the reference, with the README's command."""
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert NUMPY_PASS in ci, ci
    readme = (ROOT / "README.md").read_text()
    assert NUMPY_PASS in readme
    words = shlex.split(NUMPY_PASS)
    assert words[:1] == ["NEURO_MRAC_KERNEL=numpy"] and words[-2:] == ["-m", "kernel"]
