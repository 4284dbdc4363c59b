"""The house's floors (docs/architecture.md): a module imports only from lower floors or from its own
part of its floor, and no import circle exists. Function-local imports count as imports."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# From the ground up; a module belongs to the longest prefix that names it.
FLOORS = (
    ("agents",),
    ("platform.launch", "platform.tiers", "platform.evaluation", "platform.training_stats"),
    ("platform.config",),
    ("platform.tracking", "platform.curriculum", "platform.tasks"),
    ("platform.schema", "platform.demos", "platform.dataset", "platform.diagnostics", "platform.checkpoints",
     "platform.sweep", "platform.progress"),
    ("platform.cli", "platform.loop", "platform.status", "platform.report", "platform.job_sweeper"),
    ("platform.run", "platform.bench"),
)
PARTS = {part: floor for floor, parts in enumerate(FLOORS, 1) for part in parts}


def project_modules() -> dict[str, Path]:
    modules = {}
    for path in sorted([*ROOT.glob("platform/**/*.py"), *ROOT.glob("agents/**/*.py")]):
        name = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        modules[name] = path
    return modules


def imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the project modules it imports anywhere in its body."""
    def resolve(target: str) -> str | None:
        while target and target not in modules:
            target = target.rpartition(".")[0]
        return target if target not in ("", "platform") else None  # `platform` alone: the stdlib's shim

    edges = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [node.module, *(f"{node.module}.{alias.name}" for alias in node.names)]
            elif isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            else:
                continue
            found |= {t for t in map(resolve, targets) if t and t != name}
        edges[name] = found
    return edges


def part_of(module: str) -> str:
    prefixes = [p for p in PARTS if module == p or module.startswith(p + ".")]
    assert prefixes, f"{module} is on no floor: add it to FLOORS in tests/test_architecture.py and docs/architecture.md"
    return max(prefixes, key=len)


def circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in edges:
        if v not in index:
            visit(v)
    return found


def upward_imports(edges: dict[str, set[str]]) -> list[str]:
    bad = []
    for module, targets in edges.items():
        if module == "platform":  # the package's face: the standard library's platform.py, run into it
            continue
        here = part_of(module)
        for target in targets:
            there = part_of(target)
            if PARTS[there] > PARTS[here] or (PARTS[there] == PARTS[here] and there != here):
                bad.append(f"{module} (floor {PARTS[here]}) imports {target} (floor {PARTS[there]})")
    return sorted(bad)


def test_every_import_points_down_a_floor():
    assert upward_imports(imports(project_modules())) == []


def test_there_is_no_import_circle():
    assert circles(imports(project_modules())) == []


def test_the_checks_catch_an_upward_import_and_a_circle():
    """The rules themselves: a task importing tracking (its floor, another part), agents importing
    the platform, and a two-module circle are each found."""
    edges = {"platform.tasks.expert": {"platform.tracking"}, "platform.tracking": set(),
             "agents.sb3": {"platform.launch"}, "platform.launch": set()}
    assert upward_imports(edges) == [
        "agents.sb3 (floor 1) imports platform.launch (floor 2)",
        "platform.tasks.expert (floor 4) imports platform.tracking (floor 4)"]
    assert circles({"platform.cli": {"platform.demos"}, "platform.demos": {"platform.cli"}}) == [
        ["platform.cli", "platform.demos"]]
