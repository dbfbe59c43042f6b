"""Imports point down the layer list of DESIGN.md, and no modules import each other in a circle.

Every module of ``evojax_swarm`` is parsed with ``ast`` (nothing is imported); every
``import`` statement counts, at module level or inside a function. Layers, top to bottom::

    cli > studies > experiment, config, sweep > trainer, distributed > io
        > tasks (with the episode loop) > strategies > policies > physics > struct

A module may import its own layer and the layers below it. The exceptions the layer
list makes: ``evojax_swarm/__init__.py`` re-exports names from below (it is not
checked, and sits at the layer of the highest module it imports), and a layer's
package ``__init__`` may import its own modules.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "evojax_swarm"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE

#: top to bottom; the first dotted part after ``evojax_swarm.`` picks the layer
LAYERS = (
    ("cli",),
    ("studies",),
    ("experiment", "config", "sweep"),
    ("trainer", "distributed"),
    ("io",),
    ("tasks",),
    ("strategies",),
    ("policies",),
    ("physics",),
    ("struct", "registry", "ranges"),
)
RANK = {part: len(LAYERS) - i for i, parts in enumerate(LAYERS) for part in parts}


def module_name(path: Path) -> str:
    parts = (PACKAGE, *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def is_package(name: str) -> bool:
    return MODULES[name].name == "__init__.py"


def imported_modules(name: str) -> set[str]:
    """The ``evojax_swarm`` modules ``name`` imports, anywhere in its file."""
    tree = ast.parse(MODULES[name].read_text(encoding="utf-8"), filename=str(MODULES[name]))
    package = name if is_package(name) else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: up level - 1 packages from this module's package
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            # ``from pkg import mod`` imports the module pkg.mod; ``from mod import name`` imports mod
            targets = [f"{source}.{a.name}" if f"{source}.{a.name}" in MODULES else source for a in node.names]
        else:
            continue
        for target in targets:
            # ``import a.b.c`` names a.b.c; keep the longest prefix that is one of ours
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                out.add(target)
    return out


GRAPH = {name: imported_modules(name) for name in MODULES}


def rank(name: str) -> int:
    if name == PACKAGE:  # the re-exporting root: as high as what it re-exports
        return max((rank(m) for m in GRAPH[PACKAGE]), default=0)
    part = name.split(".")[1]
    if part not in RANK:
        raise KeyError(f"{name} is in no layer: add {part!r} to LAYERS (tests/test_layering.py) and DESIGN.md")
    return RANK[part]


def _layer(name: str) -> str:
    return "the re-exporting package root" if name == PACKAGE else name.split(".")[1]


def test_every_module_has_a_layer():
    missing = sorted({name.split(".")[1] for name in MODULES if name != PACKAGE} - set(RANK))
    assert not missing, f"modules in no layer: {missing}"


def test_imports_point_down():
    upward = []
    for name, imports in GRAPH.items():
        if name == PACKAGE:
            continue
        for target in sorted(imports):
            if rank(target) > rank(name):
                upward.append(f"{name} (layer {_layer(name)}) imports {target} (layer {_layer(target)})")
    assert not upward, "imports pointing up:\n" + "\n".join(upward)


def _cycles() -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each as one cycle."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(GRAPH[v]):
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
                components.append(component)

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return [_one_cycle(set(c)) for c in components]


def _one_cycle(component: set[str]) -> list[str]:
    """A path a -> b -> ... -> a inside ``component``."""
    start = min(component)
    path, seen = [start], {start}
    while True:
        nxt = sorted(GRAPH[path[-1]] & component)
        back = [w for w in nxt if w in seen]
        if back:
            return path[path.index(back[0]):] + [back[0]]
        path.append(nxt[0])
        seen.add(nxt[0])


def test_no_import_cycles():
    cycles = _cycles()
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


# -- the checker itself ---------------------------------------------------------------
def test_function_level_and_relative_imports_are_seen():
    # io.pictures draws the tasks (function bodies do not hide imports from this test)
    assert "evojax_swarm.tasks.khepera" in GRAPH["evojax_swarm.io.pictures"]
    # ``from .walls import bounds`` inside a function of physics.active2d.render
    assert "evojax_swarm.physics.active2d.walls" in GRAPH["evojax_swarm.physics.active2d.render"]
    # ``from evojax_swarm.physics import active2d as a``: the package, not physics/__init__
    assert "evojax_swarm.physics.active2d" in GRAPH["evojax_swarm.tasks.morphobots"]


def test_io_draws_recordings_and_runs_no_episodes():
    # io sits above the tasks and may read them, but the episode loop belongs to the task side
    runs = sorted(m for m in MODULES if m.startswith(f"{PACKAGE}.io") and f"{PACKAGE}.tasks.rollout" in GRAPH[m])
    assert not runs, f"io modules that import the episode loop: {runs}"
