"""The import graph inside ``solver/``: no circles, no bpy, stages import no command, and the root
package imports no stage eagerly (issue 15).

Every ``import`` counts, also the ones inside functions: a lazy import hides a circle from the
interpreter but not from the reader, and the next refactor that moves it to the top breaks.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SOLVER = ROOT / "solver"
STAGES = ["geometry", "landmarks", "tracking", "fitting", "prior", "actor", "evaluation", "retarget", "jobs"]


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_names(path: Path, module: str) -> set[str]:
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            names.add(target)
            names.update(f"{target}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def import_graph(root: Path = SOLVER) -> dict[str, set[str]]:
    """Module → the solver modules it imports (package ``__init__`` files that only document
    their stage are not edges: importing ``solver.prior.kde`` runs them but they import nothing)."""
    modules = {_module_name(p): p for p in root.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        graph[name] = {t for t in _imported_names(path, name)
                       if t in modules and t != name and modules[t].name != "__init__.py"}
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan's algorithm, iterative)."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(start: str) -> None:
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter[0]
                    counter[0] += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        out.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return out


def test_find_cycles_sees_a_circle():
    assert find_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []


def test_solver_has_no_import_cycles():
    cycles = find_cycles(import_graph())
    assert not cycles, "import circles inside solver/: " + "; ".join(" ↔ ".join(c) for c in cycles)


def test_solver_never_imports_bpy():
    for path in SOLVER.rglob("*.py"):
        names = _imported_names(path, _module_name(path))
        assert not {n for n in names if n == "bpy" or n.startswith("bpy.")}, path


def test_stages_do_not_import_commands():
    for name, deps in import_graph().items():
        if name.count(".") and name.split(".")[1] in STAGES:
            assert not [d for d in deps if d.startswith("solver.commands")], (name, deps)


def test_every_stage_package_exists_and_solver_imports_none_eagerly():
    for stage in STAGES:
        assert (SOLVER / stage / "__init__.py").is_file(), stage
    code = ("import sys, solver; import solver.errors; "
            "print(sorted(m for m in sys.modules if m.startswith('solver.')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "['solver.errors']", out
    heavy = subprocess.run([sys.executable, "-c", "import sys, solver; print('cv2' in sys.modules)"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout
    assert heavy.strip() == "False"


def test_no_flat_modules_left_at_the_root():
    spine = {"__init__", "__main__", "cli", "errors", "fileio", "progress", "settings", "options",
             "session", "take", "result", "validate", "rig", "names", "dependencies", "paths"}
    assert {p.stem for p in SOLVER.glob("*.py")} <= spine
