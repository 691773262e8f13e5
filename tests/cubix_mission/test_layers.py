"""The layers of DESIGN section 2, checked on the source: ``drone`` imports nothing of
``cubix_mission``, ``cubix_mission`` never imports ``sim``, and no two files import
each other (directly or around a loop).

Every module of the three packages is parsed (:mod:`ast`, nothing is imported), and
every import statement counts, at module level or inside a function (a lazy import
is a dependency too), as does ``importlib.import_module("constant")``. Imports under
``if TYPE_CHECKING:`` count for the layers (a type-level dependency is one) but not
for cycles (they never run).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

# one xdist worker runs the whole module: its module-scoped fixture is built once
pytestmark = pytest.mark.xdist_group("layers")

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("drone", "cubix_mission", "sim")
#: (importer's package, imported package): forbidden
FORBIDDEN = {("drone", "cubix_mission"), ("drone", "sim"), ("cubix_mission", "sim")}


@dataclass(frozen=True)
class Import:
    """One import statement: who imports what, where."""

    module: str  #: importing module, dotted
    target: str  #: imported module, dotted (a name imported from a module: that module)
    line: int
    type_only: bool  #: under ``if TYPE_CHECKING:``


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(source: str, module: str, is_package: bool, known: set[str]) -> list[Import]:
    """Every import in ``source`` (module ``module``), resolved to dotted names.

    ``from a import b`` names module ``a.b`` when that is a module in ``known``,
    else ``a``; relative imports are resolved against ``module``'s package.
    """
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    found: list[Import] = []

    def visit(node: ast.AST, type_only: bool) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.body:
                visit(child, True)
            for child in node.orelse:
                visit(child, type_only)
            return
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.append(Import(module, alias.name, node.lineno, type_only))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.append(Import(module, sub if sub in known else base, node.lineno, type_only))
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            found.append(Import(module, node.args[0].value, node.lineno, type_only))
        for child in ast.iter_child_nodes(node):
            visit(child, type_only)

    visit(tree, False)
    return found


def walk(root: Path, packages=PACKAGES) -> list[Import]:
    """The imports of every module of ``packages`` under ``root``."""
    files = {module_name(p, root): p for pkg in packages for p in (root / pkg).rglob("*.py")}
    known = set(files)
    out: list[Import] = []
    for name, path in sorted(files.items()):
        source = path.read_text(encoding="utf-8")
        out += imports_of(source, name, path.name == "__init__.py", known)
    return out


def layer_violations(imports: list[Import]) -> list[str]:
    bad = []
    for i in imports:
        pair = (i.module.partition(".")[0], i.target.partition(".")[0])
        if pair in FORBIDDEN:
            bad.append(f"{i.module}:{i.line} imports {i.target} ({pair[0]} -> {pair[1]})")
    return bad


def import_cycles(imports: list[Import], known: set[str]) -> list[list[str]]:
    """Strongly connected groups of modules (more than one, or one importing itself),
    over the imports that run (Tarjan's algorithm, iterative)."""
    graph: dict[str, set[str]] = {m: set() for m in known}
    for i in imports:
        if not i.type_only and i.target in known:
            graph[i.module].add(i.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    groups: list[list[str]] = []
    counter = 0
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    m = stack.pop()
                    on_stack.discard(m)
                    group.append(m)
                    if m == node:
                        break
                if len(group) > 1 or node in graph[node]:
                    groups.append(sorted(group))
    return sorted(groups)


# -- the code base ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return walk(ROOT)


def test_the_walk_sees_every_package_and_lazy_imports(imports):
    importers = {i.module.partition(".")[0] for i in imports}
    assert importers == set(PACKAGES)
    # the backend registry's lazy import inside a function is seen
    assert any(i.module == "cubix_mission.backends" for i in imports)
    assert len({i.module for i in imports}) > 100


def test_no_import_against_the_layers(imports):
    assert layer_violations(imports) == []


def test_no_import_cycle_between_files(imports):
    ours = {i.target for i in imports if i.target.partition(".")[0] in PACKAGES}
    assert import_cycles(imports, {i.module for i in imports} | ours) == []


def test_one_error_hierarchy_across_the_layers():
    import cubix_mission.errors as mission_errors
    import drone.errors as drone_errors

    for name in drone_errors.__all__:
        assert getattr(mission_errors, name) is getattr(drone_errors, name)
    for name in mission_errors.__all__:
        assert issubclass(getattr(mission_errors, name), drone_errors.CubixError)


def test_the_missions_pillar_is_what_the_estimator_reads():
    import numpy as np

    from cubix_mission.environment import AprilTagPlacement, Pillar
    from drone.estimator import TaggedPillar, TagMap, TagPlacement

    tag = AprilTagPlacement(3, "+x", 0.1, 1.2)
    pillar = Pillar("p", np.zeros(2), np.array([0.4, 0.6]), 0.0, 3.0, (tag,))
    assert isinstance(pillar, TaggedPillar) and isinstance(tag, TagPlacement)
    assert TagMap.from_pillar(pillar).tags[3][1][:3, 3] == pytest.approx([0.2, 0.0, 1.2])


def test_the_cli_parser_and_the_error_root_load_nothing_heavy():
    """The lazy package exports: ``drone.errors`` (every layer's) and the plugged-in
    ``sim-drone`` parser do not load OpenCV, numba or the simulator's physics."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from cubix_mission.cli import build_parser\n"
        "build_parser()\n"
        "heavy = ('cv2', 'numba', 'sim.world', 'drone.apriltag')\n"
        "print(sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_sim_drone_is_plugged_in_through_its_entry_point():
    from cubix_mission.commands import subcommands
    from sim.sim_drone_cli import run_sim_drone

    assert subcommands()["sim-drone"].run is run_sim_drone


# -- the checker itself -----------------------------------------------------------------


def _tree(tmp_path: Path, files: dict[str, str]) -> list[Import]:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    return walk(tmp_path)


BASE = {"drone/__init__.py": "", "cubix_mission/__init__.py": "", "sim/__init__.py": ""}


def test_a_lazy_import_against_the_layers_is_found(tmp_path):
    imports = _tree(
        tmp_path,
        BASE
        | {
            "drone/link.py": "def f():\n    from cubix_mission.errors import ConfigError\n",
            "cubix_mission/errors.py": "import drone.link\n",
            "cubix_mission/cli.py": "def g():\n    import importlib\n"
            "    importlib.import_module('sim.tool')\n",
            "sim/tool.py": "from cubix_mission import errors\nfrom drone import link\n",
        },
    )
    assert layer_violations(imports) == [
        "cubix_mission.cli:3 imports sim.tool (cubix_mission -> sim)",
        "drone.link:2 imports cubix_mission.errors (drone -> cubix_mission)",
    ]


def test_cycles_are_found_and_type_only_imports_do_not_make_one(tmp_path):
    imports = _tree(
        tmp_path,
        BASE
        | {
            "sim/a.py": "from sim.b import x\n",
            "sim/b.py": "from . import c\nx = 1\n",
            "sim/c.py": "def f():\n    from .a import y\n",
            "sim/d.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
            "    from sim.e import z\n",
            "sim/e.py": "import sim.d\n",
            "sim/f.py": "import sim.f\n",
        },
    )
    known = {i.module for i in imports} | {"sim.a", "sim.b", "sim.c", "sim.d", "sim.e", "sim.f"}
    assert import_cycles(imports, known) == [["sim.a", "sim.b", "sim.c"], ["sim.f"]]
