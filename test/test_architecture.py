"""The package's layering, read from its source with ast (nothing imported, no ROS).

core/ is plain numpy, nodes/ the rclpy adapters, bag/ storage. An edge of the
graph is any import, at module top or inside a function: a function-local
import is still a dependency, only a later one (and is kept for optional
dependencies such as rclpy and matplotlib, so the package imports without them).
"""

import ast
import itertools
from pathlib import Path

import pytest
from conftest import ROOT

PKG = ROOT / "neuro_mrac"
NAME = "neuro_mrac"
ROS = {"rclpy", "rcl_interfaces", "std_msgs", "builtin_interfaces", "rosidl_runtime_py",
       "ament_index_python", "rosbag2_py", "launch", "launch_ros", "rosgraph_msgs",
       "lifecycle_msgs", "diagnostic_msgs"}
MAX_LINES = 500

# (importing module, imported private name) -> why it is allowed.
PRIVATE_IMPORTS = {
    ("neuro_mrac.core.kernel", "neuro_mrac.core._mlp_kernel"):
        "the compiled extension, wrapped by its one public module",
}

# module -> why it imports a module of the package inside a function, not at its top.
LOCAL_IMPORTS = {
    "neuro_mrac.core.kernel": "the compiled extension is optional (numpy reference without it)",
}

# module -> why it is longer than MAX_LINES.
LONG_MODULES: dict[str, str] = {}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(name: str) -> bool:
    rel = Path(*name.split("."))
    return ((ROOT / rel).with_suffix(".py").is_file() or (ROOT / rel / "__init__.py").is_file()
            or (ROOT / rel).with_suffix(".c").is_file())  # a compiled extension


def imports(path: Path) -> list[tuple[str, int]]:
    """Every module ``path`` imports (absolute, resolved to modules), with its line."""
    mod = module_name(path)
    package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(head + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                # `from pkg import mod` depends on pkg.mod; `from mod import name` on mod
                found.append((sub if base.startswith(NAME) and is_module(sub) else base,
                              node.lineno))
    return found


def private_imports(path: Path) -> list[tuple[str, int]]:
    """Names with a leading underscore that ``path`` takes from another module.

    Imported (``from m import _x``, ``import m._x``) or reached as an attribute
    of an imported module of the package (``m._x``).
    """
    out = []
    modules: dict[str, str] = {}  # local name -> package module it is bound to
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(NAME):
            out += [(f"{node.module}.{a.name}", node.lineno) for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")]
            modules.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names
                            if is_module(f"{node.module}.{a.name}")})
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith(NAME)
                    and any(p.startswith("_") for p in a.name.split("."))]
            modules.update({a.asname: a.name for a in node.names
                            if a.name.startswith(NAME) and a.asname})
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in modules and node.attr.startswith("_") \
                and not node.attr.startswith("__"):
            out.append((f"{modules[node.value.id]}.{node.attr}", node.lineno))
    return out


