"""The import-layer contract: data flows one way, and so do imports.

Every ``import`` in the project's three packages is read from the source (function-level
ones included; ``if TYPE_CHECKING:`` blocks excluded, and ``__main__`` blocks too except in
``evolve``, whose script blocks count for its import cycles) and checked against the layers
of README's design section, and ``evolve``'s against its rooms (:data:`EVOLVE_ROOMS`).
``make lint`` runs this file; so does ``make test``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest
from support import ROOT

PACKAGES = ("shepherd2d", "policies", "evolve")

LAYERS = {
    # L0 contracts: what every layer may know.
    "params": 0,
    "obstacles": 0,
    "scenario": 0,
    "fileio": 0,
    "observation": 0,
    "teams": 0,
    # L1 stages (and the compiled helpers they share).
    "_cache": 0,
    "firstrun": 0,
    "compiled": 1,
    "_engine": 1,
    "kernel_params": 1,
    "random_streams": 1,
    "geometry": 1,
    "neighbours": 1,
    "perception": 1,
    "route": 1,
    "terrain": 1,
    "planner": 1,
    "dogs": 1,
    "sheep": 1,
    "physics": 1,
    "episode_state": 1,
    "metrics": 1,
    "displacements": 1,
    # L2 the world and its driver.
    "world": 2,
    "placement": 2,
    "snapshot": 2,
    "runner": 2,
    # L3 readers of the world.
    "envs": 3,
    "render": 3,
    "reference": 3,
    # L4 entry points.
    "cli": 4,
    "__main__": 4,
}
"""Layer of each module (or sub-package) of ``shepherd2d``; a module imports only from
its own layer or below."""

EVOLVE_ROOMS = {
    "core": {"core"},
    "watch": {"core", "watch"},
    "study": {"core", "watch", "study"},
    "cli": {"core", "watch", "study", "cli"},
}
"""The rooms of ``evolve`` and the rooms each may import: the core (settings, problem,
searcher, backends, loop) nothing else, the observers of a run the core, the studies the
core and the observers, the command lines anything."""
EVOLVE_ENTRY_MODULES = (
    "evolve.__main__",
    "evolve.bench",
    "evolve.distill",
    "evolve.obstacle_report",
    "evolve.ppo",
    "evolve.remeasure",
    "evolve.learners",
    "evolve.sensitivity",
    "evolve.sweep",
)
"""``python -m evolve[.X]``: a docstring and a guarded call of ``evolve.cli.<command>``."""

FORBIDDEN_BELOW_READERS = ("policies", "evolve", "gymnasium", "pygame", "torch", "matplotlib")
"""Never imported by an L0-L2 module of shepherd2d."""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            out[module_name(path)] = path
    return out


def _is_script_block(node: ast.AST) -> bool:
    """``if __name__ == "__main__":``."""
    return isinstance(node, ast.If) and "__name__ == '__main__'" in ast.unparse(node.test)


def _type_checking_nodes(tree: ast.AST, *, script_blocks: bool = False) -> set[int]:
    """Imports that never run as part of the module: ``if TYPE_CHECKING:`` blocks, and
    unless ``script_blocks`` ``if __name__ == "__main__":`` blocks (run as a script, the
    module is ``__main__``)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        test = ast.unparse(node.test) if isinstance(node, ast.If) else ""
        if "TYPE_CHECKING" in test or (_is_script_block(node) and not script_blocks):
            for child in node.body:
                skip.update(id(n) for n in ast.walk(child))
    return skip


