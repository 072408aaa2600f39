"""The import map (issue #31, item 7 and "Done when"): no circle, at most 3 imports that run back
up, no module over 450 lines, and the mode registry on the ground floor.

The graph is built with :mod:`ast` from the installed package's files (``warpvol.__file__``'s
folder) by ``tests/import_map.py``, which also prints it (``python tests/import_map.py``): every
``import`` / ``from … import`` of a warpvol module counts, at module level or inside a function,
a ``TYPE_CHECKING`` block included (an import put inside a function still runs, and
still ties the two files together). ``from pkg import name`` counts as an import of ``pkg.name``
when that is a module, else of ``pkg``. A package's implicit import of its parents is not counted
(every submodule would otherwise import ``warpvol/__init__.py``): ``import warpvol`` written in a
submodule is.

Floors (:data:`FLOORS`) are the layering the package is built on, lowest first; every module must
be on one (the longest matching prefix places it), so a new file is placed on purpose. An import
of a module on a higher floor "runs back up"; the ones allowed are listed in
:data:`ALLOWED_UP`, each with its reason, and there may be at most 3.
"""

from __future__ import annotations

import os

from import_map import PKG, circles, import_graph, modules

MAX_LINES = 450

#: Lowest first. A module sits on the floor of its longest matching prefix (a dotted module name;
#: a package's name covers its submodules unless one of them is named on its own; ``=name`` is
#: that module alone).
FLOORS = [
    ("ground: constants, limits, logging, the mode registry, the volume-source protocol and the support "
     "tables' vocabulary; import nothing of warpvol's but each other",
     ["warpvol.conventions", "warpvol.limits", "warpvol.log", "warpvol.identity", "warpvol.modes.registry",
      "warpvol.march.registry", "warpvol.support", "warpvol.sources"]),
    ("data: volumes, stores and their readers, transfer functions, cameras, frames, movie files",
     ["warpvol.volume", "warpvol.io", "warpvol.multiscale", "warpvol.inputs", "warpvol.transfer", "warpvol.camera",
      "warpvol.frame", "warpvol.image", "warpvol.metrics", "warpvol.movie_file"]),
    ("scene and settings: what a frame draws besides the volume, and how (host side)",
     ["warpvol.scene", "warpvol.settings", "warpvol.march.config", "warpvol.analytic", "warpvol.reference",
      "warpvol.reference_rays"]),
    ("march: the kernels' device code, the blend and skip modes, the skip maps",
     ["warpvol.march", "warpvol.modes", "warpvol.skipmaps", "warpvol.streaming.kernel", "warpvol.streaming.lod"]),
    ("frames: device resources, the renderers (in-core and streamed), DRR and gradients",
     ["warpvol.resources", "warpvol.scene.layers", "warpvol.renderer", "warpvol.streaming", "warpvol.pipeline",
      "warpvol.drr", "warpvol.dvr_grad", "warpvol.grad", "warpvol.torch"]),
    ("products: movies, the Dask cluster, the viewer, the PyVista comparison",
     ["warpvol.movie", "warpvol.distributed", "warpvol.viewer", "warpvol.pyvista_compare"]),
    ("the public door: warpvol/__init__.py (wv.X)", ["=warpvol"]),
    ("the command line, a client of the door", ["warpvol.cli"]),
]

#: Imports of a module on a higher floor that are kept, with why. At most 3.
ALLOWED_UP: dict[tuple[str, str], str] = {}

#: Modules allowed over MAX_LINES lines, with why: none.
LONG_MODULES: dict[str, str] = {}

MODULES = modules(PKG)


def floor_of(module: str) -> int | None:
    best, floor = -1, None
    for level, (_, prefixes) in enumerate(FLOORS):
        for prefix in prefixes:
            exact = prefix.startswith("=")
            prefix = prefix.lstrip("=")
            if (module == prefix or (not exact and module.startswith(prefix + "."))) and len(prefix) > best:
                best, floor = len(prefix), level
    return floor


GRAPH = import_graph(MODULES)
#: Packages that import their modules with importlib, which ast does not see: warpvol.modes imports
#: every mode file in it (each registers itself), so it imports them all.
PLUGIN_PACKAGES = ("warpvol.modes",)
for _pkg in PLUGIN_PACKAGES:
    GRAPH[_pkg] |= {m for m in MODULES if m.startswith(_pkg + ".")}


def test_no_circle():
    found = [circle for _, circle in circles(GRAPH)]
    assert not found, "import circles:\n" + "\n".join(" -> ".join(c) for c in found)


def test_every_module_is_on_a_floor():
    assert not [m for m in MODULES if floor_of(m) is None], "place these modules in FLOORS"


def test_at_most_3_imports_run_back_up():
    placed = {m for m in MODULES if floor_of(m) is not None}  # (the test above names the others)
    up = sorted((m, t) for m, ts in GRAPH.items() for t in ts if {m, t} <= placed and floor_of(t) > floor_of(m))
    unexplained = [f"{m} (floor {floor_of(m)}) -> {t} (floor {floor_of(t)})" for m, t in up
                   if (m, t) not in ALLOWED_UP]
    assert not unexplained, "imports that run back up:\n" + "\n".join(unexplained)
    assert len(up) <= 3, up
    stale = [edge for edge in ALLOWED_UP if edge not in up]
    assert not stale, f"no longer imported (or no longer upward): delete from ALLOWED_UP: {stale}"


def test_the_mode_registry_is_on_the_ground_floor():
    """Item 3: warpvol/modes/registry.py imports nothing of warpvol's (its mode files, which import
    the march and the skip maps, register themselves into it), and the ground floor imports only
    the ground floor."""
    assert GRAPH["warpvol.modes.registry"] == set()
    ground = [m for m in MODULES if floor_of(m) == 0]
    assert {t for m in ground for t in GRAPH[m]} <= set(ground)


def test_no_module_over_450_lines():
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert set(long) <= set(LONG_MODULES), f"over {MAX_LINES} lines (split by domain): {long}"
    assert not set(LONG_MODULES) - set(long), "no longer long: delete from LONG_MODULES"


def test_the_reference_stays_independent_of_the_kernels():
    """The NumPy reference (reference.py and its rays, reference_rays.py) reaches no renderer,
    march, skip-map or mode-file code, directly or through what it imports."""
    seen, todo = set(), ["warpvol.reference"]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(GRAPH[m])
    def kernel_code(m):
        first = m.split(".")[1] if "." in m else ""
        return (first in ("renderer", "resources", "skipmaps", "streaming", "drr", "dvr_grad")
                or (first == "march" and m != "warpvol.march.config")  # the settings' plain-Python kernel key
                or (first == "modes" and m != "warpvol.modes.registry"))

    banned = sorted(m for m in seen if kernel_code(m))
    assert not banned, banned


def test_import_warpvol_stays_light():
    """``import warpvol`` loads neither the viewer (wv.Viewer is imported on first use) nor the
    command line."""
    import subprocess
    import sys

    code = ("import sys, warpvol; print(sorted(m for m in sys.modules if m.split('.')[:2] in "
            "(['warpvol', 'viewer'], ['warpvol', 'cli']) or m.split('.')[0] == 'trame'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, PYTHONPATH=str(PKG.parent)))
    assert out.stdout.strip() == "[]", out.stdout
