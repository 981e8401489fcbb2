"""The shape of the code: stages import no other stage, the registry drives every command."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from doppel_data import registry
from doppel_data.errors import UsageError

PACKAGE = Path(__file__).resolve().parents[1] / "doppel_data"
# the layout is the rule: a stage is a package under doppel_data/stages/, a library is
# everything else (flat modules and the library packages)
STAGES_DIR = PACKAGE / "stages"
MAX_FLAT = 12


def _imports(path: Path) -> set[str]:
    """Every doppel_data module a file imports, at the top or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
            found |= {f"{node.module}.{a.name}" for a in node.names}
    # ``from doppel_data import x`` runs the package's root too: it is an edge of its own
    return {m for m in found if m == "doppel_data" or m.startswith("doppel_data.")}


def _package(module: str) -> str | None:
    """The stage package a module belongs to, or None for a library."""
    parts = module.split(".")
    return parts[2] if len(parts) > 2 and parts[1] == "stages" else None


def _own(path: Path) -> str | None:
    return _package("doppel_data." + ".".join(path.relative_to(PACKAGE).with_suffix("").parts))


def test_no_stage_imports_another_stage() -> None:
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        own = _own(path)
        for module in _imports(path):
            other = _package(module)
            if other is not None and other != own:
                wrong.append(f"{path.relative_to(PACKAGE)} imports {module}")
    assert wrong == []


def test_libraries_import_no_stage() -> None:
    wrong = [
        f"{path.relative_to(PACKAGE)} imports {module}"
        for path in sorted(PACKAGE.rglob("*.py"))
        if _own(path) is None
        for module in _imports(path)
        if _package(module) is not None
    ]
    assert wrong == []


def test_registry_loads_every_stage_and_refuses_unknown_names() -> None:
    for stage in registry.STAGES:
        assert callable(stage.load()) and isinstance(stage.config_class(), type)
        for attr in (*stage.inputs, *stage.outputs):
            assert isinstance(getattr(registry.Scene(Path("x")), attr), Path)
    with pytest.raises(UsageError, match="unknown stage 'mine'"):
        registry.get("mine")


def test_help_imports_no_heavy_module() -> None:
    code = (
        "import sys\nfrom doppel_data import cli\n"
        "heavy = {'pycolmap', 'pandas', 'pyarrow', 'matplotlib', 'ray', 'sklearn', 'scipy',\n"
        "         'torch', 'kornia'}\n"
        "print(sorted(heavy & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _module_of(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def test_no_module_imports_in_a_circle() -> None:
    """Top-level and function-level imports alike: a circle means the shared part belongs in
    a module below both (or a function passed in)."""
    modules = {_module_of(p): p for p in PACKAGE.rglob("*.py")}
    graph = {m: {i for i in _imports(p) if i in modules and i != m} for m, p in modules.items()}
    cycles = []
    state: dict[str, int] = {}  # 1: on the stack, 2: done

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append(" -> ".join([*stack[stack.index(n) :], n]))
            elif n not in state:
                visit(n, [*stack, n])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert cycles == []


def _names() -> dict[str, set[str]]:
    """Every module and package name under doppel_data, with where it is."""
    found: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*"):
        if (path.suffix == ".py" and path.stem != "__init__") or (path / "__init__.py").is_file():
            found.setdefault(path.stem, set()).add(str(path.relative_to(PACKAGE)))
    return found


def _one_letter_apart(a: str, b: str) -> bool:
    if abs(len(a) - len(b)) > 1 or a == b:
        return False
    if len(a) == len(b):
        return sum(x != y for x, y in zip(a, b, strict=True)) == 1
    short, long = sorted((a, b), key=len)
    return any(long[:i] + long[i + 1 :] == short for i in range(len(long)))


def test_the_layout_shows_the_plan() -> None:
    """At most a dozen flat modules, and no two names a letter apart (review and reviews,
    matches and matchers): a reader finds each thing under one name."""
    flat = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(flat) <= MAX_FLAT, flat
    names = _names()
    close = [
        f"{sorted(names[a])} ~ {sorted(names[b])}"
        for a in sorted(names)
        for b in sorted(names)
        if a < b and _one_letter_apart(a, b)
    ]
    assert close == []


REGISTRY_DIR = PACKAGE / "registry"
# what only the registry may call: the lock, and every writer of a done marker
LIFECYCLE_CALLS = {
    ("locks", "hold"),
    ("markers", "write"),
    ("markers", "clear"),
    ("markers", "retire"),
    ("markers", "drop_previous"),
    ("registry", "complete"),
    ("registry", "runner"),
}
LIFECYCLE_IMPORTS = {
    "doppel_data.scene.locks",
    "doppel_data.scene.markers.write",
    "doppel_data.scene.markers.clear",
    "doppel_data.scene.markers.retire",
    "doppel_data.registry.complete",
    "doppel_data.registry.lifecycle.complete",
}


def lifecycle_breaches(path: Path) -> list[str]:
    """Where a module locks a folder, writes a marker or loads a runner itself."""
    wrong = [f"imports {m}" for m in sorted(_imports(path) & LIFECYCLE_IMPORTS)]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            owner = node.func.value
            name = owner.id if isinstance(owner, ast.Name) else ""
            if (name, node.func.attr) in LIFECYCLE_CALLS:
                wrong.append(f"{name}.{node.func.attr}()")
            if node.func.attr == "load" and not node.args and name in {"stage", "registry"}:
                wrong.append(f"{name}.load()")
    return wrong


def test_only_the_registry_locks_and_marks() -> None:
    """Only the registry takes a folder's lock, writes or drops a done marker and loads a
    runner: every caller goes through ``registry.call`` (options checked, folder locked, old
    marker set aside, marker written last), and no runner finishes itself."""
    wrong = []
    for path in sorted(PACKAGE.rglob("*.py")):
        if REGISTRY_DIR in path.parents or path.relative_to(PACKAGE).as_posix() in {
            "scene/markers.py",
            "scene/locks.py",
        }:
            continue
        wrong += [f"{path.relative_to(PACKAGE)}: {w}" for w in lifecycle_breaches(path)]
    assert wrong == []


def test_the_lifecycle_check_finds_a_breach(tmp_path: Path) -> None:
    """The check above can fail: a runner that locks and marks by itself is found."""
    runner = tmp_path / "runner.py"
    runner.write_text(
        "from doppel_data import registry\nfrom doppel_data.scene import locks\n"
        "def run(config, out):\n    with locks.hold(out, 'x'):\n"
        "        registry.complete('x', config, out)\n"
    )
    assert lifecycle_breaches(runner) == [
        "imports doppel_data.scene.locks",
        "locks.hold()",
        "registry.complete()",
    ]


def _package_graph() -> dict[str, set[str]]:
    """Library package -> the library packages its modules import (stages and flat modules
    left out): the arrows of the plan."""
    packages = {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()} - {"stages"}
    graph: dict[str, set[str]] = {p: set() for p in packages}
    for package in packages:
        for path in (PACKAGE / package).rglob("*.py"):
            for module in _imports(path):
                parts = module.split(".")
                if len(parts) > 1 and parts[1] in packages and parts[1] != package:
                    graph[package].add(parts[1])
    return graph


def test_library_packages_import_one_way() -> None:
    """No two library packages import each other (scene/ and labels/ did, through the pair
    rule): what both need belongs in the lower one."""
    graph = _package_graph()
    both = sorted(f"{a} <-> {b}" for a in graph for b in graph[a] if a < b and a in graph[b])
    assert both == []