def unit(module: str) -> str:
    """The subpackage (``core``, ``nodes``, ...) or top-level module a module belongs to."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


MODULES = {module_name(p): p for p in sorted(PKG.rglob("*.py"))}
EDGES = {m: imports(p) for m, p in MODULES.items()}


def where(module: str, line: int) -> str:
    return f"{MODULES[module].relative_to(ROOT)}:{line}"


def test_the_graph_is_read():
    """the scan sees the package: core, nodes and bag, and their known dependencies."""
    assert {"core", "nodes", "bag"} <= {unit(m) for m in MODULES}
    assert any(t == "neuro_mrac.core.config" for t, _ in EDGES["neuro_mrac.core.loop"])
    assert any(t == "neuro_mrac.bag.writer" for t, _ in EDGES["neuro_mrac.nodes.recorder"])
    assert any(t == "rclpy" for t, _ in EDGES["neuro_mrac.nodes.loop_node"])
    # subpackages split by concern are read module by module
    assert any(t == "neuro_mrac.orchestrator.domains"
               for t, _ in EDGES["neuro_mrac.plant_contract.cli"])


@pytest.mark.parametrize("layer, forbidden", [
    ("core", {"nodes", "bag", "orchestrator", "plant_contract"}),
    ("bag", {"nodes", "orchestrator", "plant_contract"}),
])
def test_lower_layers_do_not_import_upper_ones(layer, forbidden):
    """core/ imports no ROS and no nodes/ or bag/; bag/ is storage and imports no nodes/."""
    bad = [f"{where(m, line)} imports {t}" for m, edges in EDGES.items() if unit(m) == layer
           for t, line in edges
           if t.split(".")[0] in ROS or (t.startswith(NAME + ".") and unit(t) in forbidden)]
    assert not bad, "\n".join(bad)


def test_no_cycle_between_subpackages():
    """the graph of subpackages and top-level modules has no cycle."""
    graph: dict[str, dict[str, str]] = {}
    for m, edges in EDGES.items():
        for t, line in edges:
            if t.startswith(NAME) and unit(t) != unit(m):
                graph.setdefault(unit(m), {}).setdefault(unit(t), where(m, line))
    state: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(u: str, stack: list[str]) -> None:
        state[u] = 1
        stack.append(u)
        for v in graph.get(u, {}):
            if state.get(v) == 1:
                cycle = stack[stack.index(v):] + [v]
                steps = [f"{a} -> {b} ({graph[a][b]})" for a, b in itertools.pairwise(cycle)]
                pytest.fail("import cycle: " + "; ".join(steps))
            if v not in state:
                visit(v, stack)
        stack.pop()
        state[u] = 2

    for u in sorted(graph):
        if u not in state:
            visit(u, [])


def test_no_private_name_imported_across_modules():
    """a leading-underscore name stays in its module (the listed exceptions say why)."""
    found = {(m, name): line for m, p in MODULES.items() for name, line in private_imports(p)}
    bad = [f"{where(m, line)} imports {name}" for (m, name), line in found.items()
           if (m, name) not in PRIVATE_IMPORTS]
    assert not bad, "\n".join(bad)
    stale = set(PRIVATE_IMPORTS) - set(found)
    assert not stale, f"no longer imported, drop from PRIVATE_IMPORTS: {sorted(stale)}"


def test_modules_are_short():
    """no module is over MAX_LINES lines unless LONG_MODULES says why."""
    lengths = {str(p.relative_to(ROOT)): len(p.read_text().splitlines())
               for p in MODULES.values()}
    bad = [f"{f}: {n} lines" for f, n in lengths.items()
           if n > MAX_LINES and f not in LONG_MODULES]
    assert not bad, "\n".join(bad) + f" (over {MAX_LINES}: split it, or say why in LONG_MODULES)"
    short = [f for f in LONG_MODULES if lengths.get(f, 0) <= MAX_LINES]
    assert not short, f"no longer over {MAX_LINES} lines, drop from LONG_MODULES: {short}"


def local_imports(path: Path) -> list[tuple[str, int]]:
    """Modules of the package that ``path`` imports inside a function."""
    out = []
    for fn in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith(NAME):
                    out.append((node.module, node.lineno))
                elif isinstance(node, ast.Import):
                    out += [(a.name, node.lineno) for a in node.names if a.name.startswith(NAME)]
    return out


def test_package_imports_sit_at_module_top():
    """the package's own modules are imported at module top; rclpy and the like may wait."""
    found = {m: local_imports(p) for m, p in MODULES.items()}
    bad = [f"{where(m, line)} imports {t} inside a function" for m, edges in found.items()
           if m not in LOCAL_IMPORTS for t, line in edges]
    assert not bad, "\n".join(bad) + " (move it to the top, or say why in LOCAL_IMPORTS)"
    stale = [m for m in LOCAL_IMPORTS if not found.get(m)]
    assert not stale, f"no function-local import left, drop from LOCAL_IMPORTS: {stale}"


def public_face(path: Path) -> tuple[list[str] | None, set[str]]:
    """A module's ``__all__`` (None without one) and the names it defines at top level.

    A package's ``__init__.py`` defines what it re-exports too: the names it imports
    at its top from the package's own modules.
    """
    tree = ast.parse(path.read_text(), str(path))
    names, exported = set(), None
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef) \
                and node in tree.body:
            names.add(node.name)
        elif isinstance(node, ast.ImportFrom) and node in tree.body \
                and path.name == "__init__.py" and (node.module or "").startswith(NAME):
            names.update(a.asname or a.name for a in node.names)
        elif isinstance(node, ast.Assign | ast.AnnAssign) and node in tree.body:
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                if isinstance(t, ast.Name):
                    names.add(t.id)
                    if t.id == "__all__":
                        exported = [ast.literal_eval(e) for e in node.value.elts]
    return exported, names


def test_a_modules_public_face_is_what_others_use():
    """``__all__`` names what a module defines, and others import only from it."""
    faces = {m: public_face(p) for m, p in MODULES.items()}
    assert any(e is not None for e, _ in faces.values())
    bad = [f"{m}.__all__ names {n}, which it does not define" for m, (e, names) in faces.items()
           if e is not None for n in e if n not in names]
    for m, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and faces.get(node.module, (None,))[0] \
                    is not None and node.module != m:
                bad += [f"{where(m, node.lineno)} imports {node.module}.{a.name}, "
                        "not in its __all__" for a in node.names
                        if a.name not in faces[node.module][0]]
    assert not bad, "\n".join(bad)


def test_check_plant_takes_only_the_domain_lock_from_the_orchestrator():
    """plant_contract imports orchestrator.domains and nothing else of the orchestrator."""
    used = {t for m, edges in EDGES.items() if unit(m) == "plant_contract"
            for t, _ in edges if t.startswith(NAME + ".") and unit(t) == "orchestrator"}
    assert used == {"neuro_mrac.orchestrator.domains"}, used
