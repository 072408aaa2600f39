"""The import map of warpvol, for tests/test_architecture.py and by hand: ``python
tests/import_map.py [PACKAGE_DIR]`` prints the module and edge counts, each circle (strongly
connected component) and the imports inside it, as issue #31's review measured it.

Every ``import`` / ``from … import`` of a warpvol module counts, at module level or inside a
function (a ``TYPE_CHECKING`` block too). ``from pkg import name`` is an import of ``pkg.name``
when that is a module, else of ``pkg``. A package's implicit import of its parents is not counted.
"""

from __future__ import annotations

import ast
import os
import sys
from collections import defaultdict
from pathlib import Path

import warpvol

#: The installed package's folder.
PKG = Path(warpvol.__file__).resolve().parent


def modules(pkg: Path = PKG) -> dict[str, Path]:
    """Dotted name -> file of every module under ``pkg`` (``warpvol.io`` for ``io/__init__.py``)."""
    mods = {}
    for folder, _, files in os.walk(pkg):
        for name in files:
            if name.endswith(".py"):
                path = Path(folder) / name
                parts = ("warpvol",) + path.relative_to(pkg).with_suffix("").parts
                if parts[-1] == "__init__":
                    parts = parts[:-1]
                mods[".".join(parts)] = path
    return mods


def _targets(module: str, path: Path, node, mods) -> list[str]:
    """The warpvol modules one import statement names."""
    names = []
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names if a.name.split(".")[0] == "warpvol"]
    else:
        if node.level:
            base = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            pkg = ".".join(base + ([node.module] if node.module else []))
        else:
            pkg = node.module or ""
        if pkg.split(".")[0] != "warpvol":
            return []
        names = [f"{pkg}.{a.name}" if f"{pkg}.{a.name}" in mods else pkg for a in node.names]
    out = []
    for name in names:
        while name not in mods and "." in name:
            name = name.rsplit(".", 1)[0]
        if name in mods and name != module:
            out.append(name)
    return out


def import_graph(mods: dict[str, Path]) -> dict[str, set[str]]:
    """module -> the warpvol modules it imports (anywhere in the file)."""
    graph = defaultdict(set)
    for module, path in mods.items():
        graph[module]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                graph[module].update(_targets(module, path, node, mods))
    return dict(graph)


def circles(graph: dict[str, set[str]]) -> list[tuple[list[str], list[str]]]:
    """The strongly connected components of more than one module (Tarjan): (component, one circle
    through it as a path a -> b -> ... -> a)."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append((sorted(comp), _cycle_in(set(comp), graph)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _cycle_in(comp: set[str], graph) -> list[str]:
    """One circle through the component's first module: a -> b -> ... -> a (breadth-first, shortest)."""
    start = min(comp)
    prev, queue = {start: None}, [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & comp):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return [start] + path[::-1][1:] + [start] if path[-1] == start else path[::-1] + [start]
            if w not in prev:
                prev[w] = v
                queue.append(w)
    return sorted(comp)


def main(argv: list[str]) -> None:
    mods = modules(Path(argv[0]).resolve() if argv else PKG)
    graph = import_graph(mods)
    print("modules", len(mods), "edges", sum(len(v) for v in graph.values()))
    found = sorted(circles(graph), key=lambda c: len(c[0]), reverse=True)
    for comp, _ in found:
        print(len(comp), comp)
    print()
    for comp, _ in found:
        for m in comp:
            for t in sorted(graph[m] & set(comp)):
                print(f"  {m} -> {t}")
        print("--")


if __name__ == "__main__":
    main(sys.argv[1:])