def imports_of(name: str, path: Path, *, script_blocks: bool = False) -> set[str]:
    """Absolute names of everything ``path`` imports (module-level or inside functions;
    with ``script_blocks`` also inside ``if __name__ == "__main__":``)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_checking_nodes(tree, script_blocks=script_blocks)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            found.add(target)
            found.update(f"{target}.{alias.name}" for alias in node.names)
    return found


def project_graph() -> dict[str, set[str]]:
    """Edges between project modules; importing ``a.b.c`` from outside package ``a.b``
    also runs ``a`` and ``a.b`` (their ``__init__``), so those count as edges too.  In
    ``evolve`` the imports of ``__main__`` blocks are edges as well: ``python -m evolve.X``
    runs them, and a stub there must not close a circle."""
    modules = project_modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        edges: set[str] = set()
        script_blocks = name.split(".")[0] == "evolve"
        for target in imports_of(name, path, script_blocks=script_blocks):
            parts = target.split(".")
            for i in range(1, len(parts) + 1):
                prefix = ".".join(parts[:i])
                inside = name == prefix or name.startswith(prefix + ".")
                if prefix in modules and prefix != name and (i == len(parts) or not inside):
                    edges.add(prefix)
        graph[name] = edges
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def layer(name: str) -> int | None:
    parts = name.split(".")
    if parts[0] != "shepherd2d" or len(parts) == 1:
        return None
    return LAYERS.get(parts[1])


def test_every_shepherd2d_module_has_a_layer():
    unplaced = [n for n in project_modules() if n.startswith("shepherd2d.") and layer(n) is None]
    assert not unplaced, f"give these a layer in LAYERS: {unplaced}"


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_no_import_cycles():
    cycle = find_cycle(project_graph())
    assert cycle is None, " -> ".join(cycle or [])


@pytest.mark.slow  # 1.0-1.8 s: make test-fast stays under 2 minutes (CI runs every test)
def test_imports_go_down_the_layers():
    wrong = []
    for name, edges in project_graph().items():
        own = layer(name)
        if own is None:
            continue
        for target in edges:
            theirs = layer(target)
            if theirs is not None and theirs > own:
                wrong.append(f"{name} (L{own}) imports {target} (L{theirs})")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("name", sorted(n for n in project_modules() if (layer(n) or 9) <= 2))
def test_core_imports_no_policy_cli_rendering_or_gym(name):
    found = imports_of(name, project_modules()[name])
    bad = sorted(t for t in found if t.split(".")[0] in FORBIDDEN_BELOW_READERS)
    assert not bad, f"{name} imports {bad}"


ENGINE_ROOM_DOORS = {"shepherd2d.physics", "shepherd2d.snapshot"}
"""The only modules outside ``shepherd2d._engine`` that may import it: its C boundary is
private, as pymunk's ``_chipmunk_cffi`` is."""


def test_only_the_physics_and_the_snapshots_enter_the_engine_room():
    entered = []
    for name, path in project_modules().items():
        if name.startswith("shepherd2d._engine") or name in ENGINE_ROOM_DOORS:
            continue
        found = imports_of(name, path)
        if any(t == "shepherd2d._engine" or t.startswith("shepherd2d._engine.") for t in found):
            entered.append(name)
    assert not entered, (
        f"import the engine room only through {sorted(ENGINE_ROOM_DOORS)}: {entered}"
    )


@pytest.mark.slow  # 1.0-1.8 s: make test-fast stays under 2 minutes (CI runs every test)
def test_only_the_command_line_imports_policies():
    for name, path in project_modules().items():
        if name.startswith("shepherd2d") and layer(name) != 4:
            found = imports_of(name, path)
            assert not any(t.split(".")[0] == "policies" for t in found), name


def test_policies_need_only_the_contracts():
    allowed = {"shepherd2d", "shepherd2d.observation", "shepherd2d.fileio", "shepherd2d.teams"}
    for name, path in project_modules().items():
        if name.split(".")[0] != "policies":
            continue
        simulator = {t for t in imports_of(name, path) if t.split(".")[0] == "shepherd2d"}
        modules = {t for t in simulator if t in project_modules()}
        assert modules <= allowed, f"{name} imports {sorted(modules - allowed)}"


def test_the_graph_reader_sees_function_level_imports_and_cycles():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}
    assert find_cycle(graph) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    # function-level imports are edges too (cli imports policies inside main())
    assert "policies" in imports_of("shepherd2d.cli", ROOT / "shepherd2d/cli/__init__.py")


