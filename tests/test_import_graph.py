"""The packages import one way (``../shared/DESIGN.md``): computed from every import statement in the
source, function-local ones included, so a new upward import or cycle fails here rather than in review."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# what each package may import from the others; the application layer ties them together
ALLOWED = {
    "robots": set(),
    "retarget": {"robots"},
    "recorder": {"robots"},
    "lima": {"robots", "recorder"},
    "teleop": {"robots", "retarget", "recorder"},
    "dashboard": {"robots", "retarget", "recorder", "teleop", "lima"},
    "workflows": {"robots", "retarget", "recorder", "teleop", "lima", "dashboard"},
}
PACKAGES = set(ALLOWED) | {"benchmarks"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, name: str | None = None) -> set[str]:
    """The project modules a file imports (absolute and relative, at any depth of the code); ``name``:
    the file's module name (default: from its place in the repository)."""
    name = name or _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            out.add(base)
            out |= {f"{base}.{a.name}" for a in node.names}  # `from pkg import module`
    return {m for m in out if m.split(".")[0] in PACKAGES}


def _graph() -> dict[str, set[str]]:
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    modules = {_module_name(p): p for p in files}
    graph = {}
    for mod, path in modules.items():
        deps = set()
        for m in _imports(path):
            while m and m not in modules:  # `from pkg.mod import name`: the module is pkg.mod
                m = m.rpartition(".")[0]
            if m and m != mod:
                deps.add(m)
        graph[mod] = deps
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _package(module: str) -> str:
    return module.split(".")[0]


def test_libraries_import_only_downward():
    upward = sorted(
        f"{mod} imports {dep}"
        for mod, deps in _graph().items()
        if _package(mod) in ALLOWED
        for dep in deps
        if _package(dep) != _package(mod) and _package(dep) not in ALLOWED[_package(mod)]
    )
    assert not upward, "imports against the layering:\n" + "\n".join(upward)


def test_no_module_imports_itself_back():
    cycles = _cycles(_graph())
    assert not cycles, f"module import cycles: {cycles}"


def test_package_graph_is_acyclic():
    edges = {p: set() for p in PACKAGES}
    for mod, deps in _graph().items():
        edges[_package(mod)] |= {_package(d) for d in deps} - {_package(mod)}
    assert not _cycles(edges), f"package import cycles: {_cycles(edges)}"


def test_tests_use_no_benchmark_code():
    users = sorted(
        p.name for p in (ROOT / "tests").glob("*.py") if any(_package(m) == "benchmarks" for m in _imports(p))
    )
    assert not users, f"tests import from benchmarks/ (move what they need into a package): {users}"


def test_the_graph_sees_function_local_and_relative_imports(tmp_path):
    """The check is only as good as its parser: a lazy import inside a function counts, and so does a
    relative one."""
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from teleop.loop import TeleopLoop\n    import lima.policy\n"
                   "    from .sim_rig import SimRig\n")  # fmt: skip
    got = _imports(src, "robots.m")
    assert {"teleop.loop", "lima.policy", "robots.sim_rig"} <= got
    assert "numpy" not in _imports(src, "robots.m")
