"""The layout, checked statically (AST, no imports): which package may import which, and
how long a module or a function may grow.

Import direction: flyplan -> {mission, reconstruction, sitl} -> planner; sitl imports
nothing of ours; benchmarks import no tests; nothing imports tests or benchmarks.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.helpers import REPO

FIRST_PARTY = ("planner", "mission", "sitl", "reconstruction", "flyplan", "tests", "benchmarks")
# What each package must not import (every first-party package it may is not listed).
FORBIDDEN = {
    "planner": {"mission", "sitl", "reconstruction", "flyplan", "tests", "benchmarks"},
    "sitl": {"planner", "mission", "reconstruction", "flyplan", "tests", "benchmarks"},
    "mission": {"reconstruction", "flyplan", "sitl", "tests", "benchmarks"},
    "reconstruction": {"flyplan", "sitl", "tests", "benchmarks"},
    "flyplan": {"tests", "benchmarks"},
    "benchmarks": {"tests"},
    "tests": {"benchmarks"},
}
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 100

# Known offenders, being fixed on another branch (sitl/vehicle.py: the simulator split,
# which also drops its import of mission). The lead empties this list once that branch
# has merged.
KNOWN_OFFENDERS: dict[str, set[str]] = {}


def python_files(root: Path) -> list[Path]:
    return sorted(p for pkg in FIRST_PARTY for p in (root / pkg).rglob("*.py")
                  if "__pycache__" not in p.parts)


def imported_packages(tree: ast.AST) -> set[str]:
    """Top-level names of every absolute import in the module, nested ones included."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
    return out


def import_violations(root: Path) -> list[str]:
    found = []
    for path in python_files(root):
        rel = path.relative_to(root)
        bad = imported_packages(ast.parse(path.read_text())) & FORBIDDEN[rel.parts[0]]
        if bad and "imports" not in KNOWN_OFFENDERS.get(rel.as_posix(), ()):
            found.append(f"{rel.as_posix()} imports {', '.join(sorted(bad))}")
    return found


def size_violations(root: Path) -> list[str]:
    found = []
    for path in python_files(root):
        rel = path.relative_to(root).as_posix()
        allowed = KNOWN_OFFENDERS.get(rel, ())
        text = path.read_text()
        n = len(text.splitlines())
        if n > MAX_MODULE_LINES and "module_lines" not in allowed:
            found.append(f"{rel}: {n} lines (max {MAX_MODULE_LINES})")
        if "function_lines" in allowed:
            continue
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    found.append(f"{rel}:{node.lineno} {node.name}(): {length} lines "
                                 f"(max {MAX_FUNCTION_LINES})")
    return found


def test_import_direction():
    assert import_violations(REPO) == []


def test_no_module_over_600_lines_no_function_over_100():
    assert size_violations(REPO) == []


def test_known_offenders_are_still_offending():
    """An allow-list entry that no longer offends must go (the list only shrinks)."""
    stale = []
    for rel, kinds in KNOWN_OFFENDERS.items():
        path = REPO / rel
        if not path.exists():
            stale.append(f"{rel} (gone)")
            continue
        tree = ast.parse(path.read_text())
        if "imports" in kinds and not imported_packages(tree) & FORBIDDEN[rel.split("/")[0]]:
            stale.append(f"{rel}: imports")
        if "module_lines" in kinds and len(path.read_text().splitlines()) <= MAX_MODULE_LINES:
            stale.append(f"{rel}: module_lines")
    assert stale == []


@pytest.mark.parametrize("pkg,line", [
    ("planner", "from mission.build import Mission"),
    ("sitl", "import planner.terrain"),
    ("sitl", "from mission import encode"),
    ("mission", "from flyplan.actions.plan import plan_site"),
    ("mission", "import reconstruction"),
    ("reconstruction", "from flyplan.reports.figures import coverage_png"),
    ("benchmarks", "from tests.helpers import small_demo"),
])
def test_the_check_catches_a_wrong_import(tmp_path, pkg, line):
    for p in FIRST_PARTY:
        (tmp_path / p).mkdir()
    (tmp_path / pkg / "bad.py").write_text(f"def f():\n    {line}\n")
    assert import_violations(tmp_path) == [f"{pkg}/bad.py imports {line.split()[1].split('.')[0]}"]


def test_the_check_catches_long_modules_and_functions(tmp_path):
    for p in FIRST_PARTY:
        (tmp_path / p).mkdir()
    body = "".join(f"    x{k} = {k}\n" for k in range(MAX_FUNCTION_LINES))
    (tmp_path / "mission" / "long.py").write_text("def f():\n" + body + "\n" * 600)
    found = size_violations(tmp_path)
    assert len(found) == 2 and "long.py: 701 lines" in found[0] and "f(): 101" in found[1]


def module_imports(path: Path, package: str) -> set[str]:
    """Modules of ``package`` (dotted) that a module imports, nested imports included
    (not those under ``if TYPE_CHECKING:``, which never run)."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            node.body = []
    out = set()
    for node in ast.walk(tree):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
            [node.module] if isinstance(node, ast.ImportFrom) and node.module else []
        out.update(n for n in names if n.startswith(package + ".") and n != package)
    return out


def import_cycles(root: Path, package: str) -> list[list[str]]:
    """Cycles in the import graph of the modules of ``package`` (a DFS over the AST)."""
    folder = root / package.replace(".", "/")
    graph = {f"{package}.{p.stem}": module_imports(p, package)
             for p in folder.glob("*.py") if p.stem != "__init__"}
    cycles, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"
    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    return cycles


@pytest.mark.parametrize("package", ["mission.flight", "mission.logs", "mission.files",
                                     "sitl", "flyplan.actions", "reconstruction"])
def test_imports_inside_a_package_run_one_way(package):
    """Issue 25 item 5: no module of a package imports one that imports it back."""
    assert import_cycles(REPO, package) == []


def test_the_cycle_check_catches_a_circle(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("from pkg.b import x\n")
    (pkg / "b.py").write_text("def f():\n    from pkg.a import y\n")
    assert import_cycles(tmp_path, "pkg") == [["pkg.a", "pkg.b", "pkg.a"]]