def test_importing_policies_loads_no_simulator_machinery():
    code = (
        "import sys, policies; heavy = [m for m in ('numba', 'pymunk', 'gymnasium', "
        "'torch', 'shepherd2d.world') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_no_module_imports_a_name_from_the_package_root():
    """``shepherd2d/__init__`` re-exports the package and registers the env; a module of
    the package importing a name from it would be an arrow back up (``env`` once
    imported ``register_env`` from it)."""
    modules = project_modules()
    for name, path in modules.items():
        if name.split(".")[0] != "shepherd2d" or name == "shepherd2d":
            continue
        from_root = {
            t for t in imports_of(name, path) if t.rpartition(".")[0] == "shepherd2d"
        } - set(modules)
        assert not from_root, f"{name} imports {sorted(from_root)} from shepherd2d/__init__"


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_the_simulator_never_imports_the_evolution():
    for name, path in project_modules().items():
        if name.split(".")[0] == "shepherd2d":
            found = imports_of(name, path)
            assert not any(t.split(".")[0] == "evolve" for t in found), name


def test_script_blocks_are_not_imports_of_the_module(tmp_path):
    path = tmp_path / "mod.py"
    path.write_text("import os\nif __name__ == '__main__':\n    import json\n")
    assert imports_of("mod", path) == {"os"}
    assert imports_of("mod", path, script_blocks=True) == {"os", "json"}


# ---------------------------------------------------------------------- evolve's rooms


def evolve_room(name: str) -> str | None:
    """The room (``core``, ``watch``, ``study``, ``cli``) of an ``evolve`` module, None
    for the package itself and its entry modules."""
    parts = name.split(".")
    return parts[1] if len(parts) > 2 or (len(parts) == 2 and parts[1] in EVOLVE_ROOMS) else None


def test_every_evolve_module_is_in_a_room_or_an_entry_module():
    stray = [
        n
        for n in project_modules()
        if n.startswith("evolve.")
        and evolve_room(n) not in EVOLVE_ROOMS
        and n not in EVOLVE_ENTRY_MODULES
    ]
    assert not stray, f"put these in a room of EVOLVE_ROOMS: {stray}"


def test_evolve_rooms_import_only_the_rooms_above_them():
    wrong = []
    modules = project_modules()
    for name, path in modules.items():
        room = evolve_room(name)
        if name.split(".")[0] != "evolve" or room is None:
            continue
        for target in imports_of(name, path, script_blocks=True):
            theirs = evolve_room(target)
            if target.split(".")[0] == "evolve" and theirs not in EVOLVE_ROOMS[room]:
                wrong.append(f"{name} ({room}) imports {target} ({theirs or 'evolve'})")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("name", EVOLVE_ENTRY_MODULES)
def test_evolve_entry_modules_only_call_their_command(name):
    """A docstring and ``if __name__ == "__main__":`` importing ``main`` from
    ``evolve.cli.<command>`` and raising ``SystemExit(main())``: guarded, because "spawn"
    workers import the main module as ``__mp_main__``."""
    path = project_modules()[name]
    tree = ast.parse(path.read_text())
    docstring, block = tree.body
    assert isinstance(docstring, ast.Expr) and isinstance(docstring.value, ast.Constant)
    assert _is_script_block(block)
    assert isinstance(block, ast.If)
    imported, call = block.body
    command = "evolve" if name == "evolve.__main__" else name.split(".")[1]
    assert ast.unparse(imported) == f"from .cli.{command} import main"
    assert ast.unparse(call) == "raise SystemExit(main())"


@pytest.mark.slow  # 1.3-1.9 s: make test-fast stays under 2 minutes (CI runs every test)
def test_the_evolve_room_check_sees_script_blocks_and_rooms():
    assert evolve_room("evolve.core.ga") == "core" and evolve_room("evolve.cli") == "cli"
    assert evolve_room("evolve") is None and evolve_room("evolve.sweep") is None
    edges = project_graph()["evolve.sweep"]
    assert "evolve.cli.sweep" in edges  # the entry module's script block is an edge


@pytest.mark.slow
@pytest.mark.parametrize(
    "code",
    [
        "import shepherd2d, sys; assert 'gymnasium' not in sys.modules; import gymnasium",
        "import gymnasium, shepherd2d",
        "import gymnasium",  # then make('shepherd2d:...') imports the package itself
    ],
)
def test_the_env_is_registered_whatever_the_import_order(code):
    make = "shepherd2d:Shepherd2D-v0" if code == "import gymnasium" else "Shepherd2D-v0"
    script = f"{code}\nimport gymnasium as gym\nprint(gym.make({make!r}).spec.id)"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "Shepherd2D-v0"
